"""A sweep's results: one table per sweep, the curves, and the published copy.

Per variant, mean over seeds ± 90% Student-t half-width of: the mean training return over the
first 25% / 50% / 100% of steps (the "good from the first step" claim), each evaluation of
the learned policy alone (and of the tutor alone), and each rule's effective weight at the
end of the run (report.json). Everything is read from the run folders through
:mod:`knowfn.runs`, so results need no torch and come out the same whichever backend ran.
"""

from __future__ import annotations

import json
import math
import statistics
from pathlib import Path
from typing import Any

from knowfn.runs import REPORT_JSON, RunError, RunFolder
from knowfn.sweep.curves import mean_ci, plot_curves
from knowfn.sweep.plan import EVALS_FILE, Job, read_json
from knowfn.sweep.spec import Sweep

WINDOWS = (0.25, 0.5, 1.0)
RULE_COLUMNS = ("weight", "prior", "policy_agreement", "advantage", "coverage", "blocked")
PUBLISHED = ("curves.png", "results.md", "results.json")


def episodes(folder: Path) -> list[tuple[int, float]]:
    """(step, return) of each episode the run finished."""
    try:
        return [(int(r["step"]), float(r["return"])) for r in RunFolder(folder).metrics("episode")]
    except RunError:
        return []


def _window(eps: list[tuple[int, float]], hi: float) -> float:
    vals = [r for s, r in eps if s <= hi]
    return statistics.fmean(vals) if vals else math.nan


def _rules(mine: list[Job]) -> dict[str, dict[str, Any]]:
    rows: dict[str, list[dict[str, Any]]] = {}
    for j in mine:
        data = read_json(j.folder / REPORT_JSON)
        for r in data.get("rows") or []:
            if r.get("kind") not in ("guide", "constrain"):
                continue  # features have rows too (coverage), but no weight
            rows.setdefault(str(r.get("name")), []).append(r)
    out: dict[str, dict[str, Any]] = {}
    for name, rs in rows.items():
        out[name] = {k: mean_ci([float(r[k]) for r in rs if isinstance(r.get(k), (int, float))])
                     for k in RULE_COLUMNS if any(isinstance(r.get(k), (int, float)) for r in rs)}
    return out


def summarise(jobs: list[Job]) -> dict[str, Any]:
    """Per variant (in the sweep's order) the numbers of the table; per seed kept too."""
    out: dict[str, Any] = {}
    for variant in dict.fromkeys(j.variant for j in jobs):
        mine = [j for j in jobs if j.variant == variant]
        eps = [episodes(j.folder) for j in mine]
        row: dict[str, Any] = {"seeds": [j.seed for j in mine],
                               "episodes": [len(e) for e in eps]}
        for frac in WINDOWS:
            per = [_window(e, frac * j.steps) for e, j in zip(eps, mine, strict=True)]
            row[f"train_{int(frac * 100)}"] = {"mean": mean_ci(per), "per_seed": per}
        loaded = [(j.seed, read_json(j.folder / EVALS_FILE)) for j in mine]
        names = [n for n, _ in mine[0].evals]
        row["evals"] = {}
        for name in names:
            per_seed = {str(s): float(ev[name]["mean"]) for s, ev in loaded if name in ev}
            row["evals"][name] = {"mean": mean_ci(list(per_seed.values())),
                                  "per_seed": per_seed}
        row["rules"] = _rules(mine)
        out[variant] = row
    return out


def _fmt(mc: Any) -> str:
    m, h = mc
    return "–" if m is None or math.isnan(m) else f"{m:.2f} ± {h:.2f}"


def markdown(sweep: Sweep, summary: dict[str, Any], meta: dict[str, Any]) -> str:
    spec = sweep.spec
    ev = spec.evaluation
    lines = [f"# {spec.name}: {len(summary)} variants × seeds, {spec.steps:,} steps per run",
             "", f"Sweep file: `{meta['spec']}`. Command: `{meta['command']}`.", "",
             f"Wall time: {meta['wall_s']:.0f} s on {meta['cores']} cores ({meta['backend']} "
             f"backend); {meta['runs_trained']} runs trained now, {meta['runs_reused']} reused.",
             "", "Mean training return per episode over the first 25% / 50% / 100% of steps; "
             "mean over seeds ± 90% CI half-width (Student t).", "",
             "| variant | seeds | episodes | first 25% | first 50% | all |",
             "|---|---|---|---|---|---|"]
    for v, r in summary.items():
        lines.append(f"| {v} | {len(r['seeds'])} | {sum(r['episodes'])} | "
                     + " | ".join(_fmt(r[f"train_{int(f * 100)}"]["mean"]) for f in WINDOWS)
                     + " |")
    names = list(dict.fromkeys(n for r in summary.values() for n in r["evals"]))
    if names:
        lines += ["", f"Evaluation: {ev.episodes} episodes per seed at epsilon "
                  f"{ev.epsilon:g}, tau = 0 (`learned`: the policy alone with the constrain "
                  f"masks; `no-masks`: without them; `tutor-alone`: the tutor playing; "
                  f"`@sticky`: repeat-action probability {ev.sticky or 0:g}). Mean over seeds "
                  f"± 90% CI.", "", "| variant | " + " | ".join(names) + " |",
                  "|---" * (len(names) + 1) + "|"]
        for v, r in summary.items():
            cells = [_fmt(r["evals"][n]["mean"]) if n in r["evals"] else "–" for n in names]
            lines.append(f"| {v} | " + " | ".join(cells) + " |")
    if any(r["rules"] for r in summary.values()):
        lines += ["", "Rules at the end of the runs (report.json; mean over seeds ± 90% CI):",
                  "", "| variant | rule | prior | learned weight | policy agreement | "
                  "advantage | coverage | blocked |", "|---|---|---|---|---|---|---|---|"]
        for v, r in summary.items():
            for name, s in r["rules"].items():
                cells = [_fmt(s[k]) if k in s else "" for k in
                         ("prior", "weight", "policy_agreement", "advantage", "coverage",
                          "blocked")]
                lines.append(f"| {v} | {name} | " + " | ".join(cells) + " |")
    lines += ["", "![learning curves](curves.png)", ""]
    return "\n".join(lines)


def write_results(sweep: Sweep, jobs: list[Job], out: Path, meta: dict[str, Any]) -> Path:
    """``results.md``, ``results.json`` and ``curves.png`` into the sweep folder; returns the
    markdown's path."""
    summary = summarise(jobs)
    groups = {v: [episodes(j.folder) for j in jobs if j.variant == v] for v in summary}
    plot_curves(groups, out / "curves.png", window=20, level=90,
                steps=dict.fromkeys(groups, sweep.spec.steps),
                title=f"{sweep.spec.name} (band: 90% CI over seeds)")
    (out / "results.md").write_text(markdown(sweep, summary, meta), encoding="utf-8")
    (out / "results.json").write_text(json.dumps(_clean({"meta": meta, "summary": summary}),
                                                 indent=2) + "\n",
                                      encoding="utf-8")
    return out / "results.md"


def _clean(x: Any) -> Any:
    """NaN (a window without episodes) as JSON null: ``NaN`` is not JSON."""
    if isinstance(x, float):
        return None if math.isnan(x) else x
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    return x


def publish(out: Path, where: Path) -> list[Path]:
    """Copy the results (markdown + PNG + JSON) into ``where`` (docs)."""
    where.mkdir(parents=True, exist_ok=True)
    copied = []
    for name in PUBLISHED:
        target = where / name
        target.write_bytes((out / name).read_bytes())
        copied.append(target)
    return copied
