"""Tiny synthetic envs for agent tests."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class StackEnv(gym.Env[np.ndarray, int]):
    """(4, 36, 36) uint8 frame stacks that shift by one frame per step; 3 actions.

    Reward 1 for action 2, an episode lasts ``length`` steps, ``info["lives"]`` drops every
    ``life_every`` steps.
    """

    def __init__(self, length: int = 30, life_every: int = 10) -> None:
        self.observation_space = spaces.Box(0, 255, (4, 36, 36), np.uint8)
        self.action_space = spaces.Discrete(3)  # type: ignore[assignment]
        self.length, self.life_every = length, life_every
        self.t = 0
        self.stack = np.zeros((4, 36, 36), np.uint8)
        self._rng = np.random.default_rng(0)

    def _frame(self) -> np.ndarray:
        return self._rng.integers(0, 255, (36, 36), dtype=np.uint8)

    def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.t = 0
        self.stack = np.stack([self._frame() for _ in range(4)])
        return self.stack.copy(), {"lives": 3}

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict]:
        self.t += 1
        self.stack = np.concatenate([self.stack[1:], self._frame()[None]])
        lives = 3 - self.t // self.life_every
        return (self.stack.copy(), float(action == 2), self.t >= self.length, False,
                {"lives": lives})


class RewardAt(gym.Wrapper):
    """Returns ``value`` as the reward at global step ``at`` (NaN/inf injection)."""

    def __init__(self, env: gym.Env, at: int, value: float) -> None:
        super().__init__(env)
        self.at, self.value, self.n = at, value, 0

    def step(self, action: Any) -> Any:
        obs, r, term, trunc, info = self.env.step(action)
        self.n += 1
        return obs, (self.value if self.n == self.at else r), term, trunc, info


class Recorder(gym.Wrapper):
    """Records (obs, action) of every step."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.log: list[tuple[np.ndarray, int]] = []
        self._obs: Any = None

    def reset(self, **kwargs: Any) -> Any:
        obs, info = self.env.reset(**kwargs)
        self._obs = obs
        return obs, info

    def step(self, action: Any) -> Any:
        self.log.append((np.array(self._obs), int(action)))
        out = self.env.step(action)
        self._obs = out[0]
        return out
