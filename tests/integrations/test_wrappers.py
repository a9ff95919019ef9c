"""TutorAdvice / ConstrainMask: one advise per state, info and masks, check_env, pickling."""

from __future__ import annotations

import pickle
import subprocess
import sys
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import knowfn
from knowfn.integrations import KEY, ConstrainMask, TutorAdvice

from .common import forbidden, tutor

calls = {"angle": 0}


@knowfn.feature
def angle(obs: Any) -> float:
    calls["angle"] += 1
    return float(obs[2])


@knowfn.guide(actions=["left", "right"])
def lean(angle: float) -> str:
    return "right" if angle > 0 else "left"


@knowfn.guide(actions=["left", "right"])
def lean_too(angle: float) -> str:
    return "right" if angle > 0 else "left"


@knowfn.guide(actions=["left", "right"])
def broken(obs: Any) -> str:
    raise RuntimeError("always")


class Counting:
    """A tutor proxy that counts advise calls."""

    def __init__(self, inner: knowfn.Tutor) -> None:
        self.inner, self.advised = inner, 0
        self.actions = inner.actions

    def advise(self, obs: Any, info: Any = None, *, record: bool = True) -> knowfn.Advice:
        self.advised += 1
        return self.inner.advise(obs, info, record=record)

    def feedback(self, *args: Any, **kwargs: Any) -> None:
        self.inner.feedback(*args, **kwargs)

    def report(self) -> Any:
        return self.inner.report()


@pytest.mark.parametrize("cls", [TutorAdvice, ConstrainMask])
def test_check_env_passes(cls: type[TutorAdvice]) -> None:
    check_env(cls(gym.make("CartPole-v1"), tutor()), skip_render_check=True)


def test_one_advise_and_one_feature_call_per_state_and_faults_counted_once() -> None:
    calls["angle"] = 0
    t = knowfn.Tutor([lean, lean_too, broken], features=[angle])
    counting = Counting(t)
    env = ConstrainMask(gym.make("CartPole-v1"), counting)  # type: ignore[arg-type]
    with pytest.warns(knowfn.KnowfnWarning, match="'broken'.*warned once"):
        obs, info = env.reset(seed=0)
    states, steps = 1, 0
    while True:
        mask = env.action_masks()
        env.action_masks()  # asking twice must not advise twice
        assert info[KEY]["mask"].tolist() == mask.tolist()
        assert info[KEY]["action"] == (1 if obs[2] > 0 else 0)
        obs, _, term, trunc, info = env.step(info[KEY]["action"])
        steps += 1
        if term or trunc:
            break
        states += 1
    assert counting.advised == states == calls["angle"]
    row = {r["name"]: r for r in t.report().to_records()}["broken"]
    assert row["faults"] == states
    assert KEY not in info if term else info[KEY] is not None
    if term:  # the episode is over: nothing to forbid (a vector env ignores this action)
        assert env.action_masks().tolist() == [True, True]


def test_masks_follow_the_constrain_and_info_is_plain_fresh_data() -> None:
    env = ConstrainMask(gym.make("CartPole-v1"), tutor())
    obs, info = env.reset(seed=3)
    seen_forbid = 0
    previous = None
    for _ in range(200):
        mask = env.action_masks()
        assert mask.dtype == bool and mask.shape == (2,)
        assert (not mask[0]) == forbidden(obs, 0)
        seen_forbid += not mask[0]
        entry = info[KEY]
        assert set(entry) == {"action", "weights", "mask"}
        assert previous is None or entry["mask"] is not previous["mask"]
        previous = entry
        obs, _, term, trunc, info = env.step(int(np.flatnonzero(mask)[-1]))
        if term or trunc:
            obs, info = env.reset()
    assert seen_forbid > 0


def test_wrong_action_space_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match=r"knows 2 actions.*has 3 .*`actions: \[a0, a1, a2\]`"):
        TutorAdvice(gym.make("Acrobot-v1"), tutor())
    with pytest.raises(ValueError, match=r"Box.*expected Discrete\(2\).*DiscretizeAction"):
        TutorAdvice(gym.make("MountainCarContinuous-v0"), tutor())


class _Named(gym.Wrapper[Any, Any, Any, Any]):
    """CartPole with ALE-style action names."""

    def get_action_meanings(self) -> list[str]:
        return ["LEFT", "RIGHT"]


def test_actions_named_in_another_order_are_a_clear_error() -> None:
    @knowfn.guide(actions=["RIGHT", "LEFT"])
    def lean(obs: Any) -> str:
        return "RIGHT" if obs[2] > 0 else "LEFT"

    with pytest.raises(ValueError, match=r"not the env's \['LEFT', 'RIGHT'\]"):
        TutorAdvice(_Named(gym.make("CartPole-v1")), knowfn.Tutor([lean]))


def test_action_masks_before_reset_says_what_to_do() -> None:
    with pytest.raises(RuntimeError, match=r"call env\.reset"):
        ConstrainMask(gym.make("CartPole-v1"), tutor()).action_masks()


def test_wrappers_pickle_with_their_tutor() -> None:
    env = ConstrainMask(gym.make("CartPole-v1"), tutor())
    env.reset(seed=0)
    copy = pickle.loads(pickle.dumps(env))
    _, info = copy.reset(seed=0)
    assert copy.action_masks().tolist() == info[KEY]["mask"].tolist()
    assert copy.tutor.actions == ("left", "right")


def test_the_wrappers_import_neither_sb3_nor_torch() -> None:
    code = ("import sys, knowfn.integrations as i; i.ConstrainMask; "
            "print(sorted(m for m in ('stable_baselines3', 'sb3_contrib', 'torch') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "[]", out.stdout


def test_a_rule_set_or_none_is_not_a_tutor() -> None:
    with pytest.raises(TypeError, match=r"TutorAdvice: tutor= takes a tutor.*got RuleSet"):
        TutorAdvice(gym.make("CartPole-v1"), knowfn.load_rules("rules/cartpole.yaml"))  # type: ignore[arg-type]
    with pytest.raises(TypeError, match=r"got NoneType, which has no actions, advise, feedback"):
        TutorAdvice(gym.make("CartPole-v1"), None)  # type: ignore[arg-type]
