"""Tutor4RL's timing: advice a step early, feedback a step late.

The loop of :mod:`agents.dqn` needs the tutor's advice for a state *before* it acts there (tau
draws on it, its constrain mask restricts the action) and must store the NEXT state's mask with
each transition (the TD target's max uses it), so the advice for ``s'`` is fetched right after
the env step and becomes the current advice of the next iteration. Feedback about step ``t``
carries the one-step advantage ``r + γ·V(s') − V(s)``, and ``V(s')`` is known only once the
next iteration has computed Q(s', ·): the feedback waits (:class:`Pending`) until then — or is
sent at once when ``s'`` is terminal (``V = 0``) or the episode was cut (one extra forward).

:class:`Tutoring` holds all of that state — the current advice, the pending feedback — and
the one guarantee about masks the agent relies on: a mask allows some action
(:meth:`Tutoring.advise`). ``knowfn.Tutor`` never returns an empty one; a third-party tutor
might, and that state is then read as all-allowed, counted and warned about once. With that
guarantee the masked choices below need no fallback of their own.

The handover: the first time tau is 0 while tutoring (an episode's start or an env step)
and the tutoring budget is spent too (:meth:`agents.schedules.Schedule.budget`: tau itself
for a plain schedule; an adaptive gate's tau is 0 on every agent-led episode while tutor-led
ones still come, and its budget is the ceiling it spends from), :class:`Tutoring` calls the
tutor's optional ``mark_handover()`` (``knowfn.Tutor`` has it;
a third-party tutor may not), so the report's ``own_agreement`` counts the agent's own
choices from then on. It is called before the feedback of the first step tau = 0 acted on;
the tutor saves the mark in its state, so a run resumed past the handover keeps it (the call
is idempotent, and made again once after a resume).
"""

from __future__ import annotations

import dataclasses
import inspect
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from agents.errors import EnvError
from agents.schedules import AgentState
from knowfn.protocol import Advice, TutorProtocol, actions_problem, env_action_names, tutor_problem


@dataclass(slots=True)
class Pending:
    """Feedback for the previous step, sent once V(s') is known."""

    advice: Advice
    action: int
    q: npt.NDArray[np.float32]
    followed: bool
    reward: float


