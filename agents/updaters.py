"""Where the gradient updates run: one interface, three behaviours, and the plan that picks.

The loop (:meth:`agents.dqn.DQN.learn`) holds one :class:`Updater` and never asks which kind:

1. **sequential** (:class:`InProcess`, ``lagged=False``): ``submit`` computes the update now
   and the loop acts with the online network — the textbook order (``overlap_update="off"``,
   and MLPs under ``"auto"``).
2. **overlapped, in-process** (:class:`InProcess`, ``lagged=True``): the loop's next
   ``train_freq`` steps act with the weights from before the submitted update, which is
   *finished* (computed and accounted) at the next ``submit``, a target copy, a checkpoint or
   the end of ``learn``: weights one update older than in (1). Chosen by :func:`choose` (no
   free core, ``fork`` refused, ``update_threads > 1``), it *defers* the update to its finish
   and acts with the online network, which then still holds the weights from before it: no
   copy at all, so under contention it costs what (1) costs. After a starved update process
   hands over mid-run it computes the update at once and keeps the loop's acting copy one
   update behind instead (a copy of the weights per update).
3. **overlapped, forked** (:class:`Forked`): the same schedule, the update computed in a
   forked child (:mod:`agents.overlap`) while the loop takes those steps.

(2) and (3) give the same numbers — the same minibatches, coefficients and finishing points,
the same arithmetic on the same (page-aligned) memory — so a seeded run is reproducible
whatever the machine's load, and :class:`Forked` can hand over to (2) at any update.

The interface: ``submit(step, batch, coef)`` starts (or runs) the update of env step ``step``
on ``batch`` with margin coefficient ``coef``; ``finish()`` waits for the update in flight;
``acting_net`` is the network to act with (read it again after either); ``close()`` finishes,
brings the optimizer state home and stops any child (the updater can be used again);
``state_dict()`` is the learner's state plus the acting copy. Each finished update's
:class:`agents.learner.UpdateStats` goes to the ``account`` callback.

:func:`choose` decides, at each ``learn()`` start, which updater the loop holds, with how many
threads, and records why in the :class:`agents.speed.SpeedPlan`.
"""

from __future__ import annotations

import copy
import warnings
from collections.abc import Callable, Mapping
from typing import TYPE_CHECKING, Any

import torch
from torch import nn

from agents import overlap, speed
from agents.learner import Learner, UpdateStats

if TYPE_CHECKING:
    from agents.batch import Batch
    from agents.config import DQNConfig

Account = Callable[[UpdateStats], None]
"""Receives the stats of each finished update (the agent counts and averages them)."""


class Updater:
    """The common part; see the module docstring."""

    fork_refused = False
    """The platform refused to fork an update process (planning remembers it)."""

    def __init__(self, learner: Learner, acting_net: nn.Module, account: Account) -> None:
        self.learner = learner
        self.acting_net = acting_net
        self.account = account

    def submit(self, step: int, batch: Batch, coef: float, *, pretraining: bool = False) -> None:
        """Start (or run) the update of env step ``step``; ``pretraining``: one of
        pre-training's updates (:mod:`agents.pretrain`: the imitation without its Q-filter)."""
        raise NotImplementedError

    def finish(self, *, raise_errors: bool = True) -> None:
        """Wait for the update in flight, if any, and account it; acting catches up."""

    def close(self, *, raise_errors: bool = True) -> None:
        """Finish, and leave the learner complete (nothing runs elsewhere afterwards)."""
        self.finish(raise_errors=raise_errors)

    def state_dict(self) -> dict[str, Any]:
        """The learner's state plus ``act_net``, the acting copy (None when the loop acts
        with the online network). No update may be in flight (:meth:`finish` first)."""
        out = self.learner.state_dict()
        out["act_net"] = None if self.acting_net is self.learner.q_net \
            else self.acting_net.state_dict()
        return out

    def load_acting(self, act_net: Mapping[str, Any] | None, q_net: Mapping[str, Any]) -> None:
        """Load the acting copy (``act_net``, or the online weights ``q_net`` when the
        checkpoint has none or only the weights are wanted)."""
        if self.acting_net is not self.learner.q_net:
            self.acting_net.load_state_dict(act_net if act_net is not None else q_net)


