"""A review of 2026-12-25: the scorecard's env options with runs count make_env's own
``scale`` default as said."""

from __future__ import annotations

import pytest

from knowfn.commands.scorecard import _with_given
from knowfn.errors import KnowfnError


def test_scale_at_its_default_is_what_the_runs_were_trained_with() -> None:
    assert _with_given({}, ["scale=1"], True) == {"scale": 1}
    assert _with_given({"scale": 2.0}, ["scale=2"], True) == {"scale": 2}


def test_another_scale_than_the_runs_is_refused() -> None:
    with pytest.raises(KnowfnError, match=r"--env-arg scale=2: the runs were trained with env "
                                          r"options the defaults"):
        _with_given({}, ["scale=2"], True)
