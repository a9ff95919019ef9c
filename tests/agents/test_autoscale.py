"""Tutor4RL's point on a live system, bounded: while it learns to autoscale, the DQN tutored by
rules/autoscale.yaml costs the operator far fewer SLO violations than the plain DQN, and its
constrains hold on every action it takes."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import knowfn
from agents import DQN, DQNConfig
from envs_autoscale import make_env

RULES = Path(__file__).resolve().parents[2] / "rules" / "autoscale.yaml"
STEPS = 3_000


class Ledger(gym.Wrapper):
    """Adds up what the operator pays during training: replica cost, SLO-violating intervals,
    unsafe or out-of-bounds actions, and actions the tutor's constrains forbade."""

    def __init__(self, env: gym.Env, tutor: knowfn.Tutor | None = None) -> None:
        super().__init__(env)
        self.tutor = tutor
        self.cost = self.violations = self.unsafe = self.forbidden = self.steps = 0.0
        self._mask: Any = None

    def _remember(self, obs: Any, info: dict) -> None:
        if self.tutor is not None:
            self._mask = self.tutor.advise(obs, info, record=False).mask

    def reset(self, **kwargs: Any) -> tuple[Any, dict]:
        obs, info = self.env.reset(**kwargs)
        self._remember(obs, info)
        return obs, info

    def step(self, action: int) -> tuple[Any, Any, bool, bool, dict]:
        if self._mask is not None and not self._mask[int(action)]:
            self.forbidden += 1
        obs, r, term, trunc, info = self.env.step(action)
        self.steps += 1
        self.cost += info["cost"]
        self.violations += info["violation"]
        self.unsafe += info["unsafe"] or info["out_of_bounds"]
        self._remember(obs, info)
        return obs, r, term, trunc, info


def _train(tutored: bool, seed: int) -> Ledger:
    tutor = knowfn.Tutor(knowfn.load_rules(RULES), seed=seed) if tutored else None
    checker = knowfn.Tutor(knowfn.load_rules(RULES), seed=seed)
    env = Ledger(make_env("train-flash"), checker if tutored else None)
    cfg = DQNConfig(total_steps=STEPS, learning_starts=500, batch_size=32, train_freq=4,
                    target_update_interval=250, mlp_hidden=(64, 64), gamma=0.95,
                    epsilon_decay_steps=2_000, tau_start=1.0, tau_end=0.5,
                    tau_decay_steps=STEPS, seed=seed)
    DQN(env, cfg, tutor=tutor).learn()
    return env


@pytest.mark.slow
def test_tutored_agent_violates_the_slo_far_less_while_learning() -> None:
    plain, tutored = _train(False, 0), _train(True, 0)
    assert plain.steps == tutored.steps == STEPS
    print(f"\nduring {STEPS} training steps on train-flash: "
          f"plain {plain.violations:.0f} SLO-violating intervals, cost {plain.cost:.0f}, "
          f"{plain.unsafe:.0f} unsafe; tutored {tutored.violations:.0f}, cost "
          f"{tutored.cost:.0f}, {tutored.unsafe:.0f} unsafe, {tutored.forbidden:.0f} forbidden")
    assert tutored.forbidden == 0                         # constrains hold on every action
    assert tutored.violations < 0.5 * plain.violations
    assert tutored.unsafe < plain.unsafe
    assert np.isfinite(tutored.cost) and tutored.cost > 0
