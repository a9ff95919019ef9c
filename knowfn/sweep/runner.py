"""One job, start to finish: train (unless trained), then the evaluations not yet done.

:func:`run_job` is what every backend executes, in a thread of the local pool or in a Ray
task. Its commands run as child processes with one torch thread (``OMP_NUM_THREADS=1``,
``MKL_NUM_THREADS=1``, ``--threads 1``), their output appended to ``RUN_DIR/sweep.log``. On
Linux each child gets ``PR_SET_PDEATHSIG``: if whoever started it dies (a Ray worker killed,
the sweep process killed), the child is killed too, so a retried task never finds its run
folder still locked by an orphan; the lock (``train.lock``) is an OS lock that dies with its
holder, and the retry resumes from the checkpoint.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

from knowfn.errors import KnowfnError
from knowfn.runs import atomic_write
from knowfn.sweep.plan import (
    EVALS_FILE,
    JOB_FILE,
    Job,
    conflict,
    eval_identity,
    evals_todo,
    identity,
    needs_training,
    read_json,
)

LOG_FILE = "sweep.log"
_PR_SET_PDEATHSIG = 1
_LIVE: set[subprocess.Popen[str]] = set()
"""The job commands running now (in any thread of this process): :func:`stop_children`."""
_LIVE_LOCK = threading.Lock()
_STOPPING = threading.Event()
"""Set by :func:`stop_children`: no job command starts any more (:func:`allow_jobs` clears)."""
STOP_GRACE = 60.0
"""Seconds a job command gets to stop on SIGTERM (its last writes) before it is killed."""
POLL = 1.0
"""Seconds between the checks of a running job command for an interrupt (:func:`_wait_for`)."""


class JobStopped(KnowfnError):
    """The sweep is stopping: this job's next command was not started."""


class JobError(KnowfnError):
    """A job's command failed; the message names the command and the log to read."""


def _die_with_parent() -> None:  # pragma: no cover - runs in the child, between fork and exec
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)


def child_env() -> dict[str, str]:
    """The environment of a job's commands: one torch (OpenMP, MKL) thread each."""
    root = str(Path(__file__).resolve().parents[2])
    path = os.environ.get("PYTHONPATH", "")
    return {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
            "PYTHONPATH": root + (os.pathsep + path if path else "")}


def _run(cmd: tuple[str, ...], log: Any, what: str, job: Job) -> str:
    log.write(f"$ {' '.join(cmd)}\n")
    log.flush()
    start = log.tell()  # (the log keeps earlier attempts: this command's own lines follow)
    with _LIVE_LOCK:  # (under the lock: stop_children either sees this command or stops it)
        if _STOPPING.is_set():
            raise JobStopped(f"{job.key}: the sweep is stopping; {what} not started")
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=log, env=child_env(),
                                text=True,
                                preexec_fn=_die_with_parent if sys.platform == "linux" else None)
        _LIVE.add(proc)
    try:
        stdout = _wait_for(proc)
    except BaseException:  # (this thread interrupted: a Ray cancel, a signal) - stop it too
        _stop(proc)
        raise
    finally:
        with _LIVE_LOCK:
            _LIVE.discard(proc)
    log.write(stdout)
    log.flush()
    if _STOPPING.is_set() and proc.returncode != 0:
        raise JobStopped(f"{job.key}: stopped with the sweep during {what}")
    if proc.returncode != 0:
        said = _last_error(job.folder / LOG_FILE, start)
        raise JobError(f"{job.key}: {what} exited {proc.returncode}"
                       f"{f' ({said})' if said else ''}; see {job.folder / LOG_FILE}")
    return stdout


def _wait_for(proc: subprocess.Popen[str]) -> str:
    """The command's standard output once it ends, waking every :data:`POLL` seconds: a
    Ray task's cancel is an interrupt set without a signal, which a wait with no timeout
    would not see until the training ended on its own (then ``ray.shutdown`` killed it)."""
    while True:
        try:
            stdout, _ = proc.communicate(timeout=POLL)
            return stdout
        except subprocess.TimeoutExpired:
            continue  # (retrying loses no output: communicate keeps what it read)


def stop_children(sig: int | None = signal.SIGTERM) -> None:
    """Start no more job commands and send ``sig`` (None: none) to every one running now.
    A sweep stopped by SIGTERM passes it on, so each training stops as it
    would on its own (marked interrupted, its checkpoint kept) instead of running to its
    end while the sweep waits, and no job waiting for a slot or an evaluation starts after
    it; on Ctrl-C the commands have the signal already (the terminal's process group)."""
    with _LIVE_LOCK:
        _STOPPING.set()
        procs = list(_LIVE)
    if sig is not None:
        for proc in procs:
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(sig)


def stopping() -> bool:
    """Whether :func:`stop_children` was called (and :func:`allow_jobs` not since)."""
    return _STOPPING.is_set()


def allow_jobs() -> None:
    """Let job commands start again (a backend's ``run`` begins with it)."""
    _STOPPING.clear()


def _stop(proc: subprocess.Popen[str]) -> None:
    """SIGTERM, :data:`STOP_GRACE` seconds to end, then SIGKILL: a job command whose caller
    was interrupted is not left running on its own."""
    with contextlib.suppress(ProcessLookupError):
        proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=STOP_GRACE)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _last_error(log: Path, start: int = 0) -> str:
    """The last ``knowfn ...: error: ...`` line a failed command wrote to ``log`` from byte
    ``start`` on (its cause, in its own words; not an earlier attempt's), or ''."""
    try:
        with open(log, "rb") as f:
            f.seek(max(start, f.seek(0, os.SEEK_END) - 16_384))
            tail = f.read().decode("utf-8", "replace").splitlines()
    except OSError:
        return ""
    found = [ln.strip() for ln in tail if ln.startswith("knowfn ") and ": error: " in ln]
    return found[-1] if found else ""


def run_job(job: Job) -> dict[str, Any]:
    """Train and evaluate ``job`` where it is not done yet; return its timings (seconds) and
    whether anything was left to do. Raises :class:`JobError` when a command fails."""
    t0 = time.perf_counter()
    clash = conflict(job)
    if clash is not None:  # (knowfn train would refuse it: say why, and what to do)
        raise JobError(clash)
    todo_train = needs_training(job)
    if not todo_train and not evals_todo(job):
        return {"job": job.key, "skipped": True, "train_s": 0.0, "eval_s": 0.0}
    job.folder.mkdir(parents=True, exist_ok=True)
    times = {"job": job.key, "skipped": False, "train_s": 0.0, "eval_s": 0.0}
    with open(job.folder / LOG_FILE, "a", encoding="utf-8") as log:
        if todo_train:
            _run(job.train, log, "training", job)
            atomic_write(job.folder / JOB_FILE, json.dumps({"train": identity(job)}) + "\n")
            times["train_s"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        evals = read_json(job.folder / EVALS_FILE)
        for name, cmd in evals_todo(job):
            out = _run(cmd, log, f"evaluation {name}", job)
            lines = [ln for ln in out.splitlines() if ln.startswith("{")]
            if not lines:
                raise JobError(f"{job.key}: evaluation {name} printed no JSON; see "
                               f"{job.folder / LOG_FILE}")
            evals[name] = {**json.loads(lines[-1]), "command": eval_identity(cmd)}
            # atomic: an evaluation killed halfway is simply redone
            atomic_write(job.folder / EVALS_FILE, json.dumps(evals, indent=2) + "\n")
        times["eval_s"] = time.perf_counter() - t1
    return times