class Tutoring:
    """``Tutoring(tutor, state, masks_on=..., gamma=..., always=...)``: the advice/feedback
    state of one agent. ``always``: advise every step (``DQNConfig.advise == "always"``), else
    only while tau > 0. ``state`` (the agent's) is read for the empty-mask warning only."""

    __slots__ = ("_first", "_tutor", "advice", "always", "budget", "empty_masks", "gamma",
                 "handed_over", "masks_on", "n_actions", "pending", "state")

    def __init__(self, tutor: TutorProtocol, state: AgentState, *, masks_on: bool,
                 gamma: float, always: bool) -> None:
        self.tutor = tutor
        self.masks_on = masks_on
        self.gamma = gamma
        self.always = always
        self.advice: Advice | None = None
        """The advice for the current state (None: not asked)."""
        self.pending: Pending | None = None
        """Feedback about the previous step, waiting for V of the current state."""
        self.empty_masks = 0
        """Masks from a third-party tutor that forbade everything (read as all-allowed)."""
        self.state = state
        self.handed_over = False
        """Whether the tutor was told that the agent acts alone (:meth:`handover`)."""
        self.budget: Callable[[], float] | None = None
        """The tutoring budget now (the agent's tau schedule's ``budget``); None: tau's."""
        self._first: tuple[Any, Mapping[str, Any]] | None = None
        """An episode's first state and info, not yet advised on (:meth:`late_start`)."""

    @property
    def tutor(self) -> TutorProtocol:
        return self._tutor

    @tutor.setter
    def tutor(self, tutor: TutorProtocol) -> None:
        """A new tutor (a checkpoint load, ``agent.tutor = ...``) is told of the handover
        afresh (its saved state may already hold it: the call is idempotent)."""
        self._tutor = tutor
        self.n_actions = len(tutor.actions)
        self.handed_over = False

    def handover(self, tau: float) -> None:
        """Tell the tutor, once, that the agent acts on its own (tau = 0 and no tutoring
        budget left; module docstring)."""
        if tau <= 0.0 and not self.handed_over and (self.budget is None
                                                    or self.budget() <= 0.0):
            self.handed_over = True
            mark = getattr(self.tutor, "mark_handover", None)
            if mark is not None:
                mark()

    # ------------------------------------------------------------------------- episodes
    def start(self, obs: Any, info: Mapping[str, Any], tau: float) -> None:
        """A new episode: nothing pending; advice for its first state when advising."""
        self.pending = None
        self.handover(tau)
        advising = self.always or tau > 0.0
        self.advice = self.advise(obs, info) if advising else None
        self._first = None if advising else (obs, info)

    def late_start(self) -> Advice | None:
        """The first state's advice, asked now: ``advise="while_tau"`` skips it when the
        episode starts at the last episode's tau of 0, and an adaptive tau (the performance
        gate) may hand the new episode back to the tutor once its own tau is known."""
        first, self._first = self._first, None
        if first is not None:
            self.advice = self.advise(*first)
        return self.advice

    def clear(self) -> None:
        """Forget the episode in progress (its end, an evaluation on the training env, a
        checkpoint load)."""
        self.advice = self.pending = self._first = None

    # ------------------------------------------------------------------------- advice
    def advise(self, obs: Any, info: Mapping[str, Any], *, record: bool = True) -> Advice:
        """The tutor's advice, with a mask that allows some action (see the module
        docstring). ``record=False``: an evaluation query (the tutor's report keeps
        describing training states only)."""
        advice = self.tutor.advise(obs, info) if record else \
            self.tutor.advise(obs, info, record=False)
        if not self._fits(advice):
            raise EnvError(bad_advice(self.tutor, advice, self.n_actions))
        if advice.mask.any():
            return advice
        self.empty_masks += 1
        if self.empty_masks == 1:
            warnings.warn(f"the tutor ({type(self.tutor).__name__}) returned a mask that "
                          f"forbids every action at step {self.state.step}; that state is treated "
                          f"as all-allowed (counted in agent.empty_masks, warned once). A "
                          f"tutor should never forbid everything: knowfn.Tutor resolves "
                          f"conflicting constrains in listed order", RuntimeWarning,
                          stacklevel=4)
        return dataclasses.replace(advice, mask=np.ones_like(advice.mask))

    def _fits(self, advice: Any) -> bool:
        """Whether a tutor's advice is an Advice the loop can use (a third-party tutor's is
        checked too: a few attribute tests per step; :func:`bad_advice` says what is wrong)."""
        mask = getattr(advice, "mask", None)
        if mask.__class__ is not np.ndarray or mask.shape != (self.n_actions,) or \
                mask.dtype != np.bool_:
            return False
        a = getattr(advice, "action", None)
        if a is None:
            return True
        if a.__class__ is not int and not isinstance(a, np.integer):
            return False
        return bool(0 <= a < self.n_actions and (mask[a] or not mask.any()))

    def next_advice(self, obs: Any, info: Mapping[str, Any], tau: float, terminated: bool,
                    truncated: bool) -> Advice | None:
        """Advice for the state the env step led to, when it will be used: as the next
        current advice, or (masks on, the episode cut) for the mask of the TD target's max.
        ``tau`` is the step's (the one just taken): at 0 the handover is marked first."""
        if tau <= 0.0 and not self.handed_over:
            self.handover(tau)
        if (self.always or tau > 0.0) and (
                not (terminated or truncated) or (not terminated and self.masks_on)):
            return self.advise(obs, info)
        return None

    def mask(self, advice: Advice | None) -> npt.NDArray[np.bool_] | None:
        """The constrain mask that applies (None: everything allowed, or masks off)."""
        return advice.mask if (advice is not None and self.masks_on) else None

    # ------------------------------------------------------------------------- feedback
    def value(self, q: npt.NDArray[np.float32], advice: Advice | None) -> float:
        """V(s) = max over the allowed actions of Q(s, ·)."""
        if advice is not None and self.masks_on:
            return float(q[advice.mask].max())
        return float(q.max())

    def resolve(self, q: npt.NDArray[np.float32], advice: Advice | None) -> None:
        """Send the pending feedback now that Q of its next state (``q``, with that state's
        ``advice``) is known."""
        p = self.pending
        if p is not None:
            self.send(p, self.value(q, advice))

    def record(self, advice: Advice, action: int, q: npt.NDArray[np.float32] | None,
               followed: bool, reward: float, done: bool) -> None:
        """Feedback about the step just taken: at once without Q-values (warm-up) or when
        ``s'`` is terminal (V = 0); else pending until V(s') is known (:meth:`resolve`)."""
        if q is None:
            self.tutor.feedback(advice, action=action, q_values=None, followed=followed)
            return
        pending = Pending(advice, action, q, followed, reward)
        if done:
            self.send(pending, 0.0)
        else:
            self.pending = pending

    def send(self, p: Pending, v_next: float) -> None:
        """Tell the tutor about a past step: raw Q(s, ·) (all actions), the action taken,
        whether it was the tutor's (the tau draw chose it), and the one-step advantage
        estimate ``r + γ·V(s') − V(s)`` of that action with masked maxima."""
        adv = p.reward + self.gamma * v_next - self.value(p.q, p.advice)
        self.tutor.feedback(p.advice, action=p.action, q_values=p.q, followed=p.followed,
                            td_advantage=adv)
        self.pending = None


