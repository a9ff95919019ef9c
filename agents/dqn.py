"""A DQN (Mnih et al. 2015) that learns with a tutor (Tutor4RL, Listing 2).

Read :meth:`DQN.learn` top to bottom: it is the whole algorithm. Per env step:

1. Q-values of the current state (when the agent will use them: after the warm-up, or for a
   greedy action, or because a schedule reads them).
2. The tutor's advice for the current state (every step while a tutor is present, by default:
   ``DQNConfig.advise``), then tau and epsilon from their schedules.
3. With probability tau take the tutor's action (when it has one); else epsilon-greedy on Q.
   The constrain mask restricts the random and the greedy action alike.
4. Step the env, store the transition with the NEXT state's mask (the TD target's max uses it).
5. Feedback to the tutor about step t, once V(s') is known (see :meth:`DQN._feedback`).
6. Every ``train_freq`` steps after the warm-up one gradient update (:meth:`DQN._gradient_step`,
   the single place a faster implementation needs to change); every ``target_update_interval``
   steps a target copy. With ``overlap_update`` (default for CNNs) the update runs in a
   forked child process (:mod:`agents.overlap`) while the loop takes the next ``train_freq``
   steps, acting with a copy of the weights from before that update
   (:meth:`DQN._launch_update`).
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import math
import time
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import torch
import torch.nn.functional as F  # noqa: N812
from torch import nn

from agents import overlap, speed
from agents.config import DQNConfig
from agents.errors import AgentError, CheckpointError, EnvError, NonFiniteError
from agents.margin import coefficient as margin_coefficient
from agents.margin import stored_weight
from agents.margin import term as margin_term
from agents.networks import QNetworkFactory, default_q_network
from agents.optim import AdamStep
from agents.replay import Batch, ReplayBuffer, make_replay
from agents.schedules import AgentState, Schedule
from agents.schedules import make as make_schedule
from knowfn.protocol import Advice, StatefulTutor, TutorProtocol

STATE_FORMAT = 1


@dataclass(slots=True)
class LearnResult:
    """Episodes finished during one ``learn()`` call."""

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


@dataclass(slots=True)
class _Pending:
    """Feedback for the previous step, sent once V(s') is known."""

    advice: Advice
    action: int
    q: npt.NDArray[np.float32]
    followed: bool
    reward: float


EpisodeHook = Callable[["DQN", int, float, int, float], None]
"""``(agent, episode_index, return, length, tutor_share)`` after each episode."""
LogHook = Callable[["DQN", dict[str, float]], None]
"""``(agent, metrics)`` every ``config.log_interval`` steps."""


class DQN:
    """``DQN(env, config=None, tutor=None, q_network=None)``; see the module docstring.

    ``tau_schedule`` / ``epsilon_schedule`` override the config's schedule kinds with
    :class:`agents.schedules.Schedule` objects (adaptive ones included); ``replay`` overrides
    the buffer the observation space picks.
    """

    def __init__(self, env: Any, config: DQNConfig | None = None,
                 tutor: TutorProtocol | None = None,
                 q_network: QNetworkFactory | None = None, *,
                 tau_schedule: Schedule | None = None,
                 epsilon_schedule: Schedule | None = None,
                 replay: ReplayBuffer | None = None) -> None:
        self.env = env
        self.config = cfg = config or DQNConfig()
        self.tutor = tutor
        space = getattr(env, "action_space", None)
        if space is None or not hasattr(space, "n"):
            raise EnvError(f"DQN needs a discrete action space (gymnasium.spaces.Discrete), got "
                           f"{space!r}; discretise the actions or use another algorithm")
        self.n_actions = int(space.n)
        if tutor is not None and len(tutor.actions) != self.n_actions:
            raise EnvError(f"the tutor knows {len(tutor.actions)} actions "
                           f"{list(tutor.actions)}, the env has {self.n_actions}; write the "
                           f"rules' actions in the env's order (knowfn.envs.action_names(env))")
        self.obs_space = env.observation_space
        obs_shape = tuple(self.obs_space.shape or ())
        obs_dtype = np.dtype(self.obs_space.dtype or np.float32)
        if obs_dtype == np.float64:
            obs_dtype = np.dtype(np.float32)

        torch.manual_seed(cfg.seed)
        act_seq, replay_seq = np.random.SeedSequence(cfg.seed).spawn(2)
        self.rng = np.random.default_rng(act_seq)  # tau/epsilon draws and random actions
        self.replay_rng = np.random.default_rng(replay_seq)  # minibatch sampling
        if q_network is None:
            self.q_net = default_q_network(self.obs_space, self.n_actions, dueling=cfg.dueling,
                                           mlp_hidden=cfg.mlp_hidden)
        else:
            self.q_net = q_network(self.obs_space, self.n_actions)
        self._check_network(obs_shape, obs_dtype)
        # speed settings, each detected or measured on this machine (agents.speed)
        has_conv = any(isinstance(m, nn.Conv2d) for m in self.q_net.modules())
        self.speed = speed.SpeedPlan()
        self.bf16 = self._choose_precision(has_conv, obs_shape, obs_dtype)
        if self._choose_channels_last(has_conv, obs_shape, obs_dtype):
            self.q_net.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
        self.target_net = copy.deepcopy(self.q_net)
        self.target_net.requires_grad_(False)
        # The overlapped schedule (overlap_update): the loop acts with the weights from before
        # the update in flight, whether that update runs in the forked update process or, on
        # a machine without a free core for it, in-process (the same numbers either way).
        # Acting then reads a copy of the online weights, refreshed between updates.
        self.overlap = cfg.overlap_update == "on" or (cfg.overlap_update == "auto"
                                                      and has_conv)
        self._act_net = copy.deepcopy(self.target_net) if self.overlap else self.q_net
        self._worker: overlap.UpdateProcess | None = None
        self._inflight = False
        self._lagged_result: tuple[float, float] | None = None
        self._fork_refused = False
        self._watch = speed.StarvationWatch()
        self._target_bf16 = self._bf16_shadow(obs_shape, obs_dtype) if self.bf16 else None
        self._params = list(self.q_net.parameters())
        self.optimizer = torch.optim.Adam(self._params, lr=cfg.lr, eps=cfg.adam_eps,
                                          fused=cfg.fused_adam or None)
        self._adam_step = AdamStep(self.optimizer)

        self.masks_on = tutor is not None and cfg.use_masks
        self.replay = replay or make_replay(self.obs_space, self.n_actions, cfg.buffer_size,
                                            store_masks=self.masks_on)
        self.tau_schedule = tau_schedule or make_schedule(
            cfg.tau_schedule, cfg.tau_start, cfg.tau_end, cfg.tau_decay_steps)
        self.epsilon_schedule = epsilon_schedule or make_schedule(
            cfg.epsilon_schedule, cfg.epsilon_start, cfg.epsilon_end, cfg.epsilon_decay_steps)
        self.state = AgentState(total_steps=cfg.total_steps,
                                learning_starts=cfg.learning_starts, seed=cfg.seed)
        self._needs_q = (self.tau_schedule.needs_q_values
                         or self.epsilon_schedule.needs_q_values)

        # counters and history (all checkpointed)
        self.step = 0
        self.empty_masks = 0  # masks from a third-party tutor that forbade everything
        self.resets = 0
        self.updates = 0
        self.history = LearnResult()
        # the episode in progress (not checkpointed: checkpoints are taken between episodes)
        self._obs: Any = None
        self._info: dict[str, Any] = {}
        self._advice: Advice | None = None
        self._ep_return = 0.0
        self._ep_len = 0
        self._ep_tutor = 0
        self._lives: int | None = None
        self._new_episode = True
        self._pending: _Pending | None = None
        # preallocated input for single-state forwards and running metrics
        self._obs_np = np.zeros((1, *obs_shape), obs_dtype)
        self._obs_t = torch.from_numpy(self._obs_np)
        self.last_tau = cfg.tau_start
        self.last_epsilon = cfg.epsilon_start
        self._metrics = {"loss": 0.0, "q": 0.0, "n": 0, "tutor": 0, "steps": 0}

    # ------------------------------------------------------------------------- the loop
    def learn(self, steps: int | None = None, *, on_episode: EpisodeHook | None = None,
              on_log: LogHook | None = None, progress: bool = False,
              log: Callable[[str], None] | None = None) -> LearnResult:
        """Run ``steps`` env steps (default: what is left of ``config.total_steps``).

        Continues the episode in progress from a previous call. Returns the episodes that
        finished during this call; ``agent.history`` holds all of them. ``log`` receives one
        line at the start: the speed settings chosen for this machine and why
        (:attr:`speed`, :mod:`agents.speed`).
        """
        cfg, tutor, st = self.config, self.tutor, self.state
        if steps is None:
            steps = cfg.total_steps - self.step if self.step < cfg.total_steps else 0
        result = LearnResult()
        threads_before = torch.get_num_threads()
        if steps > 0:
            self._plan_updates()
            if log is not None:
                log(self.speed.describe())
        if self.speed.loop_threads != threads_before:
            torch.set_num_threads(self.speed.loop_threads)
        bar = _progress_bar(steps) if progress else None
        started = last_log = time.perf_counter()
        end = self.step + steps
        completed = False
        flushing = cfg.flush_denormal and not flush_denormal_is_on()
        if flushing:
            torch.set_flush_denormal(True)
        try:
            while self.step < end:
                if self._obs is None:
                    self._reset()
                obs, t = self._obs, self.step
                st.step = t
                learning = t >= cfg.learning_starts

                # 1. Q-values of the current state, when they will be used
                q = self._q_values(obs, self._act_net) if (
                    learning and tutor is not None) or self._needs_q else None
                if q is not None and self._pending is not None:
                    self._feedback(self._pending, v_next=self._value(q, self._advice))
                st.q_values = q if learning else None

                # 2. the tutor's advice (already fetched for this state), tau and epsilon
                advice = self._advice
                st.mask = advice.mask if advice is not None else None
                st.tutor_action = advice.action if advice is not None else None
                tau = self.last_tau = self.tau_schedule(st) if tutor is not None else 0.0
                eps = self.last_epsilon = self.epsilon_schedule(st)
                mask = advice.mask if (advice is not None and self.masks_on) else None

                # 3. Listing 2: tutor with probability tau, else epsilon-greedy on Q (masked)
                followed = False
                if advice is not None and advice.action is not None and self.rng.random() < tau:
                    action, followed = int(advice.action), True
                elif self.rng.random() < eps:
                    allowed = np.flatnonzero(mask) if mask is not None else None
                    action = int(self.rng.choice(allowed)) if allowed is not None and \
                        len(allowed) else int(self.rng.integers(self.n_actions))
                else:
                    if q is None:
                        q = self._q_values(obs, self._act_net)
                    action = _masked_argmax(q, mask)

                # 4. env step; advice for the next state; store the transition
                next_obs, reward, terminated, truncated, info = self.env.step(action)
                reward = float(reward)
                life_lost = False
                if cfg.terminal_on_life_loss and "lives" in info:
                    lives = int(info["lives"])
                    life_lost = self._lives is not None and lives < self._lives
                    self._lives = lives
                done = bool(terminated) or life_lost
                r_learn = max(-1.0, min(1.0, reward)) if cfg.clip_rewards else reward
                episode_over = bool(terminated) or bool(truncated)
                next_advice = None
                # (after a truncation too, when masks are on: the target bootstraps from it)
                if tutor is not None and (cfg.advise == "always" or tau > 0.0) and (
                        not episode_over or (not terminated and self.masks_on)):
                    next_advice = self._advise(next_obs, info)
                next_mask = next_advice.mask if (next_advice is not None and self.masks_on) \
                    else None
                self.replay.add(obs, action, r_learn, next_obs, done, next_mask,
                                self._new_episode, followed, stored_weight(advice, action)
                                if followed and cfg.margin_loss > 0.0 else 0.0)
                self._new_episode = False

                # 5. feedback about this step: now if V(s') is known (terminal), else next step
                if advice is not None and tutor is not None:
                    if q is None or not learning:
                        tutor.feedback(advice, action=action, q_values=None, followed=followed)
                    else:
                        pending = _Pending(advice, action, q, followed, r_learn)
                        if done:
                            self._feedback(pending, v_next=0.0)
                        elif episode_over:  # truncated: one extra forward for V(s')
                            self._feedback(pending, v_next=self._value(
                                self._q_values(next_obs, self._act_net), next_advice))
                        else:
                            self._pending = pending

                # 6. learn (overlapped: started here, finished when the next one starts)
                if learning and t % cfg.train_freq == 0 and len(self.replay) >= cfg.batch_size:
                    if self.overlap:
                        self._launch_update(t)
                    else:
                        self._update(t)
                if learning and t % cfg.target_update_interval == 0:
                    self._finish_update()
                    self._sync_target()

                self.step += 1
                self._ep_return += reward
                self._ep_len += 1
                self._ep_tutor += followed
                self._metrics["tutor"] += followed
                self._metrics["steps"] += 1
                if episode_over:
                    share = self._end_episode(result)
                    if bar is not None:
                        bar.set_postfix_str(self._postfix(started, end - steps), refresh=False)
                    if on_episode is not None:
                        on_episode(self, st.episode - 1, result.episode_returns[-1],
                                   result.episode_lengths[-1], share)
                else:
                    self._obs, self._info, self._advice = next_obs, info, next_advice
                if bar is not None:
                    bar.update(1)
                if on_log is not None and self.step % cfg.log_interval == 0:
                    now = time.perf_counter()
                    on_log(self, self.pop_metrics(now - last_log))
                    last_log = now
            completed = True
        finally:
            # the update in flight finishes inside this call (its error, if any, is raised
            # here unless another one is already on its way out)
            try:
                self._finish_update(raise_errors=completed)
                try:  # after Ctrl-C too: the agent stays consistent for the next learn()
                    self._pull_optimizer()
                except AgentError:
                    if completed:
                        raise
            finally:
                self._stop_worker()
                if flushing:
                    torch.set_flush_denormal(False)
                if torch.get_num_threads() != threads_before:
                    torch.set_num_threads(threads_before)
                if bar is not None:
                    bar.close()
            result.steps = steps - (end - self.step)
            result.seconds = time.perf_counter() - started
        return result

    def _reset(self) -> None:
        seed = int(np.random.SeedSequence([self.config.seed, self.resets]).generate_state(1)[0])
        self.resets += 1
        self._obs, info = self.env.reset(seed=seed)
        self._info = dict(info)
        self._lives = int(info["lives"]) if "lives" in info else None
        self._ep_return, self._ep_len, self._ep_tutor = 0.0, 0, 0
        self._new_episode = True
        self._pending = None
        advising = self.tutor is not None and (self.config.advise == "always"
                                               or self.last_tau > 0.0)
        self._advice = self._advise(self._obs, self._info) \
            if advising and self.tutor is not None else None

    def _end_episode(self, result: LearnResult) -> float:
        share = self._ep_tutor / max(1, self._ep_len)
        for r in (result, self.history):
            r.episode_returns.append(self._ep_return)
            r.episode_ends.append(self.step)
            r.tutor_share.append(share)
            r.episode_lengths.append(self._ep_len)
        self.state.episode += 1
        self.state.recent_returns.append(self._ep_return)
        self.state.recent_tutor_share.append(share)
        self._obs, self._advice, self._pending = None, None, None
        return share

    # ------------------------------------------------------------------------- pieces
    def _q_values(self, obs: Any, net: nn.Module | None = None) -> npt.NDArray[np.float32]:
        np.copyto(self._obs_np[0], obs, casting="unsafe")
        with torch.inference_mode():
            q = (self.q_net if net is None else net)(self._obs_t)[0].numpy()
        if not np.isfinite(q).all():
            raise NonFiniteError(
                f"non-finite Q-values {q.tolist()} at step {self.step}: the network diverged "
                f"(or the observation holds NaN/inf). Likely fix: lower lr (now "
                f"{self.config.lr:g}), set clip_rewards or max_grad_norm", step=self.step,
                cause="q_values")
        return q

    def _advise(self, obs: Any, info: Mapping[str, Any], *, record: bool = True) -> Advice:
        """The tutor's advice, with the one guarantee the loop relies on: a mask that allows
        some action. ``knowfn.Tutor`` never returns an empty one; another TutorProtocol might,
        and then every constrain would be off in that state without a word, so it is counted
        (``empty_masks``), warned about once, and read as "all allowed"."""
        assert self.tutor is not None
        advice = self.tutor.advise(obs, info) if record else \
            self.tutor.advise(obs, info, record=False)
        if advice.mask.any():
            return advice
        self.empty_masks += 1
        if self.empty_masks == 1:
            warnings.warn(f"the tutor ({type(self.tutor).__name__}) returned a mask that "
                          f"forbids every action at step {self.step}; that state is treated "
                          f"as all-allowed (counted in agent.empty_masks, warned once). A "
                          f"tutor should never forbid everything: knowfn.Tutor resolves "
                          f"conflicting constrains in listed order", RuntimeWarning,
                          stacklevel=3)
        return dataclasses.replace(advice, mask=np.ones_like(advice.mask))

    def _value(self, q: npt.NDArray[np.float32], advice: Advice | None) -> float:
        """V(s) = max over allowed actions of Q(s, ·)."""
        if advice is not None and self.masks_on:
            return float(q[advice.mask].max()) if advice.mask.any() else float(q.max())
        return float(q.max())

    def _feedback(self, p: _Pending, *, v_next: float) -> None:
        """Tell the tutor about a past step: raw Q(s, ·) (all actions), the action taken,
        whether it was the tutor's (the tau draw chose it), and the one-step advantage
        estimate ``r + γ·V(s') − V(s)`` of that action with masked maxima."""
        assert self.tutor is not None
        adv = p.reward + self.config.gamma * v_next - self._value(p.q, p.advice)
        self.tutor.feedback(p.advice, action=p.action, q_values=p.q, followed=p.followed,
                            td_advantage=adv)
        self._pending = None

    def _update(self, step: int) -> None:
        """One gradient step on a replay minibatch, now (the sequential loop)."""
        self._finish_update()
        batch = self.replay.sample(self.config.batch_size, self.replay_rng)
        self._account(self._in_process_step(step, batch, margin_coefficient(self)))

    def _in_process_step(self, step: int, batch: Batch, coef: float) -> tuple[float, float]:
        """:meth:`_gradient_step` here, with the planned update thread count."""
        threads = self.speed.update_threads
        before = torch.get_num_threads()
        if threads == before:
            return self._gradient_step(step, batch, coef)
        torch.set_num_threads(threads)
        try:
            return self._gradient_step(step, batch, coef)
        finally:
            torch.set_num_threads(before)

    def _launch_update(self, step: int) -> None:
        """Overlapped update: sample the next minibatch here (the RNG and the replay are only
        touched by this process), finish the update in flight (acting switches to the weights
        it produced) and start the new one — in the update process (:mod:`agents.overlap`)
        when the plan forks, else in-process right away, with acting kept on the weights from
        before it until it is "finished" at the same point. The loop's next ``train_freq``
        steps act with weights one update older than the sequential loop's; target copies,
        checkpoints and the end of ``learn()`` finish the update early. Every such point is
        fixed, so a seeded run is reproducible exactly, whichever way its updates ran (the
        plan may switch between them, even mid-run), and it resumes exactly (the acting
        copy is checkpointed)."""
        if self.speed.update == "forked" and self._worker is None and not self._start_worker():
            self._in_process_fallback("the update process cannot start")
        batch = self.replay.sample(self.config.batch_size, self.replay_rng)
        coef = margin_coefficient(self)
        if self._worker is not None:
            # into the buffers the update in flight is not reading; the target net's forward
            # runs here, while the update process is busy with the previous update
            self._worker.stage(batch, self._next_target(batch))
        self._finish_update()  # (which may hand the updates over to this process)
        if self._worker is not None:
            self._worker.submit(step, coef)
        else:
            self._lagged_result = self._in_process_step(step, batch, coef)
        self._inflight = True

    def _start_worker(self) -> bool:
        """Fork the update process; where that is impossible (a daemonic multiprocessing
        worker may not have children, a sandbox may forbid fork) warn once and update
        in-process from now on (the same numbers: see :meth:`_launch_update`)."""
        like = self.replay.sample(self.config.batch_size, np.random.default_rng(0))
        try:
            self._worker = overlap.UpdateProcess(self, like, self._next_target(like), 1)
        except (AssertionError, OSError) as exc:
            warnings.warn(f"overlap_update: cannot start the update process ({exc}); "
                          f"updating in-process instead (set overlap_update='off' to "
                          f"silence this)", RuntimeWarning, stacklevel=3)
            self._fork_refused = True
            return False
        self._watch = speed.StarvationWatch()
        return True

    def _in_process_fallback(self, why: str) -> None:
        """Run the overlapped schedule's updates in-process from now on (same numbers)."""
        self._finish_update()
        self._pull_optimizer()
        self._stop_worker()
        self.speed.update, self.speed.update_why = "in-process", why
        self.speed.update_threads = self.config.update_threads or 1

    def _finish_update(self, *, raise_errors: bool = True) -> None:
        """Wait for the overlapped update in flight, if any, and count it."""
        if not self._inflight:
            return
        self._inflight = False
        if self._worker is None:  # it ran in-process: acting catches up with the online net
            assert self._lagged_result is not None
            self._account(self._lagged_result)
            self._lagged_result = None
            with torch.no_grad():
                torch._foreach_copy_(list(self._act_net.state_dict().values()),
                                     list(self.q_net.state_dict().values()))
            return
        try:
            self._account(self._worker.result())
        except BaseException:
            if raise_errors:
                raise
        self._act_net = self._worker.acting  # the weights that update produced
        starved = self._watch.add(*self._worker.last_times)
        if starved and self.config.overlap_update == "auto":
            ratio = self._watch.ratios[-1]
            self._in_process_fallback(f"the update process got {ratio:.0%} of a core: "
                                      f"another process holds it")
            warnings.warn(f"overlap_update: {self.speed.update_why}; updating in-process "
                          f"from step {self.step} on (same results)", RuntimeWarning,
                          stacklevel=3)

    def _plan_updates(self) -> None:
        """Decide, at each ``learn()`` start, where the updates run and with how many threads
        (agents.speed; :attr:`speed` says what was chosen and why)."""
        cfg, plan = self.config, self.speed
        torch_threads = torch.get_num_threads()
        if not self.overlap:
            plan.update, plan.update_why = "in-process", (
                "overlap_update=off" if cfg.overlap_update == "off"
                else "no convolutions: an MLP update costs less than the hand-off")
            if cfg.update_threads:
                plan.update_threads = cfg.update_threads
            elif self._is_small_net() or torch_threads == 1:
                plan.update_threads = 1  # small networks: the fastest, and immune to contention
            else:  # never more threads than free cores: that collapses 3-10x
                free = speed.free_cores_cached()
                plan.update_threads = max(1, min(torch_threads, int(free + 0.25)))
            plan.loop_threads = 1 if self._is_small_net() else plan.update_threads
            return
        for m in (self.q_net, self.target_net, self._target_bf16, self._act_net):
            if m is not None:  # page-aligned, as in the update process: the same float results
                overlap.share(m)
        plan.loop_threads = 1
        plan.update_threads = 1
        if not overlap.available() or self._fork_refused:
            plan.update, plan.update_why = "in-process", "this platform cannot fork"
        elif cfg.update_threads > 1:
            plan.update, plan.update_why = "in-process", (
                f"update_threads={cfg.update_threads}: a forked update process runs one "
                f"thread (OpenMP deadlocks in a child forked after its pool started)")
            plan.update_threads = cfg.update_threads
        elif cfg.overlap_update == "on":
            plan.update, plan.update_why = "forked", "overlap_update=on"
        else:
            free = speed.free_cores_cached()
            if free >= speed.CORES_FOR_OVERLAP:
                plan.update, plan.update_why = "forked", f"{free:.1f} free cores"
            else:
                plan.update, plan.update_why = "in-process", (
                    f"{free:.1f} free cores: the update process needs a core of its own")

    def _is_small_net(self) -> bool:
        return not any(isinstance(m, nn.Conv2d) for m in self.q_net.modules())

    def _choose_precision(self, has_conv: bool, obs_shape: tuple[int, ...],
                          dtype: np.dtype[Any]) -> bool:
        """bf16 autocast for the update: only for convolutional networks, and only where the
        CPU computes bf16 natively (its flags; a cached micro-benchmark where they can't be
        read). See :mod:`agents.speed`."""
        cfg, plan = self.config, self.speed
        if cfg.precision != "auto" or not has_conv:
            plan.precision = "bf16" if cfg.precision == "bf16" else "fp32"
            plan.precision_why = f"precision={cfg.precision}" if cfg.precision != "auto" \
                else "no convolutions"
            return cfg.precision == "bf16"
        native = speed.native_bf16()
        if native is not None:
            plan.precision = "bf16" if native else "fp32"
            plan.precision_why = ("the CPU has native bf16" if native else
                                  "the CPU has no avx512_bf16/amx_bf16: bf16 would be emulated")
            return native
        choice, secs, cached = speed.measured_choice(
            speed.machine_key("precision", repr(self.q_net), obs_shape, self.config.batch_size),
            {v: speed.update_probe(self.q_net, obs_shape, dtype, self.config.batch_size,
                                   bf16=v == "bf16", channels_last=False)
             for v in ("fp32", "bf16")}, repeats=2)  # emulated bf16 is ~2x: plain to see
        plan.precision = choice
        plan.precision_why = _measured_why(secs, cached)
        return choice == "bf16"

    def _choose_channels_last(self, has_conv: bool, obs_shape: tuple[int, ...],
                              dtype: np.dtype[Any]) -> bool:
        """channels_last for convolutional networks: as configured, or (``auto``) whichever
        layout a cached micro-benchmark of this network found faster on this machine."""
        cfg, plan = self.config, self.speed
        if not has_conv:
            return False
        if cfg.channels_last != "auto":
            plan.channels_last = cfg.channels_last == "on"
            plan.channels_last_why = f"channels_last={cfg.channels_last}"
            return plan.channels_last
        choice, secs, cached = speed.measured_choice(
            speed.machine_key("channels_last", repr(self.q_net), obs_shape,
                              self.config.batch_size, self.bf16),
            {v: speed.update_probe(self.q_net, obs_shape, dtype, self.config.batch_size,
                                   bf16=self.bf16, channels_last=v == "channels_last")
             for v in ("channels_last", "NCHW")})
        plan.channels_last = choice == "channels_last"
        plan.channels_last_why = _measured_why(secs, cached)
        return plan.channels_last

    def _pull_optimizer(self) -> None:
        """Copy the update process's optimizer state into this process's optimizer."""
        if self._worker is not None:
            self.optimizer.load_state_dict(self._worker.optimizer_state())

    def _stop_worker(self) -> None:
        worker, self._worker, self._inflight = self._worker, None, False
        if worker is not None:
            worker.close()

    def _account(self, result: tuple[float, float]) -> None:
        loss_value, q_mean = result
        self.updates += 1
        m = self._metrics
        m["loss"] += loss_value
        m["q"] += q_mean
        m["n"] += 1

    def _next_target(self, b: Batch) -> torch.Tensor:
        """The target network's Q(s', ·) for a minibatch (its bf16 shadow when the update runs
        in bf16). It depends only on the target weights, which change only at target copies,
        so the overlapped loop computes it in this process, beside the update in flight, and
        hands it over (:meth:`_launch_update`): the same numbers, a forward less for the
        update process."""
        with torch.no_grad(), (torch.autocast("cpu", torch.bfloat16) if self.bf16
                               else contextlib.nullcontext()):
            net = self.target_net if self._target_bf16 is None else self._target_bf16
            return net(b.next_obs).float()

    def _gradient_step(self, step: int, b: Batch, margin_coef: float,
                       next_target: torch.Tensor | None = None) -> tuple[float, float]:
        """The update on minibatch ``b``; returns (loss, mean Q of the taken actions). Runs
        in the update process when updates overlap: it reads only its arguments, the
        networks, the optimizer and the config. ``next_target``: :meth:`_next_target` of
        ``b``, when already computed."""
        cfg = self.config
        if next_target is None:
            next_target = self._next_target(b)
        # One bf16 autocast region (when self.bf16) for all three forwards, so the online
        # weights are cast to bf16 once per update; the online forward with grad comes first
        # (autocast caches that cast, grad-tracking, for the no-grad forward after it). The
        # target net runs as its bf16 shadow (cast once per target copy). Outputs, the TD
        # target, the loss, gradients and Adam are float32.
        with torch.autocast("cpu", torch.bfloat16) if self.bf16 else contextlib.nullcontext():
            q_all = self.q_net(b.obs).float()
            with torch.no_grad():
                if cfg.double_dqn:
                    next_online = self.q_net(b.next_obs).float()
                    if b.next_mask is not None:
                        next_online = next_online.masked_fill(~b.next_mask, -math.inf)
                    next_v = next_target.gather(1, next_online.argmax(1, keepdim=True)
                                                ).squeeze(1)
                else:
                    if b.next_mask is not None:
                        next_target = next_target.masked_fill(~b.next_mask, -math.inf)
                    next_v = next_target.max(1).values
                target = b.rewards + cfg.gamma * torch.where(b.dones, 0.0, next_v)
        q_taken = q_all.gather(1, b.actions.unsqueeze(1)).squeeze(1)
        if cfg.loss == "huber":
            loss = F.smooth_l1_loss(q_taken, target, beta=cfg.huber_delta)
        else:
            loss = F.mse_loss(q_taken, target)
        if cfg.margin_loss > 0.0:  # DQfD large margin on the tutor's transitions
            extra = margin_term(margin_coef, q_all, b, cfg.margin)
            loss = loss if extra is None else loss + extra
        loss_value = float(loss.item())
        if not math.isfinite(loss_value):
            raise self._diagnose(step, loss_value, b.obs, b.rewards, q_taken, target)
        params = self._params
        for p in params:  # optimizer.zero_grad(set_to_none=True), without its dispatch cost
            p.grad = None
        loss.backward()
        if cfg.max_grad_norm is not None:
            _clip_grad_norm(params, cfg.max_grad_norm)
        self._adam_step()
        return loss_value, float(q_taken.detach().mean())

    def _sync_target(self, *, copy_online: bool = True) -> None:
        """The hard target update (online → target), and the target's bf16 shadow."""
        if copy_online:
            self.target_net.load_state_dict(self.q_net.state_dict())
        if self._target_bf16 is not None:
            self._target_bf16.load_state_dict(self.target_net.state_dict())

    def _bf16_shadow(self, obs_shape: tuple[int, ...], dtype: np.dtype[Any]
                     ) -> nn.Module | None:
        """A bf16 copy of the target net (None if this network cannot run in bf16)."""
        shadow = copy.deepcopy(self.target_net).to(torch.bfloat16)
        try:
            with torch.no_grad(), torch.autocast("cpu", torch.bfloat16):
                shadow(torch.zeros((2, *obs_shape), dtype=torch.from_numpy(
                    np.zeros(0, dtype)).dtype))
        except (RuntimeError, TypeError):
            return None
        return shadow

    def _diagnose(self, step: int, loss: float, obs: torch.Tensor, rewards: torch.Tensor,
                  q: torch.Tensor, target: torch.Tensor) -> NonFiniteError:
        if not torch.isfinite(rewards).all():
            cause, fix = "rewards", "the env returned a NaN/inf reward; fix the env or wrap it"
        elif obs.is_floating_point() and not torch.isfinite(obs).all():
            cause, fix = "observations", "the env returned NaN/inf observations"
        elif not all(torch.isfinite(p).all() for p in self.q_net.parameters()):
            cause, fix = "weights", "the weights diverged; lower lr or set max_grad_norm"
        elif not torch.isfinite(q).all():
            cause, fix = "q_values", "Q-values overflowed; lower lr, set clip_rewards"
        elif not torch.isfinite(target).all():
            cause, fix = "td_target", ("the TD target is non-finite (target network "
                                       "diverged, or a mask forbade every next action)")
        else:
            cause, fix = "loss", "the loss overflowed; lower lr or use the huber loss"
        return NonFiniteError(f"non-finite loss ({loss}) at step {step}: cause: {cause} — "
                              f"{fix}. Nothing was written to a checkpoint.",
                              step=step, cause=cause)

    def pop_metrics(self, seconds: float = 0.0) -> dict[str, float]:
        """Means since the last call: loss, Q of taken actions, tutor share; plus epsilon,
        tau, SPS (if ``seconds`` is given) and the mean of the last 100 episode returns."""
        m = self._metrics
        recent = self.state.recent_returns
        out: dict[str, float] = {
            "step": float(self.step), "episodes": float(self.state.episode),
            "loss": m["loss"] / m["n"] if m["n"] else math.nan,
            "q_mean": m["q"] / m["n"] if m["n"] else math.nan,
            "epsilon": self.last_epsilon, "tau": self.last_tau,
            "tutor_share": m["tutor"] / m["steps"] if m["steps"] else 0.0,
            "updates": float(self.updates),
            "recent_return": float(np.mean(recent)) if recent else math.nan,
            "sps": m["steps"] / seconds if seconds > 0 else math.nan,
        }
        self._metrics = {"loss": 0.0, "q": 0.0, "n": 0, "tutor": 0, "steps": 0}
        return out

    def _postfix(self, started: float, first_step: int) -> str:
        elapsed = time.perf_counter() - started
        recent = self.state.recent_returns
        ret = f"{np.mean(list(recent)[-20:]):.1f}" if recent else "-"
        tau = f" tau={self.last_tau:.2f}" if self.tutor is not None else ""
        return (f"sps={(self.step - first_step) / max(elapsed, 1e-9):.0f} "
                f"return={ret}{tau} eps={self.last_epsilon:.2f}")

    def _check_network(self, obs_shape: tuple[int, ...], dtype: np.dtype[Any]) -> None:
        try:
            with torch.no_grad():
                out = self.q_net(torch.zeros((2, *obs_shape), dtype=torch.from_numpy(
                    np.zeros(0, dtype)).dtype))
        except Exception as exc:
            raise EnvError(f"the Q-network cannot take a batch of observations of shape "
                           f"{obs_shape} ({type(exc).__name__}: {exc})") from exc
        if tuple(out.shape) != (2, self.n_actions):
            raise EnvError(f"the Q-network must return (batch, {self.n_actions}) Q-values, it "
                           f"returned {tuple(out.shape)}")

    # ------------------------------------------------------------------------- acting
    def q_values(self, obs: Any) -> npt.NDArray[np.float32]:
        """Q(obs, ·) from the online network."""
        self._finish_update()
        return self._q_values(obs)

    def act(self, obs: Any, info: Mapping[str, Any] | None = None, *, epsilon: float = 0.0,
            use_masks: bool = True, rng: np.random.Generator | None = None) -> int:
        """The learned policy's action (tau = 0): epsilon-greedy on Q, within the tutor's
        mask when there is a tutor and ``use_masks``."""
        self._finish_update()
        mask = None
        if self.tutor is not None and use_masks:
            # An evaluation query: the tutor's report keeps describing training states only.
            mask = self._advise(obs, info or {}, record=False).mask
        rng = rng or self.rng
        if epsilon > 0 and rng.random() < epsilon:
            allowed = np.flatnonzero(mask) if mask is not None else np.arange(self.n_actions)
            return int(rng.choice(allowed if len(allowed) else np.arange(self.n_actions)))
        return _masked_argmax(self._q_values(obs), mask)

    def evaluate(self, episodes: int = 10, epsilon: float | None = None, *, env: Any = None,
                 use_masks: bool = True, seed: int | None = None,
                 max_episode_steps: int | None = None) -> list[float]:
        """Play the learned policy alone (tau = 0, no feedback to the tutor); returns each
        episode's raw return. Constrain masks still apply unless ``use_masks=False``.

        ``env`` defaults to the training env; then the training episode in progress is
        abandoned (the next ``learn()`` starts a new one). Uses its own RNG (``seed``,
        default ``config.seed + 1``), so evaluating never changes the training run.
        """
        eps = self.config.eval_epsilon if epsilon is None else epsilon
        play_env = env if env is not None else self.env
        if env is None:
            self._obs, self._advice, self._pending = None, None, None
        base = self.config.seed + 1 if seed is None else seed
        rng = np.random.default_rng([base, 0xE7A1])
        returns: list[float] = []
        for i in range(episodes):
            obs, info = play_env.reset(seed=base * 100_003 + i)
            total, n, over = 0.0, 0, False
            while not over:
                action = self.act(obs, info, epsilon=eps, use_masks=use_masks, rng=rng)
                obs, reward, terminated, truncated, info = play_env.step(action)
                total += float(reward)
                n += 1
                over = bool(terminated or truncated) or (
                    max_episode_steps is not None and n >= max_episode_steps)
            returns.append(total)
        return returns

    # ------------------------------------------------------------------------- state
    def state_dict(self) -> dict[str, Any]:
        """Everything a resumed run needs, between episodes (call it from ``on_episode`` or
        after ``learn`` returns; mid-episode the episode in progress is not saved and a
        resumed run starts a new one). Tensors, numpy arrays and JSON values only."""
        self._finish_update()
        self._pull_optimizer()
        for p in self.q_net.parameters():
            if not torch.isfinite(p).all():
                raise NonFiniteError(f"refusing to checkpoint non-finite weights at step "
                                     f"{self.step}", step=self.step, cause="weights")
        h = self.history
        tutor_state = self.tutor.state_dict() if isinstance(self.tutor, StatefulTutor) else None
        return {
            "format": STATE_FORMAT,
            "config": self.config.to_dict(),
            "q_net": self.q_net.state_dict(),
            "target_net": self.target_net.state_dict(),
            # the acting copy (one update behind q_net while updates overlap)
            "act_net": None if self._act_net is self.q_net else self._act_net.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "meta": {
                "step": self.step, "resets": self.resets, "updates": self.updates,
                "episode": self.state.episode,
                "rng": self.rng.bit_generator.state,
                "replay_rng": self.replay_rng.bit_generator.state,
                "history": {"episode_returns": h.episode_returns, "episode_ends": h.episode_ends,
                            "tutor_share": h.tutor_share, "episode_lengths": h.episode_lengths},
                "recent_returns": list(self.state.recent_returns),
                "recent_tutor_share": list(self.state.recent_tutor_share),
                "tau_schedule": self.tau_schedule.state_dict(),
                "epsilon_schedule": self.epsilon_schedule.state_dict(),
                "last_tau": self.last_tau, "last_epsilon": self.last_epsilon,
                "mid_episode": self._obs is not None,
                # the running means of the current log window (pop_metrics), so that a
                # resumed run's first "train" record equals the uninterrupted run's
                "metrics": {k: float(v) if k in ("loss", "q") else int(v)
                            for k, v in self._metrics.items()},
            },
            "torch_rng": torch.get_rng_state(),
            "replay": self.replay.state_dict() if self.config.checkpoint_replay else None,
            "tutor": tutor_state,
        }

    def save(self, path: str | Path) -> None:
        """Write a checkpoint file (atomically; see :mod:`agents.checkpoint`)."""
        from agents import checkpoint

        checkpoint.save(path, self.state_dict())

    def restore(self, path: str | Path, *, weights_only: bool = False) -> None:
        """Load a checkpoint file written by :meth:`save` (or a run folder's checkpoint.pt)."""
        from agents import checkpoint

        self.load_state_dict(checkpoint.load(path), weights_only=weights_only)

    def load_state_dict(self, state: Mapping[str, Any], *, weights_only: bool = False) -> None:
        """Restore :meth:`state_dict` (``weights_only``: just the networks, for evaluation)."""
        if state.get("format") != STATE_FORMAT:
            raise CheckpointError(f"checkpoint format {state.get('format')!r}, this version "
                                  f"reads {STATE_FORMAT}")
        self._finish_update()
        self._stop_worker()  # its optimizer state is about to be replaced
        try:
            self.q_net.load_state_dict(state["q_net"])
            self.target_net.load_state_dict(state["target_net"])
            self._sync_target(copy_online=False)
            act = state.get("act_net")
            if self._act_net is not self.q_net:
                self._act_net.load_state_dict(act if act is not None and not weights_only
                                              else state["q_net"])
        except (RuntimeError, KeyError) as exc:
            raise CheckpointError(f"the checkpoint's network does not fit this agent ({exc}); "
                                  f"was it trained with another env or network?") from None
        if weights_only:
            return
        self.optimizer.load_state_dict(state["optimizer"])
        meta = state["meta"]
        self.step, self.resets, self.updates = meta["step"], meta["resets"], meta["updates"]
        self.state.episode = meta["episode"]
        self.rng.bit_generator.state = meta["rng"]
        self.replay_rng.bit_generator.state = meta["replay_rng"]
        h = meta["history"]
        self.history = LearnResult(list(h["episode_returns"]), list(h["episode_ends"]),
                                   list(h["tutor_share"]), list(h["episode_lengths"]))
        self.state.recent_returns.clear()
        self.state.recent_returns.extend(meta["recent_returns"])
        self.state.recent_tutor_share.clear()
        self.state.recent_tutor_share.extend(meta["recent_tutor_share"])
        self.tau_schedule.load_state_dict(meta["tau_schedule"])
        self.epsilon_schedule.load_state_dict(meta["epsilon_schedule"])
        self.last_tau, self.last_epsilon = meta["last_tau"], meta["last_epsilon"]
        saved = meta.get("metrics")  # absent in checkpoints of older versions: a new window
        self._metrics = {"loss": 0.0, "q": 0.0, "n": 0, "tutor": 0, "steps": 0}
        if isinstance(saved, Mapping):
            self._metrics.update({k: float(saved[k]) if k in ("loss", "q") else int(saved[k])
                                  for k in self._metrics if k in saved})
        torch.set_rng_state(state["torch_rng"])
        if state.get("replay") is not None:
            self.replay.load_state_dict(state["replay"])
        if state.get("tutor") is not None and isinstance(self.tutor, StatefulTutor):
            self.tutor.load_state_dict(state["tutor"])
        self._obs, self._advice, self._pending = None, None, None


def flush_denormal_is_on() -> bool:
    """Whether this thread flushes denormal floats to zero (torch has a setter, no getter):
    a denormal times one is zero exactly when flushing is on."""
    return bool((torch.tensor([1e-39], dtype=torch.float32) * 1.0)[0] == 0.0)


def cpu_has_native_bf16() -> bool:
    """Whether this CPU computes bfloat16 natively (AVX-512 BF16 or AMX), so bf16 autocast is
    faster than fp32 rather than emulated: its flags say so (:func:`agents.speed.native_bf16`;
    not torch's ``_is_mkldnn_bf16_supported()``, which is True on any AVX-512 core)."""
    return bool(speed.native_bf16())


def _measured_why(seconds: Mapping[str, float], cached: bool) -> str:
    times = ", ".join(f"{k} {v * 1e3:.0f} ms" for k, v in seconds.items())
    return f"measured on this machine{' (cached)' if cached else ''}: {times}"


def _clip_grad_norm(params: list[nn.Parameter], max_norm: float) -> None:
    """``nn.utils.clip_grad_norm_`` (its foreach path: the same arithmetic, so the same
    numbers) without its per-call grouping and checks, which cost more than the clipping for
    a small network."""
    grads = [p.grad for p in params if p.grad is not None]
    if not grads:
        return
    total = torch.linalg.vector_norm(torch.stack(torch._foreach_norm(grads)))
    # torch's float32 arithmetic, on the host: max_norm / (total + 1e-6), clamped to 1.
    # Multiplying by exactly 1 changes nothing, so that (the usual case) is skipped.
    coef = np.float32(max_norm) / (np.float32(total.item()) + np.float32(1e-6))
    if coef < 1.0:
        torch._foreach_mul_(grads, float(coef))


def _masked_argmax(q: npt.NDArray[np.float32], mask: npt.NDArray[np.bool_] | None) -> int:
    if mask is None or mask.all() or not mask.any():
        return int(q.argmax())
    return int(np.where(mask, q, -np.inf).argmax())


def _progress_bar(total: int) -> Any:
    from tqdm.auto import tqdm

    return tqdm(total=total, unit="step", dynamic_ncols=True, mininterval=1.0, smoothing=0.05)
