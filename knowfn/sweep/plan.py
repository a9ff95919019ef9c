"""From a sweep file to jobs: one ordinary run folder per (variant, seed), and its commands.

Every job is ``SWEEP_OUT/VARIANT/seedN``, trained by ``python -m knowfn train`` as a child
process (the same command a user types, so a sweep's run is any other run: ``knowfn report``,
``eval`` and ``compare`` read it) and evaluated by ``python -m knowfn eval --json``. A child
process per run gives each run its own torch thread settings and its own crash, and it gives
resuming for free: ``knowfn train`` on an existing run folder resumes from its checkpoint, and
a killed and resumed run is byte-identical to one that never stopped (:mod:`knowfn.runs`), so
rerunning a sweep finishes it with the numbers an uninterrupted sweep has.

Cores: a run is one process with one torch thread, plus — where the agent may fork its
overlapped update process (:mod:`agents.updaters`: ``overlap_update=on``, or ``auto`` with a
convolutional network, i.e. an image env; never with ``update_threads > 1``) — one more.
:attr:`Job.cpus` counts both, and the backends never run more processes than cores.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from knowfn.runs import RUN_FILE, RunError, RunFolder
from knowfn.sweep.spec import Sweep, kv_value, preset_of, setting_text

JOB_FILE = "sweep-job.json"
"""The training command (without ``--steps``) that last trained the run: a run trained by
another command (the sweep file was edited) is handed to ``knowfn train`` again, which
resumes it or refuses a changed experiment (:mod:`knowfn.runs.resume`)."""
EVALS_FILE = "sweep-evals.json"
"""Each run's evaluations, by name (``learned@det``, ``tutor-alone@sticky``...)."""
IMAGE_ENVS = ("breakout", "ale/", "noframeskip")


@dataclass(frozen=True)
class Job:
    """One (variant, seed) run: its folder and the commands that train and evaluate it."""

    variant: str
    seed: int
    folder: Path
    steps: int
    train: tuple[str, ...]
    evals: tuple[tuple[str, tuple[str, ...]], ...] = field(default=())
    cpus: int = 1

    @property
    def key(self) -> str:
        return f"{self.variant}/seed{self.seed}"


def knowfn_cmd(*args: str) -> tuple[str, ...]:
    return (sys.executable, "-m", "knowfn", *args)


def update_processes(env: str, settings: dict[str, Any]) -> int:
    """Forked update processes a run may start (0 or 1), read from its config overrides."""
    overlap = str(settings.get("overlap_update", "auto")).lower()
    threads = settings.get("update_threads", 0)
    if overlap == "off" or (isinstance(threads, int) and threads > 1):
        return 0
    if overlap == "on":
        return 1
    return 1 if env.lower().startswith(IMAGE_ENVS) or "noframeskip" in env.lower() else 0


#: The env keywords that turn on ALE's sticky actions (knowfn's breakout, Gymnasium's ALE ids).
STICKY_KEYS: tuple[str, ...] = ("sticky_actions", "repeat_action_probability")


def trained_sticky(env_args: dict[str, Any]) -> bool:
    """Whether these env keywords train under sticky actions (a positive probability)."""
    for key in STICKY_KEYS:
        try:
            if float(env_args.get(key) or 0.0) > 0.0:
                return True
        except (TypeError, ValueError):
            return True  # (not a number: train will say so; never call its evals "det")
    return False


