"""Run folders: everything a training run leaves behind, and resuming from it.

Layout of ``RUN_DIR``::

    run.json         what was run: env (+ kwargs), rules file name and sha256, label, seed,
                     status (running | interrupted | failed | finished), steps done, versions
    config.json      the full DQNConfig
    rules.yaml       a copy of the rules' source text (its sha256 is in run.json)
    metrics.jsonl    one JSON object per line: {"type": "episode", step, episode, return,
                     length, tutor_share} after each episode and {"type": "train", step, loss,
                     q_mean, epsilon, tau, tutor_share, recent_return, updates, episodes}
                     every log_interval steps — deterministic values only
    timing.jsonl     wall-clock measurements, one {"step", "sps"} line per train record; kept
                     apart because they differ from run to run
    checkpoint.pt    the latest checkpoint (see agents.checkpoint: sha256-verified), taken
                     between episodes
    report.json      the tutor's accuracy report (AccuracyReport.to_json), report.md likewise
    eval.json        written by ``knowfn eval``
    train.lock       an OS file lock (``filelock``) held by the one process training here

Resuming loads checkpoint.pt and drops metric lines written after it, so a run that was killed
(even by ``kill -9``, at any point) and resumed leaves metrics.jsonl, checkpoint weights and
report.json byte-identical to a run that never stopped. What makes that hold:

- every write is atomic (temp file + ``os.replace``) except the metrics append, whose partly
  written last line (a kill mid-write) is dropped on resume;
- the metric lines at a step are written *before* the checkpoint at that step (a checkpoint due
  at an episode end on a logging step waits for that step's ``train`` record), so a checkpoint
  never covers a line that was not written, and resuming truncates back to the checkpoint;
- the checkpoint holds the agent's running metrics window, so the first ``train`` record after
  a resume averages the same steps as in the uninterrupted run;
- a kill after the last checkpoint but before "finished" was recorded is completed on resume.
- ``sps`` (steps per second) is wall-clock and cannot repeat, so it goes to timing.jsonl, not
  metrics.jsonl: the byte-identical promise covers metrics.jsonl honestly, with nothing
  stripped before comparing.

No command deletes a user's file on an error: before anything is written or replaced, every
path the run writes must be a regular file or absent (a folder named ``checkpoint.pt`` is an
error that changes nothing) and the folder must accept a test write. Only ``--force`` (asked
for) discards the previous run's checkpoint, report and eval, after those checks passed.

Status: run.json says "running" while a process trains; a process killed without a chance to
say so (``kill -9``, power loss) leaves "running" behind, so :meth:`RunFolder.info` reports
"interrupted" whenever run.json says "running" but nobody holds ``train.lock``.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import math
import os
import platform
import tempfile
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import filelock

from agents import checkpoint
from agents.config import DQNConfig
from agents.dqn import DQN, LearnResult
from agents.errors import AgentError, CheckpointError, NonFiniteError
from knowfn.protocol import TutorProtocol

RUN_FILE = "run.json"
CONFIG_FILE = "config.json"
METRICS_FILE = "metrics.jsonl"
CHECKPOINT_FILE = "checkpoint.pt"
REPORT_JSON = "report.json"
REPORT_MD = "report.md"
EVAL_FILE = "eval.json"
RULES_COPY = "rules.yaml"
TIMING_FILE = "timing.jsonl"
LOCK_FILE = "train.lock"
OWNED = (RUN_FILE, CONFIG_FILE, METRICS_FILE, CHECKPOINT_FILE, REPORT_JSON, REPORT_MD,
         EVAL_FILE, RULES_COPY, TIMING_FILE)
#: What ``--force`` discards of a previous run (the rest is overwritten in place).
DISCARDED = (CHECKPOINT_FILE, REPORT_JSON, REPORT_MD, EVAL_FILE, RULES_COPY)
#: Fields of train records that are wall-clock measurements (they go to timing.jsonl).
TIMING_FIELDS = ("sps",)
#: Types of metric fields checked when reading metrics.jsonl (None is allowed for floats).
_INT_FIELDS = ("step", "episode", "length", "episodes", "updates")
_FLOAT_FIELDS = ("return", "tutor_share", "loss", "q_mean", "epsilon", "tau", "recent_return")


class RunError(AgentError):
    """A run folder cannot be used as asked (another run is there, nothing to resume...)."""


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def _json_default(x: Any) -> Any:
    if hasattr(x, "item"):
        return x.item()
    raise TypeError(f"not JSON serialisable: {x!r}")


def _lock_held(path: Path) -> bool | None:
    """Whether some process holds the file lock at ``path`` (None: cannot tell).

    Probes with a shared, non-blocking ``flock`` on a read-only descriptor, so it works in a
    read-only folder and never creates the file."""
    try:
        import fcntl
    except ImportError:  # not POSIX: ask filelock (needs write access)
        probe = filelock.FileLock(str(path))
        try:
            probe.acquire(timeout=0)
        except filelock.Timeout:
            return True
        except OSError:
            return None
        probe.release()
        return False
    try:
        fd = os.open(path, os.O_RDONLY)
    except FileNotFoundError:
        return False
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except OSError:
        return None
    finally:
        os.close(fd)
    return False


def _type_ok(value: Any, hint: Any) -> bool:
    """Whether a JSON value fits a DQNConfig field's annotation."""
    args = typing.get_args(hint)
    if type(None) in args:
        return value is None or _type_ok(value, next(a for a in args if a is not type(None)))
    if typing.get_origin(hint) is tuple:
        return isinstance(value, list) and all(_type_ok(v, args[0]) for v in value)
    if hint is bool:
        return isinstance(value, bool)
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint is str:
        return isinstance(value, str)
    return True


