"""Adaptive tau schedules: when to follow the tutor, decided from what the agent has learned.

The paper's tau decays on a clock (:class:`agents.schedules.Linear`); its future-work section
asks for a decision that "takes into account the actual learning of the agent". Two gates,
both bounded by a *budget* — the linear tau ``start → end`` over ``decay_steps`` (the
factory's arguments, i.e. ``DQNConfig.tau_start / tau_end / tau_decay_steps``) — so neither
ever tutors more than the paper's schedule would, and both stop when the budget reaches
``end``:

``uncertainty`` (:class:`UncertaintyGate`, after RCMP, Da Silva et al. 2020)
    Per state: take the tutor's advice where the agent cannot tell its best actions apart.
    With ``q1 ≥ q2`` the two largest Q-values over the actions the constrain mask allows,

    .. math::  \\rho = \\frac{q_1 - q_2}{\\max(|q_1|, |q_2|, q_{floor})},\\qquad
               \\tau_t = b_t \\cdot \\frac{1}{1 + (\\rho / \\rho_0)^2}

    where ``b_t`` is the budget, ``ρ0`` (default 0.03) the relative gap at which the gate
    asks half as often as the budget allows and ``q_floor`` (default 1, in reward units) keeps
    ``ρ`` finite when Q-values are near 0. The gap is relative to the Q-values' own scale —
    not to a running mean of gaps, which would adapt the effect away — so wider gaps always
    mean fewer questions, and ``τ_t ≤ b_t`` always. During the warm-up (no Q-values) and
    where fewer than two actions are allowed, ``τ_t = b_t``. No learned state.

``performance`` (:class:`PerformanceGate`, after JSRL, Uchendu et al. 2022)
    Per episode: at each episode start the gate draws (its own seeded RNG, checkpointed)
    whether the episode is *tutor-led* (tau = 1 on every step: the tutor acts wherever it
    has advice) or *agent-led* (tau = 0), tutor-led with probability ``min(p, b_t)``.
    Before the draw, ``p`` moves by one step from the recent returns
    (``AgentState.recent_returns``; an episode counts as tutor-led when
    ``recent_tutor_share ≥ 0.5``): with ``T`` and ``A`` the mean returns of the last
    ``window`` (default 10) tutor-led and agent-led episodes, and at least ``min_episodes``
    (default 3) of each,

    * ``A ≥ T`` (the agent has caught up): ``p ← max(p_min, p − p_step)``;
    * ``A < T`` (the tutor is still better): ``p ← min(p_max, p + p_step)``;

    with ``p_step = 0.05``, ``p_min = 0.1`` (keep measuring the tutor while the budget lasts),
    ``p_max = 0.9`` (keep measuring the agent) and ``p`` starting at ``p_max``. One step per
    finished episode at most. Agent-led returns include the agent's epsilon exploration (they
    are its own behaviour, not a separate greedy evaluation). A resumed run continues the gate
    exactly (``p``, the RNG and the current episode's draw are in ``state_dict``).

Both are registered by name (``DQNConfig.tau_schedule="uncertainty"`` or ``"performance"``,
``knowfn train --set tau_schedule=performance``) with the defaults above; for other
parameters pass an object: ``DQN(env, cfg, tutor, tau_schedule=UncertaintyGate(1, 0, 10_000,
rho0=0.05))``. Their :meth:`~agents.schedules.Schedule.budget` (the linear ceiling) gives the
large-margin loss (:mod:`agents.margin`) its decaying coefficient.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from agents.errors import ConfigError
from agents.schedules import AgentState, Linear, Schedule, register

_TAG = 0x7A5E  # separates the gate's RNG stream from the agent's


class UncertaintyGate(Schedule):
    """Follow the tutor where the agent's top-two Q-gap is small; see the module docstring."""

    def __init__(self, start: float, end: float, decay_steps: int, *, rho0: float = 0.03,
                 q_floor: float = 1.0) -> None:
        if not rho0 > 0 or not q_floor > 0:
            raise ConfigError(f"rho0 and q_floor must be > 0, got {rho0!r} and {q_floor!r}")
        self.ceiling = Linear(start, end, decay_steps)
        """The budget ``b_t``: the linear tau the gate spends from."""
        self.rho0, self.q_floor = float(rho0), float(q_floor)
        self._inv_rho0_sq = 1.0 / (self.rho0 * self.rho0)

    @property
    def needs_q_values(self) -> bool:
        return True

    def relative_gap(self, q: Any, mask: Any = None) -> float | None:
        """``ρ`` of the module docstring, or None when fewer than two actions are allowed."""
        qa = np.asarray(q, np.float64)
        if mask is not None and not np.all(mask) and np.any(mask):
            qa = qa[np.asarray(mask, bool)]
        if qa.size < 2:
            return None
        top2 = np.partition(qa, qa.size - 2)[-2:]
        q2, q1 = float(top2[0]), float(top2[1])
        return (q1 - q2) / max(abs(q1), abs(q2), self.q_floor)

    def gate(self, rho: float) -> float:
        """The fraction of the budget spent at relative gap ``rho``: ``1 / (1 + (ρ/ρ0)²)``."""
        return 1.0 / (1.0 + rho * rho * self._inv_rho0_sq)

    def budget(self, state: AgentState) -> float:
        return self.ceiling.value(state)

    def value(self, state: AgentState) -> float:
        b = self.ceiling.value(state)
        if b <= 0.0 or state.q_values is None:
            return b
        rho = self.relative_gap(state.q_values, state.mask)
        return b if rho is None else b * self.gate(rho)

    def describe(self) -> dict[str, Any]:
        return {"kind": "uncertainty", "budget": self.ceiling.describe(), "rho0": self.rho0,
                "q_floor": self.q_floor}


