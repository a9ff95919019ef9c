"""One run folder on disk: its file names, reading and writing each file, and its lock.

Everything here is plain JSON and text (no torch): ``knowfn report`` and ``knowfn compare``
read a folder with it, and :mod:`agents.run` trains into one with it. The layout, the write
order that makes a killed run resume byte-identically, and the status rules are described in
:mod:`knowfn.runs`.
"""

from __future__ import annotations

import json
import math
import os
import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import filelock

from knowfn.errors import KnowfnError, KnowfnWarning
from knowfn.runs.atomic import TMP_SUFFIX, atomic_write, unwritable_reason

#: The largest seed a run takes: every RNG a run seeds (NumPy, torch, Python's, Gymnasium's
#: ``reset(seed=)``) accepts 0..2**32 - 1. ``knowfn train --seed``, ``DQNConfig.seed`` and a
#: sweep's seeds are held to it.
SEED_MAX = 2**32 - 1

RUN_FILE = "run.json"
CONFIG_FILE = "config.json"
METRICS_FILE = "metrics.jsonl"
CHECKPOINT_FILE = "checkpoint.pt"
REPORT_JSON = "report.json"
REPORT_MD = "report.md"
REPORT_HTML = "report.html"
EVAL_FILE = "eval.json"
RULES_COPY = "rules.yaml"
SB3_MODEL = "sb3_model.zip"
ABLATION_FILE = "ablation.json"
TIMING_FILE = "timing.jsonl"
LOCK_FILE = "train.lock"
OWNED = (RUN_FILE, CONFIG_FILE, METRICS_FILE, CHECKPOINT_FILE, REPORT_JSON, REPORT_MD,
         REPORT_HTML, EVAL_FILE, RULES_COPY, TIMING_FILE, SB3_MODEL, ABLATION_FILE)
"""The files a run folder holds (besides the lock): no others are written or deleted."""
DISCARDED = (CHECKPOINT_FILE, REPORT_JSON, REPORT_MD, REPORT_HTML, EVAL_FILE, RULES_COPY,
             SB3_MODEL, ABLATION_FILE)
"""What ``--force`` discards of a previous run (the rest is overwritten in place); also the
copy of Python rules, named after the rules (:func:`rules_copy_name`)."""


def _copy_of(rules: RulesInfo | None) -> tuple[str, ...]:
    """The name a run with ``rules`` keeps their copy under, as a tuple (none without)."""
    return (rules_copy_name(rules.name),) if rules is not None else ()


def rules_copy_name(rules_name: str) -> str:
    """The file a run folder keeps its rules' copy in: ``rules.yaml`` for a rule file, the
    Python file's own name for ``pyfile:my_rules.py``, ``MODULE.py`` for ``python:MODULE``
    (never a ``.yaml`` name for Python source)."""
    if rules_name.startswith("pyfile:"):
        return Path(rules_name.removeprefix("pyfile:")).name
    if rules_name.startswith("python:"):
        return rules_name.removeprefix("python:") + ".py"
    return RULES_COPY
TIMING_FIELDS = ("sps",)
"""Fields of train records that are wall-clock measurements (they go to timing.jsonl)."""
_INT_FIELDS = ("step", "episode", "length", "episodes", "updates")
_FLOAT_FIELDS = ("return", "tutor_share", "loss", "q_mean", "epsilon", "tau", "recent_return")


class RunError(KnowfnError):
    """A run folder cannot be used as asked (another run is there, nothing to resume, a
    damaged file...); the message names the file and, for a damaged one, the field."""


@dataclass(frozen=True, slots=True)
class RulesInfo:
    """The rules a run was trained with: their file name, source text and sha256."""

    name: str
    source_text: str
    sha256: str


def python_bytes(text: str) -> bytes:
    """A Python module's source ``text`` encoded as its coding line declares (PEP 263, line 1
    or 2; UTF-8 without one), so that Python reads the bytes back as the same text: a
    ``latin-1`` module's copy written as UTF-8 would import as other strings (and sha256)."""
    import io
    import tokenize

    raw = text.encode("utf-8")
    try:
        encoding, _ = tokenize.detect_encoding(io.BytesIO(raw).readline)
        return text.encode(encoding)
    except (SyntaxError, LookupError, UnicodeEncodeError):
        return raw  # (it was read with that encoding, so this is not reached in practice)


