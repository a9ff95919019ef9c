"""An env whose packages are an extra away says which extra (issue 17: the Atari and OpenCV
dependencies are the `atari` extra, not always installed)."""

from __future__ import annotations

import builtins
from typing import Any

import pytest

from knowfn import envs
from knowfn.errors import KnowfnError


def test_breakout_without_ale_py_names_the_atari_extra(monkeypatch: pytest.MonkeyPatch) -> None:
    real = builtins.__import__

    def fake(name: str, *args: Any, **kw: Any) -> Any:
        if name.split(".")[0] in ("ale_py", "envs_breakout"):
            raise ImportError("No module named 'ale_py'", name="ale_py")
        return real(name, *args, **kw)

    monkeypatch.setattr(builtins, "__import__", fake)
    monkeypatch.setattr(envs.importlib, "import_module", lambda m: fake(m))
    for name in ("breakout", "ALE/Breakout-v5"):
        with pytest.raises(KnowfnError, match=r"needs the 'ale_py' package.*knowfn\[atari\]"):
            envs.make(name)


def test_a_backend_imported_inside_the_factory_names_its_extra(
        monkeypatch: pytest.MonkeyPatch) -> None:
    import envs_breakout

    def factory(**kw: Any) -> Any:
        raise ImportError("No module named 'cv2'", name="cv2")

    monkeypatch.setattr(envs_breakout, "make_env", factory)
    with pytest.raises(KnowfnError, match=r"needs the 'cv2' package.*knowfn\[atari\]"):
        envs.make("breakout")


def test_a_scenario_in_the_name_and_in_the_keywords_must_agree() -> None:
    with pytest.raises(KnowfnError, match=r"names the scenario 'train-mix', and the env's "
                                          r"keywords \(--env-arg\) say scenario='eval-flash'"):
        envs.make("autoscale:train-mix", seed=0, scenario="eval-flash")
    import numpy as np

    same = envs.make("autoscale:eval-flash", seed=0, scenario="eval-flash")  # agreeing: fine
    plain = envs.make("autoscale:eval-flash", seed=0)
    assert np.array_equal(same.reset(seed=3)[0], plain.reset(seed=3)[0])
