"""Training a DQN into a run folder, resuming from it, and loading its agent back.

The folder itself — file names, reading and writing each file, the lock, the status rules and
the resume-compatibility rule — is :mod:`knowfn.runs` (torch-free, so ``knowfn report`` and
``knowfn compare`` need no torch); this module adds what needs the agent: building a
:class:`DQNConfig` from config.json, the checkpoints, and the training loop's hooks that keep
the folder's write order (a checkpoint never covers a metrics line not yet written; see
:mod:`knowfn.runs` for why a killed and resumed run is byte-identical to an uninterrupted
one).

A call is described by a :class:`TrainSpec` (what to train and how this call behaves) and run
by :func:`train_with`; :func:`train` takes the same fields as keywords.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import platform
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from agents import checkpoint
from agents.config import DQNConfig
from agents.dqn import DQN, LearnResult
from agents.errors import AgentError, CheckpointError, ConfigError, NonFiniteError
from knowfn import runs
from knowfn.protocol import TutorProtocol
from knowfn.runs import (  # re-exported: agents.run was where these lived
    CHECKPOINT_FILE,
    CONFIG_FILE,
    DISCARDED,
    EVAL_FILE,
    LOCK_FILE,
    METRICS_FILE,
    OWNED,
    REPORT_JSON,
    REPORT_MD,
    RULES_COPY,
    RUN_FILE,
    TIMING_FIELDS,
    TIMING_FILE,
    RulesInfo,
    RunError,
    check_writable_dir,
)
from knowfn.runs.resume import config_changes

__all__ = [
    "CHECKPOINT_FILE", "CONFIG_FILE", "DISCARDED", "EVAL_FILE", "LOCK_FILE", "METRICS_FILE",
    "OWNED", "REPORT_JSON", "REPORT_MD", "RULES_COPY", "RUN_FILE", "TIMING_FIELDS",
    "TIMING_FILE", "RulesInfo", "RunError", "RunFolder", "TrainSpec", "check_writable_dir",
    "guide_weights", "load_agent", "read_config", "save_report", "train", "train_with",
]


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


def _short(value: Any) -> str:
    text = json.dumps(value, default=str)
    return text if len(text) <= 60 else text[:57] + "..."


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


def read_config(folder: runs.RunFolder) -> DQNConfig:
    """The run's DQNConfig from its config.json, each field's type checked (a RunError that
    names the file and the field for an edited or damaged one). An SB3 run's config is
    SB3's keywords: refused as such, not as a list of unknown fields."""
    info = folder.info() if folder.exists() else {}
    algo = info.get("algo")
    if algo not in (None, "dqn"):
        cls = "TutoredMaskablePPO" if algo == "maskable-ppo" else "TutoredDQN"
        raise RunError(f"{folder.file(runs.RUN_FILE)}: an --algo {algo} run "
                       f"(Stable-Baselines3), not a knowfn DQN run: knowfn eval, scorecard and "
                       f"train --resume read DQN runs (knowfn report and compare read both); "
                       f"load its sb3_model.zip with knowfn.integrations.{cls}.load(path, "
                       f"env=..., tutor=...), or train into another --out (--force replaces it)")
    data = folder.config_data()
    p = folder.file(CONFIG_FILE)
    hints = typing.get_type_hints(DQNConfig)
    for key, value in data.items():
        if key in hints and not _type_ok(value, hints[key]):
            name = getattr(hints[key], "__name__", None) or str(hints[key])
            raise RunError(f"{p}: field {key!r} must be {name}, got "
                           f"{_short(value)}; the file was edited or damaged")
    recorded = (info.get("settings") or {}).get("config") or {}
    _, refused = config_changes(recorded, data)  # (a field one of them lacks: newer code's)
    edited = [(k, a, b) for k, a, b in refused if k in recorded and k in data]
    if edited:  # (both are written together; one was edited since)
        said = "; ".join(f"{k}: {a!r} in {RUN_FILE}, {b!r} here" for k, a, b in edited[:4])
        raise RunError(f"{p} disagrees with the run's {RUN_FILE} ({said}): one of them was "
                       f"edited; restore it (a resume, eval or scorecard reads the run both "
                       f"name), or train anew with --force")
    try:
        return DQNConfig.from_dict(data)
    except (AgentError, ValueError, TypeError) as exc:
        raise RunError(f"{p}: {exc}") from None


class RunFolder(runs.RunFolder):
    """:class:`knowfn.runs.RunFolder` whose :meth:`config` is the agent's DQNConfig."""

    def config(self) -> DQNConfig:
        return read_config(self)


