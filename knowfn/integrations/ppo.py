r"""sb3-contrib's MaskablePPO with a tutor: constrains as its action masks, optional tau.

The constrains need nothing of this module: wrap the env in
:class:`~knowfn.integrations.ConstrainMask` and plain ``MaskablePPO`` reads the tutor's mask
in every state (``action_masks()``), so neither its rollouts nor ``predict(obs,
action_masks=env.action_masks())`` ever take a forbidden action; add
:class:`~knowfn.integrations.TutorFeedback` for the report. :class:`TutoredMaskablePPO`
does both and adds Tutor4RL's tau.

Tau and the log-probability bookkeeping. With probability tau the rollout takes the tutor's
action instead of a sample of the policy, so the rollout's behaviour policy is the mixture
:math:`\mu(a|s) = (1-\tau)\,\pi(a|s) + \tau\,[a = a_{tutor}(s)]` (just :math:`\pi` where the
tutor has no action). :class:`TutoredMaskablePolicy` stores :math:`\log\mu(a|s)` — the true
probability of the action taken — as the rollout's log-probability, so PPO's ratio
:math:`\pi_\theta(a|s)/\mu(a|s)` is the importance weight of data drawn from :math:`\mu`
and its clipping bounds the step, as for any off-policy correction. Storing
:math:`\log\pi(a|s)` instead would start every tutor action at ratio 1 and treat it as the
policy's own sample: a biased update with no bound tied to how unlikely the action was. What
is *not* corrected: the GAE advantages and value targets are estimated along :math:`\mu`'s
trajectories, so they evaluate the mixture, not :math:`\pi` — a bias that vanishes as tau
decays to 0 (the default schedule) and that we accept rather than add a V-trace estimator.
Tau is 0 by default: pass ``tau_start`` to turn the guidance on.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt
import torch as th
from sb3_contrib import MaskablePPO
from sb3_contrib.common.maskable.policies import (
    MaskableActorCriticCnnPolicy,
    MaskableActorCriticPolicy,
    MaskableMultiInputActorCriticPolicy,
)

from knowfn.integrations.feedback import check_feedback_starts
from knowfn.integrations.tau import TauSchedule, after_load, warn_if_spent, with_feedback
from knowfn.integrations.vecadvice import VecAdvice, check_fits
from knowfn.protocol import TutorProtocol


class TutoredMaskablePolicy(MaskableActorCriticPolicy):
    """MaskablePPO's MLP policy whose rollout ``forward`` takes the tutor's action with
    probability tau and returns the behaviour policy's log-probability (module docstring).
    ``knowfn_guide`` (set by :class:`TutoredMaskablePPO`) returns (tau, the tutor's action
    per env, -1 where none); ``last_followed`` says where the last forward took it."""

    knowfn_guide: Callable[[], tuple[float, npt.NDArray[np.int64]]] | None = None
    last_followed: npt.NDArray[np.bool_] | None = None

    def forward(self, obs: th.Tensor, deterministic: bool = False,
                action_masks: np.ndarray | None = None) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        guide = self.knowfn_guide
        tau, tutor_a = guide() if guide is not None else (0.0, None)
        if tau <= 0.0 or tutor_a is None or deterministic or len(tutor_a) != obs.shape[0]:
            self.last_followed = None
            return super().forward(obs, deterministic, action_masks)
        features = self.extract_features(obs)
        if self.share_features_extractor:
            latent_pi, latent_vf = self.mlp_extractor(features)
        else:
            pi_features, vf_features = features
            latent_pi = self.mlp_extractor.forward_actor(pi_features)
            latent_vf = self.mlp_extractor.forward_critic(vf_features)
        values = self.value_net(latent_vf)
        distribution = self._get_action_dist_from_latent(latent_pi)
        if action_masks is not None:
            distribution.apply_masking(action_masks)
        sampled = distribution.get_actions(deterministic=False)
        has = tutor_a >= 0
        if action_masks is not None:  # a third-party tutor's forbidden pick is not taken
            masks = np.asarray(action_masks, dtype=bool).reshape(len(tutor_a), -1)
            has[has] = masks[has.nonzero()[0], tutor_a[has]]
        follow = (np.random.rand(len(tutor_a)) < tau) & has
        target = th.as_tensor(np.where(has, tutor_a, 0), device=sampled.device)
        actions = th.where(th.as_tensor(follow, device=sampled.device), target, sampled)
        p = distribution.log_prob(actions).exp()
        is_tutor = (actions == target) & th.as_tensor(has, device=sampled.device)
        mu = th.where(th.as_tensor(has, device=sampled.device),
                      (1.0 - tau) * p + tau * is_tutor.to(p.dtype), p)
        self.last_followed = follow
        shape = (-1, *(self.action_space.shape or ()))
        return actions.reshape(shape), values, th.log(mu)


class TutoredMaskableCnnPolicy(TutoredMaskablePolicy, MaskableActorCriticCnnPolicy):
    """:class:`TutoredMaskablePolicy` over images (MaskablePPO's ``CnnPolicy``)."""


class TutoredMaskableMultiInputPolicy(TutoredMaskablePolicy,
                                      MaskableMultiInputActorCriticPolicy):
    """:class:`TutoredMaskablePolicy` over Dict observations (``MultiInputPolicy``)."""


class TutoredMaskablePPO(MaskablePPO):
    """``TutoredMaskablePPO(policy, env, tutor=..., tau_start=0.0, tau_end=0.0,
    tau_fraction=0.5, tau_decay_steps=None, feedback_starts=None, **maskable_ppo_kwargs)``.

    ``env`` should be wrapped in :class:`~knowfn.integrations.ConstrainMask` (MaskablePPO
    refuses an env without ``action_masks``). ``"MlpPolicy"``, ``"CnnPolicy"`` and
    ``"MultiInputPolicy"`` are the tutored policies (:class:`TutoredMaskablePolicy` and its
    image and Dict forms); a policy class of one's own must subclass
    :class:`TutoredMaskablePolicy` for tau to act (refused otherwise). ``learn`` adds a
    :class:`~knowfn.integrations.TutorFeedback` in front of the caller's callbacks.
    """

    policy_aliases: ClassVar[dict[str, type[Any]]] = {
        **MaskablePPO.policy_aliases, "MlpPolicy": TutoredMaskablePolicy,
        "CnnPolicy": TutoredMaskableCnnPolicy,
        "MultiInputPolicy": TutoredMaskableMultiInputPolicy}

    def __init__(self, policy: Any, env: Any, *, tutor: TutorProtocol | None = None,
                 tau_start: float = 0.0, tau_end: float = 0.0, tau_fraction: float = 0.5,
                 tau_decay_steps: int | None = None,
                 feedback_starts: int | None = None, **kwargs: Any) -> None:
        self.tutor = tutor
        self.tau_schedule = TauSchedule(tau_start, tau_end, tau_fraction, tau_decay_steps)
        check_feedback_starts(feedback_starts, type(self).__name__)
        self.feedback_starts = feedback_starts
        self.knowfn_vec: VecAdvice | None = None
        super().__init__(policy, env, **kwargs)
        if tutor is not None and self.env is not None:
            check_fits(tutor, self.env, type(self).__name__)
        if self.env is not None and not _has_masks(self.env):
            raise ValueError(f"{type(self).__name__}: the env gives no action_masks(); wrap "
                             f"it in knowfn.integrations.ConstrainMask(env, tutor), whose "
                             f"masks are the tutor's constrains")
        self._check_tau_policy()

    def _check_tau_policy(self) -> None:
        """Tau acts through a :class:`TutoredMaskablePolicy`'s rollout forward: another
        policy with tau > 0 is refused, when built and when loaded (a plain MaskablePPO's
        saved policy under ``load(..., tau_start=0.9)`` would never let the tutor act)."""
        policy = getattr(self, "policy", None)  # (None until set up: SB3's load)
        if (max(self.tau_schedule.start, self.tau_schedule.end) > 0.0 and policy is not None
                and not isinstance(policy, TutoredMaskablePolicy)):
            raise ValueError(f"tau_start={self.tau_schedule.start}, tau_end="
                             f"{self.tau_schedule.end}: the tutor acts through the policy's "
                             f"rollout forward, and {type(policy).__name__} is not a "
                             f"TutoredMaskablePolicy (a model saved by plain MaskablePPO has "
                             f"its policy); use 'MlpPolicy', 'CnnPolicy' or "
                             f"'MultiInputPolicy', subclass TutoredMaskablePolicy, or set "
                             f"tau_start=tau_end=0")

    def _setup_learn(self, total_timesteps: int, callback: Any = None,
                     reset_num_timesteps: bool = True, tb_log_name: str = "run",
                     progress_bar: bool = False) -> Any:
        # SB3 updates the progress only after each rollout, and a second learn() (or a loaded
        # model) starts with the last run's (≈ 0): its whole first rollout would run at
        # tau_end. A new count of timesteps starts the schedule from its beginning.
        if reset_num_timesteps:
            self._current_progress_remaining = 1.0
        return super()._setup_learn(total_timesteps, callback, reset_num_timesteps,
                                    tb_log_name, progress_bar)

    @property
    def tutor_tau(self) -> float:
        """The probability of taking the tutor's action in a rollout step now."""
        return self.tau_schedule(self._current_progress_remaining, self.num_timesteps)

    @property
    def knowfn_followed(self) -> npt.NDArray[np.bool_] | None:
        return getattr(self.policy, "last_followed", None)

    @classmethod
    def load(cls, path: Any, env: Any = None, *args: Any, **kwargs: Any) -> Any:
        """SB3's ``load``, then the ``tau_*`` keywords given here applied to the schedule and
        a tutor given here checked against the env (:func:`knowfn.integrations.tau.after_load`)."""
        model = after_load(super().load(path, env, *args, **kwargs), kwargs)
        model._check_tau_policy()
        return model

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "tutor", "knowfn_vec"]

    def _knowfn_guide(self) -> tuple[float, npt.NDArray[np.int64]]:
        vec = self.knowfn_vec
        if vec is None:
            return 0.0, np.zeros(0, dtype=np.int64)
        return self.tutor_tau, vec.actions()

    def _knowfn_attach(self, vec: VecAdvice) -> None:
        self.knowfn_vec = vec
        if isinstance(self.policy, TutoredMaskablePolicy):
            self.policy.knowfn_guide = self._knowfn_guide

    def learn(  # type: ignore[override]  # MaskablePPO.learn adds use_masking itself
            self, total_timesteps: int, callback: Any = None, log_interval: int = 1,
            tb_log_name: str = "PPO", reset_num_timesteps: bool = True,
            use_masking: bool = True, progress_bar: bool = False) -> Any:
        cb, _ = with_feedback(self, self.tutor, callback, self.feedback_starts)
        warn_if_spent(self, total_timesteps, reset_num_timesteps)
        return super().learn(total_timesteps, callback=cb, log_interval=log_interval,
                             tb_log_name=tb_log_name, reset_num_timesteps=reset_num_timesteps,
                             use_masking=use_masking, progress_bar=progress_bar)


def _has_masks(env: Any) -> bool:
    """Whether a (vectorised) env answers ``action_masks`` (sb3-contrib's own test)."""
    from sb3_contrib.common.maskable.utils import is_masking_supported

    return bool(is_masking_supported(env))