def foreign_evaluation(info: Mapping[str, Any], eval_epsilon: Any,
                       data: Mapping[str, Any], use_masks: bool = True) -> str | None:
    """How the evaluation ``data`` (eval.json's fields) was not played under the run's own
    settings, or None: another epsilon than the run's ``eval_epsilon``, sticky actions, a
    tutored run without its constrain masks, a plain run with a rule file's masks, or the
    masks of other rules than the run's
    (``rules_sha256``); ``use_masks``: the run's own (a run trained without the masks is
    evaluated without them). ``knowfn eval`` writes only its own into eval.json; ``knowfn
    compare`` leaves such a result out (an older knowfn wrote every evaluation there)."""
    if data.get("epsilon") != eval_epsilon:
        return f"played at epsilon {data.get('epsilon')}, the run's eval_epsilon is {eval_epsilon}"
    if data.get("sticky") is not None:
        return f"played under sticky actions {data['sticky']}"
    if info.get("tutor") and data.get("masks") is False and use_masks:
        return "played without the constrain masks (--no-masks)"
    if info.get("tutor") and data.get("masks") is True and not use_masks:
        return "played with the constrain masks, which the run trained without (--rules)"
    if not info.get("tutor") and data.get("masks"):
        return "played with a rule file's masks, which the plain run trained without (--rules)"
    own, used = info.get("rules_sha256"), data.get("rules_sha256")
    if own and used and used != own:
        return "played with the masks of other rules than the run's (--rules)"
    return None


def _short(value: Any) -> str:
    text = json.dumps(value, default=str)
    return text if len(text) <= 60 else text[:57] + "..."


def _json_default(x: Any) -> Any:
    if hasattr(x, "item"):  # numpy and torch scalars
        return x.item()
    raise TypeError(f"not JSON serialisable: {x!r}")


def _clean(value: Any) -> Any:
    """Non-finite floats become null (strict JSON), inside nested mappings too (``weights``)."""
    if isinstance(value, Mapping):
        return {k: _clean(v) for k, v in value.items()}
    return None if isinstance(value, float) and not math.isfinite(value) else value


def _check_weights(value: Any) -> str | None:
    """Why a train record's ``weights`` (guide name -> weight or null) is malformed, or None."""
    if not isinstance(value, dict):
        return f"must be an object of guide name -> weight, got {_short(value)}"
    for name, w in value.items():
        if w is not None and not (isinstance(w, (int, float)) and not isinstance(w, bool)):
            return f"weight of {name!r} must be a number or null, got {_short(w)}"
    return None


def lock_held(path: Path) -> bool | None:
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


def check_writable_dir(path: Path) -> None:
    """Raise a RunError unless files can be created in the folder ``path``."""
    if not path.is_dir():
        raise RunError(f"{path} is not a folder")
    why = unwritable_reason(path)
    if why is not None:
        raise RunError(f"cannot write into {path} ({why}); nothing was changed — make it "
                       f"writable or choose another folder")


def _read_object(p: Path, what: str) -> dict[str, Any]:
    """The JSON object in ``p``; a RunError naming the file for anything else."""
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except ValueError as exc:
        raise RunError(f"{p}: damaged, not valid JSON ({exc}); restore it from a copy, "
                       f"or retrain with --force") from None
    except OSError as exc:
        raise RunError(f"{p}: cannot read it ({exc.strerror or exc})") from None
    if not isinstance(data, dict):
        raise RunError(f"{p}: damaged (expected a JSON object{what}, got "
                       f"{type(data).__name__}); restore it from a copy, or retrain with "
                       f"--force")
    return data


