r"""``TutorFeedback``: an SB3 callback that tells the tutor what the agent learned.

Each env step, for each env, it calls ``tutor.feedback(advice, action=..., q_values=...,
followed=..., td_advantage=...)`` about the state the action was taken in, as the project's
DQN does (:mod:`agents.tutoring`), so ``tutor.report()`` fills ``policy_agreement``,
``advantage`` and the learned ``weight`` column for SB3 agents too.

What is passed as ``q_values``:

* **DQN** (anything with a ``q_net``): the online network's Q(s, ·), unmasked.
* **Actor-critic** (PPO, MaskablePPO, A2C: a policy with ``get_distribution``): the policy's
  log-probabilities :math:`\log\pi(\cdot\mid s)`, from its *unmasked* logits. Why the
  tracker's maths accepts them (:mod:`knowfn.accuracy`): it reads, per state, the argmax
  (agreement, and ``blocked`` — the action the policy wants before the constrains),
  :math:`(\sum_a v(a) q(a) - \bar q)/(\max q - \min q)` (unchanged by adding a constant or
  scaling by a positive factor) and the gap between the two best values divided by its
  running mean (scale-free too). Log-probabilities differ from logits by one constant per
  state, and for a softmax policy they are its advantage estimates up to a temperature
  (:math:`\log\pi(a|s) = A(s,a)/\alpha + c(s)` at the entropy-regularised optimum), so the
  evidence means what it means for Q: does the agent prefer the rule's action. The report's
  ``advantage`` column is then in nats, not reward units. Unmasked, so ``blocked`` counts
  when the constrains stopped an action the policy itself wanted.

``td_advantage`` is the one-step estimate :math:`r + \gamma V(s') - V(s)`: V is the masked
max of Q for a DQN, the value head for an actor-critic; :math:`V(s') = 0` at a terminal
state, and none is sent for an episode cut by a time limit. The feedback about step *t* is
sent at step *t+1*, when :math:`V(s_{t+1})` is computed anyway.

Warm-up: before ``feedback_starts`` env steps (default: a DQN's ``learning_starts``, an
on-policy algorithm's first rollout, ``n_steps × n_envs``) the agent's values are noise, so
feedback carries no Q-values: only ``followed`` is counted (TutorProtocol's rule).
``followed`` is True where the tutor's action was taken because of tau
(:class:`~knowfn.integrations.TutoredDQN`, :class:`~knowfn.integrations.TutoredMaskablePPO`).
"""

from __future__ import annotations

import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from knowfn.integrations.vecadvice import VecAdvice, check_fits
from knowfn.protocol import Advice, TutorProtocol, tutor_problem


@dataclass(slots=True)
class _Pending:
    advice: Advice
    action: int
    scores: npt.NDArray[np.float32]
    followed: bool
    reward: float
    value: float


def raw_obs(model: Any, obs: Any) -> Any:
    """The unnormalised observation (what the rules read) under a ``VecNormalize``."""
    vn = model.get_vec_normalize_env()
    return vn.get_original_obs() if vn is not None else obs


def raw_terminals(model: Any, infos: Sequence[Mapping[str, Any]]
                  ) -> Sequence[Mapping[str, Any]]:
    """``infos`` with each ``terminal_observation`` unnormalised under a ``VecNormalize``
    (which normalises it in the infos it returns): the rules advise a time-limit-cut
    episode's last state from it when no wrapper did. Exact but where ``clip_obs`` clipped."""
    vn = model.get_vec_normalize_env()
    if vn is None or not getattr(vn, "norm_obs", False) or \
            not any("terminal_observation" in info for info in infos):
        return infos
    return [{**info, "terminal_observation": vn.unnormalize_obs(info["terminal_observation"])}
            if "terminal_observation" in info else info for info in infos]


def assess(model: Any, obs: Any, masks: npt.NDArray[np.bool_]
           ) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]:
    """(scores (n, n_actions), V (n,)) of a batch of (normalised) observations: Q and the
    masked max of Q for a DQN, log-probabilities and the value head for an actor-critic
    (see the module docstring)."""
    policy = model.policy
    if hasattr(model, "q_net"):
        cached = getattr(model, "knowfn_q", None)  # TutoredDQN's Q(s_t) of its greedy step
        if cached is not None and cached[0] is obs:
            q = cached[1].astype(np.float32, copy=False)
        else:
            with th.no_grad():
                q = model.q_net(policy.obs_to_tensor(obs)[0]).cpu().numpy().astype(
                    np.float32, copy=False)
        return q, np.where(masks, q, -np.inf).max(axis=1).astype(np.float32)
    with th.no_grad():
        obs_t, _ = policy.obs_to_tensor(obs)
        dist = policy.get_distribution(obs_t)
        logits = dist.distribution.logits
        values = policy.predict_values(obs_t).flatten()
        return (th.log_softmax(logits, dim=-1).cpu().numpy().astype(np.float32, copy=False),
                values.cpu().numpy().astype(np.float32, copy=False))


