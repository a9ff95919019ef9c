"""The tutor's advice for every env of a vectorised env (SB3's ``VecEnv``), step by step.

An SB3 algorithm acts on ``n_envs`` states at once and its VecEnv resets finished envs by
itself, so "the advice for the state each env is in now" and "the mask of each transition's
next state" need bookkeeping. :class:`VecAdvice` does it, for two situations:

* **in-process** (``DummyVecEnv`` over :class:`~knowfn.integrations.TutorAdvice` /
  :class:`~knowfn.integrations.ConstrainMask` wrappers holding *this* tutor object): the
  wrappers already advised each state once; the current advice is read from them
  (``venv.get_attr("advice")``), never recomputed, so features and faults are counted once.
* **out of process** (``SubprocVecEnv``: each worker holds a pickled copy of the tutor, whose
  counts and learned weights never come back) or no wrapper at all: this process's tutor
  advises each state itself, so the tutor that receives the feedback is the one whose report
  counts coverage and whose learned weights steer the votes. The workers' copies still
  compute the masks the env exposes (constrains have no learned state, so both agree).

The mask of a transition's next state (for a masked TD target) comes from the step's
``info[KEY]`` when a wrapper wrote it (for an episode cut by a time limit that is the last
state's mask, which SB3 bootstraps from); a terminated transition's next mask is all-allowed
(nothing bootstraps from it). Without a wrapper this process advises the cut episode's last
state (``info["terminal_observation"]``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from knowfn.integrations.wrappers import KEY, check_tutor_fits
from knowfn.protocol import Advice, TutorProtocol


def _clean_info(info: Mapping[str, Any] | None) -> dict[str, Any]:
    return {k: v for k, v in (info or {}).items() if k != KEY}


def _ensure_allowed(advice: Advice) -> Advice:
    if advice.mask.any():
        return advice
    import dataclasses  # a third-party tutor's empty mask: read as all-allowed

    return dataclasses.replace(advice, mask=np.ones_like(advice.mask))


def check_fits(tutor: Any, venv: Any, who: str) -> None:
    """:func:`~knowfn.integrations.wrappers.check_tutor_fits` for a VecEnv, when the model
    is built: the action names are its first env's (a VecEnv forwards the call, in process
    or to a worker)."""
    names: tuple[str, ...] | None = None
    try:
        if venv.has_attr("get_action_meanings"):
            names = tuple(str(a) for a in venv.env_method("get_action_meanings", indices=[0])[0])
    except Exception:  # noqa: BLE001 - an env that cannot say: only the count is checked
        names = None
    check_tutor_fits(tutor, venv.action_space, names, who)


class VecAdvice:
    """``VecAdvice(tutor)``: ``current[i]`` is the advice for env ``i``'s state now;
    ``next_masks`` (n_envs, n_actions) the masks of the last step's next states."""

    def __init__(self, tutor: TutorProtocol) -> None:
        self.tutor = tutor
        self.n_actions = len(tutor.actions)
        self.local = False
        """Whether the advice is read from in-process wrappers holding this tutor."""
        self.current: list[Advice] = []
        self.next_masks: npt.NDArray[np.bool_] = np.ones((0, self.n_actions), dtype=bool)

    def _wrapped_here(self, venv: Any) -> bool:
        try:
            if not venv.has_attr("tutor"):
                return False
            return all(t is self.tutor for t in venv.get_attr("tutor"))
        except (AttributeError, TypeError):
            return False

    def _advise(self, obs: Any, info: Mapping[str, Any] | None) -> Advice:
        return _ensure_allowed(self.tutor.advise(obs, _clean_info(info)))

    def start(self, venv: Any, obs: Any) -> None:
        """After ``venv.reset()``: ``obs`` are its (unnormalised) observations."""
        self.local = self._wrapped_here(venv)
        n = venv.num_envs
        if self.local:
            self.current = list(venv.get_attr("advice"))
        else:
            resets: Sequence[Mapping[str, Any]] = getattr(venv, "reset_infos", None) or [{}] * n
            self.current = [self._advise(obs[i], resets[i]) for i in range(n)]
        self.next_masks = np.ones((n, self.n_actions), dtype=bool)

    def step(self, venv: Any, new_obs: Any, infos: Sequence[Mapping[str, Any]],
             dones: npt.NDArray[np.bool_]) -> None:
        """After ``venv.step``: ``new_obs`` (unnormalised; a done env's is its reset state)."""
        n = len(infos)
        masks = np.ones((n, self.n_actions), dtype=bool)
        if self.local:
            self.current = list(venv.get_attr("advice"))
        else:
            resets: Sequence[Mapping[str, Any]] = getattr(venv, "reset_infos", None) or [{}] * n
            self.current = [self._advise(new_obs[i], resets[i] if dones[i] else infos[i])
                            for i in range(n)]
        for i, info in enumerate(infos):
            if KEY in info:
                entry = info[KEY]
                if entry is not None:
                    masks[i] = entry["mask"]
            elif not dones[i]:
                masks[i] = self.current[i].mask
            elif info.get("TimeLimit.truncated") and info.get("terminal_observation") is not None:
                masks[i] = self._advise(info["terminal_observation"], info).mask
        self.next_masks = masks

    def masks(self) -> npt.NDArray[np.bool_]:
        """The current states' masks, (n_envs, n_actions)."""
        return np.stack([a.mask for a in self.current]).astype(bool, copy=False)

    def actions(self) -> npt.NDArray[np.int64]:
        """The tutor's action for each current state (-1 where it has none)."""
        return np.array([-1 if a.action is None else a.action for a in self.current],
                        dtype=np.int64)
