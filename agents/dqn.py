"""A DQN (Mnih et al. 2015) that learns with a tutor (Tutor4RL, Listing 2).

Read :meth:`DQN.learn` top to bottom: it is the whole algorithm, CleanRL's loop plus a few
collaborators, each step numbered in its comments — the pre-training at the end of the warm-up
(:mod:`agents.pretrain`), Q of the current state, the tutor's advice (:mod:`agents.tutoring`:
fetched a step early, feedback sent a step late), who acts (:mod:`agents.handover`), the env
step, the transition stored with the next state's mask and the tutor's label
(:mod:`agents.imitation`), the update (:mod:`agents.updaters`, :mod:`agents.learner`) and the
target copy. ARCHITECTURE.md draws one step's path through these modules.
"""

from __future__ import annotations

import contextlib
import copy
import errno
import time
import warnings
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import torch
from torch import nn

from agents import agent_state, checkpoint, evaluation, model, speed, updaters
from agents.acting import QReader, check_obs
from agents.config import DQNConfig
from agents.episodes import Episode
from agents.errors import ConfigError, EnvError, TransferWarning
from agents.handover import Handover
from agents.imitation import label_weight
from agents.learner import Learner, LoopSettings, UpdateStats
from agents.margin import coefficient as margin_coefficient
from agents.margin import stored_weight
from agents.metrics import LearnResult, Metrics, postfix, progress_bar
from agents.networks import (
    QNetworkFactory,
    check_network,
    default_q_network,
    env_spaces,
    from_factory,
)
from agents.overrides import RunLengthWarning, decay_in_warm_up, of_type
from agents.pretrain import nothing_to_imitate, pretrain, short_warm_up
from agents.replay import ReplayBuffer, make_replay
from agents.schedules import AgentState, Schedule
from agents.schedules import make as make_schedule
from agents.tutoring import Tutoring, check_tutor, greedy, random_action
from knowfn.protocol import TutorProtocol

EpisodeHook = Callable[["DQN", int, float, int, float], None]
"""``(agent, episode_index, return, length, tutor_share)`` after each episode."""
LogHook = Callable[["DQN", dict[str, float]], None]
"""``(agent, metrics)`` every ``config.log_interval`` steps."""


@contextlib.contextmanager
def _out_of_memory(field: str, value: Any, what: str, fix: str) -> Iterator[None]:
    """An allocation that fails inside the block is a ConfigError naming the config field
    that sized it, not torch's or mmap's "cannot allocate memory" with no field in it."""
    try:
        yield
    except (MemoryError, OSError, RuntimeError) as exc:
        text = str(exc)
        if isinstance(exc, RuntimeError) and "allocate" not in text:
            raise
        if isinstance(exc, OSError) and exc.errno != errno.ENOMEM:
            raise
        why = text.strip().splitlines()[-1] if text.strip() else type(exc).__name__
        raise ConfigError(f"{field}={value!r}: {what} does not fit in this machine's memory "
                          f"({why[:220]}); use {fix}") from None


_GYMNASIUM_API = ("Gymnasium >= 0.26 envs return (obs, info) from reset and a 5-tuple from step "
                  "(shimmy's GymV26CompatibilityV0 wraps an old gym env)")


def _bad_reset(env: object, out: object) -> str:
    return (f"{type(env).__name__}.reset() returned {type(out).__name__} {out!r:.60}, not "
            f"(obs, info): the old gym API; {_GYMNASIUM_API}")


def _bad_step(env: object, out: object) -> str:
    """Why ``env.step``'s result is not Gymnasium's ``(obs, reward, terminated, truncated,
    info)`` with a number for the reward."""
    name = type(env).__name__
    if not isinstance(out, tuple) or len(out) != 5:
        size = f"a {len(out)}-tuple" if isinstance(out, tuple) else type(out).__name__
        return (f"{name}.step() returned {size}, not (obs, reward, terminated, truncated, "
                f"info): {'the old gym API; ' if isinstance(out, tuple) and len(out) == 4 else ''}"
                f"{_GYMNASIUM_API}")
    return (f"{name}.step() returned the reward {out[1]!r:.40} "
            f"({type(out[1]).__name__}); the reward must be a number")


