"""Train a Stable-Baselines3 agent with knowfn rules into a knowfn run folder.

:func:`train` is the Python recipe behind ``knowfn train --algo sb3-dqn|maskable-ppo``: it
writes the folder format of :mod:`knowfn.runs` — run.json, config.json, rules.yaml (the
rules' source), metrics.jsonl (``episode`` records after each episode, ``train`` records
with the guides' learned ``weights`` every ``log_interval`` steps), report.json / report.md
— so ``knowfn report`` and ``knowfn compare`` read SB3 runs as they read the project's DQN
runs, side by side. The SB3 model itself is saved as ``sb3_model.zip`` (SB3's format;
``TutoredDQN.load(path, env=..., tutor=...)``); ``knowfn eval`` does not read it. Runs are
not resumable: an existing run folder is refused unless ``force=True``.
"""

from __future__ import annotations

import datetime as _dt
import json
import numbers
import os
import platform
import shutil
import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3 import DQN
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

from knowfn import runs
from knowfn.errors import keywords_refused
from knowfn.integrations.dqn import MaskedReplayBuffer, TutoredDQN
from knowfn.integrations.feedback import TutorFeedback
from knowfn.integrations.wrappers import ConstrainMask
from knowfn.protocol import TutorProtocol

ALGOS = ("sb3-dqn", "maskable-ppo")
"""The algorithms :func:`train` knows (``--algo``)."""
MODEL_FILE = "sb3_model.zip"
"""The SB3 model in a run folder (SB3's zip format)."""

__all__ = ["ALGOS", "MODEL_FILE", "MaskedReplayBuffer", "ModelError", "RunRecords",
           "TutorFeedback", "TutoredDQN", "make_model", "train"]


def _now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")


class RunRecords(BaseCallback):
    """Writes the run folder's metrics: an ``episode`` record at each episode end (from
    SB3's ``Monitor`` info) with the share of its steps that were the tutor's, and a
    ``train`` record with the guides' weights every ``log_interval`` steps."""

    def __init__(self, writer: runs.MetricsWriter, tutor: TutorProtocol | None,
                 log_interval: int) -> None:
        super().__init__()
        self.writer, self.tutor, self.log_interval = writer, tutor, log_interval
        self.episodes = 0
        self._followed: np.ndarray = np.zeros(0)
        self.returns: list[float] = []

    def _on_training_start(self) -> None:
        self._followed = np.zeros(self.training_env.num_envs)

    def _on_step(self) -> bool:
        followed = getattr(self.model, "knowfn_followed", None)
        if followed is not None and len(followed) == len(self._followed):
            self._followed += followed
        for i, info in enumerate(self.locals["infos"]):
            ep = info.get("episode")
            if ep is None:
                continue
            self.episodes += 1
            length = int(ep["l"])
            self.returns.append(float(ep["r"]))
            self.writer.write({"type": "episode", "step": self.num_timesteps,
                               "episode": self.episodes, "return": float(ep["r"]),
                               "length": length,
                               "tutor_share": float(self._followed[i]) / max(1, length)})
            self._followed[i] = 0
        if self.num_timesteps % self.log_interval < self.training_env.num_envs:
            self._train_record()
        return True

    def _train_record(self) -> None:
        rec: dict[str, Any] = {"type": "train", "step": self.num_timesteps,
                               "episodes": self.episodes,
                               "tau": float(getattr(self.model, "tutor_tau", 0.0)),
                               "epsilon": float(getattr(self.model, "exploration_rate", 0.0)),
                               "recent_return": (float(np.mean(self.returns[-20:]))
                                                 if self.returns else None)}
        weights = getattr(self.tutor, "weights", None)
        if callable(weights):
            rec["weights"] = {str(k): float(v) for k, v in weights().items()}
        self.writer.write(rec)


