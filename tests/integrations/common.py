"""Shared pieces of the integration tests: the rules, a recording wrapper, env factories."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

import knowfn
from knowfn.integrations import ConstrainMask

torch.set_num_threads(1)

RULES = Path(__file__).with_name("cartpole_lean.yaml")
"""A guide pair and a constrain that binds in about one state in six."""


def tutor(**options: Any) -> knowfn.Tutor:
    return knowfn.Tutor(knowfn.load_rules(RULES), **options)


def forbidden(obs: Any, action: int) -> bool:
    """The constrain of RULES, written out independently: no left (0) while angle > 0.02."""
    return bool(float(obs[2]) > 0.02 and int(action) == 0)


class Recorder(gym.Wrapper[Any, Any, Any, Any]):
    """Placed *under* the mask wrapper: sees every action that reaches the env and checks it
    against the state it was taken in (never trusting the mask)."""

    def __init__(self, env: gym.Env[Any, Any]) -> None:
        super().__init__(env)
        self.obs: Any = None
        self.steps = 0
        self.violations = 0
        self.binding = 0  # states where the constrain forbade something

    def reset(self, **kwargs: Any) -> Any:
        self.obs, info = self.env.reset(**kwargs)
        return self.obs, info

    def step(self, action: Any) -> Any:
        self.steps += 1
        self.binding += forbidden(self.obs, 0)
        self.violations += forbidden(self.obs, action)
        out = self.env.step(action)
        self.obs = out[0]
        return out


def masked_cartpole(t: knowfn.Tutor) -> tuple[ConstrainMask, Recorder]:
    rec = Recorder(gym.make("CartPole-v1"))
    return ConstrainMask(rec, t), rec


def evaluate(model: Any, env: ConstrainMask, episodes: int, seed: int) -> list[float]:
    """Play ``model`` greedily within the env's masks; the episode returns."""
    out = []
    for k in range(episodes):
        obs, _ = env.reset(seed=seed + k)
        done, total = False, 0.0
        while not done:
            action, _ = model.predict(obs, deterministic=True, action_masks=env.action_masks())
            obs, r, term, trunc, _ = env.step(int(np.asarray(action).reshape(-1)[0]))
            total += float(r)
            done = term or trunc
        out.append(total)
    return out