def check_feedback_starts(value: Any, who: str) -> None:
    """``feedback_starts``: None or a whole number of steps >= 0 (a string or a negative
    number would fail, or be accepted, only inside ``learn``)."""
    if value is not None and (isinstance(value, bool) or not isinstance(
            value, numbers.Integral) or value < 0):
        raise ValueError(f"{who}: feedback_starts is the step feedback starts at, a whole "
                         f"number >= 0 (None: the model's learning_starts or first rollout), "
                         f"got {value!r}")


class TutorFeedback(BaseCallback):
    """``TutorFeedback(tutor, feedback_starts=None)``: feedback to ``tutor`` every step (see
    the module docstring). Give the same tutor object the env's wrappers hold; under a
    ``SubprocVecEnv`` this process's tutor advises the states itself
    (:class:`~knowfn.integrations.vecadvice.VecAdvice`)."""

    def __init__(self, tutor: TutorProtocol, *, feedback_starts: int | None = None,
                 verbose: int = 0) -> None:
        super().__init__(verbose)
        problem = tutor_problem(tutor)  # (before VecAdvice reads tutor.actions)
        if problem is not None:
            raise TypeError(f"TutorFeedback: {problem}")
        check_feedback_starts(feedback_starts, "TutorFeedback")
        self.tutor = tutor
        self.feedback_starts = feedback_starts
        self.vec = VecAdvice(tutor)
        self._pending: list[_Pending | None] = []
        self._starts = 0
        self.sent = 0
        """Feedback calls made (tests and logs read it)."""

    def _on_training_start(self) -> None:
        model = self.model
        env = self.training_env
        check_fits(self.tutor, env, "TutorFeedback")  # (a plain SB3 model has no wrapper's)
        self.vec.start(env, raw_obs(model, model._last_obs))
        self._pending = [None] * env.num_envs
        if self.feedback_starts is not None:
            self._starts = self.feedback_starts
        elif hasattr(model, "learning_starts"):
            self._starts = int(model.learning_starts)
        else:
            self._starts = int(getattr(model, "n_steps", 0)) * env.num_envs
        attach = getattr(model, "_knowfn_attach", None)
        if callable(attach):
            attach(self.vec)

    def _on_step(self) -> bool:
        model, loc = self.model, self.locals
        actions = np.asarray(loc["actions"]).reshape(-1)
        rewards, dones, infos = loc["rewards"], loc["dones"], loc["infos"]
        followed = getattr(model, "knowfn_followed", None)
        if followed is None or len(followed) != len(actions):
            followed = np.zeros(len(actions), dtype=bool)
        use_q = self.num_timesteps > self._starts
        if use_q:
            scores, values = assess(model, model._last_obs, self.vec.masks())
            for i, p in enumerate(self._pending):
                if p is not None:
                    self._send(p, float(values[i]))
        for i, advice in enumerate(self.vec.current):
            a, f = int(actions[i]), bool(followed[i])
            if not use_q:
                self.tutor.feedback(advice, action=a, q_values=None, followed=f)
                self.sent += 1
                continue
            p = _Pending(advice, a, scores[i], f, float(rewards[i]), float(values[i]))
            self._pending[i] = None
            if dones[i]:
                cut = bool(infos[i].get("TimeLimit.truncated", False))
                self._send(p, None if cut else 0.0)
            else:
                self._pending[i] = p
        self.vec.step(self.training_env, raw_obs(model, loc["new_obs"]),
                      raw_terminals(model, infos), np.asarray(dones, dtype=bool))
        return True

    def _on_training_end(self) -> None:
        """The last step's feedback, now that V of the state training stopped in is known."""
        if any(p is not None for p in self._pending):
            _, values = assess(self.model, self.model._last_obs, self.vec.masks())
            for i, p in enumerate(self._pending):
                if p is not None:
                    self._send(p, float(values[i]))
            self._pending = [None] * len(self._pending)

    def _send(self, p: _Pending, v_next: float | None) -> None:
        gamma = float(getattr(self.model, "gamma", 0.99))
        td = None if v_next is None else p.reward + gamma * v_next - p.value
        self.tutor.feedback(p.advice, action=p.action, q_values=p.scores, followed=p.followed,
                            td_advantage=td)
        self.sent += 1