def save_report(folder: runs.RunFolder, tutor: TutorProtocol | None) -> None:
    """Write the tutor's accuracy report into the folder (nothing without a tutor)."""
    if tutor is not None:
        folder.write_report(tutor.report())


@dataclass(frozen=True)
class TrainSpec:
    """One training call: what to train, and how this call behaves.

    What: ``env`` (built with ``env_name`` and ``env_kwargs``, recorded for eval), ``config``,
    ``tutor`` (None: the plain DQN), ``rules`` (the tutor's source, copied into the folder),
    ``env_sha256`` (the hash of a file the env reads, e.g. a CSV trace: a resume on an edited
    one is refused), ``label`` (for ``knowfn compare``; default env + rules name) and ``q_network``.
    How: ``resume`` (None = automatic: resume if the folder holds a checkpoint of the same
    run; True = require one; False = refuse to touch an existing run unless ``force``),
    ``force`` (discard the folder's run and start over), ``progress`` (a progress bar),
    ``tensorboard`` (mirror the metrics to RUN_DIR/tensorboard), ``log`` (where messages go)
    and ``stop_after`` (end this call after that many steps without finishing the run; tests
    use it to simulate a kill).
    """

    env: Any
    config: DQNConfig
    env_name: str
    tutor: TutorProtocol | None = None
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    rules: RulesInfo | None = None
    env_sha256: str | None = None
    label: str | None = None
    q_network: Any = None
    resume: bool | None = None
    force: bool = False
    progress: bool = True
    tensorboard: bool = False
    log: Callable[[str], None] = print
    stop_after: int | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.config, DQNConfig):
            raise ConfigError(f"TrainSpec(config=...) takes an agents.DQNConfig, got "
                              f"{type(self.config).__name__}; build one: DQNConfig(**values) "
                              f"or DQNConfig.from_dict(values)")
        if not isinstance(self.env_name, str) or not self.env_name:
            raise ConfigError(f"TrainSpec(env_name=...) is the name the run records (eval "
                              f"rebuilds the env by it), got {self.env_name!r}")
        spec_id = getattr(getattr(self.env, "spec", None), "id", None)
        if isinstance(spec_id, str) and self.env_name != spec_id and _registered(self.env_name):
            raise ConfigError(f"TrainSpec(env_name={self.env_name!r}) names another Gymnasium "
                              f"env than the one given ({spec_id!r}); the run would record "
                              f"the wrong env for eval and resume: env_name={spec_id!r}")

    def settings(self) -> dict[str, Any]:
        """What a resume must match (:func:`knowfn.runs.settings`)."""
        return runs.settings(self.env_name, self.env_kwargs,
                             self.rules.sha256 if self.rules else None, self.config.to_dict(),
                             self.env_sha256)


def _registered(name: str) -> bool:
    """Whether ``name`` is a Gymnasium env id (knowfn's own names, such as ``breakout`` or
    ``autoscale:train-mix``, are not)."""
    import gymnasium as gym

    return name in gym.registry


def train(run_dir: str | Path, env: Any, config: DQNConfig, *, tutor: TutorProtocol | None,
          env_name: str, **options: Any) -> tuple[DQN, LearnResult]:
    """:func:`train_with` ``TrainSpec(env, config, env_name, tutor, **options)`` (the
    options are :class:`TrainSpec`'s fields)."""
    return train_with(run_dir, TrainSpec(env, config, env_name, tutor, **options))


def train_with(run_dir: str | Path, spec: TrainSpec) -> tuple[DQN, LearnResult]:
    """Train into ``run_dir``, resuming from its checkpoint when it holds this run.

    Only one process trains a folder at a time (``train.lock``). Nothing is written, replaced
    or deleted before :meth:`knowfn.runs.RunFolder.preflight` passed.
    """
    folder = RunFolder(run_dir)
    if folder.path.exists() and not folder.path.is_dir():
        raise RunError(f"{folder.path} is a file, not a folder; give --out a folder (new or "
                       f"a run folder)")
    folder.lock()
    try:
        return _train(folder, spec)
    finally:
        folder.unlock()


