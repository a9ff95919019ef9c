"""Where a sweep's jobs run: a local pool of processes (default) or a Ray cluster.

Both run the same :func:`knowfn.sweep.runner.run_job` per job and learn its results only
through its run folder, so they give the same numbers (same seeds, same commands).

* :class:`LocalBackend`: threads that each wait on one job's child processes. A job takes
  :attr:`Job.cpus` slots (its trainer plus a forked update process it may start) and the
  pool never holds more than ``cores`` slots: never more processes than cores.
* :class:`RayBackend`: each job is a Ray Core task declaring ``num_cpus=job.cpus``,
  ``max_retries`` (a worker that dies — OOM, a lost node, ``kill -9`` — is retried; the retry
  resumes the run from its checkpoint). Results come back through the run folders, so the
  sweep folder must be on storage every node shares (NFS, a mounted bucket); ``ray.init()``
  starts a local Ray when no ``address`` is given.
"""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Protocol

from knowfn.errors import KnowfnError, Terminated
from knowfn.sweep.plan import Job
from knowfn.sweep.runner import (
    STOP_GRACE,
    JobStopped,
    allow_jobs,
    run_job,
    stop_children,
    stopping,
)

RAY_HINT = "pip install 'knowfn[ray]'"


def cores() -> int:
    """CPUs this process may use (its affinity mask), at least 1."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


class Progress:
    """Runs done, running and failed, with an ETA from the finished runs' mean time; one
    line per change, to ``stream`` (stderr)."""

    def __init__(self, total: int, parallel: int, stream: Any = None) -> None:
        self.total, self.parallel = total, max(1, parallel)
        self.stream = stream if stream is not None else sys.stderr
        self.done = self.failed = self.running = 0
        self.durations: list[float] = []
        self.lock = threading.Lock()

    def line(self) -> str:
        left = self.total - self.done - self.failed
        eta = ""
        if self.durations and left:
            per = sum(self.durations) / len(self.durations)
            eta = f", ETA {_minutes(per * left / min(self.parallel, left))}"
        return (f"[sweep] {self.done}/{self.total} done, {self.running} running, "
                f"{self.failed} failed{eta}")

    def _say(self, what: str) -> None:
        print(f"{self.line()}  {what}", file=self.stream, flush=True)

    def started(self, job: Job, what: str = "started") -> None:
        """``what``: "started", or "submitted" where a scheduler (Ray) decides when it runs
        (then "running" counts runs submitted and not back yet)."""
        with self.lock:
            self.running += 1
            self._say(f"{what} {job.key}")

    def finished(self, job: Job, seconds: float, skipped: bool) -> None:
        with self.lock:
            self.running -= 1
            self.done += 1
            if not skipped:
                self.durations.append(seconds)
            self._say(f"{'reused' if skipped else 'finished'} {job.key}"
                      + ("" if skipped else f" in {seconds:.0f} s"))

    def failed_job(self, job: Job, error: BaseException) -> None:
        with self.lock:
            self.running -= 1
            self.failed += 1
            self._say(f"FAILED {job.key}: {error}")


def _minutes(seconds: float) -> str:
    return f"{seconds:.0f} s" if seconds < 120 else f"{seconds / 60:.0f} min"


class Backend(Protocol):
    def run(self, jobs: Sequence[Job], progress: Progress) -> dict[str, dict[str, Any]]: ...


Outcome = dict[str, Any]


class LocalBackend:
    """A pool of child processes on this machine, ``cores`` slots (default: all of them)."""

    def __init__(self, slots: int | None = None,
                 work: Callable[[Job], dict[str, Any]] = run_job) -> None:
        self.slots = slots or cores()
        self.work = work

    def run(self, jobs: Sequence[Job], progress: Progress) -> dict[str, Outcome]:
        allow_jobs()
        try:
            return self._run(jobs, progress)
        finally:
            allow_jobs()  # (a stop ends with this sweep: the process may run another)

    def _run(self, jobs: Sequence[Job], progress: Progress) -> dict[str, Outcome]:
        free = threading.Condition()
        taken = [0]
        results: dict[str, Outcome] = {}

        def one(job: Job) -> None:
            need = min(job.cpus, self.slots)
            with free:
                free.wait_for(lambda: taken[0] + need <= self.slots)
                taken[0] += need
            try:
                if stopping():  # (stopped while this job waited for its slot)
                    results[job.key] = {"ok": False, "error": "not started: the sweep stopped"}
                    return
                progress.started(job)
                t0 = time.perf_counter()
                out = self.work(job)
                results[job.key] = {"ok": True, **out}
                progress.finished(job, time.perf_counter() - t0, bool(out.get("skipped")))
            except JobStopped as exc:
                results[job.key] = {"ok": False, "error": str(exc)}
            except Exception as exc:  # noqa: BLE001 - a failed run does not stop the others
                results[job.key] = {"ok": False, "error": str(exc)}
                progress.failed_job(job, exc)
            finally:
                with free:
                    taken[0] -= need
                    free.notify_all()

        with ThreadPoolExecutor(max_workers=max(1, min(self.slots, len(jobs)))) as pool:
            try:
                list(pool.map(one, jobs))
            except KeyboardInterrupt as exc:  # Ctrl-C or SIGTERM: start nothing more, and
                # pass a SIGTERM on (Ctrl-C reaches the children itself: the terminal's group)
                stop_children(signal.SIGTERM if isinstance(exc, Terminated) else None)
                raise
        return results


def _sigterm_handled() -> bool:
    """Whether the ``knowfn`` command's SIGTERM handler has run: it ignores SIGTERM from then
    on (knowfn.cli), so SIG_IGN in the main thread means "stopped by SIGTERM"."""
    return (threading.current_thread() is threading.main_thread()
            and signal.getsignal(signal.SIGTERM) is signal.SIG_IGN)


def _ray() -> Any:
    try:
        import ray
    except ImportError:
        raise KnowfnError(f"--backend ray needs Ray, which is not installed: {RAY_HINT}") \
            from None
    return ray


def unreachable(address: str, timeout: float = 5.0) -> str | None:
    """Why nothing answers at a Ray address ``HOST:PORT`` or ``ray://HOST:PORT`` (None: it
    answers, or the address has another form, such as ``auto``). Asked first because
    ``ray.init`` retries an address where nothing listens for minutes, silently."""
    host, sep, port = address.removeprefix("ray://").rpartition(":")
    if not sep or not host or not port.isdigit():
        return None
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            return None
    except OSError as exc:
        return exc.strerror or str(exc) or type(exc).__name__


class RayBackend:
    """Each job a Ray Core task; ``address`` names a running cluster (``auto``, ``ray://...``)
    or, when None, ``ray.init()`` starts a local Ray (``num_cpus`` cores, default all)."""

    def __init__(self, address: str | None = None, num_cpus: int | None = None,
                 max_retries: int = 3) -> None:
        self.address, self.num_cpus, self.max_retries = address, num_cpus, max_retries

    def run(self, jobs: Sequence[Job], progress: Progress) -> dict[str, Outcome]:
        ray = _ray()
        started_here = not ray.is_initialized()
        why = unreachable(self.address) if started_here and self.address else None
        if why is not None:
            raise KnowfnError(f"--address {self.address}: no Ray cluster answers there "
                              f"({why}); start one (`ray start --head` prints its address) "
                              f"or check the host and port; without --address, --backend ray "
                              f"starts a local Ray")
        if started_here:
            kwargs: dict[str, Any] = {"address": self.address} if self.address else {
                "num_cpus": self.num_cpus or cores(), "include_dashboard": False}
            on_term = signal.getsignal(signal.SIGTERM)
            ray.init(log_to_driver=False, **kwargs)
            if threading.current_thread() is threading.main_thread():
                # (ray.init installs its own SIGTERM handler, a plain exit: keep the
                # command's, which stops the sweep as Ctrl-C does and cancels the tasks)
                signal.signal(signal.SIGTERM, on_term)
        try:
            return self._run(ray, jobs, progress)
        finally:
            if started_here:
                ray.shutdown()

    def _run(self, ray: Any, jobs: Sequence[Job], progress: Progress) -> dict[str, Outcome]:
        task = ray.remote(run_job)
        pending: dict[Any, tuple[Job, float]] = {}
        for job in jobs:
            ref = task.options(num_cpus=job.cpus, max_retries=self.max_retries,
                               retry_exceptions=False, name=f"knowfn-sweep:{job.key}"
                               ).remote(job)
            pending[ref] = (job, time.perf_counter())
            progress.started(job, "submitted")  # Ray decides when it runs
        results: dict[str, Outcome] = {}
        try:
            self._collect(ray, pending, results, progress)
        except KeyboardInterrupt as exc:  # Ctrl-C or SIGTERM: each task stops its command
            for ref in pending:
                with contextlib.suppress(Exception):
                    ray.cancel(ref)
            # A cancelled task stops its command (SIGTERM, STOP_GRACE s to write its
            # checkpoint): wait for that, since ray.shutdown() would kill the commands now.
            # A second Ctrl-C cuts the wait short.
            with contextlib.suppress(Exception):
                ray.wait(list(pending), num_returns=len(pending), timeout=STOP_GRACE + 5)
            if not isinstance(exc, Terminated) and _sigterm_handled():
                # (ray.wait re-raises the handler's Terminated as a plain KeyboardInterrupt)
                raise Terminated("SIGTERM") from None
            raise
        return results

    @staticmethod
    def _collect(ray: Any, pending: dict[Any, tuple[Job, float]],
                 results: dict[str, Outcome], progress: Progress) -> None:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            for ref in ready:
                job, t0 = pending.pop(ref)
                try:
                    out = ray.get(ref)
                    results[job.key] = {"ok": True, **out}
                    progress.finished(job, time.perf_counter() - t0, bool(out.get("skipped")))
                except Exception as exc:  # noqa: BLE001 - RayTaskError, a worker dead past retries
                    results[job.key] = {"ok": False, "error": str(exc).splitlines()[0]}
                    progress.failed_job(job, exc)


def backend_named(name: str, *, address: str | None = None, jobs: int | None = None,
                  max_retries: int | None = None) -> Backend:
    """The backend ``name``; ``max_retries`` (Ray's retries of a run whose worker died,
    default 3) and ``address`` are Ray's, refused for the local pool rather than ignored."""
    if name == "local":
        if address:
            raise KnowfnError("--address is for --backend ray")
        if max_retries is not None:
            raise KnowfnError("--retries is for --backend ray (the local pool does not retry: "
                              "rerunning the sweep resumes a run that failed)")
        return LocalBackend(jobs)
    if name == "ray":
        return RayBackend(address, jobs, 3 if max_retries is None else max_retries)
    raise KnowfnError(f"unknown backend {name!r}; expected local or ray")
