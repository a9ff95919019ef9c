"""The small interface between a tutor and an agent.

An agent (``agents.DQN`` or your own) knows a tutor only through :class:`TutorProtocol`:
it asks for :class:`Advice` in a state, tells the tutor what it learned about that state
through :meth:`TutorProtocol.feedback`, and can ask for a report at the end. This module
imports nothing heavier than numpy so that any agent can depend on it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
import numpy.typing as npt

# Status codes recorded per function and state (``Advice.status``). Non-negative codes mean the
# function expressed an opinion: for a guide, the index of its top action; for a constrain, the
# number of actions it forbade (0 = it ran and allowed everything).
ABSTAIN = -1
"""The function returned ``None``: no opinion in this state."""
UNDEFINED = -2
"""The function could not be evaluated here (it raised :class:`knowfn.Undefined`, e.g. a rule
whose condition reads a feature that is ``None``)."""
FAULT = -3
"""The function raised, returned something malformed, or (a constrain) forbade every action
on its own; it abstains and is counted."""
OVERRULED = -4
"""A constrain whose forbidden actions, together with the constrains listed before it, would
have left no action allowed: it is skipped in that state (constrains listed first take
precedence) and counted as ``overruled``."""


@dataclass(frozen=True, slots=True, eq=False)
class Advice:
    """What the tutor says about one state.

    ``action`` is the index of the best allowed action under the combined vote, or ``None``
    when every guide abstained (or every voted action is forbidden). ``weights`` is the
    combined, weighted vote (length n_actions, not masked). ``mask`` is the AND of the
    constrains (True = allowed); it never forbids everything: a constrain that forbids every
    action on its own is a fault and abstains, and one that would empty the mask together
    with the constrains listed before it is overruled there (see :mod:`knowfn.tutor`).
    ``votes`` maps each guide that voted to its normalised vote
    (sums to 1) and ``forbidden`` each constrain that applied a ban to the forbidden
    action indices. ``status`` holds one code per function of the tutor, in the tutor's
    order (see the module constants); analysis objects consume it.
    """

    action: int | None
    weights: npt.NDArray[np.float64]
    mask: npt.NDArray[np.bool_]
    votes: Mapping[str, tuple[float, ...]]
    forbidden: Mapping[str, tuple[int, ...]]
    status: tuple[int, ...]


@runtime_checkable
class ReportLike(Protocol):
    """Anything with the report's record form (see :class:`knowfn.AccuracyReport`)."""

    def to_records(self) -> list[dict[str, Any]]: ...


@runtime_checkable
class TutorProtocol(Protocol):
    """The interface an agent uses. Three methods; ``actions`` names the action space.

    * ``advise(obs, info)`` → :class:`Advice` for the current state. ``record=False`` marks
      a query that is not part of training (evaluating the learned policy under the
      constrain masks): the tutor's statistics and its tie-breaking randomness are left as
      they were, so the report describes training states only.
    * ``feedback(advice, action=..., q_values=..., followed=..., td_advantage=...)`` tells the
      tutor what the agent knows about the state the advice was for. Pass ``q_values=None``
      while the agent's Q-function is still untrained (its warm-up): such calls count what
      was followed but give no accuracy evidence, and no ``blocked`` counts (the policy's
      wanted action is its greedy action under Q). Non-finite Q-values are ignored.
      ``td_advantage`` is a one-step estimate of the advantage of ``action``
      (``r + γ·V(s') − V(s)``) when the agent has it.
      It must be cheap: it is called on every step.
    * ``report()`` → the accuracy report.
    """

    @property
    def actions(self) -> tuple[str, ...]: ...

    def advise(self, obs: Any, info: Mapping[str, Any] | None = None, *,
               record: bool = True) -> Advice: ...

    def feedback(
        self,
        advice: Advice,
        *,
        action: int,
        q_values: Sequence[float] | npt.NDArray[np.floating[Any]] | None = None,
        followed: bool = False,
        td_advantage: float | None = None,
    ) -> None: ...

    def report(self) -> ReportLike: ...


@runtime_checkable
class StatefulTutor(Protocol):
    """Optional: a tutor whose learned state can be checkpointed and resumed.

    ``state_dict()`` returns JSON-compatible values and numpy arrays only, so agents can
    store it without pickle.
    """

    def state_dict(self) -> dict[str, Any]: ...

    def load_state_dict(self, state: Mapping[str, Any]) -> None: ...


def env_action_names(env: Any) -> tuple[str, ...] | None:
    """The names ``env`` gives its actions (ALE's ``get_action_meanings``, on the env or the
    one it wraps), or None for an env that only numbers them."""
    meanings = (getattr(env, "get_action_meanings", None)
                or getattr(getattr(env, "unwrapped", env), "get_action_meanings", None))
    return tuple(str(a) for a in meanings()) if callable(meanings) else None


def tutor_problem(tutor: Any) -> str | None:
    """Why ``tutor`` is not a tutor, or None: it lacks a member of :class:`TutorProtocol`
    that agents call (``actions``, ``advise``, ``feedback``) — a RuleSet, a list of knowledge
    functions or a path passed where a ``knowfn.Tutor`` belongs would otherwise fail at the
    first step, deep inside the agent."""
    missing = [m for m in ("actions", "advise", "feedback") if not hasattr(tutor, m)]
    if not missing:
        return None
    return (f"tutor= takes a tutor (knowfn.Tutor, or any object with actions, advise and "
            f"feedback: knowfn.protocol.TutorProtocol); got {type(tutor).__name__}, which has "
            f"no {', '.join(missing)}. Build one from rules or knowledge functions: "
            f"knowfn.Tutor(knowfn.load_rules(path)) or knowfn.Tutor([fn, ...])")


def actions_problem(actions: Sequence[str], n_actions: int,
                    env_names: Sequence[str] | None) -> str | None:
    """Why a tutor's ``actions`` do not fit an env of ``n_actions`` actions, or None — the one
    check of a tutor against its env, for ``agents.DQN``, the SB3 wrappers
    (:class:`knowfn.integrations.TutorAdvice`), ``knowfn play`` and ``knowfn sweep``.
    ``env_names``: the names the env gives its actions (:func:`env_action_names`), None for an
    env that only numbers them. Where the env names them, each rule must name the action at
    its position, or ``LEFT`` would press the env's RIGHT; elsewhere only the count is
    checked. The text says what to write in the rule file's ``actions:``."""
    got, n = [str(a) for a in actions], int(n_actions)
    if env_names is not None:
        names = [str(a) for a in env_names]
        if got == names:
            return None
        fix = f"write the rules' actions as [{', '.join(names)}] (the env's names, in its order)"
        if len(got) != len(names):
            return f"the tutor knows {len(got)} actions {got}, the env has {n} {names}; {fix}"
        return (f"the tutor's actions {got} are not the env's {names}: each rule would act on "
                f"the action at its position, not the one it names; {fix}")
    if len(got) == n:
        return None
    # (a numbered env's actions still need names: `actions: [0, 1]` is not a valid rule file)
    return (f"the tutor knows {len(got)} actions {got}, the env has {n} (numbered 0..{n - 1}); "
            f"write {n} action names, one per env action in its order, e.g. "
            f"`actions: [{', '.join(f'a{i}' for i in range(n))}]`")