def _recorded_decays(folder: RunFolder, config: DQNConfig) -> DQNConfig:
    """Extending the folder's run with more ``total_steps``: a decay given as a fraction (the
    default form) keeps the step count the run recorded, as ``knowfn train`` does (it starts
    from the run's own config). Resolved against the new total instead, it would differ, and
    the resume be refused as another run."""
    try:
        old = folder.config_data() if folder.file(CONFIG_FILE).is_file() else {}
    except Exception:  # noqa: BLE001 - a damaged config.json: the resume check says so
        return config
    keep = {f"{k}_decay_steps": old[f"{k}_decay_steps"] for k in ("epsilon", "tau")
            if getattr(config, f"{k}_decay_steps") is None
            and old.get(f"{k}_decay_fraction") == getattr(config, f"{k}_decay_fraction")
            and isinstance(old.get(f"{k}_decay_steps"), int)
            and old.get("total_steps") != config.total_steps}
    return config.replace(**keep) if keep else config


def _load_checkpoint(folder: runs.RunFolder, agent: DQN, *, weights_only: bool,
                     fit: str, edited: str) -> None:
    """Load the folder's checkpoint into ``agent``; every failure is a CheckpointError that
    names the file (``fit``: what the state must fit; ``edited``: the files to suspect)."""
    try:
        agent.load_state_dict(checkpoint.load(folder.checkpoint), weights_only=weights_only)
    except CheckpointError as exc:
        text = str(exc)
        raise CheckpointError(text if str(folder.checkpoint) in text
                              else f"{folder.checkpoint}: {text}") from None
    except (ValueError, KeyError, TypeError, IndexError) as exc:
        raise CheckpointError(f"{folder.checkpoint}: its saved state does not fit {fit} "
                              f"({exc}); were {edited} edited?") from None


def _resume(folder: RunFolder, spec: TrainSpec, agent: DQN
            ) -> tuple[str, dict[str, Any], list[runs.Change]]:
    """Decide what this call does with the folder: ``("new", {}, [])``, ``("resume", old
    run.json, changes)`` (the agent is loaded from the checkpoint) or ``("done", old, [])``
    (it had reached its steps: recorded as finished). Raises when the folder holds another
    run or the call's ``resume`` / ``force`` forbid what the folder needs."""
    if spec.resume and spec.force:  # (before anything is discarded)
        raise RunError("resume=True (--resume: continue the run) and force=True (--force: "
                       "discard it and start over) contradict each other; give one of them")
    if folder.exists() and spec.force:
        folder.discard_previous_run()
        return "new", {}, []
    if not folder.exists():
        if spec.resume:
            raise RunError(f"{folder.path}: nothing to resume (not a run folder)")
        folder.refuse_strays(spec.force, spec.rules)
        return "new", {}, []
    old = folder.info()
    recorded = runs.with_new_fields(old.get("settings") or {}, DQNConfig().to_dict(), spec.log)
    changes = runs.check_resumable(str(folder.path), recorded, spec.settings())
    if folder.has_checkpoint() and spec.resume is not False:
        _load_checkpoint(folder, agent, weights_only=False, fit="the run's rules or agent",
                         edited=f"{RULES_COPY} or {RUN_FILE}")
        if agent.step >= spec.config.total_steps:
            if old.get("status") == "finished":
                raise RunError(f"{folder.path} is a finished run of {agent.step} steps; ask "
                               f"for more --steps to continue it, or --force to retrain")
            if agent.step > spec.config.total_steps:
                raise RunError(f"{folder.path}: its checkpoint is at step {agent.step:,}, past "
                               f"the {spec.config.total_steps:,} steps asked for; ask for at "
                               f"least {agent.step:,} --steps to continue the run, or --force "
                               f"to retrain")
            return "done", old, []  # killed after its last checkpoint, before "finished"
        return "resume", old, changes
    if folder.has_checkpoint():
        raise RunError(f"{folder.path} already holds a run (checkpoint at "
                       f"{old.get('steps_done', '?')} steps); use --force to overwrite")
    if spec.resume:
        raise RunError(f"{folder.path}: nothing to resume (no {CHECKPOINT_FILE})")
    done, status = old.get("steps_done") or 0, old.get("status")
    if done > 0 or status == "finished":  # (steps_done moves only at checkpoints)
        raise RunError(f"{folder.path}: {RUN_FILE} records a {status} run of {done:,} steps, "
                       f"but its {CHECKPOINT_FILE} is missing (deleted or moved?); put it back "
                       f"to resume, or --force to retrain from scratch (its metrics and "
                       f"report would be replaced)")
    return "new", {}, []  # the same run, killed before its first checkpoint: start over


