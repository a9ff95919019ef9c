"""The episode in progress: its first state, running return, length and tutor steps, lives.

Not checkpointed: checkpoints are taken between episodes (a resumed run starts a new one).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any


class Episode:
    """The running episode of one agent (``obs`` None: none in progress)."""

    __slots__ = ("length", "lives", "new", "obs", "ret", "tutor_steps")

    def __init__(self) -> None:
        self.obs: Any = None
        """The current state (None: the next step resets the env)."""
        self.ret = 0.0
        self.length = 0
        self.tutor_steps = 0
        self.lives: int | None = None
        self.new = True
        """The current state is the episode's first (the replay stores its stack whole)."""

    def begin(self, obs: Any, info: Mapping[str, Any]) -> None:
        self.obs = obs
        self.lives = int(info["lives"]) if "lives" in info else None
        self.ret, self.length, self.tutor_steps = 0.0, 0, 0
        self.new = True

    def life_lost(self, info: Mapping[str, Any]) -> bool:
        """Whether ``info["lives"]`` fell at this step (Atari's life-loss signal)."""
        if "lives" not in info:
            return False
        lives = int(info["lives"])
        lost = self.lives is not None and lives < self.lives
        self.lives = lives
        return lost

    def count(self, reward: float, followed: bool) -> None:
        self.ret += reward
        self.length += 1
        self.tutor_steps += followed

    @property
    def tutor_share(self) -> float:
        return self.tutor_steps / max(1, self.length)
