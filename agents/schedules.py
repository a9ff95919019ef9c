"""Schedules for tau (how often to follow the tutor) and epsilon (how often to explore).

One small interface: a :class:`Schedule` is called once per env step with the agent's
:class:`AgentState` — the global step, the episode count, recent episode returns (with the
share of tutor actions in each) and the Q-values of the current state (``None`` before the
warm-up ends) — and returns a value in [0, 1]. Schedules that learn something (an adaptive
gate) keep it in ``state_dict()`` (JSON values only) so a resumed run continues them.

``decay_steps`` is always a step count here: ``DQNConfig`` resolves decays given as a fraction
of the run (its default) before the agent builds its schedules.

Built in: :class:`Linear` (the paper's), :class:`Cosine`, :class:`Exponential`,
:class:`Constant`. New kinds register a factory under a name with :func:`register` and
become available to ``DQNConfig.tau_schedule`` / ``epsilon_schedule`` and the CLI without
touching the loop::

    @register("gap")
    def _gap(start, end, decay_steps):
        return MyGapSchedule(start, end, decay_steps)
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from agents.errors import ConfigError
from knowfn.suggest import did_you_mean


@dataclass(slots=True)
class AgentState:
    """What a schedule may look at. One object per agent, updated in place every step
    (read it, don't keep references to its mutable fields)."""

    step: int = 0
    """Global env step (0 at the first step of a run; continues across resumes)."""
    episode: int = 0
    """Episodes finished so far."""
    total_steps: int = 0
    """The config's run length."""
    learning_starts: int = 0
    """The config's warm-up length."""
    seed: int = 0
    """The config's seed (schedules that draw random numbers seed their own RNG from it)."""
    q_values: npt.NDArray[np.float32] | None = None
    """Q-values of the current state (masked actions included), ``None`` during warm-up."""
    mask: npt.NDArray[np.bool_] | None = None
    """The tutor's constrain mask for the current state (None without a tutor)."""
    tutor_action: int | None = None
    """The tutor's proposed action for the current state (None: no advice)."""
    recent_returns: deque[float] = field(default_factory=lambda: deque(maxlen=100))
    """Returns of the last (up to 100) finished episodes, oldest first."""
    recent_tutor_share: deque[float] = field(default_factory=lambda: deque(maxlen=100))
    """For the same episodes, the fraction of steps that took the tutor's action."""


class Schedule:
    """Base class: override :meth:`value`; optionally ``state_dict``/``load_state_dict``."""

    def value(self, state: AgentState) -> float:
        raise NotImplementedError

    def __call__(self, state: AgentState) -> float:
        return self.value(state)

    @property
    def needs_q_values(self) -> bool:
        """True if the schedule reads ``state.q_values`` (the agent then computes them
        before asking it, even on steps it would not otherwise need them)."""
        return False

    def budget(self, state: AgentState) -> float:
        """The tutoring budget at ``state``: the most this schedule would tutor there. It
        scales the large-margin loss (:mod:`agents.margin`), so that term fades with the
        tutoring. For a plain schedule it is the schedule's value itself (tau); an adaptive
        gate returns the ceiling it spends from (:mod:`agents.adaptive`). A schedule whose
        :meth:`value` has side effects (draws, counters) should override this."""
        return self.value(state)

    def state_dict(self) -> dict[str, Any]:
        """Learned state, JSON values only (the built-in schedules have none)."""
        return {}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        del state

    def describe(self) -> dict[str, Any]:
        """Kind and parameters, recorded in the run folder."""
        return {"kind": type(self).__name__}


class Linear(Schedule):
    """``start`` → ``end`` linearly over ``decay_steps`` steps, then ``end`` (the paper's)."""

    def __init__(self, start: float, end: float, decay_steps: int) -> None:
        self.start, self.end, self.decay_steps = float(start), float(end), int(decay_steps)

    def value(self, state: AgentState) -> float:
        if self.decay_steps <= 0 or state.step >= self.decay_steps:
            return self.end
        return self.start + (self.end - self.start) * (state.step / self.decay_steps)

    def describe(self) -> dict[str, Any]:
        return {"kind": "linear", "start": self.start, "end": self.end,
                "decay_steps": self.decay_steps}


class Exponential(Schedule):
    """``end + (start − end) · exp(−rate · step / decay_steps)``: fast early decay, a long tail.

    With the default ``rate=5`` the gap to ``end`` is below 1% of ``start − end`` after
    ``decay_steps``; from then on the value is exactly ``end`` (so tau really reaches 0).
    """

    def __init__(self, start: float, end: float, decay_steps: int, rate: float = 5.0) -> None:
        self.start, self.end, self.decay_steps = float(start), float(end), int(decay_steps)
        self.rate = float(rate)

    def value(self, state: AgentState) -> float:
        if self.decay_steps <= 0 or state.step >= self.decay_steps:
            return self.end
        gap = self.start - self.end
        return self.end + gap * math.exp(-self.rate * state.step / self.decay_steps)

    def describe(self) -> dict[str, Any]:
        return {"kind": "exponential", "start": self.start, "end": self.end,
                "decay_steps": self.decay_steps, "rate": self.rate}


class Cosine(Schedule):
    """``end + (start − end) · (1 + cos(π · step / decay_steps)) / 2``, then ``end``.

    The same budget as :class:`Linear` over the decay (its mean is the midpoint of ``start``
    and ``end`` too), spent differently at both ends: it leaves ``start`` slowly, and it
    arrives at ``end`` flat, so the last steps before tau reaches 0 hold few tutor actions
    (over the last 20% of the decay the gap to ``end`` averages 3.2% of ``start − end``,
    linear's 10%). A handover then removes a small share of tutor actions, not a tenth
    (docs/transfer.md). Exactly ``end`` from ``decay_steps`` on.
    """

    def __init__(self, start: float, end: float, decay_steps: int) -> None:
        self.start, self.end, self.decay_steps = float(start), float(end), int(decay_steps)

    def value(self, state: AgentState) -> float:
        if self.decay_steps <= 0 or state.step >= self.decay_steps:
            return self.end
        frac = (1.0 + math.cos(math.pi * state.step / self.decay_steps)) / 2.0
        return self.end + (self.start - self.end) * frac

    def describe(self) -> dict[str, Any]:
        return {"kind": "cosine", "start": self.start, "end": self.end,
                "decay_steps": self.decay_steps}


class Constant(Schedule):
    """Always ``start`` (``end`` and ``decay_steps`` are ignored)."""

    def __init__(self, start: float, end: float = 0.0, decay_steps: int = 0) -> None:
        del end, decay_steps
        self.start = float(start)

    def value(self, state: AgentState) -> float:
        return self.start

    def describe(self) -> dict[str, Any]:
        return {"kind": "constant", "value": self.start}


ScheduleFactory = Callable[[float, float, int], Schedule]

_REGISTRY: dict[str, ScheduleFactory] = {
    "linear": Linear,
    "cosine": Cosine,
    "exponential": Exponential,
    "constant": Constant,
}


def register(name: str) -> Callable[[ScheduleFactory], ScheduleFactory]:
    """Register a schedule factory ``(start, end, decay_steps) -> Schedule`` under ``name``."""

    def deco(factory: ScheduleFactory) -> ScheduleFactory:
        if name in _REGISTRY and _REGISTRY[name] is not factory:
            raise ConfigError(f"a schedule named {name!r} is already registered")
        _REGISTRY[name] = factory
        return factory

    return deco


def names() -> tuple[str, ...]:
    return tuple(sorted(_REGISTRY))


#: The adaptive tutoring gates (agents.adaptive): what they decide is who acts, not epsilon.
TAU_ONLY = ("performance", "uncertainty")


def make(name: str, start: float, end: float, decay_steps: int,
         field: str = "schedule") -> Schedule:
    """Build the schedule registered as ``name``; ``field`` (``tau_schedule`` or
    ``epsilon_schedule``) names the config field in errors."""
    factory = _REGISTRY.get(name)
    if factory is None:
        raise ConfigError(f"unknown {field} {name!r}{did_you_mean(str(name), names())}; "
                          f"expected one of {', '.join(names())} (or register your own with "
                          f"agents.schedules.register)")
    if field == "epsilon_schedule" and name in TAU_ONLY:
        raise ConfigError(f"epsilon_schedule={name!r} is a tutoring gate (agents.adaptive: it "
                          f"decides per episode whether the tutor leads, 0 or 1): it belongs in "
                          f"tau_schedule; epsilon takes a decay, e.g. linear, exponential, "
                          f"cosine or constant")
    schedule = factory(start, end, decay_steps)
    if not isinstance(schedule, Schedule):
        raise ConfigError(f"schedule factory {name!r} returned {schedule!r}, expected an "
                          f"agents.schedules.Schedule")
    return schedule
