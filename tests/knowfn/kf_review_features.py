"""A Python feature that is None in some states (tests/knowfn/test_bad_input_review.py)."""

from __future__ import annotations

from typing import Any

import knowfn


@knowfn.feature
def speed(obs: Any) -> Any:
    """obs[0] where it is not negative; None (undefined) elsewhere."""
    return None if obs[0] < 0 else obs[0]
