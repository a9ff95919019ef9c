"""Gymnasium wrappers that put a tutor beside any agent: advice in ``info``, constrain masks.

Library-neutral: they import gymnasium and numpy only, so any agent that reads ``info`` or
calls ``env.action_masks()`` (sb3-contrib's MaskablePPO and ``ActionMasker``) can use them.

One advise per state. The wrapper asks the tutor once for each state the env returns (on
``reset`` and on every ``step`` that does not terminate the episode) and keeps that
:class:`~knowfn.Advice` as :attr:`TutorAdvice.advice`; the mask of
:meth:`ConstrainMask.action_masks`, the ``info`` entry and the SB3 callbacks of
:mod:`knowfn.integrations` all read that one advice. So each feature is computed once per
state (the tutor's own cache) and a faulty rule is counted once per state, as in the
project's DQN. A terminated step has no next
decision: it is not advised (its ``info`` has no ``KEY``: a key that is None on some steps and
a dict on others breaks Gymnasium's vector envs' info merging), as :mod:`agents.tutoring`
does; ``action_masks()`` there allows every action (a Gymnasium vector env ignores that step's
action and resets the copy, as its default next-step autoreset does).

``info[KEY]`` is a plain dict — ``{"action": int (-1: no advice), "weights": float64 array,
"mask": bool array}``, of the same types in every state (Gymnasium's vector envs merge infos
by the first value's type: None in one state and an int in another broke them) — fresh arrays
each step, so ``gymnasium.utils.env_checker.check_env`` (which
compares infos of equal seeds and checks that no two calls share an object) passes. The full
Advice (votes, statuses) is :attr:`TutorAdvice.advice`, read in-process.

Pickling: a wrapper pickles with its env and tutor (``knowfn.Tutor`` pickles with its learned
state), so SB3's ``SubprocVecEnv`` can ship it to a worker; the worker then advises with its
own copy of the tutor (see :mod:`knowfn.integrations.vecadvice` for how the feedback side
handles that).
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
import numpy.typing as npt

from knowfn.protocol import Advice, TutorProtocol, actions_problem, env_action_names, tutor_problem

KEY = "knowfn"
"""The ``info`` key that holds the advice for the state returned with it."""


def advice_info(advice: Advice | None) -> dict[str, Any] | None:
    """The plain-data form of an advice put into ``info`` (None stays None)."""
    if advice is None:
        return None
    # knowfn.Tutor builds fresh arrays for each advice: no copy needed for check_env's
    # "no two calls share an object" (a tutor that reuses arrays would fail it)
    return {"action": -1 if advice.action is None else int(advice.action),
            "weights": advice.weights, "mask": advice.mask}


def check_tutor_fits(tutor: Any, space: Any, names: tuple[str, ...] | None, who: str) -> None:
    """Refuse a tutor that does not fit an env with action ``space`` and action ``names``
    (ALE's ``get_action_meanings``; None: numbered only) — not a tutor, a non-Discrete space,
    another number of actions, or the env's names in another order — instead of a broadcast
    error at the first step or rules silently pressing the wrong buttons
    (:func:`knowfn.protocol.actions_problem`, the check ``knowfn train`` makes). For the
    wrappers here and, through :func:`knowfn.integrations.vecadvice.check_fits`, the SB3
    models; ``who`` names the caller in the message."""
    problem = tutor_problem(tutor)
    if problem is not None:
        raise TypeError(f"{who}: {problem}")
    n = len(tutor.actions)
    if not isinstance(space, gym.spaces.Discrete):
        raise ValueError(
            f"{who}: the env's action space is {space}, the tutor has {n} actions "
            f"{list(tutor.actions)}; expected Discrete({n}) — rules choose among discrete "
            f"actions (discretise it, e.g. gymnasium.wrappers.DiscretizeAction)")
    if int(space.start) != 0:  # (action i of the tutor would be the env's action i + start)
        raise ValueError(
            f"{who}: the env's action space is {space}, which starts at {int(space.start)}; "
            f"the tutor's actions are indices from 0 — wrap the env so its actions start at 0 "
            f"(e.g. a gymnasium.ActionWrapper that adds {int(space.start)})")
    problem = actions_problem(tutor.actions, int(space.n), names)
    if problem is not None:
        raise ValueError(f"{who}: {problem}")


class TutorAdvice(gym.Wrapper[Any, Any, Any, Any], gym.utils.RecordConstructorArgs):
    """``TutorAdvice(env, tutor)``: the tutor's advice for each state, in ``info[KEY]``.

    ``env`` must have a ``Discrete(n)`` action space with ``n == len(tutor.actions)`` (the
    tutor names actions by index). :attr:`advice` is the full Advice of the current state
    (None before the first ``reset`` and after a terminated step). A third-party tutor's
    mask that forbids every action is read as all-allowed, counted in :attr:`empty_masks`
    and warned about once (``knowfn.Tutor`` never returns one).
    """

    def __init__(self, env: gym.Env[Any, Any], tutor: TutorProtocol) -> None:
        # RecordConstructorArgs: gymnasium can rebuild the wrapped env from its spec
        # (check_env does), with the same tutor object
        gym.utils.RecordConstructorArgs.__init__(self, tutor=tutor)
        gym.Wrapper.__init__(self, env)
        check_tutor_fits(tutor, env.action_space, env_action_names(env), type(self).__name__)
        self.tutor = tutor
        self.advice: Advice | None = None
        self.empty_masks = 0
        self.ended = False
        """Whether the last step terminated the episode (no state to advise until reset)."""

    def _advise(self, obs: Any, info: dict[str, Any]) -> Advice:
        advice = self.tutor.advise(obs, info)
        if advice.mask.any():
            return advice
        self.empty_masks += 1
        if self.empty_masks == 1:
            warnings.warn(f"the tutor ({type(self.tutor).__name__}) returned a mask that forbids "
                          f"every action; that state is treated as all-allowed (counted in "
                          f"{type(self).__name__}.empty_masks, warned once)", RuntimeWarning,
                          stacklevel=3)
        return dataclasses.replace(advice, mask=np.ones_like(advice.mask))

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        info = dict(info)
        self.advice = self._advise(obs, info)
        self.ended = False
        info[KEY] = advice_info(self.advice)
        return obs, info

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        info = dict(info)
        self.ended = bool(terminated)
        self.advice = None if terminated else self._advise(obs, info)
        if self.advice is not None:
            info[KEY] = advice_info(self.advice)
        else:
            info.pop(KEY, None)
        return obs, reward, terminated, truncated, info


class ConstrainMask(TutorAdvice):
    """``ConstrainMask(env, tutor)``: :class:`TutorAdvice` plus ``action_masks()``, the
    constrain mask of the current state (bool, True = allowed) in the form sb3-contrib's
    ``MaskablePPO`` reads from an env (as its ``ActionMasker`` provides)."""

    def action_masks(self) -> npt.NDArray[np.bool_]:
        if self.advice is None:
            if self.ended:  # (the episode is over: whatever comes next is not a decision)
                n = int(getattr(self.env.action_space, "n", len(self.tutor.actions)))
                return np.ones(n, dtype=np.bool_)
            raise RuntimeError("ConstrainMask.action_masks() was called before reset(); there "
                               "is no state to mask: call env.reset() first")
        return np.array(self.advice.mask, dtype=bool)