def make_model(algo: str, env: Any, tutor: TutorProtocol | None, seed: int,
               algo_kwargs: Mapping[str, Any]) -> Any:
    """The SB3 model of ``algo`` over ``env`` (tutored when ``tutor`` is given)."""
    from stable_baselines3.common.preprocessing import is_image_space

    kw = {"seed": seed, "verbose": 0, **algo_kwargs}
    # SB3's CNN for image observations (Breakout's frames), its MLP otherwise; policy=...
    # (--set policy=MlpPolicy) chooses
    policy = kw.pop("policy", None) or ("CnnPolicy" if is_image_space(
        env.observation_space, check_channels=False) else "MlpPolicy")
    if algo == "sb3-dqn":
        return (TutoredDQN(policy, env, tutor=tutor, **kw) if tutor is not None
                else DQN(policy, env, **kw))
    if algo == "maskable-ppo":
        _needs_rules(algo, tutor)
        from knowfn.integrations.ppo import TutoredMaskablePPO

        return TutoredMaskablePPO(policy, env, tutor=tutor, **kw)
    raise ValueError(f"unknown algo {algo!r}; expected one of {', '.join(ALGOS)}")


def _needs_rules(algo: str, tutor: TutorProtocol | None) -> None:
    """``maskable-ppo`` without a tutor is refused: its masks are the constrains."""
    if algo == "maskable-ppo" and tutor is None:
        raise ValueError("algo 'maskable-ppo' needs rules (its masks are the constrains); "
                         "give --rules, or use 'sb3-dqn' without rules for a plain baseline")


def _tutor_from(rules: str | Path | None, tutor: TutorProtocol | None, seed: int
                ) -> tuple[TutorProtocol | None, runs.RulesInfo | None]:
    if rules is None:
        return tutor, None
    from knowfn.sources import load_knowledge

    k = load_knowledge(str(rules))
    return (tutor if tutor is not None else k.tutor(seed=seed)), runs.RulesInfo(
        k.name, k.text, k.sha256)


class ModelError(ValueError):
    """The SB3 model could not be built from the keywords and env given (an unknown or
    ill-typed keyword, a tutor that does not fit the env), raised before the run folder is
    written, or its training failed (a previous run there is put back). ``keywords``:
    whether the keywords (``--set``) are the likely cause, else the env or the tutor."""

    def __init__(self, message: str, *, keywords: bool = True) -> None:
        super().__init__(message)
        self.keywords = keywords


def _build(algo: str, make: Callable[[], gym.Env[Any, Any]], tutor: TutorProtocol | None,
           seed: int, algo_kwargs: Mapping[str, Any]) -> Any:
    """:func:`make_model` over a one-env ``DummyVecEnv`` of ``make``; any refusal (a keyword
    SB3 or torch refuses, a tutor that does not fit the env) is a :class:`ModelError` that
    names the keywords, before anything of a previous run is touched."""
    try:
        venv = DummyVecEnv([make])
    except Exception as exc:  # (the env or ConstrainMask: one line, its message)
        raise ModelError(f"{algo}: the env could not be set up ({exc})", keywords=False) \
            from exc
    try:
        return make_model(algo, venv, tutor, seed, algo_kwargs)
    except Exception as exc:  # (SB3's and torch's refusals are of every kind)
        raise ModelError(f"{algo}: the model could not be built with "
                         f"{keywords_refused(algo_kwargs, exc)}",
                         keywords=bool(algo_kwargs)) from exc


def _refuse_existing(folder: runs.RunFolder, force: bool, rules: runs.RulesInfo | None
                     ) -> None:
    """Refuse to overwrite a run unless ``force``, after preflight (the copy of the rules
    included); nothing is written."""
    folder.preflight(rules)
    if folder.exists() and not force:
        raise runs.RunError(f"{folder.path} already holds a run; use force=True (--force) to "
                            f"overwrite it (SB3 runs are not resumable)")
    folder.refuse_strays(force, rules)


PREVIOUS = ".knowfn-previous-run"
"""Where ``force`` keeps the previous run's files while the new run trains: put back if the
new one fails (a keyword SB3 only refuses once learning starts), deleted once it finished."""


