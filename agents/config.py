"""The agent's configuration: one frozen dataclass, a docstring per field, and presets.

``DQNConfig()`` is textbook DQN for small classic-control tasks (CartPole learns in a few
thousand steps), without knowledge transfer; ``DQNConfig.classic()`` adds it (imitation of
the tutor, n-step returns, pre-training: docs/transfer.md), as ``DQNConfig.cpu()`` does for
Breakout at CPU scale; ``DQNConfig.paper()`` is Table 1 of the Tutor4RL paper, with
Keras-RL's defaults (the library the paper used, its ``dqn_atari.py`` example) for everything
the paper does not state;
``DQNConfig.atari()`` is the usual Nature-DQN / CleanRL Atari setting. Every preset is a plain
value: derive variants with :meth:`DQNConfig.replace` or ``--set name=value`` on the CLI.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import numbers
import typing
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

from agents.errors import ConfigError
from agents.overrides import (
    RunLengthWarning,
    apply_aliases,
    caller_level,
    check_fields,
    parse_assignments,
    run_length_problems,
    unknown_fields_message,
)
from knowfn.suggest import closest

#: Where each preset comes from (recorded in the run folder's config.json).
PRESETS: tuple[str, ...] = ("classic", "paper", "cpu", "atari", "autoscale")

#: Knowledge transfer in the ``cpu`` preset (docs/transfer.md has the measurements that chose
#: it): imitation of the tutor on every state with uniform label weights (trust weights fed
#: the student's NOOP bias on Breakout) and a Q-filter that tolerates gaps up to the margin
#: (δ = 0 stepped aside on 40-70% of Breakout's near-tied states), 10-step returns, DQfD's
#: pre-training on the warm-up.
CPU_TRANSFER: dict[str, Any] = dict(imitation=1.0, imitation_weights="uniform", qfilter=0.8,
                                    n_step=10, pretrain_updates=2_000, handover="coin")
#: The same for the ``classic`` preset (small vector tasks: shorter returns, fewer updates;
#: trust weights and Nair's strict filter δ = 0 measured best on CartPole and MountainCar).
CLASSIC_TRANSFER: dict[str, Any] = dict(imitation=1.0, imitation_weights="trust", qfilter=0.0,
                                        n_step=5, pretrain_updates=500, handover="coin")


@dataclass(frozen=True, slots=True)
class DQNConfig:
    """Everything a DQN run needs besides the env, the tutor and the network.

    Schedules are defined in env steps of the whole run (a resumed run continues them); the
    decays default to fractions of ``total_steps`` (``*_decay_fraction``, half the run), so any
    run length gets whole decays, and :meth:`resolved` turns them into step counts. A warm-up
    or decay longer than the run is warned about (:class:`RunLengthWarning`).
    """

    # --- run length and seed -------------------------------------------------------------
    total_steps: int = 20_000
    """Env steps ``agent.learn()`` runs when called without ``steps``."""
    seed: int = 0
    """Seeds network init, action selection, replay sampling and env resets (episode ``i``
    is reset with a seed derived from ``(seed, i)``, which is what lets a resumed run replay
    an uninterrupted one exactly)."""

    # --- replay and updates ----------------------------------------------------------------
    learning_starts: int = 1_000
    """Warm-up: env steps before the first update. Before it the Q-function is untrained, so
    the tutor gets ``q_values=None`` in its feedback (no accuracy evidence)."""
    buffer_size: int = 50_000
    """Replay capacity in transitions."""
    batch_size: int = 64
    """Transitions per gradient update."""
    train_freq: int = 1
    """One gradient update every ``train_freq`` env steps."""
    target_update_interval: int = 500
    """Env steps between hard copies of the online network into the target network."""
    gamma: float = 0.99
    """Discount factor."""
    lr: float = 1e-3
    """Adam learning rate."""
    adam_eps: float = 1e-7
    """Adam epsilon (1e-7 is the Keras default the paper's Keras-RL used)."""
    double_dqn: bool = True
    """Double DQN target: the online net picks argmax a' (masked), the target net values it."""
    dueling: bool = False
    """Dueling head (value + mean-centred advantage) in the default networks."""
    loss: str = "huber"
    """``"huber"`` (smooth L1 with ``huber_delta``) or ``"mse"``."""
    huber_delta: float = 1.0
    """Huber loss delta (Keras-RL's ``delta_clip``)."""
    max_grad_norm: float | None = 10.0
    """Clip the global gradient norm to this value; ``None`` disables clipping."""
    clip_rewards: bool = False
    """Clip rewards to [-1, 1] for learning (episode returns always report raw scores)."""
    terminal_on_life_loss: bool = False
    """Atari: treat a lost life (``info["lives"]`` decreases) as terminal in the TD target,
    without resetting the game."""
    mlp_hidden: tuple[int, ...] = (128, 128)
    """Hidden layer sizes of the default MLP (vector observations)."""

    # --- exploration -----------------------------------------------------------------------
    epsilon_schedule: str = "linear"
    """Schedule kind for epsilon: ``linear``, ``cosine``, ``exponential`` or ``constant``
    (see :mod:`agents.schedules`; more can be registered)."""
    epsilon_start: float = 1.0
    """Epsilon at step 0."""
    epsilon_end: float = 0.05
    """Epsilon after ``epsilon_decay_steps``."""
    epsilon_decay_steps: int | None = None
    """Steps over which epsilon goes from start to end; ``None`` (default): a fraction of the
    run, ``epsilon_decay_fraction × total_steps`` (rounded down), so any run length gets a
    whole decay. A number is used as given (the ``paper``, ``cpu`` and ``atari`` presets)."""
    epsilon_decay_fraction: float = 0.5
    """The share of ``total_steps`` epsilon decays over while ``epsilon_decay_steps`` is
    ``None`` (SB3's ``exploration_fraction``). Setting it with ``replace``/``--set``/a config
    file without ``epsilon_decay_steps`` in the same change clears ``epsilon_decay_steps``."""

    # --- the tutor (Listing 2) -------------------------------------------------------------
    tau_schedule: str = "linear"
    """Schedule kind for tau, the probability of taking the tutor's action: ``linear`` (the
    paper's), ``cosine`` (the same budget, a flat arrival at ``tau_end``), ``exponential``,
    ``constant``, or the adaptive gates of :mod:`agents.adaptive`,
    whose budget is the linear tau below: ``uncertainty`` (ask where the agent's top-two
    Q-gap is small) and ``performance`` (tutor-led episodes while the tutor's returns beat
    the agent's)."""
    tau_start: float = 1.0
    """Tau at step 0."""
    tau_end: float = 0.0
    """Tau after ``tau_decay_steps``."""
    tau_decay_steps: int | None = None
    """Steps over which tau goes from start to end; ``None`` (default): a fraction of the run,
    ``tau_decay_fraction × total_steps`` (rounded down). A number is used as given."""
    tau_decay_fraction: float = 0.5
    """The share of ``total_steps`` tau decays over while ``tau_decay_steps`` is ``None`` (as
    ``epsilon_decay_fraction``; at the default 20,000 steps both are 10,000 steps)."""
    advise: str = "always"
    """When to ask the tutor: ``"always"`` (every step while a tutor is present, so its
    constrain masks always apply and its accuracy tracker keeps getting feedback) or
    ``"while_tau"`` (only while tau > 0 — cheaper once the tutor is no longer followed, but
    masks and feedback stop with it)."""
    use_masks: bool = True
    """Apply the tutor's constrain masks to every action taken and to the TD target's max."""
    margin_loss: float = 0.0
    """λ of the DQfD large-margin loss on the tutor's transitions (:mod:`agents.margin`),
    each weighted by the learned accuracy of the guides that voted for the action and the
    whole term scaled by the tutoring budget (tau): 0 (default) = off; 1 is a usual value."""
    margin: float = 0.8
    """The margin ``m`` of the supervised losses (DQfD's 0.8): how far the tutor's action's
    Q-value must exceed every other action's before the term is 0."""

    # --- knowledge transfer: the tutor's knowledge into Q (docs/transfer.md) --------------
    imitation: float = 0.0
    """λ of the imitation term (:mod:`agents.imitation`): a large-margin loss towards the
    tutor's advised action on every stored state, the agent's own included (DAgger), each
    weighted by the learned trust of the rules behind it, with no tau factor: trusted rules
    keep shaping Q after the tutor stops acting. 0 = off. Only acts with a tutor."""
    imitation_weights: str = "trust"
    """How each label is weighted in the imitation term: ``"trust"`` (the learned effective
    weight of the rules behind it) or ``"uniform"`` (1; the Q-filter alone steps aside)."""
    qfilter: float | None = 0.0
    """The Q-filter's gap δ: imitation steps aside on a state where the agent's own Q-values
    prefer another action to the tutor's by more than δ (0: Nair et al.'s filter, wherever
    its own Q ranks another action first). ``None``: imitate everywhere."""
    n_step: int = 1
    """TD targets over ``n`` steps of stored rewards (:mod:`agents.nstep`; DQfD uses 10), so
    the rewards of the tutor's play reach the states that earned them sooner. 1: one-step."""
    pretrain_updates: int = 0
    """DQfD's pre-training: gradient updates on the warm-up buffer (the tutor's play when
    tau starts at 1) at step ``learning_starts`` (or ``batch_size``, if the warm-up holds
    less than a minibatch), before the agent acts on its own, with a
    target copy every ``target_update_interval / train_freq`` of them. 0 = none."""
    handover: str = "coin"
    """How the tutor hands over (:mod:`agents.handover`): ``"coin"`` (the paper: each step
    the tutor acts with probability tau) or ``"stretch"`` (JSRL: the tutor plays the first
    tau-fraction of each episode's expected length, the agent the rest)."""

    # --- speed (how the update is computed; only overlap_update changes the order of work) --
    precision: str = "auto"
    """Arithmetic of the update's forward and backward passes: ``"bf16"`` (bfloat16 autocast;
    weights, optimizer state, loss and TD target stay float32), ``"fp32"``, or ``"auto"``
    (default): bf16 for networks with convolutions on a CPU whose flags say it computes bf16
    natively (``avx512_bf16`` / ``amx_bf16``; where the flags can't be read, a cached
    micro-benchmark decides), fp32 otherwise: emulated bf16 is slower than fp32 (docs/speed.md
    has the measurements). ``"bf16-rounded"``: fp32 kernels whose matrix products read and
    return bf16-rounded numbers (:mod:`agents.rounding`) — bf16's arithmetic on a CPU without
    native bf16, slower than fp32 but faster than emulated autocast. Acting always runs in
    fp32. See :mod:`agents.speed`."""
    channels_last: str = "auto"
    """Memory format of convolutional networks: ``"on"`` (channels-last), ``"off"`` (NCHW), or
    ``"auto"`` (default): whichever a micro-benchmark of this network's update found faster
    on this machine (cached per CPU, torch version and network). No effect on networks
    without 2-D convolutions. ``true``/``false`` are read as on/off."""
    fused_adam: bool = True
    """Use Adam's fused implementation (one kernel for all parameters) instead of its
    per-tensor loop; same algorithm, float rounding aside."""
    update_threads: int = 0
    """Torch threads for in-process updates; 0 (default) decides: one for networks without
    convolutions (small networks are fastest on one), else torch's setting capped by the
    cores no other process is using (threads on a core another process holds slow down
    sharply: docs/speed.md). The forked update process always runs one thread, so a value
    above 1 moves the updates in-process."""
    flush_denormal: bool = True
    """Flush denormal floats to zero while ``learn()`` runs (x86 FTZ/DAZ, in the update and in
    the loop, your knowledge functions included; the setting it found is restored after).
    Adam's moments for weights whose gradient stays 0 (dead units) decay through the denormal
    range, where CPU float arithmetic is many times slower, and a long run's updates slow down
    (measured in docs/speed.md, ``bench/denormals.py``). Values below 1.2e-38 become 0 — far
    below anything Adam's epsilon lets matter."""
    overlap_update: str = "auto"
    """The overlapped schedule: each gradient update runs while the loop takes the next
    ``train_freq`` env steps, which act with the weights from before that update — one
    update (``train_freq`` steps) older than in the sequential loop, as in asynchronous DQNs
    (an update is finished early, so acting catches up, at a target copy, a checkpoint and
    the end of ``learn``). The update then runs in a forked child process
    (:mod:`agents.updaters`, :mod:`agents.overlap`; a thread would not help: the loop holds
    Python's GIL) when a core is free for it, else in-process: the numbers are the same
    either way, so a seeded run is exactly reproducible whatever the machine's load.
    ``"on"`` (always fork when possible), ``"off"`` (the textbook order, in-process), or
    ``"auto"`` (default): the overlapped schedule for networks with convolutions, forked only
    while :func:`agents.speed.free_cores` finds ~2 free cores at ``learn()`` start and the
    update process is not starved later, and never for a network whose forward draws random
    numbers (Dropout, noisy layers: two processes would draw them); the sequential loop for
    MLPs, where the hand-off costs more than it saves."""

    # --- evaluation and bookkeeping --------------------------------------------------------
    eval_epsilon: float = 0.05
    """Epsilon of ``agent.evaluate()`` (the paper's test epsilon)."""
    checkpoint_interval: int = 10_000
    """Run folders: write a checkpoint at the first episode end after every this many steps
    (and always at the end of a run). With the overlapped schedule a checkpoint finishes the
    update in flight early (acting catches up there), so this is part of the order of work:
    a seeded run replays exactly at the same value (a resume may change it, with a note)."""
    log_interval: int = 1_000
    """Run folders: write a metrics line every this many steps (episodes are always logged)."""
    checkpoint_replay: bool = True
    """Checkpoints include the replay buffer (needed for a resumed run to equal an
    uninterrupted one). False keeps checkpoints small (the paper's 1M 105×105 frames are
    10.3 GiB); a resumed run then starts with an empty buffer."""

    preset: str = field(default="classic")
    """Which preset these values started from (informational). ``DQNConfig()`` itself reads
    ``classic``, the preset nearest to it (``classic()`` is these defaults plus the knowledge
    transfer, :data:`CLASSIC_TRANSFER`): the transfer fields in config.json say which it
    was."""

    def __post_init__(self) -> None:
        check_fields(self)
        if self.preset not in PRESETS:  # (informational, but a wrong name mislabels the run)
            guess = closest(str(self.preset), list(PRESETS))
            hint = f" (did you mean {guess!r}?)" if guess else ""
            raise ConfigError(f"preset must be one of {', '.join(PRESETS)}, got "
                              f"{self.preset!r}{hint}; the values come from the preset's "
                              f"constructor (DQNConfig.cpu(), knowfn train --preset cpu): "
                              f"setting the field alone only relabels them")
        for message in run_length_problems(self):
            warnings.warn(message, RunLengthWarning,
                          stacklevel=caller_level((__file__, dataclasses.__file__, "<string>")))

    # --- presets ---------------------------------------------------------------------------
    @classmethod
    def classic(cls, **overrides: Any) -> DQNConfig:
        """Small vector-observation tasks (CartPole): the defaults plus knowledge transfer
        (:data:`CLASSIC_TRANSFER`; it acts only with a tutor, n-step returns aside)."""
        return cls(**{**CLASSIC_TRANSFER, **overrides})

    @classmethod
    def autoscale(cls, **overrides: Any) -> DQNConfig:
        """``envs_autoscale`` (issue 18's experiment, docs/autoscale.md): ``classic`` with
        its knowledge transfer, a 128×128 dueling MLP, gamma 0.95 (episodes are 720–1,440
        30-second intervals and a replica starts in 3: a 20-step horizon is enough, and it
        trains faster than 0.99), lr 1e-3, batch 64, an update every 4 steps, epsilon 1 →
        0.05 and tau 1 → 0 over the first half of the run, greedy evaluation; 100,000 steps."""
        values: dict[str, Any] = dict(
            total_steps=100_000, mlp_hidden=(128, 128), dueling=True, gamma=0.95, lr=1e-3,
            batch_size=64, train_freq=4, learning_starts=1_000, target_update_interval=500,
            epsilon_start=1.0, epsilon_end=0.05, epsilon_decay_fraction=0.5,
            tau_start=1.0, tau_end=0.0, tau_decay_fraction=0.5, eval_epsilon=0.0,
            preset="autoscale")
        _override(values, overrides)
        return cls.classic(**values)

    @classmethod
    def paper(cls, **overrides: Any) -> DQNConfig:
        """Table 1 of Tutor4RL (AAAI-MAKE 2020) for Breakout.

        From the paper: epsilon 0.3 → 0.1 linearly over 1.75M steps, gamma 0.99, 50,000
        warm-up steps, Adam lr 0.00025, tau 1 → 0 linearly over 1.5M steps, 1.75M steps.
        From Keras-RL (``DQNAgent`` defaults and its ``examples/dqn_atari.py``, which the paper
        modified): replay 1M, batch 32, train every 4 steps, hard target update every 10,000
        steps, Double DQN on (Keras-RL's default), no dueling, Huber loss with delta 1
        (``delta_clip=1``), rewards clipped to [-1, 1] (``AtariProcessor``), Adam epsilon 1e-7
        (Keras), no gradient clipping, no life-loss signal, test epsilon 0.05.
        """
        values: dict[str, Any] = dict(
            total_steps=1_750_000, learning_starts=50_000, buffer_size=1_000_000,
            batch_size=32, train_freq=4, target_update_interval=10_000, gamma=0.99,
            lr=0.00025, adam_eps=1e-7, double_dqn=True, dueling=False, loss="huber",
            huber_delta=1.0, max_grad_norm=None, clip_rewards=True,
            terminal_on_life_loss=False,
            epsilon_schedule="linear", epsilon_start=0.3, epsilon_end=0.1,
            epsilon_decay_steps=1_750_000,
            tau_schedule="linear", tau_start=1.0, tau_end=0.0, tau_decay_steps=1_500_000,
            eval_epsilon=0.05, checkpoint_interval=50_000, log_interval=10_000,
            preset="paper",
        )
        _override(values, overrides)
        return cls(**values)

    @classmethod
    def cpu(cls, total_steps: int = 100_000, **overrides: Any) -> DQNConfig:
        """Table 1 scaled to a run of ``total_steps`` that a 2-core CPU can afford.

        What stays as in :meth:`paper`: the network, batch 32, train every 4 steps, gamma,
        Adam lr 2.5e-4, Huber loss, clipped rewards, Double DQN, epsilon 0.3 → 0.1 linearly
        over the whole run. What is scaled, and why: the warm-up is 5% of the run (the
        paper's 50k of 1.75M is 2.9%, too few updates' worth of data at 100k), the replay
        holds the whole run, the target network is copied every 2% of the run (10k of 1.75M
        is 0.6%: at 100k steps that would be only ~140 updates between copies), and tau decays
        1 → 0 over the first half of the run instead of 86% of it, so the learned policy has
        half the run to stand on its own before it is evaluated alone.
        """
        given: Any = total_steps  # (callers pass what they have: a float, a string...)
        if isinstance(given, bool) or not isinstance(given, numbers.Integral):
            fix = f"; write {int(given)}" if isinstance(given, float) and given.is_integer() \
                else ""
            raise ConfigError(f"total_steps must be an integer, got {total_steps!r}{fix}")
        t = int(total_steps)
        if t <= 0:
            raise ConfigError(f"total_steps must be > 0, got {total_steps!r}")
        values: dict[str, Any] = dict(
            total_steps=t, learning_starts=max(1_000, t // 20), buffer_size=min(1_000_000, t),
            target_update_interval=max(500, t // 50), epsilon_decay_steps=t,
            tau_decay_steps=max(1, t // 2), checkpoint_interval=max(5_000, t // 10),
            log_interval=max(1_000, t // 50), **CPU_TRANSFER,
        )
        _override(values, overrides)
        values["preset"] = "cpu"
        return cls.paper(**values)

    @classmethod
    def atari(cls, **overrides: Any) -> DQNConfig:
        """The common Atari DQN setting (Mnih et al. 2015 as in CleanRL's ``dqn_atari.py``):
        epsilon 1 → 0.01 over 10% of 10M steps, 80k warm-up, lr 1e-4, target every 1,000
        steps, life loss as terminal; tau 1 → 0 over the first 10% of the run."""
        values: dict[str, Any] = dict(
            total_steps=10_000_000, learning_starts=80_000, buffer_size=1_000_000,
            batch_size=32, train_freq=4, target_update_interval=1_000, gamma=0.99, lr=1e-4,
            adam_eps=1e-8, double_dqn=False, loss="huber", max_grad_norm=10.0,
            clip_rewards=True, terminal_on_life_loss=True,
            epsilon_start=1.0, epsilon_end=0.01, epsilon_decay_steps=1_000_000,
            tau_start=1.0, tau_end=0.0, tau_decay_steps=1_000_000,
            checkpoint_interval=50_000, log_interval=10_000, preset="atari",
        )
        _override(values, overrides)
        return cls(**values)

    @classmethod
    def preset_named(cls, name: str, **overrides: Any) -> DQNConfig:
        """``classic``, ``paper``, ``cpu``, ``atari`` or ``autoscale`` (``cpu`` scales to
        ``total_steps``)."""
        if name not in PRESETS:
            raise ConfigError(f"unknown preset {name!r}; expected one of {', '.join(PRESETS)}")
        factory = getattr(cls, name)
        result: DQNConfig = factory(**overrides)
        return result

    # --- conversions -----------------------------------------------------------------------
    def replace(self, **changes: Any) -> DQNConfig:
        """A copy with some fields changed (validated like the constructor). A ``*_fraction``
        changed without its ``*_decay_steps`` makes that schedule a fraction of the run."""
        unknown = sorted(set(changes) - set(self.field_names()))
        if unknown:
            raise ConfigError(unknown_fields_message(unknown, self.field_names()))
        for kind in ("epsilon", "tau"):
            if f"{kind}_decay_fraction" in changes:
                changes.setdefault(f"{kind}_decay_steps", None)
        return dataclasses.replace(self, **changes)

    def decay_steps(self, kind: str) -> int:
        """Steps over which ``kind`` (``"epsilon"`` or ``"tau"``) decays in this run: the
        ``*_decay_steps`` field, or its fraction of ``total_steps`` when that is ``None``."""
        steps: int | None = getattr(self, f"{kind}_decay_steps")
        if steps is not None:
            return steps
        return int(getattr(self, f"{kind}_decay_fraction") * self.total_steps)

    def resolved(self) -> DQNConfig:
        """This config with both decays as step counts (``self`` when they already are): what
        the agent runs and a run folder records, so a resumed run keeps its schedules."""
        if self.epsilon_decay_steps is not None and self.tau_decay_steps is not None:
            return self
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RunLengthWarning)  # (said when self was made)
            return dataclasses.replace(self, epsilon_decay_steps=self.decay_steps("epsilon"),
                                       tau_decay_steps=self.decay_steps("tau"))

    @classmethod
    def field_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    def to_dict(self) -> dict[str, Any]:
        out = dataclasses.asdict(self)
        out["mlp_hidden"] = list(self.mlp_hidden)
        return out

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=True)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> DQNConfig:
        """From :meth:`to_dict` (a run's config.json); SB3's names are read as knowfn's."""
        values = apply_aliases(data)
        unknown = sorted(set(values) - set(cls.field_names()))
        if unknown:
            raise ConfigError(unknown_fields_message(unknown, cls.field_names()))
        return cls(**values)  # (check_fields reads mlp_hidden's list as its tuple)

    def with_overrides(self, assignments: list[str]) -> DQNConfig:
        """Apply ``name=value`` strings (the CLI's ``--set``), parsed by the field's type;
        SB3's names (``learning_rate``, ``exploration_fraction``...) are read as knowfn's."""
        return self.replace(**self.parse_overrides(assignments))

    @classmethod
    def parse_overrides(cls, assignments: list[str]) -> dict[str, Any]:
        """``--set`` strings → field values (errors name the field and what it expects).
        ``preset`` is refused: setting it changes no value, only the run's label."""
        changes = parse_assignments(assignments, typing.get_type_hints(cls), cls.field_names())
        if "preset" in changes:
            raise ConfigError(f"--set preset={changes['preset']}: a preset is chosen with "
                              f"--preset NAME (it sets that preset's values); --set preset= "
                              f"would only relabel these")
        return changes


def _checked_init(init: Any) -> Any:
    """The dataclass ``__init__`` with unknown keywords refused as :meth:`DQNConfig.replace`
    refuses them ("did you mean 'lr' (SB3's name: learning_rate)"), not as Python's bare
    "unexpected keyword argument"; the presets pass their overrides through it too."""
    @functools.wraps(init)
    def checked(self: DQNConfig, *args: Any, **kwargs: Any) -> None:
        unknown = sorted(set(kwargs) - set(DQNConfig.field_names()))
        if unknown:
            raise ConfigError(unknown_fields_message(unknown, DQNConfig.field_names()))
        init(self, *args, **kwargs)

    return checked


DQNConfig.__init__ = _checked_init(DQNConfig.__init__)  # type: ignore[method-assign]


def _override(values: dict[str, Any], overrides: Mapping[str, Any]) -> None:
    """A preset's ``values`` with the caller's ``overrides``: as :meth:`DQNConfig.replace`
    does, a ``*_decay_fraction`` given without its ``*_decay_steps`` drops the preset's steps
    (which would win over the fraction), so the schedule is that fraction of the run."""
    for kind in ("epsilon", "tau"):
        if f"{kind}_decay_fraction" in overrides and f"{kind}_decay_steps" not in overrides:
            values.pop(f"{kind}_decay_steps", None)
    values.update(overrides)
