"""Per-run metrics of a sweep: each run folder's numbers, computed once (:class:`RunResult`).

Read through :mod:`knowfn.runs` (no torch), so they are the same whichever backend ran the
run; :mod:`knowfn.sweep.results` puts them into one table (the windows and the handover
windows are defined there, in its module docstring).
"""

from __future__ import annotations

import itertools
import math
import statistics
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from knowfn.errors import KnowfnError
from knowfn.runs import CONFIG_FILE, REPORT_JSON, RunError, RunFolder
from knowfn.sweep.plan import EVALS_FILE, Job, evals_todo, read_json

WINDOWS = (0.25, 0.5, 1.0)
HANDOVER_FRAC = 0.1
AFTER_BINS = 10
RULE_COLUMNS = ("weight", "prior", "policy_agreement", "advantage", "coverage", "blocked")
LEGACY_EVALS = "experiment-evals.json"
"""The evaluations file of runs made by the old bench/experiment.py (read when a run folder
has no sweep-evals.json)."""
Episode = tuple[int, int, float]
"""(end step, length, return) of one finished training episode."""


class ResultsError(KnowfnError):
    """Runs that cannot be put in one table (the message names them and the fix)."""


# ------------------------------------------------------------------------ per-run metrics
def episode_records(folder: Path) -> list[Episode]:
    """(end step, length, return) of each episode the run finished ([] without metrics)."""
    try:
        rows = RunFolder(folder).metrics("episode")
    except RunError:
        return []
    return [(int(r["step"]), int(r.get("length") or 0), float(r["return"])) for r in rows]


def episodes(folder: Path) -> list[tuple[int, float]]:
    """(step, return) of each episode the run finished."""
    return [(s, r) for s, _, r in episode_records(folder)]


def train_window(eps: Sequence[Episode], hi: float) -> float:
    """Mean return of the episodes that ended by step ``hi`` (NaN: none did)."""
    vals = [r for s, _, r in eps if s <= hi]
    return statistics.fmean(vals) if vals else math.nan


def window_return(eps: Sequence[Episode], lo: float, hi: float) -> float:
    """Mean return over the steps (lo, hi]: each episode weighted by its steps inside."""
    total = weight = 0.0
    for end, length, ret in eps:
        inside = min(end, hi) - max(end - max(length, 1), lo)
        if inside > 0:
            total += inside * ret
            weight += inside
    return total / weight if weight else math.nan


def handover_windows(eps: Sequence[Episode], handover: int, total: int,
                     frac: float = HANDOVER_FRAC) -> dict[str, Any]:
    """The training return over the ``frac`` of steps before tau reaches 0 and after."""
    w = frac * total
    before = window_return(eps, max(0.0, handover - w), handover)
    after = window_return(eps, handover, min(float(total), handover + w))
    return {"handover_step": handover, "window": w, "before": before, "after": after,
            "no_dip": None if math.isnan(before) or math.isnan(after) else after >= before}


def after_handover(eps: Sequence[Episode], handover: int, total: int,
                   bins: int = AFTER_BINS) -> list[float]:
    """The step-weighted training return in ``bins`` equal windows, handover → end."""
    edges = [handover + (total - handover) * i / bins for i in range(bins + 1)]
    return [window_return(eps, lo, hi) for lo, hi in itertools.pairwise(edges)]


def _config(folder: Path, info: dict[str, Any]) -> dict[str, Any]:
    config = (info.get("settings") or {}).get("config")
    if isinstance(config, dict):
        return config
    return read_json(folder / CONFIG_FILE)