def _type_name(hint: Any) -> str:
    return getattr(hint, "__name__", None) or str(hint)


def _short(value: Any) -> str:
    text = json.dumps(value, default=str)
    return text if len(text) <= 60 else text[:57] + "..."


def _clean(value: Any) -> Any:
    return None if isinstance(value, float) and not math.isfinite(value) else value


class RunFolder:
    """Paths and small helpers for one run folder."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self._lock: filelock.BaseFileLock | None = None

    def file(self, name: str) -> Path:
        return self.path / name

    @property
    def checkpoint(self) -> Path:
        return self.file(CHECKPOINT_FILE)

    def has_checkpoint(self) -> bool:
        return self.checkpoint.is_file()

    def exists(self) -> bool:
        return self.file(RUN_FILE).is_file()

    def info(self) -> dict[str, Any]:
        p = self.file(RUN_FILE)
        if not p.is_file():
            raise RunError(f"{self.path}: not a run folder (no {RUN_FILE}); train one with "
                           f"`knowfn train --env ENV --steps N --out {self.path}`")
        try:
            data = json.loads(p.read_text(encoding="utf-8"))
        except ValueError as exc:
            raise RunError(f"{p}: damaged, not valid JSON ({exc}); restore it from a copy, "
                           f"or retrain with --force") from None
        except OSError as exc:
            raise RunError(f"{p}: cannot read it ({exc.strerror or exc})") from None
        if not isinstance(data, dict):
            raise RunError(f"{p}: damaged: expected a JSON object, found a "
                           f"{type(data).__name__}; restore it from a copy, or retrain "
                           f"with --force")
        for key, kinds in (("env", str), ("seed", int), ("steps_done", int),
                           ("env_kwargs", dict), ("settings", dict), ("status", str)):
            value = data.get(key)
            if value is not None and (not isinstance(value, kinds) or isinstance(value, bool)):
                kind = {str: "a string", int: "an integer", dict: "an object"}[kinds]
                raise RunError(f"{p}: field {key!r} must be {kind}, got {_short(value)}; "
                               f"the file was edited or damaged")
        if data.get("status") == "running" and not _lock_held(self.file(LOCK_FILE)):
            data["status"] = "interrupted"  # its trainer died without saying so (kill -9)
        return data

    def write_info(self, info: Mapping[str, Any]) -> None:
        self._write_text(RUN_FILE, json.dumps(dict(info), indent=2, sort_keys=True) + "\n")

    def config(self) -> DQNConfig:
        p = self.file(CONFIG_FILE)
        try:
            data = json.loads(p.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise RunError(f"{self.path}: no {CONFIG_FILE}; not a complete run folder") from None
        except ValueError as exc:
            raise RunError(f"{p}: damaged, not valid JSON ({exc})") from None
        except OSError as exc:
            raise RunError(f"{p}: cannot read it ({exc.strerror or exc})") from None
        if not isinstance(data, dict):
            raise RunError(f"{p}: damaged: expected a JSON object of config fields, found a "
                           f"{type(data).__name__}")
        hints = typing.get_type_hints(DQNConfig)
        for key, value in data.items():
            if key in hints and not _type_ok(value, hints[key]):
                raise RunError(f"{p}: field {key!r} must be {_type_name(hints[key])}, got "
                               f"{_short(value)}; the file was edited or damaged")
        try:
            return DQNConfig.from_dict(data)
        except (AgentError, ValueError, TypeError) as exc:
            raise RunError(f"{p}: {exc}") from None

    def _write_text(self, name: str, text: str) -> None:
        p = self.file(name)
        tmp = p.with_name(p.name + ".tmp")
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, p)

    def _lines(self, name: str) -> list[tuple[str, dict[str, Any]]]:
        """(raw line, record) of a JSON-lines file, each record checked; a last line cut short
        by a kill (no newline, not JSON) is left out, any other damage is a RunError naming
        FILE:LINE and the field."""
        p = self.file(name)
        if not p.is_file():
            return []
        try:
            text = p.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise RunError(f"{p}: cannot read it ({exc})") from None
        lines = text.split("\n")
        out = []
        for n, line in enumerate(lines, 1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except ValueError as exc:
                if n == len(lines):  # no newline after it: a line cut by a kill
                    continue
                raise RunError(f"{p}:{n}: damaged line, not JSON ({exc}); delete that line "
                               f"or restore the file") from None
            if not isinstance(rec, dict):
                raise RunError(f"{p}:{n}: expected a JSON object, got {_short(rec)}")
            for key in _INT_FIELDS:
                v = rec.get(key)
                if key in rec and not (isinstance(v, int) and not isinstance(v, bool)):
                    raise RunError(f"{p}:{n}: field {key!r} must be an integer, got "
                                   f"{_short(v)}; the file was edited or damaged")
            if "step" not in rec:
                raise RunError(f"{p}:{n}: field 'step' is missing")
            for key in (*_FLOAT_FIELDS, *TIMING_FIELDS):
                v = rec.get(key)
                if v is not None and not (isinstance(v, (int, float))
                                          and not isinstance(v, bool)):
                    raise RunError(f"{p}:{n}: field {key!r} must be a number or null, got "
                                   f"{_short(v)}; the file was edited or damaged")
            out.append((line, rec))
        return out

    def metrics(self, kind: str | None = None) -> list[dict[str, Any]]:
        return [rec for _, rec in self._lines(METRICS_FILE)
                if kind is None or rec.get("type") == kind]

    def timing(self) -> list[dict[str, Any]]:
        """The wall-clock records (``sps``) of timing.jsonl."""
        return [rec for _, rec in self._lines(TIMING_FILE)]

    def truncate_metrics(self, step: int) -> None:
        """Drop metric (and timing) lines after ``step``: written after the checkpoint we
        resume from. The kept lines are kept byte for byte."""
        for name in (METRICS_FILE, TIMING_FILE):
            kept = [line for line, rec in self._lines(name) if rec["step"] <= step]
            if kept or self.file(name).exists():
                self._write_text(name, "".join(line + "\n" for line in kept))

    def lock(self) -> None:
        """Claim the folder for one training process: an OS file lock (``flock`` through
        ``filelock``) that dies with its process, so a kill -9 leaves no stale lock and a
        leftover ``train.lock`` (of any content) blocks nobody."""
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except FileExistsError:
            raise RunError(f"{self.path} is a file, not a folder; give --out a folder "
                           f"(new or a run folder)") from None
        except OSError as exc:
            raise RunError(f"cannot create the run folder {self.path} "
                           f"({exc.strerror or exc})") from None
        p = self.file(LOCK_FILE)
        if p.exists() and not p.is_file():
            raise RunError(f"{p} is not a regular file; move it away (knowfn uses that name "
                           f"for its lock)")
        lock = filelock.FileLock(str(p))
        try:
            lock.acquire(timeout=0)
        except filelock.Timeout:
            raise RunError(f"{self.path} is being trained by another process (it holds "
                           f"{p}); wait for it, or stop it, before training here") from None
        except OSError as exc:
            raise RunError(f"cannot write into {self.path} ({exc.strerror or exc}); "
                           f"nothing was changed") from None
        self._lock = lock

    def unlock(self) -> None:
        lock = getattr(self, "_lock", None)
        if lock is not None:
            lock.release()
            self._lock = None

    def is_locked(self) -> bool:
        """Whether a process trains this folder right now (holds ``train.lock``)."""
        return bool(_lock_held(self.file(LOCK_FILE)))

    def preflight(self) -> None:
        """Raise before anything is written when a write would fail or destroy something:
        every path a run writes must be a regular file or absent, the folder writable."""
        for name in (*OWNED, LOCK_FILE):
            for p in (self.file(name), self.file(name + ".tmp")):
                if (p.exists() or p.is_symlink()) and not p.is_file():
                    raise RunError(f"{p} is not a regular file (a folder or a special file); "
                                   f"knowfn writes that name: move it away. Nothing was "
                                   f"changed")
        check_writable_dir(self.path)

    def discard_previous_run(self) -> None:
        """``--force``: drop the previous run's checkpoint, report and eval (after
        :meth:`preflight`); run.json, config.json and the metrics are overwritten in place."""
        for name in DISCARDED:
            for p in (self.file(name), self.file(name + ".tmp")):
                if p.is_file():
                    p.unlink()


def check_writable_dir(path: Path) -> None:
    """Raise a RunError unless files can be created in the folder ``path``.

    ``os.access`` answers from permission bits, which root ignores and which miss read-only
    mounts, so a real test file is created and removed as well."""
    if not path.is_dir():
        raise RunError(f"{path} is not a folder")
    why = None
    if not os.access(path, os.W_OK | os.X_OK):
        why = "permission denied"
    else:
        try:
            fd, name = tempfile.mkstemp(dir=path, prefix=".knowfn-write-test-")
            os.close(fd)
            os.unlink(name)
        except OSError as exc:
            why = exc.strerror or str(exc)
    if why is not None:
        raise RunError(f"cannot write into {path} ({why}); nothing was changed — make it "
                       f"writable or choose another folder")


@dataclass(frozen=True, slots=True)
class RulesInfo:
    """The rules a run was trained with: their file name, source text and sha256."""

    name: str
    source_text: str
    sha256: str


class _Writer:
    """Appends metrics (line-buffered) and optionally mirrors them to TensorBoard."""

    def __init__(self, folder: RunFolder, tensorboard: bool) -> None:
        self.f = open(folder.file(METRICS_FILE), "a", encoding="utf-8", buffering=1)  # noqa: SIM115
        self.timing = open(folder.file(TIMING_FILE), "a", encoding="utf-8",  # noqa: SIM115
                           buffering=1)
        self.tb: Any = None
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter
            except ImportError:
                raise RunError("--tensorboard needs the tensorboard package "
                               "(pip install tensorboard)") from None
            self.tb = SummaryWriter(str(folder.file("tensorboard")))

    def write(self, record: Mapping[str, Any]) -> None:
        rec = {k: _clean(v) for k, v in record.items()}
        timing = {k: rec.pop(k) for k in TIMING_FIELDS if k in rec}
        self.f.write(json.dumps(rec, default=_json_default) + "\n")
        if timing:
            self.timing.write(json.dumps({"step": rec["step"], **timing},
                                         default=_json_default) + "\n")
        if self.tb is not None:
            step = int(rec["step"])
            for k, v in rec.items():
                if isinstance(v, (int, float)) and k not in ("step", "type") and v is not None:
                    self.tb.add_scalar(f"{rec['type']}/{k}", v, step)

    def close(self) -> None:
        self.f.close()
        self.timing.close()
        if self.tb is not None:
            self.tb.close()


def _settings(env_name: str, env_kwargs: Mapping[str, Any], rules: RulesInfo | None,
              config: DQNConfig) -> dict[str, Any]:
    """What must match for a folder's run to be resumed (total_steps may grow)."""
    cfg = config.to_dict()
    cfg.pop("total_steps")
    return {"env": env_name, "env_kwargs": dict(env_kwargs),
            "rules_sha256": rules.sha256 if rules else None, "config": cfg}