class InProcess(Updater):
    """Updates in this process, on ``plan.update_threads`` torch threads: sequential, or
    (``lagged``) the overlapped schedule with the acting weights one update behind — deferred
    when ``acting_net`` is the online network itself, else with a copy (module docstring)."""

    def __init__(self, learner: Learner, acting_net: nn.Module, account: Account,
                 plan: speed.SpeedPlan, *, lagged: bool) -> None:
        super().__init__(learner, acting_net if lagged else learner.q_net, account)
        self.plan = plan
        self.lagged = lagged
        self.deferred = lagged and acting_net is learner.q_net
        self._held: UpdateStats | None = None  # copy mode: computed, not yet finished
        # deferred: not yet computed
        self._deferred: tuple[int, Batch, float, bool] | None = None

    def submit(self, step: int, batch: Batch, coef: float, *, pretraining: bool = False) -> None:
        if not self.lagged:
            self.account(self._step(step, batch, coef, pretraining))
            return
        self.finish()
        if self.deferred:  # (the replay's batch buffers alternate: this one stays intact)
            self._deferred = (step, batch, coef, pretraining)
        else:
            self._held = self._step(step, batch, coef, pretraining)

    def finish(self, *, raise_errors: bool = True) -> None:
        deferred = self._deferred
        if deferred is not None:
            self._deferred = None
            try:
                self.account(self._step(*deferred))
            except BaseException:
                if raise_errors:
                    raise
            return
        held = self._held
        if held is None:
            return
        self._held = None
        self.account(held)
        with torch.no_grad():  # acting catches up with the online net
            torch._foreach_copy_(list(self.acting_net.state_dict().values()),
                                 list(self.learner.q_net.state_dict().values()))

    def _step(self, step: int, batch: Batch, coef: float, pretraining: bool) -> UpdateStats:
        threads = self.plan.update_threads
        before = torch.get_num_threads()
        if threads == before:
            return self.learner.step(batch, coef, step, pretraining=pretraining)
        torch.set_num_threads(threads)
        try:
            return self.learner.step(batch, coef, step, pretraining=pretraining)
        finally:
            torch.set_num_threads(before)