@dataclass
class RunResult:
    """One (variant, seed): every number the table needs, computed once."""

    variant: str
    seed: int
    steps: int
    source: str
    tutored: bool = True
    episodes: list[Episode] = field(default_factory=list)
    n_episodes: int | None = None
    windows: dict[str, float] = field(default_factory=dict)
    evals: dict[str, dict[str, Any]] = field(default_factory=dict)
    rules: list[dict[str, Any]] = field(default_factory=list)
    handover: dict[str, Any] | None = None
    after_handover: list[float] = field(default_factory=list)

    @property
    def key(self) -> str:
        return f"{self.variant}/seed{self.seed}"

    @classmethod
    def from_folder(cls, folder: Path, variant: str | None = None, seed: int | None = None,
                    steps: int | None = None) -> RunResult:
        """Read a run folder (variant: its label; seed and steps: its run.json)."""
        folder = Path(folder)
        try:
            info = RunFolder(folder).info()
        except RunError as exc:
            raise ResultsError(str(exc)) from None
        steps = int(steps or info.get("total_steps") or info.get("steps_done") or 0)
        eps = episode_records(folder)
        config = _config(folder, info)
        evals = read_json(folder / EVALS_FILE) or read_json(folder / LEGACY_EVALS)
        rows = [r for r in (read_json(folder / REPORT_JSON).get("rows") or [])
                if isinstance(r, dict) and r.get("kind") in ("guide", "constrain")]
        out = cls(variant=variant or str(info.get("label") or folder.parent.name),
                  seed=int(seed if seed is not None else info.get("seed") or 0), steps=steps,
                  source=str(folder), tutored=bool(info.get("tutor")), episodes=eps,
                  n_episodes=len(eps),
                  windows={f"train_{int(f * 100)}": train_window(eps, f * steps)
                           for f in WINDOWS},
                  # (each evaluation's command names local paths: not part of a result)
                  evals={n: {k: v for k, v in e.items() if k != "command"}
                         for n, e in evals.items() if isinstance(e, dict) and "mean" in e},
                  rules=rows)
        handover = config.get("tau_decay_steps")
        if isinstance(handover, int) and 0 < handover < steps:
            out.handover = handover_windows(eps, handover, steps)
            out.after_handover = after_handover(eps, handover, steps)
        return out

    @classmethod
    def from_job(cls, job: Job) -> RunResult:
        """The run of ``job``, with only the evaluations its sweep file asks for now, done
        at the run's steps with the file's options: an evaluation the file no longer asks
        for (``no_masks: false``), or one played on a shorter run, is not this sweep's."""
        out = cls.from_folder(job.folder, job.variant, job.seed, job.steps)
        stale = {n for n, _ in evals_todo(job)}
        wanted = {n for n, _ in job.evals} - stale
        out.evals = {n: e for n, e in out.evals.items() if n in wanted}
        return out

    def to_record(self) -> dict[str, Any]:
        """The numbers and the episodes (``[end step, length, return]`` each, so a record
        still draws its curve once the run folder is gone): what :meth:`from_record` reads
        back."""
        return clean_json({"variant": self.variant, "seed": self.seed, "steps": self.steps,
                       "source": self.source, "tutored": self.tutored,
                       "n_episodes": self.n_episodes, "windows": self.windows,
                       "evals": self.evals, "rules": self.rules, "handover": self.handover,
                       "after_handover": self.after_handover,
                       "episodes": [list(e) for e in self.episodes]})

    @classmethod
    def from_record(cls, record: dict[str, Any], source: str = "record") -> RunResult:
        """A run kept only as a record (:meth:`to_record`; null reads as NaN). Records
        written before episodes were kept have none, and draw no curve."""
        try:
            handover = record.get("handover")
            eps = [(int(e[0]), int(e[1]), float(e[2])) for e in record.get("episodes") or []]
            return cls(variant=str(record["variant"]), seed=int(record["seed"]),
                       steps=int(record["steps"]), source=str(record.get("source") or source),
                       tutored=bool(record.get("tutored", True)), episodes=eps,
                       n_episodes=record.get("n_episodes", len(eps) or None),
                       windows={k: _num(v) for k, v in (record.get("windows") or {}).items()},
                       evals=dict(record.get("evals") or {}),
                       rules=list(record.get("rules") or []),
                       handover=None if handover is None else {
                           **handover, "before": _num(handover.get("before")),
                           "after": _num(handover.get("after"))},
                       after_handover=[_num(x) for x in record.get("after_handover") or []])
        except (KeyError, TypeError, ValueError, AttributeError, IndexError) as exc:
            raise ResultsError(f"{source}: not a run record ({type(exc).__name__}: {exc}); "
                               f"a record needs variant, seed, steps and may have windows, "
                               f"evals, rules, handover, after_handover, episodes "
                               f"([end step, length, return] each) "
                               f"(RunResult.to_record writes one)") from None


def _num(x: Any) -> float:
    return math.nan if x is None else float(x)


def clean_json(x: Any) -> Any:
    """NaN (a window without episodes) as JSON null: ``NaN`` is not JSON."""
    if isinstance(x, float):
        return None if math.isnan(x) else x
    if isinstance(x, dict):
        return {k: clean_json(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [clean_json(v) for v in x]
    return x