def _train(folder: RunFolder, spec: TrainSpec) -> tuple[DQN, LearnResult]:
    # Schedules given as fractions become step counts here: config.json records what ran.
    config = spec.config if spec.force else _recorded_decays(folder, spec.config)
    spec = dataclasses.replace(spec, config=config.resolved())
    config, tutor, log = spec.config, spec.tutor, spec.log
    agent = DQN(spec.env, config, tutor=tutor, q_network=spec.q_network)
    folder.preflight(spec.rules)
    what, old, changes = _resume(folder, spec, agent)
    if what in ("done", "resume"):
        lost = folder.missing_episodes(agent.step, len(agent.history.episode_returns))
        if lost is not None:
            raise runs.RunError(lost)
    if what == "done":
        folder.truncate_metrics(agent.step)
        folder.write_text(CONFIG_FILE, config.to_json() + "\n")
        save_report(folder, tutor)
        old.update(status="finished", steps_done=agent.step, updated=_now())
        folder.write_info(old)
        log(f"{folder.path} had reached its {agent.step:,} steps; recorded it as finished")
        return agent, LearnResult()
    folder.path.mkdir(parents=True, exist_ok=True)
    folder.truncate_metrics(agent.step if what == "resume" else -1)
    if what == "resume":
        log(f"resuming {folder.path} from its checkpoint at step {agent.step:,} "
            f"({len(agent.history.episode_returns)} episodes)")
        for c in changes:
            if c.field != "total_steps":
                log(f"resuming with {c.field} {c.old!r} -> {c.new!r}{c.note}")
    info = _run_info(spec, agent, old if what == "resume" else {}, changes)
    folder.write_text(CONFIG_FILE, config.to_json() + "\n")
    if spec.rules is not None:
        folder.write_rules_copy(spec.rules)
    folder.write_info(info)
    return _learn(folder, spec, agent, info)


def _run_info(spec: TrainSpec, agent: DQN, old: Mapping[str, Any],
              changes: list[runs.Change]) -> dict[str, Any]:
    """run.json of this call (``old``: the resumed run's, whose creation time and earlier
    resume changes carry over)."""
    import torch

    config, rules = spec.config, spec.rules
    history = list(old.get("resume_changes") or [])
    history += [{"step": agent.step, **c.to_json()} for c in changes
                if c.field != "total_steps"]
    info: dict[str, Any] = {
        "env": spec.env_name, "env_kwargs": dict(spec.env_kwargs),
        # a resumed run keeps its label unless this call names one (compare groups by it)
        "label": (spec.label or (old.get("label") if isinstance(old.get("label"), str) else None)
                  or _default_label(spec.env_name, rules, spec.tutor)),
        "seed": config.seed, "total_steps": config.total_steps,
        "rules_file": rules.name if rules else None,
        "rules_sha256": rules.sha256 if rules else None,
        "rules_copy": runs.rules_copy_name(rules.name) if rules else None,
        "tutor": spec.tutor is not None,
        "settings": spec.settings(), "status": "running", "steps_done": agent.step,
        "created": old.get("created") or _now(), "updated": _now(),
        "schedules": {"tau": agent.tau_schedule.describe(),
                      "epsilon": agent.epsilon_schedule.describe()},
        "margin_loss": {"coefficient": config.margin_loss, "margin": config.margin},
        "versions": {"python": platform.python_version(), "torch": torch.__version__},
    }
    if history:
        info["resume_changes"] = history
    return info


class _TensorBoard:
    """Mirrors metric records to TensorBoard scalars (``type/field``)."""

    def __init__(self, folder: runs.RunFolder) -> None:
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError:
            raise RunError("--tensorboard needs the tensorboard package "
                           "(pip install 'knowfn[tensorboard]')") from None
        self.tb = SummaryWriter(str(folder.file("tensorboard")))

    def write(self, rec: Mapping[str, Any]) -> None:
        step = int(rec["step"])
        for k, v in rec.items():
            if isinstance(v, (int, float)) and k not in ("step", "type") and v is not None:
                self.tb.add_scalar(f"{rec['type']}/{k}", v, step)
            elif isinstance(v, Mapping):  # the guides' weights: one scalar per guide
                for name, x in v.items():
                    if isinstance(x, (int, float)):
                        self.tb.add_scalar(f"{k}/{name}", x, step)

    def close(self) -> None:
        self.tb.close()