def _probability(x: object) -> bool:
    """Whether a schedule's value is a number in 0..1 (NaN and None are not)."""
    try:
        return 0.0 <= x <= 1.0  # type: ignore[operator]
    except TypeError:
        return False


def _bad_value(name: str, schedule: Schedule, value: object, step: int) -> str:
    return (f"{name} {type(schedule).__name__}.value() gave {value!r:.40} at step {step:,}; "
            f"a schedule's value is a probability in 0..1")


def _checked_replay(replay: ReplayBuffer, obs_shape: tuple[int, ...], n_actions: int,
                    masks_on: bool, batch_size: int) -> ReplayBuffer:
    """``DQN(replay=...)``, if it fits this agent: a ReplayBuffer for this env's observations
    and actions, storing masks when the tutor's masks are on, holding at least a minibatch."""
    if not isinstance(replay, ReplayBuffer):
        raise ConfigError(f"replay= takes an agents.replay.ReplayBuffer (VectorReplay, "
                          f"FrameReplay), got {type(replay).__name__}")
    missing = [a for a in ("capacity", "n_actions", "store_masks") if not hasattr(replay, a)]
    if missing:
        raise ConfigError(f"replay= ({type(replay).__name__}) has no {', '.join(missing)}: a "
                          f"ReplayBuffer sets capacity, n_actions and store_masks (subclass "
                          f"VectorReplay or FrameReplay)")
    shape = getattr(replay, "obs_shape", None)
    problems = []
    if shape is not None and tuple(shape) != tuple(obs_shape):
        problems.append(f"its obs_shape is {tuple(shape)}, the env's {tuple(obs_shape)}")
    if replay.n_actions != n_actions:
        problems.append(f"its n_actions is {replay.n_actions}, the env's {n_actions}")
    if masks_on and not replay.store_masks:
        problems.append("it does not store masks (store_masks=False) while the tutor's "
                        "constrain masks are on: the TD target would ignore the constrains")
    if replay.capacity < batch_size:
        problems.append(f"its capacity {replay.capacity} is below batch_size={batch_size}")
    if problems:
        raise ConfigError("replay= does not fit this agent: " + "; ".join(problems) +
                          " (build it for this env, or leave replay= out for the default)")
    return replay


