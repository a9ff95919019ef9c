"""Run folders: everything a training run leaves behind, read and written without torch.

``knowfn report`` and ``knowfn compare`` read a folder through this package, ``knowfn eval``
and :mod:`agents.run` (which trains into one) read and write it through it too, so the layout
is defined once, here. Importing it imports no torch (a test checks ``sys.modules``).

Layout of ``RUN_DIR``::

    run.json         what was run: env (+ kwargs), rules file name and sha256, label, seed,
                     status (running | interrupted | failed | finished), steps done,
                     ``settings`` (what a resume must match, see :mod:`knowfn.runs.resume`),
                     ``resume_changes`` (resumable fields changed on a resume), versions
    config.json      the agent's full config (the latest values, after any resume)
    rules.yaml       a copy of the rules' source text (its sha256 is in run.json)
    metrics.jsonl    one JSON object per line: {"type": "episode", step, episode, return,
                     length, tutor_share} after each episode and {"type": "train", step, loss,
                     q_mean, epsilon, tau, tutor_share, recent_return, updates, episodes}
                     every log_interval steps — deterministic values only
    timing.jsonl     wall-clock measurements, one {"step", "sps"} line per train record; kept
                     apart because they differ from run to run
    checkpoint.pt    the latest checkpoint (agents.checkpoint: sha256-verified), taken
                     between episodes
    report.json      the tutor's accuracy report (AccuracyReport.to_json), report.md likewise
    eval.json        written by ``knowfn eval``
    train.lock       an OS file lock (``filelock``) held by the one process training here

Resuming loads checkpoint.pt and drops metric lines written after it, so a run that was killed
(even by ``kill -9``, at any point) and resumed leaves metrics.jsonl, checkpoint weights and
report.json byte-identical to a run that never stopped. What makes that hold:

- every write replaces its file atomically (:func:`atomic_write`: temp file, fsync,
  ``os.replace``) except the metrics append, whose partly written last line (a kill
  mid-write) is dropped on resume;
- the metric lines at a step are written *before* the checkpoint at that step (a checkpoint due
  at an episode end on a logging step waits for that step's ``train`` record), so a checkpoint
  never covers a line that was not written, and resuming truncates back to the checkpoint;
- the checkpoint holds the agent's running metrics window, so the first ``train`` record after
  a resume averages the same steps as in the uninterrupted run;
- a kill after the last checkpoint but before "finished" was recorded is completed on resume;
- ``sps`` (steps per second) is wall-clock and cannot repeat, so it goes to timing.jsonl, not
  metrics.jsonl: the byte-identical promise covers metrics.jsonl honestly, with nothing
  stripped before comparing.

No command deletes a user's file on an error: before anything is written or replaced, every
path the run writes must be a regular file or absent (a folder named ``checkpoint.pt`` is an
error that changes nothing) and the folder must accept a test write
(:meth:`RunFolder.preflight`). Only ``--force`` (asked for) discards the previous run's
checkpoint, report and eval, after those checks passed.

Status: run.json says "running" while a process trains; a process killed without a chance to
say so (``kill -9``, power loss) leaves "running" behind, so :meth:`RunFolder.info` reports
"interrupted" whenever run.json says "running" but nobody holds ``train.lock``.

Resuming with changed settings: :mod:`knowfn.runs.resume` (which fields may change, and why).
"""

from __future__ import annotations

from knowfn.runs.atomic import atomic_file, atomic_write, temp_path, unwritable_reason
from knowfn.runs.folder import (
    CHECKPOINT_FILE,
    CONFIG_FILE,
    DISCARDED,
    EVAL_FILE,
    LOCK_FILE,
    METRICS_FILE,
    OWNED,
    REPORT_HTML,
    REPORT_JSON,
    REPORT_MD,
    RULES_COPY,
    RUN_FILE,
    SB3_MODEL,
    SEED_MAX,
    TIMING_FIELDS,
    TIMING_FILE,
    MetricsWriter,
    RulesInfo,
    RunError,
    RunFolder,
    check_writable_dir,
    foreign_evaluation,
    lock_held,
    rules_copy_name,
)
from knowfn.runs.resume import (
    ARITHMETIC_FIELDS,
    BOOKKEEPING_FIELDS,
    RESUMABLE_FIELDS,
    SCHEDULE_FIELDS,
    Change,
    check_resumable,
    settings,
    with_new_fields,
)

__all__ = [
    "ARITHMETIC_FIELDS", "BOOKKEEPING_FIELDS", "CHECKPOINT_FILE", "CONFIG_FILE", "DISCARDED",
    "EVAL_FILE", "LOCK_FILE", "METRICS_FILE", "OWNED", "REPORT_HTML", "REPORT_JSON",
    "REPORT_MD", "RESUMABLE_FIELDS", "RULES_COPY", "RUN_FILE", "SB3_MODEL", "SCHEDULE_FIELDS",
    "SEED_MAX",
    "TIMING_FIELDS", "TIMING_FILE", "Change", "MetricsWriter", "RulesInfo", "RunError", "RunFolder",
    "atomic_file", "atomic_write", "check_resumable", "check_writable_dir", "foreign_evaluation",
    "lock_held", "rules_copy_name", "settings", "temp_path", "unwritable_reason", "with_new_fields",
]