def _with_new_fields(settings: Mapping[str, Any], log: Callable[[str], None]) -> dict[str, Any]:
    """Settings of a run folder written before some config fields existed: those fields take
    their defaults (which is what the older code did), so the run can still be resumed."""
    out = dict(settings)
    cfg = out.get("config")
    if isinstance(cfg, dict):
        defaults = {f.name: f.default for f in dataclasses.fields(DQNConfig)
                    if f.name != "total_steps" and f.default is not dataclasses.MISSING}
        missing = sorted(set(defaults) - set(cfg))
        if missing:
            log(f"this run folder predates config fields {', '.join(missing)}; "
                f"they take their defaults")
            out["config"] = {**{k: DQNConfig().to_dict()[k] for k in missing}, **cfg}
    return out


def save_report(folder: RunFolder, tutor: TutorProtocol | None) -> None:
    if tutor is None:
        return
    report: Any = tutor.report()
    text = report.to_json() if hasattr(report, "to_json") else json.dumps(report.to_records())
    folder._write_text(REPORT_JSON, text + "\n")
    if hasattr(report, "to_markdown"):
        folder._write_text(REPORT_MD, report.to_markdown())


def train(run_dir: str | Path, env: Any, config: DQNConfig, *, tutor: TutorProtocol | None,
          env_name: str, env_kwargs: Mapping[str, Any] | None = None,
          rules: RulesInfo | None = None, label: str | None = None,
          resume: bool | None = None, force: bool = False, progress: bool = True,
          tensorboard: bool = False, log: Callable[[str], None] = print,
          q_network: Any = None, stop_after: int | None = None) -> tuple[DQN, LearnResult]:
    """Train into ``run_dir``, resuming from its checkpoint when it holds this run.

    ``resume``: None = automatic (resume if there is a checkpoint of the same run), True =
    require one, False = refuse to touch an existing run unless ``force``. ``force`` wipes
    the folder's run files and starts over. ``stop_after`` ends this call after that many
    steps without finishing the run (tests use it to simulate a kill). Only one process
    trains a folder at a time (``train.lock``). Nothing is written, replaced or deleted before
    :meth:`RunFolder.preflight` passed.
    """
    folder = RunFolder(run_dir)
    if folder.path.exists() and not folder.path.is_dir():
        raise RunError(f"{folder.path} is a file, not a folder; give --out a folder (new or "
                       f"a run folder)")
    folder.lock()
    try:
        return _train(folder, env, config, tutor=tutor, env_name=env_name,
                      env_kwargs=env_kwargs, rules=rules, label=label, resume=resume,
                      force=force, progress=progress, tensorboard=tensorboard, log=log,
                      q_network=q_network, stop_after=stop_after)
    finally:
        folder.unlock()