# ----------------------------------------------------------------------------- masked actions
def greedy(q: npt.NDArray[np.float32], mask: npt.NDArray[np.bool_] | None) -> int:
    """argmax of ``q`` over the allowed actions (``mask`` never forbids all of them)."""
    if mask is None or mask.all():
        return int(q.argmax())
    return int(np.where(mask, q, -np.inf).argmax())


def random_action(rng: np.random.Generator, mask: npt.NDArray[np.bool_] | None,
                  n_actions: int) -> int:
    """A uniformly random allowed action (``mask`` None: any of ``n_actions``)."""
    if mask is None:
        return int(rng.integers(n_actions))
    return int(rng.choice(np.flatnonzero(mask)))


def bad_advice(tutor: Any, advice: Any, n_actions: int) -> str:
    """What is wrong with ``advice`` (:class:`knowfn.protocol.Advice` is expected), in one
    line naming the tutor."""
    who = f"{type(tutor).__name__}.advise()"
    mask = getattr(advice, "mask", None)
    if not hasattr(advice, "mask") or not hasattr(advice, "action"):
        return (f"{who} returned {type(advice).__name__} {advice!r:.60}; a tutor returns a "
                f"knowfn.protocol.Advice (action, mask, votes, ...) for the state")
    if not isinstance(mask, np.ndarray) or mask.dtype != np.bool_ or mask.shape != (n_actions,):
        got = (f"an array of {mask.dtype} shape {mask.shape}" if isinstance(mask, np.ndarray)
               else type(mask).__name__)
        return (f"{who}: Advice.mask must be a numpy bool array of shape ({n_actions},) (one "
                f"entry per action, True = allowed), got {got}")
    a = advice.action
    if not (isinstance(a, (int, np.integer)) and not isinstance(a, bool)):
        return (f"{who}: Advice.action must be an action index (int) or None, got "
                f"{type(a).__name__} {a!r:.40}")
    if not 0 <= a < n_actions:
        return f"{who}: Advice.action {a} is out of range 0..{n_actions - 1}"
    return (f"{who}: Advice.action {a} is forbidden by its own mask {mask.tolist()}; advise "
            f"an allowed action, or None")


def check_tutor(tutor: Any, env: Any, n_actions: int) -> None:
    """Raise an EnvError unless ``tutor`` is a tutor that fits ``env``: it has the three
    members the agent uses (``actions``, ``advise``, ``feedback``: :class:`TutorProtocol`),
    as many actions as the env, and — where the env names its actions (ALE's
    ``get_action_meanings``) — the same names in the same order, so that rule ``LEFT``
    means the env's LEFT (``knowfn play`` refuses the same mismatch)."""
    problem = tutor_problem(tutor)
    if problem is not None:
        raise EnvError(problem)
    name, acts = type(tutor).__name__, tutor.actions
    if isinstance(acts, str) or not isinstance(acts, (list, tuple)):
        raise EnvError(f"{name}.actions must be a list or tuple of the action names, in the "
                       f"env's order, got {type(acts).__name__} {acts!r:.60}")
    try:
        params = inspect.signature(tutor.advise).parameters.values()
    except (TypeError, ValueError):  # (a builtin: nothing to read)
        params = None
    if params is not None and not any(p.name == "record" or p.kind is p.VAR_KEYWORD
                                      for p in params):
        raise EnvError(f"{name}.advise(obs, info) must also take the keyword record= (the "
                       f"agent passes record=False for evaluation queries, which a tutor's "
                       f"report leaves out): def advise(self, obs, info=None, *, record=True)")
    problem = actions_problem(tuple(acts), n_actions, env_action_names(env))
    if problem is not None:
        raise EnvError(problem)
