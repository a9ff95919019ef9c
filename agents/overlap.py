"""The update process: a :class:`agents.learner.Learner`'s gradient steps in a forked child.

Why a process and not a thread: the update is ~20 ms of torch kernels, but each of its ~150
operators takes Python's GIL to dispatch, and the training loop (env wrappers, the tutor, the
replay) holds the GIL most of the time it runs. Measured on 2 cores by ``bench/gil_update.py``
(the numbers are in docs/speed.md), an update in a thread stretches several times next to env
steps and far more next to a pure-Python loop.
A forked child has its own interpreter, so the update and the loop really run on two cores.

How: before the fork the learner's online network, its target network (and bf16 shadow) and
two copies of the acting network are moved into anonymous shared mappings (``mmap``, in place:
the same ``Parameter`` objects, new storage), and two minibatch buffers are allocated there.
Anonymous mappings, not ``Tensor.share_memory_()``: those live in ``/dev/shm``, which Docker
caps at 64 MiB by default, and running out of it there is a SIGBUS, not an error. The child
(forked: nothing is pickled, any network class works) serves the learner it was given; it
first runs ``in_child`` (the agent drops its replay, env and tutor there, so that the parent
rewrites those pages without copy-on-write duplicates where ``MADV_DONTFORK`` does not keep
them out of the child already: :func:`agents.replay.stored_array`) and waits on a pipe; the
parent writes the next minibatch into the idle buffer, waits for the update in flight,
switches its acting network to the copy the child just refreshed, and starts the next update.
The child's Adam updates the shared online weights in place and then copies them into the
acting copy the parent is not using, so the parent never reads a half-written tensor.

The optimizer's state lives in the child while it runs and is copied back on demand
(:meth:`UpdateProcess.optimizer_state`: checkpoints, end of ``learn``), so the parent's learner
is complete and checkpointable whenever no update is in flight. The child ignores SIGINT
(Ctrl-C reaches the whole process group; the parent finishes the update in flight and stops
the child itself) and exits when the pipe closes (the parent died). Needs the ``fork`` start
method (Linux, macOS); elsewhere :func:`available` is False and the agent updates in-process
(:mod:`agents.updaters` decides).
"""

from __future__ import annotations

import contextlib
import copy
import gc
import io
import mmap
import multiprocessing as mp
import multiprocessing.connection
import signal
import time
import traceback
import weakref
from collections.abc import Callable
from dataclasses import fields
from typing import TYPE_CHECKING, Any

import torch
from torch import nn

from agents.errors import AgentError, NonFiniteError

if TYPE_CHECKING:
    from agents.batch import Batch
    from agents.learner import Learner

_SHARED: weakref.WeakSet[nn.Module] = weakref.WeakSet()  # not an attribute: deepcopy keeps those


def available() -> bool:
    """Whether this platform can fork (the overlapped update needs it)."""
    return "fork" in mp.get_all_start_methods()