def _set_aside(folder: runs.RunFolder) -> Path | None:
    """``force``: move the previous run's files aside (only once the new model was built)."""
    if not folder.exists():
        return None
    aside = folder.path / PREVIOUS
    if aside.exists():
        shutil.rmtree(aside)
    aside.mkdir()
    for name in (*runs.OWNED, *folder.python_rules_copy()):
        p = folder.file(name)
        if p.is_file():
            p.replace(aside / name)
    return aside


def _steps_done(run_json: Path) -> int:
    try:
        return int(json.loads(run_json.read_text(encoding="utf-8")).get("steps_done") or 0)
    except (OSError, ValueError, TypeError, AttributeError):
        return 0


def _after_interrupt(folder: runs.RunFolder, aside: Path, log: Callable[[str], None]) -> None:
    """A ``--force`` run stopped with Ctrl-C: stopped, not failed, so it keeps its model so
    far — unless it got less far than the run it replaces, which then comes back (an early
    Ctrl-C must not trade a finished run for a few steps)."""
    old, new = _steps_done(aside / runs.RUN_FILE), _steps_done(folder.file(runs.RUN_FILE))
    if new < old:
        _put_back(folder, aside)
        log(f"interrupted at {new:,} steps, before the previous run's {old:,}: {folder.path} "
            f"holds the previous run again (the same --force command replaces it)")
    else:
        shutil.rmtree(aside, ignore_errors=True)
        log(f"the previous run ({old:,} steps) was discarded, as --force asked")


def _put_back(folder: runs.RunFolder, aside: Path) -> None:
    """The new run failed: its files go, the previous run's come back."""
    for name in (*runs.OWNED, *folder.python_rules_copy()):
        p = folder.file(name)
        if p.is_file():
            p.unlink()
    for p in aside.iterdir():
        p.replace(folder.path / p.name)
    aside.rmdir()