class PerformanceGate(Schedule):
    """Tutor-led or agent-led episodes, handing over as the agent's returns catch up with
    the tutor's; see the module docstring."""

    def __init__(self, start: float, end: float, decay_steps: int, *, p_step: float = 0.05,
                 p_min: float = 0.1, p_max: float = 0.9, window: int = 10,
                 min_episodes: int = 3, seed: int | None = None) -> None:
        if not 0.0 <= p_min <= p_max <= 1.0:
            raise ConfigError(f"need 0 <= p_min <= p_max <= 1, got {p_min!r}, {p_max!r}")
        if not p_step > 0 or window < 1 or not 1 <= min_episodes <= window:
            raise ConfigError(f"need p_step > 0 and 1 <= min_episodes <= window, got p_step="
                              f"{p_step!r}, window={window!r}, min_episodes={min_episodes!r}")
        self.ceiling = Linear(start, end, decay_steps)
        """The budget ``b_t``: the linear tau that caps the tutor-led share."""
        self.p_step, self.p_min, self.p_max = float(p_step), float(p_min), float(p_max)
        """How far ``p`` moves per finished episode, and its bounds."""
        self.window, self.min_episodes = int(window), int(min_episodes)
        self.seed = seed  # None: the agent's seed (AgentState.seed)
        self.p = self.p_max
        self.episode = -1  # the episode whose draw ``led`` holds
        self.led = False
        self.tutor_mean: float | None = None
        self.agent_mean: float | None = None
        self._rng: np.random.Generator | None = None

    def _generator(self, state: AgentState) -> np.random.Generator:
        if self._rng is None:
            seed = self.seed if self.seed is not None else int(getattr(state, "seed", 0))
            self._rng = np.random.default_rng([seed, _TAG])
        return self._rng

    def _means(self, state: AgentState) -> tuple[float | None, float | None]:
        tutor: list[float] = []
        agent: list[float] = []
        for ret, share in zip(reversed(state.recent_returns),
                              reversed(state.recent_tutor_share), strict=False):
            side = tutor if share >= 0.5 else agent
            if len(side) < self.window:
                side.append(float(ret))
            if len(tutor) >= self.window and len(agent) >= self.window:
                break
        t = float(np.mean(tutor)) if len(tutor) >= self.min_episodes else None
        a = float(np.mean(agent)) if len(agent) >= self.min_episodes else None
        return t, a

    def _new_episode(self, state: AgentState) -> None:
        self.tutor_mean, self.agent_mean = self._means(state)
        if self.tutor_mean is not None and self.agent_mean is not None:
            if self.agent_mean >= self.tutor_mean:
                self.p = max(self.p_min, self.p - self.p_step)
            else:
                self.p = min(self.p_max, self.p + self.p_step)
        b = self.ceiling.value(state)
        u = float(self._generator(state).random())
        self.led = b > 0.0 and u < min(self.p, b)
        self.episode = state.episode

    def budget(self, state: AgentState) -> float:
        return self.ceiling.value(state)

    def value(self, state: AgentState) -> float:
        if state.episode != self.episode:
            self._new_episode(state)
        return 1.0 if self.led else 0.0

    def state_dict(self) -> dict[str, Any]:
        return {"p": self.p, "episode": self.episode, "led": self.led,
                "tutor_mean": self.tutor_mean, "agent_mean": self.agent_mean,
                "rng": self._rng.bit_generator.state if self._rng is not None else None}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        if not state:
            return
        self.p, self.episode = float(state["p"]), int(state["episode"])
        self.led = bool(state["led"])
        self.tutor_mean, self.agent_mean = state.get("tutor_mean"), state.get("agent_mean")
        rng = state.get("rng")
        if rng is None:
            self._rng = None
        else:
            self._rng = np.random.default_rng()
            self._rng.bit_generator.state = dict(rng)

    def describe(self) -> dict[str, Any]:
        return {"kind": "performance", "budget": self.ceiling.describe(),
                "p_step": self.p_step, "p_min": self.p_min, "p_max": self.p_max,
                "window": self.window, "min_episodes": self.min_episodes, "seed": self.seed}


register("uncertainty")(UncertaintyGate)
register("performance")(PerformanceGate)
