"""What the agent counts and reports: finished episodes (:class:`LearnResult`) and the running
means of the current log window (:class:`Metrics`), both checkpointed with the agent so that a
resumed run reports exactly what the uninterrupted one would; the progress bar's line; and an
evaluation's returns (:func:`play`)."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(slots=True)
class LearnResult:
    """Episodes finished during one ``learn()`` call (or, as ``agent.history``, all of them)."""

    episode_returns: list[float] = field(default_factory=list)
    """Raw (unclipped) return of each episode: the game score."""
    episode_ends: list[int] = field(default_factory=list)
    """Global step (1-based count of env steps) at which each episode ended."""
    tutor_share: list[float] = field(default_factory=list)
    """Fraction of each episode's steps that took the tutor's action."""
    episode_lengths: list[int] = field(default_factory=list)
    """Steps in each episode."""
    steps: int = 0
    """Env steps run by this call."""
    seconds: float = 0.0
    """Wall time of this call."""

    @property
    def sps(self) -> float:
        return self.steps / self.seconds if self.seconds > 0 else 0.0

    def add(self, ret: float, end: int, share: float, length: int) -> None:
        self.episode_returns.append(ret)
        self.episode_ends.append(end)
        self.tutor_share.append(share)
        self.episode_lengths.append(length)

    def state_dict(self) -> dict[str, list[Any]]:
        """The episode lists (a checkpoint's ``meta.history``)."""
        return {"episode_returns": self.episode_returns, "episode_ends": self.episode_ends,
                "tutor_share": self.tutor_share, "episode_lengths": self.episode_lengths}

    @classmethod
    def from_state(cls, h: Mapping[str, Any]) -> LearnResult:
        return cls(list(h["episode_returns"]), list(h["episode_ends"]),
                   list(h["tutor_share"]), list(h["episode_lengths"]))


class Metrics:
    """Sums since the last :meth:`pop`: loss and Q of the updates finished, the imitation
    term's part of the loss (:mod:`agents.imitation`), tutor actions and env steps taken."""

    __slots__ = ("aside_l", "aside_w", "imitation", "labelled", "loss", "n", "n_imit", "q",
                 "steps", "tutor")
    _FLOATS = ("loss", "q", "imitation", "labelled", "aside_w", "aside_l")
    _INTS = ("n", "n_imit", "tutor", "steps")

    def __init__(self) -> None:
        self.clear()

    def clear(self) -> None:
        self.loss, self.q, self.imitation, self.labelled = 0.0, 0.0, 0.0, 0.0
        self.aside_w, self.aside_l = 0.0, 0.0
        self.n, self.n_imit, self.tutor, self.steps = 0, 0, 0, 0

    def add_update(self, stats: Any) -> None:
        """Count one finished update's :class:`~agents.learner.UpdateStats`."""
        self.loss += stats.loss
        self.q += stats.q_mean
        self.n += 1
        if stats.labelled > 0.0:
            self.imitation += stats.imitation
            self.labelled += stats.labelled
            self.n_imit += 1
            if not stats.pretraining:  # (pre-training runs no Q-filter)
                self.aside_w += stats.stepped_aside * stats.labelled
                self.aside_l += stats.labelled

    def pop(self, *, step: int, episodes: int, epsilon: float, tau: float, updates: int,
            recent: Iterable[float], seconds: float) -> dict[str, float]:
        """The window's means (see ``DQN.pop_metrics``), and a new window. With imitation on,
        also ``imitation`` (its mean part of the loss), ``imitation_share`` (that part over
        the loss), ``labelled`` and ``stepped_aside`` (the Q-filter's share of the labelled
        states, over the updates that ran it: not pre-training's; NaN where none did)."""
        recent = list(recent)
        out: dict[str, float] = {
            "step": float(step), "episodes": float(episodes),
            "loss": self.loss / self.n if self.n else math.nan,
            "q_mean": self.q / self.n if self.n else math.nan,
            "epsilon": epsilon, "tau": tau,
            "tutor_share": self.tutor / self.steps if self.steps else 0.0,
            "updates": float(updates),
            "recent_return": float(np.mean(recent)) if recent else math.nan,
            "sps": self.steps / seconds if seconds > 0 else math.nan,
        }
        if self.n_imit:
            out["imitation"] = self.imitation / self.n
            out["imitation_share"] = self.imitation / self.loss if self.loss > 0 else 0.0
            # (over every update: a minibatch without labels counts as 0 labelled)
            out["labelled"] = self.labelled / self.n
            out["stepped_aside"] = self.aside_w / self.aside_l if self.aside_l else math.nan
        self.clear()
        return out

    def state_dict(self) -> dict[str, float | int]:
        return {**{k: float(getattr(self, k)) for k in self._FLOATS},
                **{k: int(getattr(self, k)) for k in self._INTS}}

    def load_state_dict(self, saved: Any) -> None:
        """Restore :meth:`state_dict`; anything else (checkpoints of older versions have
        none) starts a new window."""
        self.clear()
        if isinstance(saved, Mapping):
            for k in self._FLOATS:
                if k in saved:
                    setattr(self, k, float(saved[k]))
            for k in self._INTS:
                if k in saved:
                    setattr(self, k, int(saved[k]))
            if "aside" in saved and "aside_w" not in saved and self.n_imit:  # (before 2026-12-25:
                # an unweighted sum of the shares) the same mean, weighted by the labels
                self.aside_w = float(saved["aside"]) * self.labelled / self.n_imit
            if "aside_l" not in saved:  # (older checkpoints: every update ran the filter)
                self.aside_l = self.labelled


def play(policy: Callable[[Any, Any], int], env: Any, episodes: int, *, seed: int,
         max_episode_steps: int | None = None) -> list[float]:
    """Each episode's raw return with ``policy(obs, info) -> action`` on ``env``, episode
    ``i`` reset with a seed derived from ``(seed, i)``."""
    returns: list[float] = []
    for i in range(episodes):
        obs, info = env.reset(seed=seed * 100_003 + i)
        total, n, over = 0.0, 0, False
        while not over:
            obs, reward, terminated, truncated, info = env.step(policy(obs, info))
            total += float(reward)
            n += 1
            over = bool(terminated or truncated) or (
                max_episode_steps is not None and n >= max_episode_steps)
        returns.append(total)
    return returns


def progress_bar(total: int) -> Any:
    from tqdm.auto import tqdm

    return tqdm(total=total, unit="step", dynamic_ncols=True, mininterval=1.0, smoothing=0.05)


def postfix(recent: Iterable[float], tau: float | None, epsilon: float) -> str:
    """The progress bar's line: mean of the last 20 returns, tau (None: no tutor), epsilon.
    No speed: tqdm's own rate (steps/s, updated every second) is the speed, and a second one
    refreshed only at episode ends disagreed with it."""
    last = list(recent)[-20:]
    ret = f"{np.mean(last):.1f}" if last else "-"
    shown = f" tau={tau:.2f}" if tau is not None else ""
    return f"return={ret}{shown} eps={epsilon:.2f}"