def _train(folder: RunFolder, env: Any, config: DQNConfig, *, tutor: TutorProtocol | None,
          env_name: str, env_kwargs: Mapping[str, Any] | None = None,
          rules: RulesInfo | None = None, label: str | None = None,
          resume: bool | None = None, force: bool = False, progress: bool = True,
          tensorboard: bool = False, log: Callable[[str], None] = print,
          q_network: Any = None, stop_after: int | None = None) -> tuple[DQN, LearnResult]:
    env_kwargs = dict(env_kwargs or {})
    settings = _settings(env_name, env_kwargs, rules, config)
    agent = DQN(env, config, tutor=tutor, q_network=q_network)
    resumed = False
    folder.preflight()
    if folder.exists() and force:
        folder.discard_previous_run()
    elif folder.exists():
        old = folder.info()
        old_settings = _with_new_fields(old.get("settings") or {}, log)
        if old_settings != settings:
            diff = _diff(old_settings, settings)
            raise RunError(f"{folder.path} holds a different run ({diff}); use another --out, "
                           f"or --force to overwrite it")
        if folder.has_checkpoint() and resume is not False:
            state = checkpoint.load(folder.checkpoint)
            try:
                agent.load_state_dict(state)
            except CheckpointError as exc:
                text = str(exc)
                raise CheckpointError(text if str(folder.checkpoint) in text
                                      else f"{folder.checkpoint}: {text}") from None
            except (ValueError, KeyError, TypeError, IndexError) as exc:
                raise CheckpointError(
                    f"{folder.checkpoint}: its saved state does not fit the run's rules or "
                    f"agent ({exc}); were {RULES_COPY} or {RUN_FILE} edited?") from None
            if agent.step >= config.total_steps:
                if old.get("status") == "finished":
                    raise RunError(f"{folder.path} is a finished run of {agent.step} steps; "
                                   f"ask for more --steps to continue it, or --force to "
                                   f"retrain")
                # killed after its last checkpoint, before "finished" was recorded
                folder.truncate_metrics(agent.step)
                save_report(folder, tutor)
                old.update(status="finished", steps_done=agent.step, updated=_now())
                folder.write_info(old)
                log(f"{folder.path} had reached its {agent.step:,} steps; recorded it as "
                    f"finished")
                return agent, LearnResult()
            folder.truncate_metrics(agent.step)
            resumed = True
            log(f"resuming {folder.path} from its checkpoint at step {agent.step:,} "
                f"({len(agent.history.episode_returns)} episodes)")
        elif folder.has_checkpoint():
            raise RunError(f"{folder.path} already holds a run (checkpoint at "
                           f"{old.get('steps_done', '?')} steps); use --force to overwrite")
        elif resume:
            raise RunError(f"{folder.path}: nothing to resume (no {CHECKPOINT_FILE})")
        # else: the same run, killed before its first checkpoint: it starts over in place
    elif resume:
        raise RunError(f"{folder.path}: nothing to resume (not a run folder)")
    folder.path.mkdir(parents=True, exist_ok=True)
    if not resumed:
        folder.truncate_metrics(-1)

    import torch

    info: dict[str, Any] = {
        "env": env_name, "env_kwargs": env_kwargs, "label": label or _default_label(
            env_name, rules, tutor), "seed": config.seed, "total_steps": config.total_steps,
        "rules_file": rules.name if rules else None,
        "rules_sha256": rules.sha256 if rules else None,
        "rules_copy": RULES_COPY if rules else None, "tutor": tutor is not None,
        "settings": settings, "status": "running", "steps_done": agent.step,
        "created": _now(), "updated": _now(),
        "schedules": {"tau": agent.tau_schedule.describe(),
                      "epsilon": agent.epsilon_schedule.describe()},
        "margin_loss": {"coefficient": config.margin_loss, "margin": config.margin},
        "versions": {"python": platform.python_version(), "torch": torch.__version__},
    }
    if resumed:
        info["created"] = folder.info().get("created", info["created"])
    folder._write_text(CONFIG_FILE, config.to_json() + "\n")
    if rules is not None:
        folder._write_text(RULES_COPY, rules.source_text)
    folder.write_info(info)

    writer = _Writer(folder, tensorboard)
    next_ckpt = (agent.step // config.checkpoint_interval + 1) * config.checkpoint_interval
    due = False  # a checkpoint waits for the train record of its step (see the docstring)

    def save_checkpoint() -> None:
        nonlocal next_ckpt, due
        checkpoint.save(folder.checkpoint, agent.state_dict())
        save_report(folder, tutor)
        info.update(steps_done=agent.step, updated=_now())
        folder.write_info(info)
        next_ckpt = (agent.step // config.checkpoint_interval + 1) * config.checkpoint_interval
        due = False

    def on_episode(a: DQN, episode: int, ret: float, length: int, share: float) -> None:
        nonlocal due
        writer.write({"type": "episode", "step": a.step, "episode": episode, "return": ret,
                      "length": length, "tutor_share": share})
        if a.step >= next_ckpt:
            if a.step % config.log_interval == 0:
                due = True  # on_log follows at this very step: checkpoint after its record
            else:
                save_checkpoint()

    def on_log(a: DQN, metrics: dict[str, float]) -> None:
        rec: dict[str, Any] = {"type": "train", **metrics}
        for key in ("step", "episodes", "updates"):
            rec[key] = int(metrics[key])
        writer.write(rec)
        if due:
            save_checkpoint()

    steps = config.total_steps - agent.step
    if stop_after is not None:
        steps = min(steps, stop_after)
    try:
        result = agent.learn(steps, on_episode=on_episode, on_log=on_log, progress=progress,
                             log=log)
    except KeyboardInterrupt:
        info.update(status="interrupted", updated=_now())
        folder.write_info(info)
        log(f"interrupted at step {agent.step:,}; the checkpoint at step "
            f"{info['steps_done']:,} is kept — run the same command again to resume")
        raise
    except NonFiniteError as exc:
        info.update(status="failed", error=str(exc), updated=_now())
        folder.write_info(info)
        raise
    finally:
        writer.close()
    if due:  # (learn() ended before the train record that the checkpoint waited for)
        save_checkpoint()
    if stop_after is None or agent.step >= config.total_steps:
        save_checkpoint()
        info.update(status="finished")
        folder.write_info(info)
    return agent, result


def _default_label(env_name: str, rules: RulesInfo | None, tutor: Any) -> str:
    if rules is not None:
        name = rules.name.removeprefix("python:")
        return f"{env_name} + {name if rules.name.startswith('python:') else Path(name).stem}"
    return f"{env_name} + tutor" if tutor is not None else f"{env_name} (no tutor)"


def _diff(old: Mapping[str, Any], new: Mapping[str, Any]) -> str:
    parts = []
    for key in ("env", "env_kwargs", "rules_sha256"):
        if old.get(key) != new.get(key):
            parts.append(f"{key}: {old.get(key)!r} there, {new.get(key)!r} now")
    oc, nc = old.get("config") or {}, new.get("config") or {}
    for key in sorted(set(oc) | set(nc)):
        if oc.get(key) != nc.get(key):
            parts.append(f"{key}: {oc.get(key)!r} there, {nc.get(key)!r} now")
    return "; ".join(parts[:4]) + ("; ..." if len(parts) > 4 else "") if parts else "unknown"


def load_agent(run_dir: str | Path, env: Any, tutor: TutorProtocol | None,
               *, weights_only: bool = True) -> DQN:
    """The agent of a run folder, its weights (or full state) loaded from checkpoint.pt."""
    folder = RunFolder(run_dir)
    config = folder.config()
    if not folder.has_checkpoint():
        raise RunError(f"{folder.path}: no {CHECKPOINT_FILE} yet (the run was stopped before "
                       f"its first checkpoint); train it further first")
    agent = DQN(env, config, tutor=tutor)
    try:
        agent.load_state_dict(checkpoint.load(folder.checkpoint), weights_only=weights_only)
    except CheckpointError as exc:
        text = str(exc)
        raise CheckpointError(text if str(folder.checkpoint) in text
                              else f"{folder.checkpoint}: {text}") from None
    except (ValueError, KeyError, TypeError, IndexError) as exc:
        raise CheckpointError(f"{folder.checkpoint}: its saved state does not fit this run "
                              f"({exc}); were {CONFIG_FILE} or {RUN_FILE} edited?") from None
    return agent
