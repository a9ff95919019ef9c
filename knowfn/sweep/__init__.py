"""Sweeps: seeds × rule sets × settings, each an ordinary run folder, on a local pool or Ray.

``knowfn sweep SPEC.yaml`` is :func:`load_sweep` → :func:`plan` → a backend
(:class:`LocalBackend` or :class:`RayBackend`) → :func:`write_results`; :func:`run_sweep` is
the same from Python. :func:`aggregate` puts the finished runs of several sweep folders (and
runs kept only as records, :class:`RunResult`) into one table. Layout of a sweep folder::

    SWEEP_OUT/
      sweep.yaml            the sweep file as it was run
      sweep.lock            held (an OS lock) while a sweep runs here: a second one is refused
      VARIANT/seedN/        an ordinary run folder (knowfn train) + sweep-evals.json, sweep.log
      results.md            the table (mean ± 90% CI per variant)
      results.json          the same numbers, raw (per seed too)
      curves.png            Figure-3-style curves: mean over seeds, 90% CI band

This package is knowfn's core floor: it starts ``knowfn train``/``knowfn eval`` as child
processes and reads run folders through :mod:`knowfn.runs`; it never imports torch or the
agent (the command checks ``set:`` overrides against :class:`agents.DQNConfig`).
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import filelock

from knowfn.errors import KnowfnError
from knowfn.runs.folder import lock_held
from knowfn.sweep.backends import (
    RAY_HINT,
    Backend,
    LocalBackend,
    Progress,
    RayBackend,
    backend_named,
    cores,
)
from knowfn.sweep.curves import CI_LEVELS, band, curve, mean_ci, plot_curves, t_quantile
from knowfn.sweep.plan import (
    EVALS_FILE,
    Job,
    conflict,
    eval_names,
    finished,
    plan,
    update_processes,
)
from knowfn.sweep.results import (
    ResultsError,
    RunResult,
    aggregate,
    collect,
    machine,
    publish,
    summarise,
    sweep_runs,
    write_results,
)
from knowfn.sweep.runner import JobError, run_job
from knowfn.sweep.spec import (
    FORMAT_KEY,
    LOCK_FILE,
    SPEC_COPY,
    Evaluation,
    Sweep,
    SweepSpec,
    Variant,
    is_sweep_file,
    load_sweep,
    override_problems,
)

__all__ = [
    "CI_LEVELS", "EVALS_FILE", "FORMAT_KEY", "LOCK_FILE", "RAY_HINT", "Backend", "Evaluation",
    "Job",
    "JobError", "LocalBackend", "Progress", "RayBackend", "ResultsError", "RunResult", "Sweep",
    "SweepBusy", "SweepResult", "SweepSpec", "Variant", "aggregate", "backend_named", "band",
    "busy", "collect", "conflict", "cores", "curve", "eval_names", "finished", "is_sweep_file",
    "load_sweep", "machine", "mean_ci", "override_problems", "plan", "plot_curves", "publish",
    "run_job", "run_sweep", "summarise", "sweep_runs", "t_quantile", "update_processes",
    "write_results",
]


class SweepResult(dict[str, Any]):
    """What :func:`run_sweep` returns: ``jobs``, ``outcomes`` (per job key), ``failed``
    (job keys), ``results`` (the results.md path, None when a run failed) and ``wall_s``."""


def busy(out: Path) -> str | None:
    """Why :func:`run_sweep` would refuse ``out`` now (another sweep holds its lock), or None;
    probed read-only: no lock file is made."""
    return _in_use(Path(out)) if lock_held(Path(out) / LOCK_FILE) is True else None


def _in_use(out: Path) -> str:
    return (f"{out} is in use by another knowfn sweep (it holds {out / LOCK_FILE}); wait for "
            f"it to finish, or give this sweep another folder (--out or the sweep file's out:)")


class SweepBusy(KnowfnError):
    """Another sweep is running in the same folder (it holds ``sweep.lock``)."""


def run_sweep(sweep: Sweep, out: Path, backend: Backend, *, progress: Progress | None = None,
              meta: dict[str, Any] | None = None) -> SweepResult:
    """Run every job not finished yet, then write the results (only when all finished).

    The sweep holds ``OUT/sweep.lock`` throughout: a second sweep started into the same
    folder is refused before it writes anything (its jobs would otherwise fail on the first
    one's run locks, interleave their logs, and overwrite its sweep.yaml and results)."""
    out = Path(out).resolve()
    out.mkdir(parents=True, exist_ok=True)
    lock = filelock.FileLock(str(out / LOCK_FILE))
    try:
        lock.acquire(timeout=0)
    except filelock.Timeout:
        raise SweepBusy(_in_use(out)) from None
    except OSError as exc:
        raise KnowfnError(f"cannot write into the sweep folder {out} ({exc.strerror or exc}); "
                          f"give the sweep a folder it can write (--out)") from None
    try:
        return _run_locked(sweep, out, backend, progress, meta)
    finally:
        lock.release()


def _run_locked(sweep: Sweep, out: Path, backend: Backend, progress: Progress | None,
                meta: dict[str, Any] | None) -> SweepResult:
    # the sweep file as last run; each run folder's sweep-job.json says what trained it
    (out / SPEC_COPY).write_text(sweep.doc.text, encoding="utf-8")
    jobs = plan(sweep, out)
    parallel = getattr(backend, "slots", None) or getattr(backend, "num_cpus", None) or cores()
    progress = progress or Progress(len(jobs), parallel)
    t0 = time.perf_counter()
    outcomes = backend.run(jobs, progress)
    wall = time.perf_counter() - t0
    failed = [k for k, o in outcomes.items() if not o.get("ok")]
    result = SweepResult(jobs=jobs, outcomes=outcomes, failed=failed, results=None, wall_s=wall)
    if not failed:
        worked = [o for o in outcomes.values() if not o.get("skipped")]
        trained = [o for o in worked if o.get("train_s", 0.0) > 0.0]  # (else: evaluated only)
        info = {"spec": str(sweep.file), "wall_s": wall, "cores": cores(), **machine(),
                "backend": type(backend).__name__.removesuffix("Backend").lower(),
                "runs_trained": len(trained), "runs_evaluated": len(worked) - len(trained),
                "runs_reused": len(outcomes) - len(worked),
                "seconds_per_run": (sum(o["train_s"] + o["eval_s"] for o in worked)
                                    / len(worked)) if worked else 0.0,
                "command": f"knowfn sweep {sweep.file.name}", **(meta or {})}
        result["results"] = write_results(sweep, jobs, out, info)
    return result
