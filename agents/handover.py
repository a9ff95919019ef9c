"""Who acts this step, the tutor or the agent: the paper's coin flip or whole stretches.

``"coin"`` (Tutor4RL, Listing 2): at every step the tutor's action is taken with probability
tau, so while tau falls the agent's and the tutor's actions interleave within an episode.

``"stretch"`` (after JSRL, Uchendu et al. 2023): the tutor plays the first part of each episode
and the agent the rest. At an episode's first step the tutor's horizon is fixed at
``h = tau · L``, where ``L`` is the mean length of the last :data:`WINDOW` finished episodes
(with no episode finished yet, the whole episode while tau > 0). The tutor then acts on the
episode's first ``h`` steps (where it advises an action) and never after: the agent always
plays an episode's end from states the tutor led it to, and the tutor's share of each episode
shrinks with tau — or with an adaptive schedule's value, so the performance gate of
:mod:`agents.adaptive` decides the curriculum when it is the tau schedule.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

WINDOW = 10
"""Finished episodes whose mean length sets a stretch's horizon."""


class Handover:
    """``Handover(kind)``: :meth:`begin` at an episode's first step, :meth:`tutor_acts` at
    every step the tutor advises an action."""

    __slots__ = ("horizon", "kind")

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self.horizon = math.inf
        """Stretch: the steps of the current episode the tutor plays."""

    def begin(self, tau: float, lengths: Sequence[int]) -> None:
        """A new episode whose first step has tau ``tau``; ``lengths``: the lengths of the
        episodes finished so far."""
        if self.kind != "stretch":
            return
        recent = lengths[-WINDOW:]
        if tau <= 0.0:
            self.horizon = 0.0
        elif not recent or tau >= 1.0:
            self.horizon = math.inf
        else:
            self.horizon = tau * float(np.mean(recent))

    def tutor_acts(self, rng: np.random.Generator, tau: float, step_in_episode: int) -> bool:
        """Whether the tutor's action is taken now (``coin`` draws from ``rng``)."""
        if self.kind == "stretch":
            return step_in_episode < self.horizon
        return bool(rng.random() < tau)