class Forked(Updater):
    """The overlapped schedule with the update in a forked child (:mod:`agents.overlap`),
    started at the first ``submit``. Where it cannot start, or (``overlap_update="auto"``)
    the child is starved of CPU, it hands over to :class:`InProcess` (lagged) for the rest of
    this ``learn()`` call, with the same numbers, and says so."""

    def __init__(self, learner: Learner, acting_net: nn.Module, account: Account,
                 plan: speed.SpeedPlan, config: DQNConfig,
                 in_child: Callable[[], None] | None = None) -> None:
        super().__init__(learner, acting_net, account)
        self.plan, self.config = plan, config
        self.in_child = in_child
        """Run first in the update process (:class:`agents.overlap.UpdateProcess`)."""
        self.child: overlap.UpdateProcess | None = None
        self._last_step = 0
        self._watch = speed.StarvationWatch()
        self._handed: InProcess | None = None
        self._monitor = speed.CoreMonitor()
        self._since_check = 0
        self._refork_due = False
        self._warned = False

    def submit(self, step: int, batch: Batch, coef: float, *, pretraining: bool = False) -> None:
        self._last_step = step
        if self._refork_due and self._refork(step, batch, coef, pretraining):
            return
        if self._handed is None and self.child is None:
            next_target = self.learner.next_target(batch)
            if not self._start(batch, next_target):
                self._hand_over("the update process cannot start")
        else:
            next_target = None
        if self._handed is not None:
            self._handed.submit(step, batch, coef, pretraining=pretraining)
            self._check_cores()
            return
        child = self.child
        assert child is not None
        # into the buffers the update in flight is not reading; the target net's forward
        # runs here, while the update process is busy with the previous update
        child.stage(batch, next_target if next_target is not None
                    else self.learner.next_target(batch))
        self.finish()  # (which may hand the updates over to this process)
        if self._handed is not None:
            self._handed.submit(step, batch, coef, pretraining=pretraining)
        else:
            # Double DQN's online forward of s' runs here too, while the update process runs
            # the forward of s: the acting copy now holds exactly the weights it starts from
            child.submit(step, coef, early=(lambda: self.learner.next_online(
                batch, self.acting_net)) if self.config.double_dqn else None,
                pretraining=pretraining)

    def finish(self, *, raise_errors: bool = True) -> None:
        if self._handed is not None:
            self._handed.finish(raise_errors=raise_errors)
            return
        child = self.child
        if child is None or not child.busy:
            return
        try:  # (clean-up after an error or interrupt: never wait for ever)
            self.account(UpdateStats(*child.result(None if raise_errors else overlap.STOP_WAIT)))
        except BaseException:
            if raise_errors:
                raise
        self.acting_net = child.acting  # the weights that update produced
        starved = self._watch.add(*child.last_times)
        if starved and self.config.overlap_update == "auto":
            ratio = self._watch.ratios[-1]
            self._hand_over(f"the update process got {ratio:.0%} of a core: another process "
                            f"holds it")
            self._monitor.free()  # from now on: fork again once a core is free
            if not self._warned:
                self._warned = True
                warnings.warn(f"overlap_update: {self.plan.update_why}; updating in-process "
                              f"from step {self._last_step} on, until a core is free again "
                              f"(same results either way)", RuntimeWarning, stacklevel=4)

    def _check_cores(self) -> None:
        """While handed over for want of a core (``auto``), check every 64 updates whether
        one is free again; the next ``submit`` then forks (the numbers do not change)."""
        if self.config.overlap_update != "auto" or self.fork_refused:
            return
        self._since_check += 1
        if self._since_check < 64:
            return
        self._since_check = 0
        free = self._monitor.free()
        if free is not None and free >= speed.CORES_FOR_OVERLAP:
            self._refork_due = True
            self.plan.update, self.plan.update_why = "forked", f"{free:.1f} free cores again"
            self.plan.update_threads = 1

    def _refork(self, step: int, batch: Batch, coef: float, pretraining: bool) -> bool:
        """Fork a new update process and take the updates back from the in-process
        updater; its update in flight finishes at the usual point (before this one starts),
        so the numbers are those of either alone."""
        self._refork_due = False
        handed = self._handed
        assert handed is not None
        next_target = self.learner.next_target(batch)
        if not self._start(batch, next_target):
            return False
        child = self.child
        assert child is not None
        self._handed = None
        child.stage(batch, next_target)
        handed.finish()
        child.submit(step, coef, early=(lambda: self.learner.next_online(
            batch, self.acting_net)) if self.config.double_dqn else None, pretraining=pretraining)
        return True

    def close(self, *, raise_errors: bool = True) -> None:
        """Finish (its error, if any, is raised unless ``raise_errors`` is False), copy the
        child's optimizer state home, stop the child."""
        try:
            self.finish(raise_errors=raise_errors)
            try:  # after Ctrl-C too: the agent stays consistent for the next learn()
                self._pull_optimizer(None if raise_errors else overlap.STOP_WAIT)
            except BaseException as exc:  # (raise_errors=False: the error being handled
                if raise_errors:          # goes on, and this one is said)
                    raise
                if self.child is not None:
                    warnings.warn(f"the update process's optimizer state could not be "
                                  f"brought back ({type(exc).__name__}: {exc}); a later "
                                  f"learn() would restart Adam's moments from this "
                                  f"process's copy, possibly empty: for the exact state, "
                                  f"resume from the last checkpoint (knowfn train "
                                  f"--resume, or DQN.restore)", RuntimeWarning, stacklevel=3)
        finally:
            self._stop()

    def state_dict(self) -> dict[str, Any]:
        self._pull_optimizer()
        return super().state_dict()

    def _start(self, like: Batch, like_target: torch.Tensor) -> bool:
        """Fork the update process; where that is impossible (a daemonic multiprocessing
        worker may not have children, a sandbox may forbid fork) warn and say so."""
        try:
            self.child = overlap.UpdateProcess(self.learner, self.acting_net, like, like_target,
                                               1, self.config.flush_denormal, self.in_child)
        except (AssertionError, OSError) as exc:
            warnings.warn(f"overlap_update: cannot start the update process ({exc}); "
                          f"updating in-process instead (set overlap_update='off' to "
                          f"silence this)", RuntimeWarning, stacklevel=4)
            self.fork_refused = True
            return False
        self._watch = speed.StarvationWatch()
        return True

    def _hand_over(self, why: str) -> None:
        """Run the rest of the updates in-process (same numbers); nothing is in flight."""
        self._pull_optimizer()
        self._stop()
        self.plan.update, self.plan.update_why = "in-process", why
        self.plan.update_threads = self.config.update_threads or 1
        self._handed = InProcess(self.learner, self.acting_net, self.account, self.plan,
                                 lagged=True)

    def _pull_optimizer(self, timeout: float | None = None) -> None:
        """Copy the update process's optimizer state into the learner's optimizer (and
        account an update whose reply came late, so the two agree)."""
        child = self.child
        if child is not None:
            self.learner.optimizer.load_state_dict(child.optimizer_state(timeout))
            if child.late_result is not None:
                self.account(UpdateStats(*child.late_result))
                child.late_result = None
                self.acting_net = child.acting

    def _stop(self) -> None:
        child, self.child = self.child, None
        if child is not None:
            child.close()