def eval_names(sweep: Sweep, tutored: bool, sticky_training: bool = False
               ) -> list[tuple[str, tuple[str, ...]]]:
    """(name, ``knowfn eval`` options) of every evaluation a run gets; ``learned@det`` last,
    so the eval.json it leaves is the masked learned policy's (what ``knowfn compare`` shows).

    ``@det`` is the deterministic env: a variant trained under sticky actions
    (``sticky_training``, its ``env_args``) is evaluated there with ``--sticky 0``, as eval
    would otherwise play the env as the run trained on it.
    """
    ev = sweep.spec.evaluation
    if ev.episodes == 0:
        return []
    kinds: list[tuple[str, tuple[str, ...]]] = []
    if tutored and ev.no_masks:
        kinds.append(("no-masks", ("--no-masks",)))
    if tutored and ev.tutor_alone:
        kinds.append(("tutor-alone", ("--tutor-alone",)))
    kinds.append(("learned", ()))
    det: tuple[str, ...] = ("--sticky", "0") if sticky_training else ()
    where = [("det", det)] + ([("sticky", ("--sticky", str(ev.sticky)))] if ev.sticky else [])
    out = [(f"{k}@{w}", (*opts, *wopts)) for w, wopts in where for k, opts in kinds]
    return sorted(out, key=lambda item: item[0] == "learned@det")


def plan(sweep: Sweep, out: Path) -> list[Job]:
    """Every job of the sweep, seeds interleaved across variants (a sweep cut short still has
    every variant's first seeds)."""
    spec = sweep.spec
    per_variant: list[list[Job]] = []
    for v in spec.variants:
        rules = sweep.rules[v.name]
        settings = {**spec.set, **v.set}
        env_args = {**spec.env_args, **v.env_args}
        ev = eval_names(sweep, rules is not None, trained_sticky(env_args))
        cpus = 1 + update_processes(spec.env, settings)
        jobs = []
        for seed in spec.seed_list(v):
            folder = out / v.name / f"seed{seed}"
            train = ["train", "--env", spec.env, "--steps", str(spec.steps), "--seed",
                     str(seed), "--out", str(folder), "--label", v.name, "--preset",
                     preset_of(spec, v), "--threads", "1", "--no-progress",
                     *(["--rules", str(rules)] if rules else ["--no-tutor"])]
            for k, val in settings.items():
                train += ["--set", f"{k}={setting_text(val)}"]
            for k, val in env_args.items():
                train += ["--env-arg", f"{k}={_env_arg_text(val)}"]
            evals = tuple(
                (name, knowfn_cmd("eval", str(folder), "--episodes",
                                  str(spec.evaluation.episodes), "--epsilon",
                                  str(spec.evaluation.epsilon), "--json", *opts,
                                  # name the rules: the folder's copy may import Python
                                  *(["--rules", str(rules)] if rules and "--no-masks" not in opts
                                    else [])))
                for name, opts in ev)
            jobs.append(Job(v.name, seed, folder, spec.steps, knowfn_cmd(*train), evals, cpus))
        per_variant.append(jobs)
    most = max(len(j) for j in per_variant)
    return [jobs[i] for i in range(most) for jobs in per_variant if i < len(jobs)]


def _env_arg_text(value: Any) -> str:
    """``value`` as ``knowfn train --env-arg`` reads it back to the same value: a string that
    it would read as something else (``"null"``, ``"3"``, ``"true"``) goes JSON-quoted."""
    if not isinstance(value, str):
        return json.dumps(value)
    return value if kv_value(value) == value else json.dumps(value)


def read_json(path: Path) -> dict[str, Any]:
    """A JSON object file; {} when it is missing or damaged (then that work is redone)."""
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def steps_done(job: Job) -> int:
    try:
        info = RunFolder(job.folder).info() if (job.folder / RUN_FILE).is_file() else {}
    except RunError:
        return 0
    return int(info.get("steps_done") or 0)


#: ``knowfn train`` options that say where and how a run is made, not what it is: the step
#: count (a run may grow), the folder, and the rule file's path (its content is compared by
#: sha256: :func:`_rules_changed`), so a moved folder or repository is the same experiment.
_NOT_IDENTITY = ("--steps", "--out", "--rules")
_MANY = ("--set", "--env-arg")  # repeatable NAME=VALUE options: their order means nothing


