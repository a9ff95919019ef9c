"""The tutor alone plays one game: the loop behind ``knowfn play`` and ``knowfn.ablation``.

No agent is involved: in every state the tutor's advice is the action. Where the tutor has no
advice (every guide abstains, or every action a guide voted for is forbidden) the player takes
a *fallback* action, always within the constrains' mask: ``noop`` takes the env's no-op if
it is allowed — the action named ``hold``, ``noop``, ``stay``, ``idle`` or ``none`` (any
case; autoscaling's ``hold``), else action 0, which is the no-op of Atari and Gymnasium's
classic envs — and otherwise the first allowed action; ``random`` takes a uniformly random allowed
action from the ``rng`` it is given. Either way the game goes on (the report's ``no_advice``
count says how often it happened).

Every step sends the tutor the same feedback ``knowfn play`` always sent (the action taken and
whether it was the tutor's; no Q-values, so no learned weight moves): a tutor plays the same
whether it is playing for ``play`` or for an ablation.

The env is anything with Gymnasium's ``reset(seed=...)`` / ``step(action)``; this module never
imports gymnasium, torch or an env package (knowfn's core floor, see ARCHITECTURE.md).
"""

from __future__ import annotations

import random
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal, Protocol

import numpy as np

from knowfn.errors import KnowfnError
from knowfn.protocol import Advice

#: The default cap per game in agent steps: the ALE benchmark's 108,000 frames at frameskip 4,
#: so that a tutor that never serves, or keeps a rally going forever, still ends.
DEFAULT_MAX_STEPS = 27_000

Fallback = Literal["noop", "random"]
FALLBACKS: tuple[str, ...] = ("noop", "random")


class Advisor(Protocol):
    """What :func:`play_game` needs of a tutor (a :class:`knowfn.Tutor` is one)."""

    def advise(self, obs: Any, info: Mapping[str, Any] | None = None) -> Advice: ...

    def feedback(self, advice: Advice, *, action: int, followed: bool = False) -> None: ...


class NoRules:
    """The tutor with no rules at all: it never advises and forbids nothing, so the player
    takes its fallback everywhere (an ablation's empty coalition; a :class:`knowfn.Tutor`
    needs at least one function)."""

    def __init__(self, actions: int | Sequence[str]):
        # With the action names, the player's no-op fallback is the env's no-op ("hold",
        # "noop"...) as it is for a real tutor over the same actions, not action 0 (autoscale's
        # down2): else the first rule into a coalition is credited with that difference.
        self.actions: tuple[str, ...] | None = None if isinstance(actions, int) \
            else tuple(actions)
        n = actions if isinstance(actions, int) else len(actions)
        self._mask = np.ones(n, dtype=bool)
        self._weights = np.zeros(n)

    def advise(self, obs: Any, info: Mapping[str, Any] | None = None) -> Advice:
        return Advice(None, self._weights.copy(), self._mask.copy(), {}, {}, ())

    def feedback(self, advice: Advice, *, action: int, followed: bool = False) -> None:
        """Nothing to learn."""


@dataclass(frozen=True)
class Game:
    """One game the tutor played."""

    score: float
    """The sum of the env's rewards (the game's return)."""
    steps: int
    capped: bool
    """True when the game was stopped at ``max_steps`` rather than ended by the env."""


NOOP_NAMES = frozenset({"hold", "noop", "stay", "idle", "none"})
"""Action names that mean "change nothing" (compared in lower case)."""


def noop_index(actions: Any) -> int:
    """The no-op among the tutor's action names (see the module docstring), else 0: in the
    autoscaling env action 0 is ``down2``, which a no-op must not be."""
    for i, name in enumerate(actions or ()):
        if isinstance(name, str) and name.lower() in NOOP_NAMES:
            return i
    return 0


def fallback_action(mask: Any, fallback: str, rng: random.Random, noop: int = 0) -> int:
    """The action taken where the tutor has no advice, inside ``mask`` (see the docstring);
    ``noop``: the no-op's index (:func:`noop_index`)."""
    allowed = np.flatnonzero(mask).tolist()
    if fallback == "random":
        return int(rng.choice(allowed))
    return noop if mask[noop] else int(allowed[0])


def check_fallback(fallback: str) -> None:
    if fallback not in FALLBACKS:
        raise KnowfnError(f"fallback must be one of {list(FALLBACKS)}, got {fallback!r}")


def play_game(tutor: Advisor, env: Any, *, seed: int | None, max_steps: int,
              fallback: str = "noop", rng: random.Random | None = None) -> Game:
    """Play one game from ``env.reset(seed=seed)`` to its end or ``max_steps`` steps.

    ``rng`` draws the ``random`` fallback's actions (a fresh ``random.Random(seed)`` when not
    given); it is unused with ``noop``.
    """
    check_fallback(fallback)
    if max_steps < 1:
        raise KnowfnError(f"max_steps must be at least 1, got {max_steps}")
    draw = rng if rng is not None else random.Random(seed)
    noop = noop_index(getattr(tutor, "actions", None))
    obs, info = env.reset(seed=seed)
    score, steps, done = 0.0, 0, False
    while not done and steps < max_steps:
        advice = tutor.advise(obs, info)
        action = advice.action
        if action is None:
            action = fallback_action(advice.mask, fallback, draw, noop)
        tutor.feedback(advice, action=action, followed=advice.action is not None)
        obs, reward, terminated, truncated, info = env.step(action)
        score += float(reward)
        steps += 1
        done = bool(terminated or truncated)
    return Game(score, steps, not done)
