"""Run folders: everything a training run leaves behind, and resuming from it.

Layout of ``RUN_DIR``::

    run.json         what was run: env (+ kwargs), rules file name and sha256, label, seed,
                     status (running | interrupted | failed | finished), steps done, versions
    config.json      the full DQNConfig
    rules.yaml       a copy of the rules' source text (its sha256 is in run.json)
    metrics.jsonl    one JSON object per line: {"type": "episode", step, episode, return,
                     length, tutor_share} after each episode and {"type": "train", step, loss,
                     q_mean, epsilon, tau, tutor_share, recent_return, sps, updates, episodes}
                     every log_interval steps
    checkpoint.pt    the latest checkpoint (see agents.checkpoint), taken between episodes
    report.json      the tutor's accuracy report (AccuracyReport.to_json), report.md likewise
    eval.json        written by ``knowfn eval``

Resuming loads checkpoint.pt and drops metric lines written after it, so a run that was killed
and resumed leaves the same files as one that never stopped.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import math
import os
import platform
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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
LOCK_FILE = "train.lock"
OWNED = (RUN_FILE, CONFIG_FILE, METRICS_FILE, CHECKPOINT_FILE, REPORT_JSON, REPORT_MD,
         EVAL_FILE, RULES_COPY)


class RunError(AgentError):
    """A run folder cannot be used as asked (another run is there, nothing to resume...)."""


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def _json_default(x: Any) -> Any:
    if hasattr(x, "item"):
        return x.item()
    raise TypeError(f"not JSON serialisable: {x!r}")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _clean(value: Any) -> Any:
    return None if isinstance(value, float) and not math.isfinite(value) else value


class RunFolder:
    """Paths and small helpers for one run folder."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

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
            data: dict[str, Any] = json.loads(p.read_text(encoding="utf-8"))
        except ValueError as exc:
            raise CheckpointError(f"{p}: damaged ({exc})") from None
        return data

    def write_info(self, info: Mapping[str, Any]) -> None:
        self._write_text(RUN_FILE, json.dumps(dict(info), indent=2, sort_keys=True) + "\n")

    def config(self) -> DQNConfig:
        p = self.file(CONFIG_FILE)
        try:
            return DQNConfig.from_dict(json.loads(p.read_text(encoding="utf-8")))
        except FileNotFoundError:
            raise RunError(f"{self.path}: no {CONFIG_FILE}; not a complete run folder") from None
        except ValueError as exc:
            raise CheckpointError(f"{p}: damaged ({exc})") from None

    def _write_text(self, name: str, text: str) -> None:
        p = self.file(name)
        tmp = p.with_name(p.name + ".tmp")
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, p)

    def metrics(self, kind: str | None = None) -> list[dict[str, Any]]:
        p = self.file(METRICS_FILE)
        if not p.is_file():
            return []
        out = []
        for line in p.read_text(encoding="utf-8").splitlines():
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except ValueError:
                continue  # a line cut by a kill
            if kind is None or rec.get("type") == kind:
                out.append(rec)
        return out

    def truncate_metrics(self, step: int) -> None:
        """Drop metric lines after ``step`` (written after the checkpoint we resume from)."""
        kept = [r for r in self.metrics() if int(r.get("step", 0)) <= step]
        self._write_text(METRICS_FILE, "".join(
            json.dumps(r, default=_json_default) + "\n" for r in kept))

    def lock(self) -> None:
        """Claim the folder for one training process (a stale lock of a dead one is taken)."""
        p = self.file(LOCK_FILE)
        if p.is_file():
            try:
                pid = int(p.read_text().strip() or 0)
            except ValueError:
                pid = 0
            if pid and pid != os.getpid() and _alive(pid):
                raise RunError(f"{self.path} is being trained by another process (pid {pid}); "
                               f"wait for it, or stop it, before training here")
        self.path.mkdir(parents=True, exist_ok=True)
        p.write_text(str(os.getpid()))

    def unlock(self) -> None:
        p = self.file(LOCK_FILE)
        if p.is_file() and p.read_text().strip() == str(os.getpid()):
            p.unlink()

    def remove_owned(self) -> None:
        for name in OWNED:
            for p in (self.file(name), self.file(name + ".tmp")):
                if p.exists():
                    p.unlink()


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
        self.f.write(json.dumps(rec, default=_json_default) + "\n")
        if self.tb is not None:
            step = int(rec["step"])
            for k, v in rec.items():
                if isinstance(v, (int, float)) and k not in ("step", "type") and v is not None:
                    self.tb.add_scalar(f"{rec['type']}/{k}", v, step)

    def close(self) -> None:
        self.f.close()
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
    trains a folder at a time (``train.lock``).
    """
    folder = RunFolder(run_dir)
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
    if folder.exists() and force:
        folder.remove_owned()
    elif folder.exists():
        old = folder.info()
        old_settings = _with_new_fields(old.get("settings") or {}, log)
        if old_settings != settings:
            diff = _diff(old_settings, settings)
            raise RunError(f"{folder.path} holds a different run ({diff}); use another --out, "
                           f"or --force to overwrite it")
        if folder.has_checkpoint() and resume is not False:
            state = checkpoint.load(folder.checkpoint)
            agent.load_state_dict(state)
            if agent.step >= config.total_steps:
                raise RunError(f"{folder.path} is a finished run of {agent.step} steps; ask for "
                               f"more --steps to continue it, or --force to retrain")
            folder.truncate_metrics(agent.step)
            resumed = True
            log(f"resuming {folder.path} from its checkpoint at step {agent.step:,} "
                f"({len(agent.history.episode_returns)} episodes)")
        elif folder.has_checkpoint():
            raise RunError(f"{folder.path} already holds a run (checkpoint at "
                           f"{old.get('steps_done', '?')} steps); use --force to overwrite")
        elif resume:
            raise RunError(f"{folder.path}: nothing to resume (no {CHECKPOINT_FILE})")
        else:
            folder.remove_owned()  # the same run, killed before its first checkpoint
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

    def save_checkpoint() -> None:
        checkpoint.save(folder.checkpoint, agent.state_dict())
        save_report(folder, tutor)
        info.update(steps_done=agent.step, updated=_now())
        folder.write_info(info)

    def on_episode(a: DQN, episode: int, ret: float, length: int, share: float) -> None:
        nonlocal next_ckpt
        writer.write({"type": "episode", "step": a.step, "episode": episode, "return": ret,
                      "length": length, "tutor_share": share})
        if a.step >= next_ckpt:
            save_checkpoint()
            next_ckpt = (a.step // config.checkpoint_interval + 1) * config.checkpoint_interval

    def on_log(a: DQN, metrics: dict[str, float]) -> None:
        rec: dict[str, Any] = {"type": "train", **metrics}
        for key in ("step", "episodes", "updates"):
            rec[key] = int(metrics[key])
        writer.write(rec)

    steps = config.total_steps - agent.step
    if stop_after is not None:
        steps = min(steps, stop_after)
    try:
        result = agent.learn(steps, on_episode=on_episode, on_log=on_log, progress=progress)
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
    agent.load_state_dict(checkpoint.load(folder.checkpoint), weights_only=weights_only)
    return agent