class RunFolder:
    """Paths and the reading and writing of one run folder's files (see :mod:`knowfn.runs`)."""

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

    def refuse_strays(self, force: bool, rules: RulesInfo | None = None) -> None:
        """Raise a RunError, unless ``force``, when a folder without run.json holds
        run-folder names (a run whose run.json was lost, or someone's own files): a new run
        would overwrite them — the copy of the run's ``rules`` included, named after them
        (``my_rules.py``). For knowfn's DQN and the SB3 recipe alike."""
        if force or self.exists() or not self.path.is_dir():
            return
        strays = [n for n in dict.fromkeys((*OWNED, *_copy_of(rules)))
                  if n != RUN_FILE and (self.file(n).exists() or self.file(n).is_symlink())]
        if strays:
            raise RunError(f"{self.path} holds {', '.join(strays)} but no {RUN_FILE} (a run "
                           f"whose {RUN_FILE} was lost, or files of your own): training would "
                           f"overwrite them. Give another --out, or --force (force=True) to "
                           f"overwrite them")

    # --- run.json, config.json, the other whole files ------------------------------------
    def _not_a_run(self) -> str:
        """Why this path is no run folder, and what to give instead: a file is not one, a
        folder of runs (``runs/``) names the runs it holds, a missing one says how to make it
        (a file or a folder of one's own is never offered as ``--out``)."""
        where = f"{self.path}: not a run folder (no {RUN_FILE})"
        made = "give the folder that `knowfn train --out` wrote"
        if not self.path.exists():
            return (f"{self.path}: no such folder; train a run there with "
                    f"`knowfn train --env ENV --steps N --out {self.path}`")
        if not self.path.is_dir():
            return f"{self.path}: a file, not a run folder; {made} (it holds {RUN_FILE})"
        try:
            runs = sorted(c.name for c in self.path.iterdir()
                          if c.is_dir() and (c / RUN_FILE).is_file())
        except OSError:
            runs = []
        if runs:
            shown = ", ".join(str(self.path / r) for r in runs[:3])
            more = f" and {len(runs) - 3} more" if len(runs) > 3 else ""
            return f"{where}, but it holds runs: {shown}{more}; give one of them"
        return f"{where}; {made}"

    def info(self) -> dict[str, Any]:
        """run.json, its field types checked; a "running" status that no process backs (no
        one holds the lock: a kill -9) reads as "interrupted"."""
        p = self.file(RUN_FILE)
        if not p.is_file():
            raise RunError(self._not_a_run())
        data = _read_object(p, "")
        for key, kinds in (("env", str), ("seed", int), ("steps_done", int),
                           ("env_kwargs", dict), ("settings", dict), ("status", str)):
            value = data.get(key)
            if value is not None and (not isinstance(value, kinds) or isinstance(value, bool)):
                kind = {str: "a string", int: "an integer", dict: "an object"}[kinds]
                raise RunError(f"{p}: field {key!r} must be {kind}, got {_short(value)}; "
                               f"the file was edited or damaged")
        config = (data.get("settings") or {}).get("config")
        if config is not None and not isinstance(config, dict):
            raise RunError(f"{p}: field 'settings.config' must be an object, got "
                           f"{_short(config)}; the file was edited or damaged")
        if data.get("status") == "running" and not lock_held(self.file(LOCK_FILE)):
            data["status"] = "interrupted"  # its trainer died without saying so (kill -9)
        return data

    def write_info(self, info: Mapping[str, Any]) -> None:
        self.write_text(RUN_FILE, json.dumps(dict(info), indent=2, sort_keys=True) + "\n")

    def config_data(self) -> dict[str, Any]:
        """config.json as a JSON object (the agent checks and builds its config from it)."""
        p = self.file(CONFIG_FILE)
        if not p.exists():
            raise RunError(f"{self.path}: no {CONFIG_FILE}; not a complete run folder")
        return _read_object(p, " of config fields")

    def write_text(self, name: str, text: str) -> None:
        """Replace the folder's file ``name`` atomically (:func:`knowfn.runs.atomic_write`)."""
        atomic_write(self.file(name), text)

    def write_rules_copy(self, rules: RulesInfo) -> str:
        """Write the run's copy of its rules under :func:`rules_copy_name` and return that
        name; Python source in the encoding it declares (:func:`python_bytes`)."""
        name = rules_copy_name(rules.name)
        atomic_write(self.file(name), python_bytes(rules.source_text)
                     if name.endswith(".py") else rules.source_text)
        return name

    def evaluation(self) -> dict[str, Any] | None:
        """eval.json (None before ``knowfn eval`` wrote one)."""
        p = self.file(EVAL_FILE)
        return _read_object(p, "") if p.is_file() else None

    def write_evaluation(self, result: Mapping[str, Any]) -> None:
        self.write_text(EVAL_FILE, json.dumps(dict(result), indent=2) + "\n")

    def write_report(self, report: Any) -> None:
        """report.json (and report.md where the report has a markdown form: the table and
        findings ``knowfn report --format markdown`` shows, without the command's transfer
        lines and notes) of a tutor's ``report()``: an
        :class:`knowfn.AccuracyReport` or any object with ``to_records``."""
        text = report.to_json() if hasattr(report, "to_json") else json.dumps(
            report.to_records())
        self.write_text(REPORT_JSON, text + "\n")
        if hasattr(report, "to_markdown"):  # (as knowfn report shows it: with the effects)
            shown = report.as_shown(self.path) if hasattr(report, "as_shown") else report
            self.write_text(REPORT_MD, shown.to_markdown())

    def report_file(self) -> Path:
        """report.json, the tutor's accuracy report (load it with
        :meth:`knowfn.AccuracyReport.load`); a RunError when the run has none (yet)."""
        info = self.info()
        if not info.get("tutor"):
            raise RunError(f"{self.path} was trained without a tutor (--no-tutor), so it has "
                           f"no accuracy report; train with --rules FILE to get one")
        p = self.file(REPORT_JSON)
        if p.exists() and not p.is_file():
            raise RunError(f"{p}: not a file (a folder?); remove it, and `knowfn train` with "
                           f"the run's command writes the report again at its next checkpoint")
        if not p.is_file():
            if info.get("status") == "finished":
                raise RunError(f"{p}: missing, though the run finished (deleted or moved?); "
                               f"restore it, or extend the run (more --steps): its next "
                               f"checkpoint writes it again")
            raise RunError(f"{p}: no report yet — it is written with each checkpoint; let "
                           f"the run reach its first checkpoint or finish")
        return p

    # --- metrics.jsonl and timing.jsonl ---------------------------------------------------
    def _lines(self, name: str) -> list[tuple[str, dict[str, Any]]]:
        """(raw line, record) of a JSON-lines file, each record checked; a last line cut short
        by a kill (no newline, not JSON) is left out, any other damage is a RunError naming
        FILE:LINE and the field."""
        p = self.file(name)
        if not p.is_file():
            if p.exists():
                raise RunError(f"{p}: not a file (a folder?); it holds the run's record: "
                               f"restore it, or train the run anew with --force")
            done = (self.info().get("steps_done") or 0) if name == METRICS_FILE and \
                self.file(RUN_FILE).is_file() else 0
            if done > 0:  # (metrics are written before the checkpoint that counts them)
                raise RunError(f"{p} is missing, but {RUN_FILE} records {done:,} steps done: "
                               f"the run's record was deleted or moved; restore it, or train "
                               f"anew with --force")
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
                                          and not isinstance(v, bool) and math.isfinite(v)):
                    # (json reads NaN / Infinity, which knowfn never writes: _clean)
                    raise RunError(f"{p}:{n}: field {key!r} must be a finite number or null, "
                                   f"got {_short(v)}; the file was edited or damaged")
            why = _check_weights(rec["weights"]) if "weights" in rec else None
            if why is not None:
                raise RunError(f"{p}:{n}: field 'weights' {why}; the file was edited or "
                               f"damaged")
            out.append((line, rec))
        return out

    def metrics(self, kind: str | None = None) -> list[dict[str, Any]]:
        """The records of metrics.jsonl (``kind``: only ``"episode"`` or ``"train"`` ones)."""
        return [rec for _, rec in self._lines(METRICS_FILE)
                if kind is None or rec.get("type") == kind]

    def timing(self) -> list[dict[str, Any]]:
        """The wall-clock records (``sps``) of timing.jsonl."""
        return [rec for _, rec in self._timing_lines()]

    def _timing_lines(self) -> list[tuple[str, dict[str, Any]]]:
        """timing.jsonl's lines, a damaged one dropped with a warning rather than refused:
        wall-clock speed only, kept apart from the run's record so that it can never stop a
        resume or a report (metrics.jsonl's damage still does)."""
        try:
            return self._lines(TIMING_FILE)
        except RunError as exc:
            if not self.file(TIMING_FILE).is_file():
                raise
            first = str(exc)
        out = []
        text = self.file(TIMING_FILE).read_text(encoding="utf-8", errors="replace")
        for line in text.split("\n"):
            try:
                rec = json.loads(line)
            except ValueError:
                continue
            v = rec.get("step") if isinstance(rec, dict) else None
            sps = rec.get("sps") if isinstance(rec, dict) else None
            if isinstance(v, int) and not isinstance(v, bool) and (sps is None or (
                    isinstance(sps, (int, float)) and not isinstance(sps, bool)
                    and math.isfinite(sps))):
                out.append((line, rec))
        warnings.warn(f"{first.split('; ')[0]}: timing.jsonl holds the run's speed only, "
                      f"so its damaged lines are left out (resuming rewrites it without "
                      f"them)", KnowfnWarning, stacklevel=3)
        return out

    def missing_episodes(self, step: int, episodes: int) -> str | None:
        """Why metrics.jsonl cannot be the record of a run resumed at ``step`` whose checkpoint
        counts ``episodes`` finished episodes (it holds fewer up to that step: emptied, cut
        or edited by hand; or a record of a step at or before the previous one of its type:
        lines copied or moved), or None. Resuming would append to a record that misses them, and
        report, compare and the sweep would read the shorter run."""
        have, last = 0, {"episode": -1, "train": -1}
        for _, rec in self._lines(METRICS_FILE):
            kind = rec.get("type")
            if kind in last and rec["step"] <= step:
                if rec["step"] <= last[kind]:  # (one of each per step at most, in order)
                    return (f"{self.file(METRICS_FILE)} has a {kind} record at step "
                            f"{rec['step']:,} after one at step {last[kind]:,} (lines copied "
                            f"or moved by hand): restore the file, or train the run anew "
                            f"with --force")
                last[kind] = rec["step"]
                have += kind == "episode"
        if have >= episodes:
            return None
        return (f"{self.file(METRICS_FILE)} holds {have} of the {episodes} episodes the "
                f"checkpoint at step {step:,} has finished (the file was emptied, cut or "
                f"edited): restore it, or train the run anew with --force")

    def truncate_metrics(self, step: int) -> None:
        """Drop metric (and timing) lines after ``step``: written after the checkpoint we
        resume from. The kept lines are kept byte for byte."""
        for name in (METRICS_FILE, TIMING_FILE):
            lines = self._lines(name) if name == METRICS_FILE else self._timing_lines()
            kept = [line for line, rec in lines if rec["step"] <= step]
            if kept or self.file(name).exists():
                self.write_text(name, "".join(line + "\n" for line in kept))

    # --- the lock and the checks before writing -------------------------------------------
    def lock(self) -> None:
        """Claim the folder for one training process: an OS file lock (``flock`` through
        ``filelock``) that dies with its process, so a kill -9 leaves no stale lock and a
        leftover ``train.lock`` (of any content) blocks nobody. A folder this call created is
        removed again by :meth:`unlock` when nothing but the lock was written into it (a run
        refused before its first file leaves no empty folder behind)."""
        created = not self.path.exists()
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
        try:  # (a reader's lock_held probe holds it for microseconds: wait that out)
            lock.acquire(timeout=0.5, poll_interval=0.02)
        except filelock.Timeout:
            raise RunError(f"{self.path} is being trained by another process (it holds "
                           f"{p}); wait for it, or stop it, before training here") from None
        except OSError as exc:
            raise RunError(f"cannot write into {self.path} ({exc.strerror or exc}); "
                           f"nothing was changed") from None
        self._lock = lock
        self._created = created

    def unlock(self) -> None:
        lock = getattr(self, "_lock", None)
        if lock is None:
            return
        if getattr(self, "_created", False):  # (removed while still held: no one else
            try:                                #  can have claimed it in between)
                if [p.name for p in self.path.iterdir()] == [LOCK_FILE]:
                    self.file(LOCK_FILE).unlink()
                    self.path.rmdir()
            except OSError:
                pass  # (a folder that can't be tidied is only untidy)
        lock.release()
        self._lock = None
        self._created = False

    def is_locked(self) -> bool:
        """Whether a process trains this folder right now (holds ``train.lock``)."""
        return bool(lock_held(self.file(LOCK_FILE)))

    def preflight(self, rules: RulesInfo | None = None) -> None:
        """Raise before anything is written when a write would fail or destroy something:
        every path a run writes (the copy of its ``rules`` too) must be a regular file or
        absent, the folder writable."""
        for name in (*OWNED, LOCK_FILE, *_copy_of(rules)):
            self.check_target(name)
        check_writable_dir(self.path)

    def check_target(self, name: str) -> None:
        """Raise a RunError when ``name`` (or its atomic-write temp file) is there but not a
        regular file: a folder or a special file that writing it would fail on or destroy."""
        for p in (self.file(name), self.file(name + TMP_SUFFIX)):
            if (p.exists() or p.is_symlink()) and not p.is_file():
                raise RunError(f"{p} is not a regular file (a folder or a special file); "
                               f"knowfn writes that name: move it away. Nothing was changed")

    def discard_previous_run(self) -> None:
        """``--force``: drop the previous run's checkpoint, report and eval (after
        :meth:`preflight`); run.json, config.json and the metrics are overwritten in place."""
        for name in (*DISCARDED, *self.python_rules_copy()):
            for p in (self.file(name), self.file(name + TMP_SUFFIX)):
                if p.is_file():
                    p.unlink()

    def python_rules_copy(self) -> list[str]:
        """The previous run's copy of its Python rules, as its run.json names it (only that
        file: other ``.py`` files in the folder are the user's)."""
        try:
            name = json.loads(self.file(RUN_FILE).read_text(encoding="utf-8")).get("rules_copy")
        except (OSError, ValueError, AttributeError):
            return []
        if isinstance(name, str) and name.endswith(".py") and Path(name).name == name:
            return [name]
        return []