def train(run_dir: str | Path, env: str | Callable[[], gym.Env[Any, Any]], *,
          algo: str = "sb3-dqn", rules: str | Path | None = None,
          tutor: TutorProtocol | None = None, steps: int = 20_000, seed: int = 0,
          algo_kwargs: Mapping[str, Any] | None = None,
          env_kwargs: Mapping[str, Any] | None = None, label: str | None = None,
          log_interval: int = 1_000, force: bool = False,
          log: Callable[[str], None] = print) -> Any:
    """Train ``algo`` (``"sb3-dqn"`` or ``"maskable-ppo"``) on ``env`` (a Gymnasium id, made
    with ``env_kwargs``, or a function returning an env) for ``steps`` env steps into
    ``run_dir``; returns the SB3 model.

    ``rules``: a rule file or ``python:module`` source (its text is copied into the folder);
    ``tutor``: a ready tutor (with ``rules`` too, ``rules`` is only recorded). Neither: a plain
    SB3 DQN baseline. ``algo_kwargs`` go to the SB3 constructor (``learning_starts``,
    ``tau_start``...); a model they cannot build is a :class:`ModelError`, before anything is
    written. ``env_kwargs`` with a function: recorded in run.json only (what the function
    builds the env with, for ``knowfn scorecard`` and the report). The env is wrapped as
    ``Monitor(ConstrainMask(env, tutor))``. An interrupted or failed run keeps what it
    learned: the model so far and the tutor's report are saved, run.json says why it ended.
    """
    if algo not in ALGOS:
        raise ValueError(f"unknown algo {algo!r}; expected one of {', '.join(ALGOS)}")
    for name, value in (("steps", steps), ("log_interval", log_interval)):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
            raise ValueError(f"{name} must be a whole number >= 1, got {value!r}")
    steps, log_interval = int(steps), int(log_interval)  # (numpy integers: JSON records)
    tutor, info_rules = _tutor_from(rules, tutor, seed)
    _needs_rules(algo, tutor)  # (before a build error could blame --set)
    env_name = env if isinstance(env, str) else getattr(env, "__name__", "custom")
    folder = runs.RunFolder(run_dir)
    folder.lock()
    try:
        _refuse_existing(folder, force, info_rules)

        def make() -> gym.Env[Any, Any]:
            e = gym.make(env, **dict(env_kwargs or {})) if isinstance(env, str) else env()
            return Monitor(ConstrainMask(e, tutor) if tutor is not None else e)

        model = _build(algo, make, tutor, seed, dict(algo_kwargs or {}))
        for line in _short_run(model, steps):
            log(f"warning: {line}")
        aside = _set_aside(folder)
        config = {"algo": algo, "total_steps": steps, "seed": seed, "log_interval": log_interval,
                  **{k: v for k, v in (algo_kwargs or {}).items() if _recordable(v)}}
        info = _run_info(env_name, env_kwargs, label, info_rules, tutor, config)
        try:
            folder.write_text(runs.CONFIG_FILE,
                              json.dumps(config, indent=2, sort_keys=True) + "\n")
            if info_rules is not None:
                folder.write_rules_copy(info_rules)
            folder.write_info(info)
            _learn(folder, model, tutor, steps, log_interval, info, log)
        except KeyboardInterrupt:
            if aside is not None:
                _after_interrupt(folder, aside, log)
            raise
        except BaseException as exc:
            if aside is not None:  # (the previous run is not lost to a failed --force)
                _put_back(folder, aside)
                log(f"the new run failed; {folder.path} holds the previous run again")
            if isinstance(exc, Exception) and not isinstance(exc, runs.RunError):
                # (the keywords are the likely cause only where some were given)
                raise ModelError(f"{algo}: training failed at its start or on the way "
                                 f"({type(exc).__name__}: {exc})",
                                 keywords=bool(algo_kwargs)) from exc
            raise
        if aside is not None:
            shutil.rmtree(aside)
        return model
    finally:
        folder.unlock()


def _short_run(model: Any, steps: int) -> list[str]:
    """Why ``steps`` would not train the way they read: PPO collects whole rollouts
    (``n_steps`` × envs per update: ``learn(300)`` runs 2,048 steps), and a DQN whose
    warm-up (``learning_starts``) outlasts the run never updates — nor gives the tutor any
    evidence (knowfn's own DQN warns the same way)."""
    out = []
    rollout = int(getattr(model, "n_steps", 0) or 0) * int(getattr(model, "n_envs", 1) or 1)
    if rollout and steps < rollout:
        out.append(f"--steps {steps:,} is less than one rollout (n_steps={model.n_steps:,} "
                   f"per env): SB3 trains whole rollouts, so the run will take {rollout:,} "
                   f"steps; --set n_steps=N (N <= {steps:,}) for a shorter one")
    starts = getattr(model, "learning_starts", None)
    if isinstance(starts, int) and steps <= starts:
        out.append(f"--steps {steps:,} is not more than learning_starts={starts:,}: the DQN "
                   f"makes no update and the tutor gets no evidence; --set "
                   f"learning_starts=N below {steps:,}, or more --steps")
    return out


def _recordable(value: Any) -> bool:
    """A keyword's value that config.json can hold as it is (JSON: numbers, strings, None,
    and lists / mappings of them, e.g. policy_kwargs={"net_arch": [64, 64]})."""
    try:
        json.dumps(value, allow_nan=False)
    except (TypeError, ValueError):
        return False
    return True


