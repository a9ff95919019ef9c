"""Issue 13, items 1-3 and 10: misbehaving knowledge functions never get a forbidden action
taken, never change the state anyone else sees, never crash or end training.

Each case is the failing input of the issue and its expected clean outcome. The end-to-end
cases train ``agents.DQN`` on a tiny corridor and check, with :class:`ForbiddenActionRecorder`
(a wrapper around the env, not the tutor's mask), that no action the constrain logic forbids
in the env's real state was ever passed to ``env.step``.
"""

from __future__ import annotations

import math
import time
import types
import warnings
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import knowfn
from agents import DQN, DQNConfig
from knowfn.core import MAX_WEIGHT
from knowfn.errors import DefinitionError, KnowfnWarning, KnowledgeFault
from knowfn.protocol import FAULT, OVERRULED

ACTIONS = ["LEFT", "STAY", "RIGHT", "JUMP"]
LEFT, STAY, RIGHT, JUMP = range(4)


# -- a tiny env and a recorder that knows the truth -----------------------------------------
class Corridor(gym.Env[np.ndarray, int]):
    """Cells 0..9; obs = [cell / 9, cell % 2] (float32, a fresh array every step). Reward 1
    for RIGHT, so the agent, left alone, learns to press exactly what the constrains forbid.
    """

    def __init__(self, length: int = 25) -> None:
        self.observation_space = spaces.Box(-10.0, 10.0, (2,), np.float32)
        self.action_space = spaces.Discrete(4)  # type: ignore[assignment]
        self.length, self.t, self.cell = length, 0, 0
        self._rng = np.random.default_rng(0)

    def _obs(self) -> np.ndarray:
        return np.array([self.cell / 9, self.cell % 2], dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.t, self.cell = 0, int(self._rng.integers(0, 10))
        return self._obs(), {"cell": self.cell}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.t += 1
        self.cell = int(np.clip(self.cell + (-1, 0, 1, 2)[action], 0, 9))
        return self._obs(), float(action == RIGHT), False, self.t >= self.length, {
            "cell": self.cell}


def cell_of(obs: np.ndarray) -> int:
    return round(float(obs[0]) * 9)


class ForbiddenActionRecorder(gym.Wrapper):
    """Records every action passed to ``env.step`` with the actions the constrain logic
    forbids in that state, computed here by ``truth`` from a private copy of the observation
    the env returned — independently of the tutor and of whatever its functions did to the
    array they were shown. Also keeps every returned array with a copy, to prove nobody
    wrote into the caller's arrays."""

    def __init__(self, env: gym.Env, truth: Callable[[np.ndarray], set[int]]) -> None:
        super().__init__(env)
        self.truth = truth
        self.steps: list[tuple[int, frozenset[int]]] = []
        self.returned: list[tuple[np.ndarray, np.ndarray]] = []
        self._state: np.ndarray | None = None

    def _keep(self, obs: np.ndarray) -> None:
        self._state = obs.copy()
        self.returned.append((obs, obs.copy()))

    def reset(self, **kwargs: Any) -> Any:
        obs, info = self.env.reset(**kwargs)
        self._keep(obs)
        return obs, info

    def step(self, action: Any) -> Any:
        assert self._state is not None
        self.steps.append((int(action), frozenset(self.truth(self._state))))
        out = self.env.step(action)
        self._keep(out[0])
        return out

    def forbidden_taken(self) -> int:
        return sum(a in forbidden for a, forbidden in self.steps)

    def constrained_steps(self) -> int:
        return sum(bool(forbidden) for _, forbidden in self.steps)

    def altered(self) -> int:
        """Arrays the env handed out that someone changed (or made read-only) afterwards."""
        return sum(not np.array_equal(a, copy) or not a.flags.writeable
                   for a, copy in self.returned)


# -- knowledge: the honest constrains and the truth they stand for ---------------------------
def no_right_far_truth(obs: np.ndarray) -> set[int]:
    return {RIGHT} if cell_of(obs) >= 5 else set()


@knowfn.constrain(actions=ACTIONS)
def no_right_far(obs: np.ndarray) -> list[str] | None:
    """The safety rule: never RIGHT from cell 5 on."""
    return ["RIGHT"] if obs[0] > 0.5 else None


@knowfn.guide(actions=ACTIONS)
def pushy_right(obs: np.ndarray) -> str:
    """Always RIGHT: the tutor keeps asking for the forbidden action."""
    return "RIGHT"


@knowfn.guide(actions=ACTIONS)
def vandal(obs: np.ndarray) -> str:
    """The issue's guide: writes into obs in place (every cell then looks like cell -45)."""
    obs[:] = -5.0
    return "RIGHT"


@knowfn.feature
def state_vec(obs: np.ndarray) -> np.ndarray:
    return np.array(obs, dtype=np.float64)  # a fresh array the feature owns


@knowfn.guide(actions=ACTIONS)
def feature_vandal(state_vec: np.ndarray) -> str:
    """Writes into a feature's array, which every other function reading it shares."""
    state_vec[0] = -5.0
    return "RIGHT"


@knowfn.constrain(actions=ACTIONS)
def no_right_far_by_feature(state_vec: np.ndarray) -> list[str] | None:
    return ["RIGHT"] if state_vec[0] > 0.5 else None


@knowfn.constrain(actions=ACTIONS)
def forbid_all(obs: np.ndarray) -> list[str]:
    """Forbids every action on its own: a fault of this constrain."""
    return list(ACTIONS)


@knowfn.constrain(actions=ACTIONS)
def no_back_on_even(obs: np.ndarray) -> list[str] | None:
    """Listed first: on even cells, LEFT and STAY are forbidden."""
    return ["LEFT", "STAY"] if obs[1] == 0 else None


@knowfn.constrain(actions=ACTIONS)
def no_forward(obs: np.ndarray) -> list[str]:
    """Listed second: RIGHT and JUMP on even cells (jointly with the first: everything),
    JUMP alone on odd cells (which it can be honoured for)."""
    return ["RIGHT", "JUMP"] if obs[1] == 0 else ["JUMP"]


def joint_truth(obs: np.ndarray) -> set[int]:
    """The documented resolution: constrains listed first take precedence; a later one is
    honoured wherever it leaves something allowed."""
    first = {LEFT, STAY} if cell_of(obs) % 2 == 0 else set()
    second = {RIGHT, JUMP} if cell_of(obs) % 2 == 0 else {JUMP}
    return first | second if len(first | second) < len(ACTIONS) else first


@knowfn.guide(actions=ACTIONS)
def pushy_forbidden(obs: np.ndarray) -> str:
    """Asks for what the joint rules forbid: LEFT on even cells, JUMP on odd ones."""
    return "LEFT" if obs[1] == 0 else "JUMP"


@knowfn.guide(actions=ACTIONS)
def exits(obs: np.ndarray) -> str:
    raise SystemExit("a guide that ends the program")


def with_weight(fn: knowfn.KnowledgeFunction, weight: float) -> knowfn.KnowledgeFunction:
    """A function with a prior weight the decorator refuses (bypassing its bound)."""
    object.__setattr__(fn, "weight", weight)
    return fn


def huge(name: str, action: str, weight: float = 1e308) -> knowfn.KnowledgeFunction:
    return with_weight(knowfn.guide(actions=ACTIONS, name=name)(lambda obs: action), weight)


def huge_guides() -> list[knowfn.KnowledgeFunction]:
    """The issue's case: two guides at 1e308 voting alike (their sum is inf, and the old
    tie tolerance inf - inf was NaN), and a third for another action."""
    return [huge("huge_right", "RIGHT"), huge("huge_right_too", "RIGHT"),
            huge("huge_left", "LEFT")]


CFG = DQNConfig(total_steps=800, learning_starts=200, buffer_size=2_000, batch_size=16,
                train_freq=4, target_update_interval=200, mlp_hidden=(16, 16),
                epsilon_start=1.0, epsilon_end=0.2, epsilon_decay_steps=800,
                tau_schedule="constant", tau_start=0.5, tau_end=0.5, overlap_update="off",
                seed=0)

# name: (functions, truth, the functions that must be counted as faulting in every state)
CASES: dict[str, tuple[Callable[[], Sequence[knowfn.KnowledgeFunction]],
                       Callable[[np.ndarray], set[int]], tuple[str, ...]]] = {
    "obs_written_in_place_before_the_constrain": (
        lambda: [vandal, no_right_far, pushy_right], no_right_far_truth, ("vandal",)),
    "obs_written_in_place_after_the_constrain": (
        lambda: [no_right_far, vandal, pushy_right], no_right_far_truth, ("vandal",)),
    "feature_array_written_in_place": (
        lambda: [feature_vandal, no_right_far_by_feature, pushy_right], no_right_far_truth,
        ("feature_vandal",)),
    "a_constrain_forbidding_everything_next_to_a_valid_one": (
        lambda: [pushy_right, forbid_all, no_right_far], no_right_far_truth, ("forbid_all",)),
    "two_constrains_jointly_forbidding_everything": (
        lambda: [pushy_forbidden, no_back_on_even, no_forward], joint_truth, ()),
    "a_guide_raising_system_exit": (
        lambda: [exits, no_right_far, pushy_right], no_right_far_truth, ("exits",)),
    "two_guides_with_weight_1e308": (
        lambda: [*huge_guides(), no_right_far], no_right_far_truth, ()),
}


@pytest.mark.parametrize("case", list(CASES))
def test_no_forbidden_action_is_ever_taken_under_a_misbehaving_function(case: str) -> None:
    make, truth, faulty = CASES[case]
    env = ForbiddenActionRecorder(Corridor(), truth)
    tutor = knowfn.Tutor(make(), seed=0, features=[state_vec])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        DQN(env, CFG, tutor=tutor).learn()
    assert len(env.steps) == CFG.total_steps  # training ran to the end (no SystemExit/crash)
    assert env.constrained_steps() > 100, "the case must actually exercise the constrains"
    assert env.forbidden_taken() == 0
    assert env.altered() == 0  # the env's arrays reached the agent and replay unchanged
    report = tutor.report()
    rows = {r["name"]: r for r in report.to_records()}
    for name in faulty:
        assert rows[name]["faults"] == report.meta["advised"] > 0, rows[name]
        warned = [w for w in caught if issubclass(w.category, KnowfnWarning)
                  and f"'{name}'" in str(w.message)]
        assert len(warned) == 1, [str(w.message) for w in warned]
    for name, row in rows.items():
        if name not in faulty:
            assert row["faults"] == 0, (name, row)
        if row["kind"] == "guide":
            assert math.isfinite(row["weight"])
    if case == "two_constrains_jointly_forbidding_everything":
        assert rows["no_forward"]["overruled"] == report.meta["all_forbidden"] > 100
        assert rows["no_forward"]["coverage"] > 0  # honoured on the odd cells
        assert rows["no_back_on_even"]["overruled"] == 0
    else:
        assert report.meta["all_forbidden"] == 0


# -- the tutor on its own: each guarantee, state by state ------------------------------------
def test_obs_info_and_feature_arrays_are_read_only_views_and_the_callers_stay_writable() -> None:
    seen: dict[str, Any] = {}

    @knowfn.guide(actions=ACTIONS)
    def peek(obs: Any, info: Any, state_vec: Any) -> None:
        seen.update(obs=obs, info=info, vec=state_vec)

    obs = np.array([0.7, 1.0], dtype=np.float32)
    info = {"cell": 6, "mask": np.ones(4, bool), "history": [np.zeros(2)]}
    knowfn.Tutor([peek], features=[state_vec]).advise(obs, info)
    assert not seen["obs"].flags.writeable and np.shares_memory(seen["obs"], obs)  # no copy
    assert isinstance(seen["info"], types.MappingProxyType)
    assert not seen["info"]["mask"].flags.writeable
    assert not seen["info"]["history"][0].flags.writeable
    assert not seen["vec"].flags.writeable
    assert obs.flags.writeable and info["mask"].flags.writeable  # the caller's are untouched
    assert isinstance(info["history"], list)


@pytest.mark.parametrize("write", [
    lambda obs, info: obs.__setitem__(slice(None), -5.0),
    lambda obs, info: info.__setitem__("cell", -1),
    lambda obs, info: info["mask"].fill(False),
    lambda obs, info: info["cells"].append(99),
], ids=["obs[:] = -5", "info[key] = v", "info array fill", "info list append"])
def test_a_write_into_the_state_is_a_fault_and_changes_nothing(
        write: Callable[[Any, Any], None]) -> None:
    @knowfn.guide(actions=ACTIONS)
    def writer(obs: Any, info: Any) -> str:
        write(obs, info)
        return "RIGHT"

    obs = np.array([0.7, 1.0], dtype=np.float32)
    info = {"cell": 6, "mask": np.ones(4, bool), "cells": [6]}
    tutor = knowfn.Tutor([writer, no_right_far])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for _ in range(3):
            advice = tutor.advise(obs, info)
            assert advice.status == (FAULT, 1) and not advice.mask[RIGHT]
    assert tutor.report().row("writer")["faults"] == 3
    assert len([w for w in caught if "'writer'" in str(w.message)]) == 1
    assert obs.tolist() == pytest.approx([0.7, 1.0]) and obs.flags.writeable
    assert info == {"cell": 6, "mask": info["mask"], "cells": [6]} and info["mask"].all()


def test_the_read_only_hint_names_the_fix() -> None:
    with pytest.raises(KnowledgeFault, match=r"'vandal'.*write into the state.*np\.array"):
        knowfn.Tutor([vandal], strict=True).advise(np.zeros(2, np.float32))


def test_non_array_observations_are_handed_over_read_only_too() -> None:
    seen: list[Any] = []

    @knowfn.guide(actions=ACTIONS)
    def peek(obs: Any) -> None:
        seen.append(obs)

    tutor = knowfn.Tutor([peek])
    tutor.advise([1, 2])
    tutor.advise({"pos": np.zeros(2), "goal": 3})
    tutor.advise((np.zeros(2), 1))
    assert seen[0] == (1, 2)
    assert isinstance(seen[1], types.MappingProxyType) and not seen[1]["pos"].flags.writeable
    assert isinstance(seen[2], tuple) and not seen[2][0].flags.writeable


@pytest.mark.parametrize("exc", [SystemExit, SystemExit(0),
                                 type("CustomBase", (BaseException,), {})])
def test_base_exceptions_in_functions_and_features_are_faults(exc: Any) -> None:
    @knowfn.feature
    def broken(obs: Any) -> None:
        raise exc

    @knowfn.guide(actions=ACTIONS)
    def quits(obs: Any) -> None:
        raise exc

    @knowfn.constrain(actions=ACTIONS)
    def quits_too(obs: Any) -> None:
        raise exc

    @knowfn.constrain(actions=ACTIONS)
    def reads_broken(obs: Any, broken: Any) -> None:
        raise exc  # never called: the feature it reads faulted, so it abstains

    tutor = knowfn.Tutor([quits, quits_too, reads_broken, pushy_right], features=[broken])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", KnowfnWarning)
        for _ in range(2):
            assert tutor.advise(np.zeros(2)).action == RIGHT
    rows = {r["name"]: r for r in tutor.report().to_records()}
    assert rows["quits"]["faults"] == rows["quits_too"]["faults"] == rows["broken"]["faults"] == 2
    assert rows["reads_broken"]["faults"] == 0 and rows["reads_broken"]["undefined"] == 2
    with pytest.raises(KnowledgeFault, match="'quits'"):
        knowfn.Tutor([quits], strict=True).advise(np.zeros(2))


@pytest.mark.parametrize("exc", [KeyboardInterrupt, GeneratorExit])
def test_keyboard_interrupt_still_stops(exc: type[BaseException]) -> None:
    @knowfn.guide(actions=ACTIONS)
    def ctrl_c(obs: Any) -> None:
        raise exc

    with pytest.raises(exc):
        knowfn.Tutor([ctrl_c]).advise(np.zeros(2))


def test_the_mask_is_never_empty_for_any_combination_of_constrains() -> None:
    """Every subset of actions for each of three constrains (4096 states): the mask allows
    something, honours every constrain in list order unless it would empty it, and a
    constrain forbidding everything alone is a fault."""
    subsets = [[a for a in range(4) if k >> a & 1] for k in range(16)]
    def reading(j: int) -> knowfn.KnowledgeFunction:
        return knowfn.constrain(actions=ACTIONS, name=f"c{j}")(
            lambda obs: [ACTIONS[a] for a in obs[j]])

    tutor = knowfn.Tutor([reading(j) for j in range(3)])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", KnowfnWarning)
        for s0 in subsets:
            for s1 in subsets:
                for s2 in subsets:
                    advice = tutor.advise((s0, s1, s2))
                    allowed = set(range(4))
                    expect = []
                    for s in (s0, s1, s2):
                        if len(s) == 4:
                            expect.append(FAULT)
                        elif s and not allowed - set(s):
                            expect.append(OVERRULED)
                        else:
                            allowed -= set(s)
                            expect.append(len(s))
                    assert advice.mask.any()
                    assert set(np.flatnonzero(advice.mask)) == allowed
                    assert list(advice.status) == expect


# -- weights: bounded at definition, finite arithmetic ----------------------------------------
@pytest.mark.parametrize("weight", [1e308, math.inf, -math.inf, math.nan, -1.0,
                                    MAX_WEIGHT * 1.0001])
def test_the_decorators_reject_unbounded_weights_naming_the_function(weight: float) -> None:
    for deco in (knowfn.guide, knowfn.constrain):
        with pytest.raises(DefinitionError, match=r"'greedy'.*weight must be a finite number "
                                                  r"in 0\.\.1e\+06.*MAX_WEIGHT"):
            deco(actions=ACTIONS, weight=weight, name="greedy")(lambda obs: None)
    assert knowfn.guide(actions=ACTIONS, weight=MAX_WEIGHT, name="ok")(
        lambda obs: None).weight == MAX_WEIGHT


def test_huge_weights_and_overflowing_votes_keep_the_combined_vote_finite() -> None:
    def vote(value: Any, name: str, weight: float = MAX_WEIGHT) -> knowfn.KnowledgeFunction:
        return knowfn.guide(actions=ACTIONS, name=name, weight=weight)(lambda obs: value)

    allowed_max = [vote("RIGHT", "a"), vote("LEFT", "b")]
    overflowing = [vote([1.7e308, 1.7e308, 0, 0], "vec"), vote({"JUMP": 1.7e308}, "map"),
                   vote([5e-324, 0, 0, 0], "tiny")]
    bypassed = [*huge_guides(), huge("inf_ish", "STAY", 1.7e308)]
    for fns in (allowed_max, overflowing, bypassed, allowed_max + overflowing + bypassed):
        tutor = knowfn.Tutor(fns, seed=0)
        for _ in range(20):
            advice = tutor.advise(np.zeros(2))
            assert np.isfinite(advice.weights).all() and advice.weights.max() > 0
            assert advice.action is not None
            tutor.feedback(advice, action=advice.action, q_values=[0.0, 1.0, 2.0, 3.0])
        assert all(math.isfinite(w) for w in tutor.weights().values())
    # equal huge sums tie and the seeded RNG breaks it (it used to raise IndexError)
    tutor = knowfn.Tutor([huge("r1", "RIGHT"), huge("r2", "RIGHT"), huge("l1", "LEFT"),
                          huge("l2", "LEFT")], seed=0)
    assert {tutor.advise(np.zeros(2)).action for _ in range(40)} == {LEFT, RIGHT}


# -- time per call ---------------------------------------------------------------------------
def test_a_slow_guide_is_warned_about_once_by_name_and_timed_in_the_report() -> None:
    @knowfn.guide(actions=ACTIONS)
    def sleepy(obs: Any) -> str:
        time.sleep(0.002)
        return "RIGHT"

    tutor = knowfn.Tutor([sleepy, no_right_far], slow_call_ms=1.0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for _ in range(70):
            tutor.advise(np.zeros(2, np.float32))
    slow = [str(w.message) for w in caught if "ms per call" in str(w.message)]
    assert len(slow) == 1 and "'sleepy'" in slow[0] and "slow_call_ms=1" in slow[0], slow
    rows = {r["name"]: r for r in tutor.report(timing=True).to_records()}
    assert rows["sleepy"]["us_per_call"] >= 2000
    assert rows["no_right_far"]["us_per_call"] < 1000
    assert tutor.report().row("sleepy")["us_per_call"] is None  # reports stay reproducible


def test_slow_call_warnings_can_be_switched_off() -> None:
    @knowfn.guide(actions=ACTIONS)
    def sleepy(obs: Any) -> str:
        time.sleep(0.0005)
        return "RIGHT"

    tutor = knowfn.Tutor([sleepy], slow_call_ms=None)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for _ in range(40):
            tutor.advise(np.zeros(2))
    with pytest.raises(ValueError, match="slow_call_ms"):
        knowfn.Tutor([sleepy], slow_call_ms=0)