class MetricsWriter:
    """Appends records to metrics.jsonl (line-buffered: a kill loses at most a partial last
    line, which readers drop), their wall-clock fields to timing.jsonl, and hands each record
    to an optional ``mirror`` (an object with ``write(record)`` and ``close()``, e.g. the
    agent's TensorBoard writer)."""

    def __init__(self, folder: RunFolder, mirror: Any = None) -> None:
        self.mirror = mirror
        self.f: TextIO = open(folder.file(METRICS_FILE), "a", encoding="utf-8",  # noqa: SIM115
                              buffering=1)
        self.timing: TextIO = open(folder.file(TIMING_FILE), "a",  # noqa: SIM115
                                   encoding="utf-8", buffering=1)

    def write(self, record: Mapping[str, Any]) -> None:
        rec = {k: _clean(v) for k, v in record.items()}
        timing = {k: rec.pop(k) for k in TIMING_FIELDS if k in rec}
        self.f.write(json.dumps(rec, default=_json_default) + "\n")
        if timing:
            self.timing.write(json.dumps({"step": rec["step"], **timing},
                                         default=_json_default) + "\n")
        if self.mirror is not None:
            self.mirror.write(rec)

    def close(self) -> None:
        self.f.close()
        self.timing.close()
        if self.mirror is not None:
            self.mirror.close()
