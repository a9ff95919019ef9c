"""``TutoredDQN``: Stable-Baselines3's DQN with a Tutor4RL tutor (the paper's Listing 2).

Built on SB3's extension points only; its training loop (``collect_rollouts``, ``train``) is
SB3's own:

* ``_sample_action`` — the action rule: with probability tau (:class:`TauSchedule`) the
  tutor's action, else epsilon-greedy *within the constrain mask* (a random allowed action
  with SB3's ``exploration_rate`` — always during the warm-up, as SB3 does — else the argmax
  of Q over the allowed actions). No action it takes is ever forbidden.
* ``replay_buffer_class`` — :class:`MaskedReplayBuffer` stores each transition's next-state
  mask beside it (``next_masks``) and hands the sampled rows' masks to
* the target network alias (``_create_aliases``): SB3's ``train`` computes
  ``q_net_target(next_obs).max(dim=1)``; :class:`_MaskedTarget` sets forbidden actions to
  -inf first, so the TD target's max runs over allowed actions only (as the project's DQN).
* ``learn`` puts a :class:`~knowfn.integrations.TutorFeedback` in front of the caller's
  callbacks: it keeps the current advice per env and feeds the tutor Q-values.

The env should be wrapped in :class:`~knowfn.integrations.TutorAdvice` or
:class:`~knowfn.integrations.ConstrainMask` (one advise per state, masks in ``info``);
without one this process's tutor advises each state itself.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np
import numpy.typing as npt
import torch as th
from gymnasium import spaces
from stable_baselines3 import DQN
from stable_baselines3.common.buffers import ReplayBuffer

from knowfn.integrations.feedback import check_feedback_starts
from knowfn.integrations.tau import TauSchedule, after_load, warn_if_spent, with_feedback
from knowfn.integrations.vecadvice import VecAdvice, check_fits
from knowfn.integrations.wrappers import KEY
from knowfn.protocol import TutorProtocol


class MaskedReplayBuffer(ReplayBuffer):
    """SB3's ReplayBuffer plus ``next_masks[pos, env]``: the constrain mask of each stored
    transition's next state (True = allowed). The masks come from ``incoming_masks`` (set by
    :class:`TutoredDQN` before each ``add``) or else the step's ``info[KEY]``; a terminated
    transition's is all-allowed (nothing bootstraps from it)."""

    def __init__(self, buffer_size: int, observation_space: spaces.Space[Any],
                 action_space: spaces.Space[Any], *args: Any, **kwargs: Any) -> None:
        super().__init__(buffer_size, observation_space, action_space, *args, **kwargs)
        if not isinstance(action_space, spaces.Discrete):
            raise ValueError(f"MaskedReplayBuffer needs a Discrete action space, got "
                             f"{action_space}")
        self.n_actions = int(action_space.n)
        self.next_masks = np.ones((self.buffer_size, self.n_envs, self.n_actions), dtype=bool)
        self.incoming_masks: npt.NDArray[np.bool_] | None = None
        self._sampled: th.Tensor | None = None

    def add(self, obs: Any, next_obs: Any, action: Any, reward: Any, done: Any,
            infos: list[dict[str, Any]]) -> None:
        masks = self.incoming_masks
        if masks is None:
            masks = np.ones((self.n_envs, self.n_actions), dtype=bool)
            for i, info in enumerate(infos):
                entry = info.get(KEY)
                if entry is not None:
                    masks[i] = entry["mask"]
        self.next_masks[self.pos] = masks
        self.incoming_masks = None
        super().add(obs, next_obs, action, reward, done, infos)

    def _get_samples(self, batch_inds: npt.NDArray[np.int64], env: Any = None) -> Any:
        # SB3 draws the env of each row inside _get_samples: redraw the same indices from
        # the same RNG state, so the masks match the rows and the RNG ends where SB3 left it.
        before = np.random.get_state()
        samples = super()._get_samples(batch_inds, env)
        after = np.random.get_state()
        np.random.set_state(before)
        env_indices = np.random.randint(0, high=self.n_envs, size=(len(batch_inds),))
        np.random.set_state(after)
        self._sampled = th.as_tensor(self.next_masks[batch_inds, env_indices], device=self.device)
        return samples

    def take_next_masks(self, rows: int) -> th.Tensor:
        """The masks of the last sampled batch's next states, once."""
        masks, self._sampled = self._sampled, None
        if masks is None or masks.shape[0] != rows:
            raise RuntimeError(f"the target network was asked for {rows} rows but the replay "
                               f"buffer's last sample has "
                               f"{None if masks is None else masks.shape[0]} masks: "
                               f"TutoredDQN's masked target expects SB3's DQN.train (one "
                               f"sample, then one target forward)")
        return masks


class _MaskedTarget(th.nn.Module):
    """The target Q-network with forbidden next actions at -inf (see the module docstring)."""

    def __init__(self, net: th.nn.Module, buffer: Callable[[], MaskedReplayBuffer]) -> None:
        super().__init__()
        self.net = net
        self.buffer = buffer
        """The model's replay buffer *now* (``load_replay_buffer`` replaces the object)."""

    def forward(self, obs: th.Tensor) -> th.Tensor:
        q: th.Tensor = self.net(obs)
        masks = self.buffer().take_next_masks(q.shape[0])
        masks = masks | ~masks.any(dim=1, keepdim=True)  # never all-forbidden
        return q.masked_fill(~masks, -th.inf)