def shared_empty_like(t: torch.Tensor) -> torch.Tensor:
    """An uninitialised tensor with ``t``'s shape, dtype and strides in an anonymous shared
    mapping: a forked child and its parent see the same memory."""
    n = max(1, t.untyped_storage().nbytes() // t.element_size())
    flat = torch.frombuffer(mmap.mmap(-1, n * t.element_size()), dtype=t.dtype, count=n)
    return torch.as_strided(flat, t.size(), t.stride(), t.storage_offset())


def share(module: nn.Module) -> nn.Module:
    """Move ``module``'s parameters and buffers into shared mappings, in place (the same
    objects, so optimizers keep working); once per module. Returns the module."""
    if module not in _SHARED:
        with torch.no_grad():
            for t in (*module.parameters(), *module.buffers()):
                shared = shared_empty_like(t.data)
                shared.copy_(t.data)
                t.data = shared
        _SHARED.add(module)
    return module


STOP_WAIT = 10.0
"""Seconds :meth:`UpdateProcess.close` waits for the child to stop before it kills it."""


class UpdateProcess:
    """A child process that runs ``learner.step`` on shared weights.

    ``UpdateProcess(learner, acting, like, like_target, threads=1, flush_denormal=True,
    in_child=None)`` forks now; ``acting`` is the network the parent acts with, ``like`` a
    minibatch whose shapes and dtypes every later one has (``like_target``: its target-net
    values). Then per update: ``stage(batch, next_target)`` (while the previous one may still run),
    ``result()`` for the previous one, ``submit(step, coef)``. One update is in flight at
    most; ``optimizer_state()`` between updates; ``close()`` at the end. :attr:`acting` is
    ``acting`` at first, then the copy the child refreshed after each update.
    """

    def __init__(self, learner: Learner, acting: nn.Module, like: Batch,
                 like_target: torch.Tensor, threads: int = 1,
                 flush_denormal: bool = True,
                 in_child: Callable[[], None] | None = None) -> None:
        for m in (learner.q_net, learner.target_net, learner.target_bf16, acting):
            if m is not None:
                share(m)
        self._acting = (acting, share(copy.deepcopy(acting)))
        self._slot = 0  # the acting copy the parent uses; the child writes the other
        self._batches = tuple({f.name: shared_empty_like(getattr(like, f.name))
                               for f in fields(like)
                               if isinstance(getattr(like, f.name), torch.Tensor)}
                              for _ in range(2))
        for b in self._batches:  # the target net's Q(s', ·), computed by the parent
            b["next_target"] = shared_empty_like(like_target)
            b["next_online"] = shared_empty_like(like_target)
        self._staged = self._running = 0
        ctx = mp.get_context("fork")
        self._conn, child_conn = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, name="knowfn-update", daemon=True,
                                 args=(learner, child_conn, self._batches, self._acting, threads,
                                       flush_denormal, in_child, self._conn))
        self._proc.start()
        child_conn.close()
        self._busy = False
        self._online_due = False
        self._late = False  # result() timed out: the next reply may be that update's
        self.late_result: tuple[float, ...] | None = None
        """Stats of an update whose reply came after result() gave up (clean-up only)."""
        self.last_times = (0.0, 0.0)
        """(CPU seconds, wall seconds) the last update took in the child: a starved child
        (another process holds its core) shows a CPU share far below 1."""

    @property
    def acting(self) -> nn.Module:
        return self._acting[self._slot]

    def stage(self, batch: Batch, next_target: torch.Tensor) -> None:
        """Copy ``batch`` and the target net's values for it into the buffers the update in
        flight is not reading."""
        self._staged = 1 - self._running if self._busy else self._running
        buffer = self._batches[self._staged]
        buffer["next_target"].copy_(next_target)
        for f in fields(batch):
            value, buf = getattr(batch, f.name), buffer.get(f.name)
            if buf is not None:
                buf.copy_(value)
            elif isinstance(value, torch.Tensor):
                raise AgentError(f"replay batch field {f.name!r} appeared after the first "
                                 f"batch; a replay buffer must return the same fields")

    def submit(self, step: int, margin_coef: float,
               early: Callable[[], torch.Tensor] | None = None, *,
               pretraining: bool = False) -> None:
        """Start the update of ``step`` on the staged minibatch. ``early``, when given,
        computes Double DQN's online Q(s', ·) here while the child runs the forward of s;
        the child waits for it before its loss (one message, sent even if ``early`` fails,
        whose error then ends the update in the child and is raised here)."""
        assert not self._busy, "one update in flight at most"
        self._running = self._staged
        self._busy = True  # (before the send: an interrupt after it must not lose the reply)
        self._online_due = early is not None  # (until sent: the clean-up sends it otherwise)
        ok = False
        try:  # (the send inside: an interrupt right after it still sends "online")
            self._send(("update", step, margin_coef, self._running, 1 - self._slot,
                        early is not None, pretraining))
            if early is not None:
                self._batches[self._running]["next_online"].copy_(early())
                ok = True
        finally:
            if early is not None:
                self._send(("online", ok))
                self._online_due = False

    @property
    def busy(self) -> bool:
        """An update was submitted whose reply has not been read."""
        return self._busy

    @property
    def pid(self) -> int | None:
        """The child's process id (for tests and diagnostics)."""
        return self._proc.pid

    def result(self, timeout: float | None = None) -> tuple[float, ...]:
        """Wait for the update in flight: its :class:`~agents.learner.UpdateStats` as a
        tuple, and switch :attr:`acting` to the weights it produced. Re-raises the child's
        error (a NonFiniteError stays one). ``timeout``: seconds to wait at most (clean-up
        after an interrupt, when the update's other half may never have been sent), then
        AgentError."""
        assert self._busy, "no update in flight"
        if timeout is not None and self._online_due:  # an interrupt kept it from going out:
            self._online_due = False                  # the update waits for it; it fails
            self._send(("online", False))
        # in flight until its reply is read: a Ctrl-C while waiting leaves the reply in the
        # pipe, and close() or the next result() must read it, not take it for another
        try:
            msg = self._recv(timeout)
        except AgentError:
            if timeout is not None and self._proc.is_alive():  # its reply may still come,
                self._busy, self._late = False, True            # told apart by its tag
            raise
        self._busy = False
        return self._update_reply(msg)

    def _update_reply(self, msg: tuple[Any, ...]) -> tuple[float, ...]:
        if msg[0] == "error":
            raise _rebuild(msg[1])
        if msg[1] != "update":
            raise AgentError(f"the update process answered {msg[1]!r} to an update")
        self._slot = 1 - self._slot
        self.last_times = (float(msg[3]), float(msg[4]))
        return tuple(float(v) for v in msg[2])

    def optimizer_state(self, timeout: float | None = None) -> dict[str, Any]:
        """The child's optimizer state dict (no update may be in flight; ``timeout``: as
        for :meth:`result`)."""
        assert not self._busy, "finish the update in flight first"
        self._send(("optimizer",))
        msg = self._recv(timeout)
        if self._late:  # the reply of an update a timed-out result() gave up on, if any
            self._late = False
            if msg[0] == "error" or msg[1] == "update":
                with contextlib.suppress(AgentError):  # (it failed: nothing to account)
                    self.late_result = self._update_reply(msg)
                msg = self._recv(timeout)
        if msg[0] == "error":
            raise _rebuild(msg[1])
        if msg[1] != "optimizer":
            raise AgentError(f"the update process answered {msg[1]!r} to 'optimizer'")
        state: dict[str, Any] = torch.load(io.BytesIO(msg[2]), weights_only=True)
        return state

    def close(self) -> None:
        """Stop the child (waits for the update in flight, discarding its result)."""
        try:
            if self._busy:  # (at most STOP_WAIT: the update may wait for a message that an
                self._busy = False  # interrupt kept the parent from sending; then: killed)
                self._recv(STOP_WAIT)
            self._send(("stop",))
        except (AgentError, OSError):
            self._proc.kill()  # (no answer, or none possible: it would not stop either)
        self._proc.join(timeout=STOP_WAIT)
        if self._proc.is_alive():  # (SIGKILL: the child ignores SIGTERM, as it does SIGINT)
            self._proc.kill()
            self._proc.join()
        self._conn.close()

    def _send(self, msg: tuple[Any, ...]) -> None:
        try:
            self._conn.send(msg)
        except OSError:
            raise self._died() from None

    def _recv(self, timeout: float | None = None) -> tuple[Any, ...]:
        try:
            if timeout is not None and not self._conn.poll(timeout):
                raise AgentError(f"the update process did not answer within {timeout:g} s")
            msg: tuple[Any, ...] = self._conn.recv()
        except (EOFError, OSError):
            raise self._died() from None
        return msg

    def _died(self) -> AgentError:
        self._proc.join(timeout=5)
        return AgentError(f"the update process died (exit code {self._proc.exitcode}; -9 is "
                          f"usually the out-of-memory killer). Rerun with --set "
                          f"overlap_update=off to run updates in-process and see the error "
                          f"there")