def _run_info(env_name: str, env_kwargs: Mapping[str, Any] | None, label: str | None,
              rules: runs.RulesInfo | None, tutor: TutorProtocol | None,
              config: Mapping[str, Any]) -> dict[str, Any]:
    import stable_baselines3

    algo = str(config["algo"])
    default = f"{env_name} {algo}" + (f" + {Path(rules.name).stem}" if rules else
                                      " + tutor" if tutor is not None else " (no tutor)")
    return {"env": env_name, "env_kwargs": dict(env_kwargs or {}), "label": label or default,
            "seed": int(config["seed"]), "total_steps": int(config["total_steps"]),
            "algo": algo, "rules_file": rules.name if rules else None,
            "rules_sha256": rules.sha256 if rules else None,
            "rules_copy": runs.rules_copy_name(rules.name) if rules else None,
            "tutor": tutor is not None,
            "settings": runs.settings(env_name, dict(env_kwargs or {}),
                                      rules.sha256 if rules else None, dict(config)),
            "status": "running", "steps_done": 0, "created": _now(), "updated": _now(),
            "versions": {"python": platform.python_version(),
                         "stable_baselines3": stable_baselines3.__version__}}


def _learn(folder: runs.RunFolder, model: Any, tutor: TutorProtocol | None, steps: int,
           log_interval: int, info: dict[str, Any], log: Callable[[str], None]) -> None:
    from stable_baselines3.common.logger import HumanOutputFormat, KVWriter, Logger

    # the run folder is the log: without a logger of its own, SB3's learn() makes an empty
    # folder /tmp/SB3-<date> on every run. A model asked for SB3's own logs keeps them:
    # tensorboard_log=DIR gets SB3's logger (which writes there), verbose=1 its tables
    if getattr(model, "tensorboard_log", None) is None:
        shown: list[KVWriter] = [HumanOutputFormat(sys.stdout)] if getattr(
            model, "verbose", 0) else []
        model.set_logger(Logger(folder=None, output_formats=shown))
    writer = runs.MetricsWriter(folder)
    records = RunRecords(writer, tutor, log_interval)
    try:
        try:
            model.learn(steps, callback=records)
        finally:
            writer.close()
        _save(folder, model, tutor)
        info.update(status="finished", steps_done=int(model.num_timesteps), updated=_now())
        folder.write_info(info)
        log(f"{folder.path}: {model.num_timesteps:,} steps, {records.episodes} episodes")
    except BaseException as exc:
        stopped = isinstance(exc, KeyboardInterrupt)
        info.update(status="interrupted" if stopped else "failed",
                    steps_done=int(model.num_timesteps), updated=_now())
        if not stopped:
            info["error"] = f"{type(exc).__name__}: {exc}"
        if isinstance(exc, Exception) or stopped:  # (not on SystemExit or the like)
            kept = _save(folder, model, tutor, partial=True)
            if kept:
                info["kept"] = kept
                log(f"{folder.path}: {info['status']} at {model.num_timesteps:,} steps; kept "
                    f"{', '.join(kept)} (SB3 runs are not resumable)")
        folder.write_info(info)
        raise


def _save(folder: runs.RunFolder, model: Any, tutor: TutorProtocol | None,
          partial: bool = False) -> list[str]:
    """The tutor's report and the model into the folder; what was written. ``partial``
    (after an interruption or a failure): each save is tried on its own, and one that
    fails is skipped rather than hiding the error that ended the run."""
    saves: list[tuple[str, Callable[[], None]]] = [
        ("sb3_model.zip", lambda: _save_model(model, folder.file(MODEL_FILE)))]
    if tutor is not None:
        saves.insert(0, ("the tutor's report", lambda: folder.write_report(tutor.report())))
    kept: list[str] = []
    for what, save in saves:
        try:
            save()
        except Exception:
            if not partial:
                raise
            continue  # (the run's own error is the one to raise)
        kept.append(what)
    return kept


def _save_model(model: Any, path: Path) -> None:
    """``model.save`` into a temporary file beside ``path``, then renamed over it: SB3 writes
    its zip in place, so an interruption mid-write would leave a truncated model where the
    previous one (or none) was."""
    part = path.with_name(f".{path.stem}.partial.zip")  # (SB3 appends .zip to other names)
    try:
        model.save(str(part))
        os.replace(part, path)
    finally:
        part.unlink(missing_ok=True)