def masked_greedy(q: npt.NDArray[np.float32], masks: npt.NDArray[np.bool_]
                  ) -> npt.NDArray[np.int64]:
    """Row-wise argmax of ``q`` over the allowed actions."""
    return np.where(masks, q, -np.inf).argmax(axis=1).astype(np.int64)


def random_allowed(masks: npt.NDArray[np.bool_]) -> npt.NDArray[np.int64]:
    """A uniformly random allowed action per row (SB3's seeded ``np.random``)."""
    return np.array([np.random.choice(np.flatnonzero(m)) for m in masks], dtype=np.int64)


class TutoredDQN(DQN):
    """``TutoredDQN(policy, env, tutor=..., tau_start=1.0, tau_end=0.0, tau_fraction=0.5,
    tau_decay_steps=None, feedback_starts=None, mask_target=True, **dqn_kwargs)``
    (see the module docstring).

    ``knowfn_followed`` holds, per env, whether the last action was the tutor's (the tau
    draw). ``predict(..., action_masks=...)`` plays greedily within a mask (evaluation under
    the constrains). ``load(path, env=..., tutor=...)`` restores one (the tutor is not saved).
    """

    _knowfn_excluded: ClassVar[tuple[str, ...]] = ("tutor", "knowfn_vec", "knowfn_followed",
                                                   "knowfn_q")

    def __init__(self, policy: Any, env: Any, *, tutor: TutorProtocol | None = None,
                 tau_start: float = 1.0, tau_end: float = 0.0, tau_fraction: float = 0.5,
                 tau_decay_steps: int | None = None,
                 feedback_starts: int | None = None, mask_target: bool = True,
                 **kwargs: Any) -> None:
        self.tutor = tutor
        self.tau_schedule = TauSchedule(tau_start, tau_end, tau_fraction, tau_decay_steps)
        check_feedback_starts(feedback_starts, type(self).__name__)
        self.feedback_starts = feedback_starts
        self.mask_target = mask_target
        self.knowfn_vec: VecAdvice | None = None
        self.knowfn_followed: npt.NDArray[np.bool_] | None = None
        self.knowfn_q: tuple[Any, npt.NDArray[np.float32]] | None = None
        if int(kwargs.get("n_steps", 1)) > 1 and "replay_buffer_class" not in kwargs:
            # SB3 would warn and train on 1-step returns (its n-step buffer is not the masked
            # one), while a plain DQN with the same keywords uses n steps: an unfair pair
            raise ValueError(f"n_steps={kwargs['n_steps']}: TutoredDQN's masked replay buffer "
                             f"has no n-step returns; train with n_steps=1, or use knowfn's "
                             f"DQN (--algo dqn, --set n_step=...), whose replay has them")
        space = getattr(env, "observation_space", None)
        if isinstance(space, spaces.Dict) and "replay_buffer_class" not in kwargs:
            raise ValueError("TutoredDQN: Dict observations are not supported yet (its masked "
                             "replay buffer is SB3's flat ReplayBuffer); flatten them "
                             "(gymnasium.wrappers.FlattenObservation), or use "
                             "TutoredMaskablePPO with 'MultiInputPolicy'")
        kwargs.setdefault("replay_buffer_class", MaskedReplayBuffer)
        super().__init__(policy, env, **kwargs)
        if tutor is not None and self.env is not None:
            check_fits(tutor, self.env, type(self).__name__)

    @property
    def tutor_tau(self) -> float:
        """The probability of taking the tutor's action now (SB3's own ``tau`` is the
        target network's Polyak coefficient)."""
        return self.tau_schedule(self._current_progress_remaining, self.num_timesteps)

    def _create_aliases(self) -> None:
        super()._create_aliases()
        if getattr(self, "mask_target", True):
            if not isinstance(self.replay_buffer, MaskedReplayBuffer):
                raise TypeError(f"TutoredDQN's masked TD target needs replay_buffer_class="
                                f"MaskedReplayBuffer (or a subclass), got "
                                f"{type(self.replay_buffer).__name__}; or pass "
                                f"mask_target=False")
            # SB3 annotates the alias as a QNetwork; train() only calls it (and reads its
            # parameters, which the wrapper shares)
            masked = _MaskedTarget(self.policy.q_net_target, self._masked_buffer)
            self.q_net_target = masked  # type: ignore[assignment]

    def _masked_buffer(self) -> MaskedReplayBuffer:
        """The replay buffer the masked target reads, looked up at every target forward: SB3's
        ``load_replay_buffer`` (resuming a run) puts a new object in its place."""
        buffer = self.replay_buffer
        if not isinstance(buffer, MaskedReplayBuffer):
            raise TypeError(f"TutoredDQN's masked TD target needs a MaskedReplayBuffer, and "
                            f"the model's replay buffer is a {type(buffer).__name__} (one "
                            f"saved by a plain DQN has no next-state masks); load one saved "
                            f"by a TutoredDQN, or pass mask_target=False")
        return buffer

    def load_replay_buffer(self, path: Any, truncate_last_traj: bool = True) -> None:
        """SB3's ``load_replay_buffer``, refusing one without next-state masks up front."""
        super().load_replay_buffer(path, truncate_last_traj)
        if getattr(self, "mask_target", True):
            self._masked_buffer()

    @classmethod
    def load(cls, path: Any, env: Any = None, *args: Any, **kwargs: Any) -> Any:
        """SB3's ``load``, then the ``tau_*`` keywords given here applied to the schedule and
        a tutor given here checked against the env (:func:`knowfn.integrations.tau.after_load`)."""
        return after_load(super().load(path, env, *args, **kwargs), kwargs)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), *self._knowfn_excluded]

    def _knowfn_attach(self, vec: VecAdvice) -> None:
        self.knowfn_vec = vec

    def learn(self, total_timesteps: int, callback: Any = None, log_interval: int = 4,
              tb_log_name: str = "DQN", reset_num_timesteps: bool = True,
              progress_bar: bool = False) -> Any:
        cb, _ = with_feedback(self, self.tutor, callback, self.feedback_starts)
        warn_if_spent(self, total_timesteps, reset_num_timesteps)
        return super().learn(total_timesteps, callback=cb, log_interval=log_interval,
                             tb_log_name=tb_log_name, reset_num_timesteps=reset_num_timesteps,
                             progress_bar=progress_bar)

    def _q(self, obs: Any) -> npt.NDArray[np.float32]:
        with th.no_grad():
            obs_t, _ = self.policy.obs_to_tensor(obs)
            return self.q_net(obs_t).cpu().numpy()

    def _sample_action(self, learning_starts: int, action_noise: Any = None,
                       n_envs: int = 1) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
        vec = self.knowfn_vec
        if vec is None or len(vec.current) != n_envs:
            return super()._sample_action(learning_starts, action_noise, n_envs)
        masks, tutor_a = vec.masks(), vec.actions()
        ok = tutor_a >= 0
        ok[ok] = masks[ok.nonzero()[0], tutor_a[ok]]  # a third-party tutor's forbidden pick
        followed = (np.random.rand(n_envs) < self.tutor_tau) & ok
        eps = 1.0 if self.num_timesteps < learning_starts else self.exploration_rate
        explore = (np.random.rand(n_envs) < eps) & ~followed
        actions = tutor_a.copy()
        if explore.any():
            actions[explore] = random_allowed(masks[explore])
        greedy = ~followed & ~explore
        self.knowfn_q = None
        if greedy.any():
            q = self._q(self._last_obs)
            self.knowfn_q = (self._last_obs, q)  # TutorFeedback reuses Q(s_t)
            actions[greedy] = masked_greedy(q[greedy], masks[greedy])
        self.knowfn_followed = followed
        return actions, actions

    def _store_transition(self, replay_buffer: Any, buffer_action: Any, new_obs: Any,
                          reward: Any, dones: Any, infos: Any) -> None:
        if self.knowfn_vec is not None and isinstance(replay_buffer, MaskedReplayBuffer):
            replay_buffer.incoming_masks = self.knowfn_vec.next_masks
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = False, action_masks: Any = None) -> tuple[Any, Any]:
        """SB3's ``predict``; with ``action_masks`` (n_actions or (n, n_actions), True =
        allowed) the greedy and the random actions stay within the mask."""
        if action_masks is None:
            if self.tutor is not None and not getattr(self, "_warned_unmasked", False):
                self._warned_unmasked = True
                warnings.warn(
                    "TutoredDQN.predict() without action_masks ignores the tutor's constrains, "
                    "and the Q-values of the actions they forbid were never trained (the agent "
                    "never took them): pass action_masks=env.action_masks() (the ConstrainMask "
                    "wrapper's), or evaluate with sb3_contrib.common.maskable.evaluation."
                    "evaluate_policy, which passes them (warned once)", UserWarning,
                    stacklevel=2)
            return super().predict(observation, state, episode_start, deterministic)
        obs_t, vectorized = self.policy.obs_to_tensor(observation)
        with th.no_grad():
            q = self.q_net(obs_t).cpu().numpy()
        masks = np.asarray(action_masks, dtype=bool)
        if masks.size != q.size:
            raise ValueError(f"predict(action_masks=...): expected {q.shape[1]} entries per "
                             f"observation (one per action, True = allowed), got shape "
                             f"{masks.shape} for {q.shape[0]} observation(s)")
        masks = masks.reshape(q.shape)
        masks = masks | ~masks.any(axis=1, keepdims=True)  # all forbidden: read as all allowed
        actions = masked_greedy(q, masks)
        if not deterministic:
            explore = np.random.rand(len(actions)) < self.exploration_rate
            if explore.any():
                actions[explore] = random_allowed(masks[explore])
        return (actions if vectorized else actions[0]), state