def _learn(folder: RunFolder, spec: TrainSpec, agent: DQN,
           info: dict[str, Any]) -> tuple[DQN, LearnResult]:
    """``agent.learn`` with the hooks that write metrics and checkpoints in the folder's
    order (a checkpoint due at an episode end on a logging step waits for that step's
    ``train`` record), and the final status."""
    config, tutor, log = spec.config, spec.tutor, spec.log
    mirror = _TensorBoard(folder) if spec.tensorboard else None
    writer = runs.MetricsWriter(folder, mirror)
    interval = config.checkpoint_interval
    next_ckpt = (agent.step // interval + 1) * interval
    due = False  # a checkpoint waits for the train record of its step
    saved = info.get("steps_done")  # the step checkpoint.pt holds, once a save returned

    def save_checkpoint() -> None:
        nonlocal next_ckpt, due, saved
        checkpoint.save(folder.checkpoint, agent.state_dict())
        saved = agent.step  # (a Ctrl-C from here on finds the new checkpoint in place)
        save_report(folder, tutor)
        info.update(steps_done=agent.step, updated=_now())
        folder.write_info(info)
        next_ckpt = (agent.step // interval + 1) * interval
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
        weights = guide_weights(tutor)
        if weights is not None:
            rec["weights"] = weights
        writer.write(rec)
        if due:
            save_checkpoint()

    steps = config.total_steps - agent.step
    if spec.stop_after is not None:
        steps = min(steps, spec.stop_after)
    try:
        try:
            result = agent.learn(steps, on_episode=on_episode, on_log=on_log,
                                 progress=spec.progress, log=log)
        finally:
            writer.close()
        if due:  # (learn() ended before the train record that the checkpoint waited for)
            save_checkpoint()
        if spec.stop_after is None or agent.step >= config.total_steps:
            save_checkpoint()
            info.update(status="finished")
            folder.write_info(info)
    except KeyboardInterrupt:
        info.update(status="interrupted", updated=_now(),
                    **({"steps_done": saved} if saved is not None else {}))
        folder.write_info(info)
        if folder.has_checkpoint():
            log(f"interrupted at step {agent.step:,}; the checkpoint at step "
                f"{info['steps_done']:,} is kept — run the same command again to resume")
        else:
            log(f"interrupted at step {agent.step:,}, before the first checkpoint (due at "
                f"step {next_ckpt:,}: --set checkpoint_interval=N saves more often); "
                f"running the same command again starts over")
        raise
    except Exception as exc:
        _mark_failed(folder, info, exc, log)
        raise
    return agent, result


def guide_weights(tutor: Any) -> dict[str, float] | None:
    """Each guide's learned weight for a ``train`` record (``tutor.weights()``), or None for
    a plain run or a tutor without ``weights`` (the protocol does not require it)."""
    weights = getattr(tutor, "weights", None) if tutor is not None else None
    if not callable(weights):
        return None
    return {str(name): float(w) for name, w in weights().items()}


def _mark_failed(folder: runs.RunFolder, info: dict[str, Any], exc: Exception,
                 log: Callable[[str], None]) -> None:
    """Record a training error in run.json (status "failed", the error), so the folder does
    not read as a run still going or merely interrupted; the caller re-raises ``exc``. A
    failure to write (the disk that broke training) is logged, never hides ``exc``."""
    error = str(exc) if isinstance(exc, NonFiniteError) else f"{type(exc).__name__}: {exc}"
    info.update(status="failed", error=error, updated=_now())
    try:
        folder.write_info(info)
    except (OSError, RunError) as write_exc:
        log(f"training failed ({error}) and run.json could not record it ({write_exc})")
        return
    kept = (f"its checkpoint at step {info['steps_done']:,} is kept" if folder.has_checkpoint()
            else "it had no checkpoint yet")
    log(f"training failed: {error}; {folder.path} is marked failed ({kept})")


def _default_label(env_name: str, rules: RulesInfo | None, tutor: Any) -> str:
    if rules is not None:
        name = rules.name.removeprefix("python:")
        return f"{env_name} + {name if rules.name.startswith('python:') else Path(name).stem}"
    return f"{env_name} + tutor" if tutor is not None else f"{env_name} (no tutor)"


def load_agent(run_dir: str | Path, env: Any, tutor: TutorProtocol | None,
               *, weights_only: bool = True) -> DQN:
    """The agent of a run folder, its weights (or full state) loaded from checkpoint.pt."""
    folder = RunFolder(run_dir)
    config = folder.config()
    if not folder.has_checkpoint():
        if folder.is_locked():
            raise RunError(f"{folder.path}: no {CHECKPOINT_FILE} yet: the run is training now "
                           f"and has not reached its first checkpoint (every "
                           f"{config.checkpoint_interval:,} steps); try again after it")
        raise RunError(f"{folder.path}: no {CHECKPOINT_FILE} yet (the run was stopped before "
                       f"its first checkpoint); train it further first")
    agent = DQN(env, config, tutor=tutor)
    _load_checkpoint(folder, agent, weights_only=weights_only, fit="this run",
                     edited=f"{CONFIG_FILE} or {RUN_FILE}")
    return agent