def canonical(argv: Sequence[str]) -> dict[str, Any]:
    """What defines the experiment of a ``train ...`` command line (the interpreter and
    ``-m knowfn`` removed): its options by name, the repeatable ones as sorted mappings, so
    that the order of keys in a sweep file's ``set:`` or a folder's path do not make a
    finished run look like another experiment."""
    out: dict[str, Any] = {"command": argv[0] if argv else "", "rules": "--rules" in argv}
    many: dict[str, dict[str, str]] = {k: {} for k in _MANY}
    i = 1
    while i < len(argv):
        flag = argv[i]
        has_value = i + 1 < len(argv) and not argv[i + 1].startswith("--")
        value = argv[i + 1] if has_value else True
        i += 2 if has_value else 1
        if flag in _NOT_IDENTITY:
            continue
        if flag in many and isinstance(value, str):
            key, _, text = value.partition("=")
            many[flag][key] = text
        else:
            out[flag] = value
    out.update({k: dict(sorted(v.items())) for k, v in many.items()})
    return out


def identity(job: Job) -> dict[str, Any]:
    """The job's experiment (:func:`canonical` of its training command)."""
    argv = list(job.train)
    return canonical(argv[argv.index("train"):])


def _recorded_identity(job: Job) -> dict[str, Any] | None:
    """The identity recorded when the job last trained (older sweeps recorded the command
    itself, a list: read the same way)."""
    recorded = read_json(job.folder / JOB_FILE).get("train")
    if isinstance(recorded, list) and all(isinstance(a, str) for a in recorded):
        return canonical(recorded)
    return recorded if isinstance(recorded, dict) else None


def conflict(job: Job) -> str | None:
    """Why the job's folder holds a finished run that ``knowfn train`` will not turn into
    this job's (more steps than asked for, or other settings), or None. Training it again
    would be refused, so the sweep says so before it starts, with what to do."""
    done = steps_done(job)
    hashes = _rule_hashes(job)
    if done > 0 and hashes is not None and None not in hashes and hashes[0] != hashes[1]:
        # (knowfn train refuses to continue it; an unreadable rule file it reports itself)
        return (f"{job.key}: {job.folder} holds a run trained on other rules than the sweep "
                f"file's now (the rule file was edited since: its content hashes otherwise); "
                f"use another out: folder (or --out), or delete the run to train it again")
    if done > job.steps:  # (finished or interrupted: knowfn train refuses fewer steps)
        what = f"a finished run of {done:,} steps" if _status(job) == "finished" else \
            f"a run interrupted at step {done:,}"
        return (f"{job.key}: {job.folder} holds {what}, and the sweep asks for "
                f"{job.steps:,}; its numbers would mix the two lengths. Use another out: "
                f"folder (or --out), or delete the run to train it again")
    if done == 0 or _status(job) != "finished":
        return None
    recorded, mine = _recorded_identity(job), identity(job)
    if recorded is not None and not same_identity(recorded, mine):
        return (f"{job.key}: {job.folder} holds a finished run made with other settings "
                f"({'; '.join(identity_differences(recorded, mine))}); use another out: "
                f"folder (or --out), or delete the run to train it again")
    return None


def same_identity(a: dict[str, Any], b: dict[str, Any]) -> bool:
    """Whether two identities are the same experiment: ``NAME=VALUE`` values compared as
    ``knowfn train`` reads them (``200``, ``200.0`` and ``2.0e2`` are one number)."""
    return not identity_differences(a, b)


def identity_differences(recorded: dict[str, Any], mine: dict[str, Any]) -> list[str]:
    """What differs, one phrase per option or ``NAME=VALUE`` key (``--set gamma: 0.9 there,
    0.99 now``)."""
    out: list[str] = []
    for key in sorted({*recorded, *mine}):
        old, new = recorded.get(key), mine.get(key)
        if key in _MANY and isinstance(old or {}, dict) and isinstance(new or {}, dict):
            old, new = old or {}, new or {}
            out += [f"{key} {name}: {_shown(old.get(name))} there, {_shown(new.get(name))} now"
                    for name in sorted({*old, *new})
                    if name not in old or name not in new
                    or kv_value(str(old[name])) != kv_value(str(new[name]))]
        elif old != new:
            out.append(f"{key}: {_shown(old)} there, {_shown(new)} now")
    return out