def _serve(learner: Learner, conn: multiprocessing.connection.Connection,
           buffers: tuple[dict[str, torch.Tensor], ...], acting: tuple[nn.Module, ...],
           threads: int, flush_denormal: bool, in_child: Callable[[], None] | None,
           parent_end: multiprocessing.connection.Connection | None = None) -> None:
    """The child's loop: updates on the shared minibatches until told to stop, or until the
    pipe closes (the parent died: the child closes its copy of the parent's end first, so
    the parent's exit is what closes the pipe)."""
    if parent_end is not None:
        parent_end.close()
    # Ctrl-C and SIGTERM reach the whole process group; the parent handles them (it stops
    # this process in turn), so the child ignores both rather than die mid-update.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    # One thread unless told otherwise: the parent may have started OpenMP's thread pool
    # before the fork, and a child then deadlocks in its first parallel region with more.
    torch.set_num_threads(threads)
    torch.set_flush_denormal(flush_denormal)  # per thread: say it here too
    if in_child is not None:  # what the parent's objects need not keep alive here
        in_child()
        gc.collect()
    from agents.batch import Batch

    batches = [Batch(**{f.name: b.get(f.name) for f in fields(Batch)})  # type: ignore[arg-type]
               for b in buffers]
    online = list(learner.q_net.state_dict().values())
    copies = [list(m.state_dict().values()) for m in acting]
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        try:
            if msg[0] == "update":
                _, step, coef, batch, write, early, pretraining = msg
                wall, cpu = time.perf_counter(), time.thread_time()
                stats = learner.step(
                    batches[batch], float(coef), int(step), buffers[batch]["next_target"],
                    _awaiter(conn, buffers[batch]["next_online"]) if early else None,
                    pretraining=bool(pretraining))
                with torch.no_grad():
                    torch._foreach_copy_(copies[write], online)
                conn.send(("ok", "update", tuple(stats), time.thread_time() - cpu,
                           time.perf_counter() - wall))
            elif msg[0] == "online":  # left over from an update that failed before it
                continue
            elif msg[0] == "optimizer":
                out = io.BytesIO()
                torch.save(learner.optimizer.state_dict(), out)
                conn.send(("ok", "optimizer", out.getvalue()))
            else:
                return
        except BaseException as exc:  # noqa: BLE001 - every failure goes to the parent
            conn.send(("error", _describe(exc)))


def _awaiter(conn: multiprocessing.connection.Connection,
             buffer: torch.Tensor) -> Callable[[], torch.Tensor]:
    """The child's side of :meth:`UpdateProcess.submit`'s ``early``: wait for the parent's
    message, then read the values it wrote."""
    def wait() -> torch.Tensor:
        msg = conn.recv()
        if msg != ("online", True):
            raise AgentError(f"the training loop could not compute Q(s', ·) ({msg!r})")
        return buffer
    return wait


def _describe(exc: BaseException) -> dict[str, Any]:
    return {"type": type(exc).__name__, "message": str(exc),
            "step": getattr(exc, "step", None), "cause": getattr(exc, "cause", None),
            "traceback": "".join(traceback.format_exception(exc))}


def _rebuild(info: dict[str, Any]) -> AgentError:
    if info["type"] == "NonFiniteError":
        return NonFiniteError(info["message"], step=int(info["step"]), cause=str(info["cause"]))
    return AgentError(f"the update failed in the update process: {info['type']}: "
                      f"{info['message']}\n{info['traceback']}")