def choose(plan: speed.SpeedPlan, config: DQNConfig, previous: Updater, *, overlapped: bool,
           small_net: bool, in_child: Callable[[], None] | None = None) -> Updater:
    """The updater for a ``learn()`` call, planned now (:mod:`agents.speed`; ``plan`` records
    what was chosen and why). ``previous``: the agent's updater so far (closed), whose
    learner, acting copy and account the new one takes over; ``in_child``: see
    :class:`Forked`."""
    learner, account = previous.learner, previous.account
    torch_threads = torch.get_num_threads()
    if not overlapped:
        plan.update, plan.update_why = "in-process", (
            "overlap_update=off" if config.overlap_update == "off"
            else "no convolutions: an MLP update costs less than the hand-off")
        if config.update_threads:
            plan.update_threads = config.update_threads
        elif small_net or torch_threads == 1:
            plan.update_threads = 1  # small networks: the fastest, and immune to contention
        else:  # never more threads than free cores: that collapses 3-10x
            free = speed.free_cores_cached()
            plan.update_threads = max(1, min(torch_threads, int(free + 0.25)))
        plan.loop_threads = 1 if small_net else plan.update_threads
        return InProcess(learner, learner.q_net, account, plan, lagged=False)
    acting = previous.acting_net
    if acting is learner.q_net:  # (after a deferred updater) a separate copy to fork with
        acting = copy.deepcopy(learner.q_net)
    for m in (learner.q_net, learner.target_net, learner.target_bf16, acting):
        if m is not None:  # page-aligned, as in the update process: the same float results
            overlap.share(m)
    plan.loop_threads = 1
    plan.update_threads = 1
    refused = previous.fork_refused
    if not overlap.available() or refused:
        plan.update, plan.update_why = "in-process", "this platform cannot fork"
    elif config.update_threads > 1:
        plan.update, plan.update_why = "in-process", (
            f"update_threads={config.update_threads}: a forked update process runs one "
            f"thread (OpenMP deadlocks in a child forked after its pool started)")
        plan.update_threads = config.update_threads
    elif config.overlap_update == "on":
        plan.update, plan.update_why = "forked", "overlap_update=on"
    elif learner.draws_random:
        plan.update, plan.update_why = "in-process", (
            "the network's forward draws random numbers (Dropout, noisy layers): forked, it "
            "would draw them in two processes, and the run would depend on the machine's "
            "load (overlap_update=on forks anyway)")
    else:
        free = speed.free_cores_cached()
        if free >= speed.CORES_FOR_OVERLAP:
            plan.update, plan.update_why = "forked", f"{free:.1f} free cores"
        else:
            plan.update, plan.update_why = "in-process", (
                f"{free:.1f} free cores: the update process needs a core of its own")
    chosen: Updater = Forked(learner, acting, account, plan, config, in_child) \
        if plan.update == "forked" else InProcess(learner, learner.q_net, account, plan,
                                                  lagged=True)
    chosen.fork_refused = refused
    return chosen