class DQN(model.Model):
    """``DQN(env, config=None, tutor=None, q_network=None)``; see the module docstring.
    ``DQN.load(path)`` and ``agent.predict(obs)`` as in SB3: :class:`agents.model.Model`.

    ``tau_schedule`` / ``epsilon_schedule`` override the config's schedule kinds with
    :class:`agents.schedules.Schedule` objects (adaptive ones included); ``replay`` overrides
    the buffer the observation space picks. The parts: :attr:`learner` (networks, optimizer,
    loss), :attr:`updater` (where updates run), :attr:`tutoring` (advice and feedback).
    """

    _tutor: TutorProtocol | None

    def __init__(self, env: Any, config: DQNConfig | None = None,
                 tutor: TutorProtocol | None = None,
                 q_network: QNetworkFactory | None = None, *,
                 tau_schedule: Schedule | None = None,
                 epsilon_schedule: Schedule | None = None,
                 replay: ReplayBuffer | None = None) -> None:
        self.env = env
        if config is not None and not isinstance(config, DQNConfig):
            raise ConfigError(f"config= takes an agents.DQNConfig, got {type(config).__name__}"
                              f"; the order is DQN(env, config, tutor) (or name them: "
                              f"DQN(env, tutor=...))")
        self.config = cfg = (config or DQNConfig()).resolved()  # (fractions → steps)
        self.n_actions, obs_shape, obs_dtype = env_spaces(env)
        self.obs_shape = obs_shape
        if tutor is not None:
            check_tutor(tutor, env, self.n_actions)
            for message in decay_in_warm_up(cfg, "tau"):  # (the config alone can't say)
                warnings.warn(message, RunLengthWarning, stacklevel=2)
        self.obs_space = env.observation_space
        torch.manual_seed(cfg.seed)
        act_seq, replay_seq = np.random.SeedSequence(cfg.seed).spawn(2)
        self.rng = np.random.default_rng(act_seq)  # tau/epsilon draws and random actions
        self.replay_rng = np.random.default_rng(replay_seq)  # minibatch sampling
        with _out_of_memory("mlp_hidden", cfg.mlp_hidden, "the Q-network",
                            "smaller layers, e.g. mlp_hidden=[256, 256]"):
            q_net = default_q_network(self.obs_space, self.n_actions, dueling=cfg.dueling,
                                      mlp_hidden=cfg.mlp_hidden) if q_network is None \
                else from_factory(q_network, self.obs_space, self.n_actions)
        check_network(q_net, obs_shape, obs_dtype, self.n_actions)
        self.speed = speed.SpeedPlan()  # each setting detected or measured (agents.speed)
        self.learner = Learner.build(q_net, cfg, self.speed, obs_shape, obs_dtype)
        self.bf16 = self.learner.bf16
        # The overlapped schedule (overlap_update; agents.updaters): the loop acts with a
        # copy of the online weights from before the update in flight.
        self.overlap = cfg.overlap_update == "on" or (cfg.overlap_update == "auto"
                                                      and self.learner.has_conv)
        acting = copy.deepcopy(self.learner.target_net) if self.overlap else q_net
        self.updater: updaters.Updater = updaters.InProcess(
            self.learner, acting, self._account, self.speed, lagged=self.overlap)

        self.masks_on = tutor is not None and cfg.use_masks
        with _out_of_memory("buffer_size", cfg.buffer_size, "the replay buffer",
                            f"a smaller buffer_size (more than total_steps="
                            f"{cfg.total_steps:,} is never filled)"):
            # (not `replay or ...`: an empty buffer has len() 0, and was silently replaced)
            self.replay = make_replay(self.obs_space, self.n_actions, cfg.buffer_size,
                                      store_masks=self.masks_on) if replay is None \
                else _checked_replay(replay, obs_shape, self.n_actions, self.masks_on,
                                     cfg.batch_size)
        self.replay.set_n_step(cfg.n_step, cfg.gamma)
        self.handover = Handover(cfg.handover)
        for name, given in (("tau_schedule", tau_schedule),
                            ("epsilon_schedule", epsilon_schedule)):
            if given is not None and not isinstance(given, Schedule):
                raise ConfigError(f"{name}= takes an agents.Schedule (subclass it and override "
                                  f"value(state) -> a probability in 0..1), got "
                                  f"{type(given).__name__} {given!r:.60}")
        self.tau_schedule = make_schedule(
            cfg.tau_schedule, cfg.tau_start, cfg.tau_end, cfg.decay_steps("tau"),
            "tau_schedule") if tau_schedule is None else tau_schedule
        self.epsilon_schedule = make_schedule(
            cfg.epsilon_schedule, cfg.epsilon_start, cfg.epsilon_end,
            cfg.decay_steps("epsilon"), "epsilon_schedule") if epsilon_schedule is None \
            else epsilon_schedule
        self.state = AgentState(total_steps=cfg.total_steps,
                                learning_starts=cfg.learning_starts, seed=cfg.seed)
        self._needs_q = (self.tau_schedule.needs_q_values
                         or self.epsilon_schedule.needs_q_values)
        self.tutoring: Tutoring | None = None
        self.tutor = tutor  # (builds self.tutoring)

        # counters and history (all checkpointed)
        self.step = 0
        self.resets = 0
        self.updates = 0
        self.pretrained = 0  # pre-training's updates done (an interrupted one goes on from here)
        self._said: set[str] = set()  # warnings given once per agent (not checkpointed)
        self.history = LearnResult()
        self.episode = Episode()  # the one in progress (not checkpointed)
        self.read_q = QReader(obs_shape, obs_dtype, cfg.lr)  # single-state forwards
        self.last_tau = cfg.tau_start
        self.last_epsilon = cfg.epsilon_start
        self.metrics = Metrics()  # the current log window (pop_metrics)

    # ------------------------------------------------------------------------- the parts
    @property
    def tutor(self) -> TutorProtocol | None:
        return self._tutor

    @tutor.setter
    def tutor(self, tutor: TutorProtocol | None) -> None:
        """A tutor set after construction is checked as ``DQN(env, tutor=...)`` checks it;
        an agent built without one has no place for constrain masks (its replay stores none,
        its loop applies none), so one is refused rather than having its masks ignored."""
        if tutor is not None and hasattr(self, "_tutor") and self._tutor is not tutor:
            check_tutor(tutor, self.env, self.n_actions)
            if self.config.use_masks and not self.masks_on:
                raise ConfigError("this agent was built without a tutor, so it has no place "
                                  "for a tutor's constrain masks (its replay stores none) and "
                                  "they would be ignored: pass the tutor to DQN(env, config, "
                                  "tutor) (or set use_masks=False in the config to use its "
                                  "advice only)")
        self._tutor = tutor
        if tutor is None:
            self.tutoring = None
        elif self.tutoring is not None:
            self.tutoring.tutor = tutor
        else:
            self.tutoring = Tutoring(tutor, self.state, masks_on=self.masks_on,
                                     gamma=self.config.gamma,
                                     always=self.config.advise == "always")
            self._tell_budget()

    def _tell_budget(self) -> None:
        """Give the tutoring the tau schedule's budget, where it is not tau itself (an
        adaptive gate's ceiling), for the handover (:meth:`Tutoring.handover`); a plain
        schedule's budget is its value, which is not asked twice (it may count its calls)."""
        if self.tutoring is not None:
            own = type(self.tau_schedule).budget is not Schedule.budget
            self.tutoring.budget = (lambda: self.tau_schedule.budget(self.state)) if own \
                else None

    @property
    def q_net(self) -> nn.Module:
        """The online network (:attr:`learner`'s)."""
        return self.learner.q_net

    @property
    def target_net(self) -> nn.Module:
        return self.learner.target_net

    @property
    def optimizer(self) -> torch.optim.Optimizer:
        return self.learner.optimizer

    @property
    def empty_masks(self) -> int:
        """Masks from a third-party tutor that forbade every action (read as all-allowed)."""
        return self.tutoring.empty_masks if self.tutoring is not None else 0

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
        cfg, st, tut = self.config, self.state, self.tutoring
        if steps is None:
            steps = cfg.total_steps - self.step if self.step < cfg.total_steps else 0
        elif not of_type(steps, int) or steps < 0:
            raise ConfigError(f"learn(steps) takes a whole number of env steps >= 0 (or None: "
                              f"what is left of total_steps), got {type(steps).__name__} "
                              f"{steps!r:.40}")
        steps = int(steps)
        result = LearnResult()
        if steps > 0:
            self.updater = updaters.choose(self.speed, cfg, self.updater,
                                           overlapped=self.overlap,
                                           small_net=not self.learner.has_conv,
                                           in_child=self._drop_in_child)
            if log is not None:
                log(self.speed.describe())
        bar = progress_bar(steps) if progress else None
        started = last_log = time.perf_counter()
        end = self.step + steps
        completed = False
        # (no locals for the env and the replay: a forked update process drops them)
        rng, updater = self.rng, self.updater
        act = updater.acting_net  # read again whenever an update may have finished
        masks_on, needs_q, n_actions = self.masks_on, self._needs_q, self.n_actions
        margin = cfg.margin_loss if tut is not None else 0.0
        trust = cfg.imitation_weights == "trust"
        window, ep, handover, read_q = self.metrics, self.episode, self.handover, self.read_q
        settings = LoopSettings(self.speed.loop_threads, cfg.flush_denormal)
        pretrain_at = max(cfg.learning_starts, cfg.batch_size)
        # (no regular update before the pre-training, should the warm-up be under a minibatch)
        updates_from = pretrain_at if cfg.pretrain_updates > 0 and tut is not None else 0
        try:
            while self.step < end:
                obs, t = ep.obs, self.step
                st.step = t
                if obs is None:
                    obs = self._reset()
                learning = t >= cfg.learning_starts

                # 0. DQfD's pre-training on the warm-up's (the tutor's) play, before acting
                #    (at the first step the replay holds a minibatch, if the warm-up is shorter)
                if t == pretrain_at and tut is not None:
                    for why in (nothing_to_imitate(cfg, self.replay),
                                short_warm_up(cfg, self.replay, t)):
                        if why and why not in self._said:  # (once per agent object)
                            self._said.add(why)
                            warnings.warn(why, TransferWarning, stacklevel=2)
                    if cfg.pretrain_updates > self.pretrained:
                        pretrain(cfg.pretrain_updates, step=t, config=cfg, updater=updater,
                                 learner=self.learner, replay=self.replay,
                                 rng=self.replay_rng, done=self.pretrained,
                                 margin_coef=margin_coefficient(margin, self.tau_schedule, st))
                        act = updater.acting_net

                # 1. Q-values of the current state, when they will be used
                q = read_q(obs, act, t) if (learning and tut is not None) or needs_q else None
                st.q_values = q if learning else None

                # 2. the tutor's advice for this state (fetched a step early): the previous
                #    step's feedback goes out now that V(s) is known; then tau and epsilon
                if tut is not None:
                    advice = tut.advice
                    if q is not None and tut.pending is not None:
                        tut.resolve(q, advice)
                    st.mask = advice.mask if advice is not None else None
                    st.tutor_action = advice.action if advice is not None else None
                    tau = self.last_tau = self.tau_schedule(st)
                    if not _probability(tau):
                        raise ConfigError(_bad_value("tau_schedule", self.tau_schedule, tau,
                                                     self.step))
                    if ep.length == 0:
                        handover.begin(tau, self.history.episode_lengths)
                        if advice is None and tau > 0.0:  # (while_tau: asked at tau 0)
                            advice = tut.late_start()
                            st.mask = advice.mask if advice is not None else None
                            st.tutor_action = advice.action if advice is not None else None
                    mask = advice.mask if (advice is not None and masks_on) else None
                else:
                    advice, mask = None, None
                    tau = self.last_tau = 0.0
                eps = self.last_epsilon = self.epsilon_schedule(st)
                if not _probability(eps):
                    raise ConfigError(_bad_value("epsilon_schedule", self.epsilon_schedule,
                                                 eps, self.step))

                # 3. Listing 2: the tutor when the handover says so (coin: with probability
                #    tau), else epsilon-greedy on Q (masked)
                followed = False
                if advice is not None and advice.action is not None and \
                        handover.tutor_acts(rng, tau, ep.length):
                    action, followed = int(advice.action), True
                elif rng.random() < eps:
                    action = random_action(rng, mask, n_actions)
                else:
                    if q is None:
                        q = read_q(obs, act, t)
                    action = greedy(q, mask)

                # 4. env step; advice for the next state; store the transition
                out = self.env.step(action)
                try:
                    next_obs, reward, terminated, truncated, info = out
                    reward = float(reward)
                except (ValueError, TypeError):
                    raise EnvError(_bad_step(self.env, out)) from None
                if getattr(next_obs, "shape", None) != self.obs_shape:  # (a list is fine)
                    check_obs(next_obs, self.obs_shape,
                              f"{type(self.env).__name__}.step()'s observation")
                if type(info) is not dict and not isinstance(info, Mapping):
                    raise EnvError(f"{type(self.env).__name__}.step() returned info "
                                   f"{type(info).__name__} {info!r:.40}; Gymnasium's step "
                                   f"returns (obs, reward, terminated, truncated, info) with "
                                   f"info a dict (an empty one will do)")
                done = bool(terminated) or (cfg.terminal_on_life_loss and ep.life_lost(info))
                # (max/min would turn a NaN reward into +1: clipping keeps it, to be caught)
                r_learn = reward if not cfg.clip_rewards or reward != reward else \
                    max(-1.0, min(1.0, reward))
                episode_over = bool(terminated) or bool(truncated)
                next_advice = tut.next_advice(next_obs, info, tau, terminated, truncated) \
                    if tut is not None else None
                next_mask = next_advice.mask if (next_advice is not None and masks_on) \
                    else None
                label = -1 if advice is None or advice.action is None else int(advice.action)
                self.replay.add(obs, action, r_learn, next_obs, done, next_mask, ep.new,
                                followed, stored_weight(advice, action)
                                if followed and margin > 0.0 else 0.0, label,
                                label_weight(advice, label, trust))
                ep.new = False

                # 5. feedback about this step: now if V(s') is known (terminal), else next step
                if advice is not None and tut is not None:
                    tut.record(advice, action, q if learning else None, followed, r_learn, done)
                    if episode_over and tut.pending is not None:  # cut: a forward for V(s')
                        tut.resolve(read_q(next_obs, act, t), next_advice)

                # 6. learn (overlapped: finished when the next one starts); the target copy
                if learning and t % cfg.train_freq == 0 and len(self.replay) >= cfg.batch_size \
                        and t >= updates_from:
                    updater.submit(t, self.replay.sample(cfg.batch_size, self.replay_rng),
                                   margin_coefficient(margin, self.tau_schedule, st)
                                   if margin > 0.0 else 0.0)
                    act = updater.acting_net
                if learning and t % cfg.target_update_interval == 0:
                    updater.finish()
                    act = updater.acting_net
                    self.learner.sync_target()

                self.step += 1
                ep.count(reward, followed)
                window.tutor += followed
                window.steps += 1
                if episode_over:
                    share = self._end_episode(result)
                    if bar is not None:
                        bar.set_postfix_str(postfix(
                            st.recent_returns, self.last_tau if tut is not None else None,
                            self.last_epsilon), refresh=False)
                    if on_episode is not None:
                        on_episode(self, st.episode - 1, result.episode_returns[-1],
                                   result.episode_lengths[-1], share)
                        act = updater.acting_net  # (a checkpoint finishes the update)
                else:
                    ep.obs = next_obs
                    if tut is not None:
                        tut.advice = next_advice
                if bar is not None:
                    bar.update(1)
                if on_log is not None and self.step % cfg.log_interval == 0:
                    now = time.perf_counter()
                    on_log(self, self.pop_metrics(now - last_log))
                    last_log = now
                    act = updater.acting_net
            completed = True
        finally:
            # the update in flight finishes inside this call (its error, if any, is raised
            # here unless another one is already on its way out)
            try:
                updater.close(raise_errors=completed)
            finally:
                settings.restore()
                if bar is not None:
                    bar.close()
            result.steps = steps - (end - self.step)
            result.seconds = time.perf_counter() - started
        return result

    def _reset(self) -> Any:
        seed = int(np.random.SeedSequence([self.config.seed, self.resets]).generate_state(1)[0])
        self.resets += 1
        out = self.env.reset(seed=seed)
        if not (isinstance(out, tuple) and len(out) == 2 and isinstance(out[1], Mapping)):
            raise EnvError(_bad_reset(self.env, out))
        obs, info = out
        if getattr(obs, "shape", None) != self.obs_shape:  # (once an episode)
            check_obs(obs, self.obs_shape, f"{type(self.env).__name__}.reset()'s observation")
        self.episode.begin(obs, info)
        if self.tutoring is not None:
            self.tutoring.start(obs, dict(info), self.last_tau)
        return obs

    def _end_episode(self, result: LearnResult) -> float:
        ep = self.episode
        share = ep.tutor_share
        for r in (result, self.history):
            r.add(ep.ret, self.step, share, ep.length)
        self.state.episode += 1
        self.state.recent_returns.append(ep.ret)
        self.state.recent_tutor_share.append(share)
        self.abandon_episode()
        return share

    def _drop_in_child(self) -> None:
        """In a forked update process: drop what it never reads (the replay above all)."""
        self.replay = self.env = None  # type: ignore[assignment]
        self.tutor = None

    def _account(self, result: UpdateStats) -> None:
        self.updates += 1
        self.pretrained += result.pretraining > 0.0
        self.metrics.add_update(result)

    def pop_metrics(self, seconds: float = 0.0) -> dict[str, float]:
        """Means since the last call: loss, Q of taken actions, tutor share; plus epsilon,
        tau, SPS (if ``seconds`` is given) and the mean of the last 100 episode returns."""
        return self.metrics.pop(step=self.step, episodes=self.state.episode,
                                epsilon=self.last_epsilon, tau=self.last_tau,
                                updates=self.updates, recent=self.state.recent_returns,
                                seconds=seconds)

    # ------------------------------------------------------------------------- acting
    def q_values(self, obs: Any) -> npt.NDArray[np.float32]:
        """Q(obs, ·) from the online network."""
        return evaluation.q_values(self, obs)

    def act(self, obs: Any, info: Mapping[str, Any] | None = None, *, epsilon: float = 0.0,
            use_masks: bool | None = None, rng: np.random.Generator | None = None) -> int:
        """The learned policy's action (tau = 0): epsilon-greedy on Q, within the tutor's
        mask when there is a tutor and ``use_masks`` (None: ``config.use_masks``). See
        :func:`agents.evaluation.act`."""
        return evaluation.act(self, obs, info, epsilon=epsilon, use_masks=use_masks, rng=rng)

    def evaluate(self, episodes: int = 10, epsilon: float | None = None, *, env: Any = None,
                 use_masks: bool | None = None, seed: int | None = None,
                 max_episode_steps: int | None = None) -> list[float]:
        """Play the learned policy alone (tau = 0, no feedback to the tutor); returns each
        episode's raw return. See :func:`agents.evaluation.evaluate`."""
        if not of_type(episodes, int) or episodes < 1:
            raise ConfigError(f"evaluate(episodes) takes a whole number >= 1, got "
                              f"{type(episodes).__name__} {episodes!r:.40}")
        if epsilon is not None and (not of_type(epsilon, float) or not 0.0 <= epsilon <= 1.0):
            raise ConfigError(f"evaluate(epsilon=...) is the probability of a random action, "
                              f"0..1 (or None: the config's eval_epsilon), got {epsilon!r:.40}")
        if seed is not None and (not of_type(seed, int) or not 0 <= seed < 2**63):
            raise ConfigError(f"evaluate(seed=...) takes a whole number >= 0 (or None: the "
                              f"config's seed + 1), got {type(seed).__name__} {seed!r:.40}")
        if max_episode_steps is not None and (not of_type(max_episode_steps, int)
                                              or max_episode_steps < 1):
            raise ConfigError(f"evaluate(max_episode_steps=...) takes a whole number >= 1 (or "
                              f"None: the env's own limit), got "
                              f"{type(max_episode_steps).__name__} {max_episode_steps!r:.40}")
        return evaluation.evaluate(self, episodes, epsilon, env=env, use_masks=use_masks,
                                   seed=seed, max_episode_steps=max_episode_steps)

    # ------------------------------------------------------------------------- state
    def state_dict(self) -> dict[str, Any]:
        """Everything a resumed run needs, between episodes (call it from ``on_episode`` or
        after ``learn`` returns; mid-episode the episode in progress is not saved and a
        resumed run starts a new one). Tensors, numpy arrays and JSON values only; the
        layout is :mod:`agents.agent_state`'s."""
        return agent_state.state_dict(self)

    def save(self, path: str | Path) -> None:
        """Write a checkpoint file (atomically; see :mod:`agents.checkpoint`)."""
        checkpoint.save(path, self.state_dict())

    def restore(self, path: str | Path, *, weights_only: bool = False) -> None:
        """Load a checkpoint file written by :meth:`save` (or a run folder's checkpoint.pt)."""
        self.load_state_dict(checkpoint.load(path), weights_only=weights_only)

    def load_state_dict(self, state: Mapping[str, Any], *, weights_only: bool = False) -> None:
        """Restore :meth:`state_dict` (``weights_only``: just the networks, for evaluation)."""
        agent_state.load_state_dict(self, state, weights_only=weights_only)

    @property
    def mid_episode(self) -> bool:
        """Whether an episode is in progress (the next ``learn()`` continues it)."""
        return self.episode.obs is not None

    def abandon_episode(self) -> None:
        """Drop the episode in progress (the next ``learn()`` starts a new one)."""
        self.episode.obs = None
        if self.tutoring is not None:
            self.tutoring.clear()