def _shown(value: Any) -> str:
    return "not given" if value is None else str(value)


def needs_training(job: Job) -> bool:
    """Whether ``knowfn train`` must run: too few steps, another experiment than the one
    recorded (the sweep file was edited: :func:`conflict` says so where the run is
    finished), or rules whose content is no longer what the run trained on (an edited rule
    file: ``knowfn train`` then refuses the changed experiment, and the sweep says so,
    instead of reporting the old run's numbers as done). A finished run without a recorded
    command (a sweep killed right after training) is adopted as trained."""
    done = steps_done(job)
    if done != job.steps or _rules_changed(job):
        return True
    recorded = _recorded_identity(job)
    if recorded is None:
        return _status(job) != "finished"
    return not same_identity(recorded, identity(job))


def _status(job: Job) -> str | None:
    try:
        return str(RunFolder(job.folder).info().get("status"))
    except RunError:
        return None


def _rules_changed(job: Job) -> bool:
    """Whether the job's rule source now hashes otherwise than the run's recorded rules (or
    cannot be read now: then knowfn train says why, in its log)."""
    hashes = _rule_hashes(job)
    if hashes is None:
        return False
    recorded, now = hashes
    return now is None or (recorded is not None and now != recorded)


def _rule_hashes(job: Job) -> tuple[str | None, str | None] | None:
    """(the run's recorded rules sha256, the job's rule source's now), None where either
    cannot be read; None for a job without rules or without a run yet."""
    argv = list(job.train)
    if "--rules" not in argv or not (job.folder / RUN_FILE).is_file():
        return None
    try:
        recorded = RunFolder(job.folder).info().get("rules_sha256")
    except RunError:
        return None, None
    try:
        from knowfn.sources import load_knowledge, python_file_sha256

        source = argv[argv.index("--rules") + 1]
        now: str | None = (python_file_sha256(source) if source.endswith(".py")
                           else load_knowledge(source).sha256)
    except Exception:  # noqa: BLE001 - unreadable now: knowfn train says why, in its log
        now = None
    return (None if recorded is None else str(recorded)), now


def eval_identity(cmd: tuple[str, ...]) -> list[str]:
    """An evaluation's command without the interpreter (recorded with its result)."""
    return list(cmd[3:])


def _eval_options(args: Sequence[str]) -> list[str]:
    """What an evaluation is, from its recorded command (``eval RUN_DIR OPTIONS``): the
    options, without the run folder's path or the rule file's (a moved folder or repository
    holds the same evaluation; an edited rule file retrains the run: :func:`_rules_changed`)."""
    out = [a for i, a in enumerate(args) if i != 1]
    return [("" if i > 0 and out[i - 1] == "--rules" else a) for i, a in enumerate(out)]


def evals_todo(job: Job) -> list[tuple[str, tuple[str, ...]]]:
    """Evaluations not yet done at the run's step count with the sweep's current options (a
    run since extended, or an edited ``evaluation:`` — episodes, epsilon — is redone)."""
    done = steps_done(job)
    evals = read_json(job.folder / EVALS_FILE)

    def same(recorded: Any, cmd: tuple[str, ...]) -> bool:
        mine = eval_identity(cmd)
        if not isinstance(recorded, list):
            return recorded is None  # (an older record without its command: as it was)
        return _eval_options(recorded) == _eval_options(mine)

    return [(n, cmd) for n, cmd in job.evals
            if (evals.get(n) or {}).get("steps_trained") != done
            or not same((evals.get(n) or {}).get("command"), cmd)]


def finished(job: Job) -> bool:
    """Trained to its steps and evaluated: a rerun of the sweep leaves it alone."""
    return not needs_training(job) and not evals_todo(job)
