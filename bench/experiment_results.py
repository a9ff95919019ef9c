"""The tables of ``bench/experiment.py``: per-variant summaries, issue 15's acceptance
checks, the curves and ``results.md`` (kept apart from the script that runs the jobs)."""

from __future__ import annotations

import json
import math
import statistics
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from handover_dip import PAPER, after_handover, dip_summary, episodes

from knowfn.commands.compare import plot_curves, t_quantile

RULES = "rules/breakout.yaml"
FOLLOWER = "rules/breakout-follower.yaml"

#: name -> (rules file or None, --set overrides). PAPER (from bench/handover_dip.py) switches
#: the transfer parts off: the paper's linear tau and per-step coin flip, nothing else.
VARIANTS: dict[str, tuple[str | None, tuple[str, ...]]] = {
    "plain": (None, ()),
    "tutor-paper": (RULES, PAPER),
    "tutor": (RULES, ()),
    "follower": (FOLLOWER, ()),
    # the paper's tutoring with one change each (the earlier 50k-step experiment's variants)
    "tutor-uncertainty": (RULES, (*PAPER, "tau_schedule=uncertainty")),
    "tutor-performance": (RULES, (*PAPER, "tau_schedule=performance")),
    "tutor-margin": (RULES, (*PAPER, "margin_loss=1.0")),
}
DEFAULT_VARIANTS = ("plain", "tutor-paper", "tutor", "follower")

EVALS_FILE = "experiment-evals.json"
#: eval name -> knowfn eval options; a plain run has no tutor: only "learned" applies to it.
#: "learned" comes last: the eval.json it leaves is the masked policy's (``knowfn compare``).
EVALS: dict[str, tuple[str, ...]] = {
    "no-masks": ("--no-masks",),
    "tutor-alone": ("--tutor-alone",),
    "learned": (),
}
ENVS = ("det", "sticky")


@dataclass(frozen=True)
class Job:
    variant: str
    seed: int
    folder: Path


def read_json(path: Path) -> dict[str, Any]:
    """A JSON object file; {} when it is missing or damaged (then the work is redone)."""
    try:
        data = json.loads(path.read_text())
    except (FileNotFoundError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def load_evals(job: Job) -> dict[str, Any]:
    return read_json(job.folder / EVALS_FILE)


def eval_names(job: Job) -> list[str]:
    """``learned@det``, ``tutor-alone@sticky``...: every evaluation this run gets."""
    kinds = [k for k in EVALS if VARIANTS[job.variant][0] is not None or k == "learned"]
    return sorted((f"{k}@{e}" for k in kinds for e in ENVS), key=lambda n: n == "learned@det")


def _episodes(folder: Path) -> list[tuple[int, float]]:
    return [(step, ret) for step, _, ret in episodes(folder)]


def _mean_ci(xs: list[float]) -> tuple[float, float]:
    xs = [x for x in xs if not math.isnan(x)]
    if not xs:
        return math.nan, math.nan
    half = (t_quantile(len(xs) - 1, 90) * statistics.stdev(xs) / math.sqrt(len(xs))
            if len(xs) > 1 else 0.0)
    return statistics.fmean(xs), half


def _window_mean(eps: list[tuple[int, float]], hi: float) -> float:
    vals = [r for s, r in eps if s <= hi]
    return statistics.fmean(vals) if vals else math.nan


def summarise(jobs: list[Job], steps: int) -> dict[str, Any]:
    """Per variant: training reward over the first 25/50/100% of steps, the evaluations, the
    handover dip, the return after the handover, rule weights."""
    out: dict[str, Any] = {}
    for variant in dict.fromkeys(j.variant for j in jobs):
        mine = [j for j in jobs if j.variant == variant]
        eps = [_episodes(j.folder) for j in mine]
        row: dict[str, Any] = {"seeds": [j.seed for j in mine],
                               "episodes": [len(e) for e in eps]}
        for frac in (0.25, 0.5, 1.0):
            row[f"train_{int(frac * 100)}"] = _mean_ci([_window_mean(e, frac * steps)
                                                        for e in eps])
        row["evals"] = {}
        loaded = [(j.seed, load_evals(j)) for j in mine]  # each run's file, read once
        for name in eval_names(mine[0]):
            per_seed = {str(seed): float(ev[name]["mean"]) for seed, ev in loaded}
            row["evals"][name] = {"mean": _mean_ci(list(per_seed.values())),
                                  "per_seed": per_seed,
                                  "games": [r for _, ev in loaded for r in ev[name]["returns"]]}
        row["eval"] = row["evals"]["learned@det"]["mean"]  # the paper's number
        row["handover"] = dip_summary([j.folder for j in mine])
        row["after_handover"] = after_handover([j.folder for j in mine], steps)
        weights: dict[str, list[dict[str, Any]]] = {}
        for j in mine:
            report = j.folder / "report.json"
            if report.is_file():
                for r in json.loads(report.read_text())["rows"]:
                    weights.setdefault(r["name"], []).append(r)
        row["rules"] = {
            name: {k: statistics.fmean(float(r[k]) for r in rs if r.get(k) is not None)
                   for k in ("weight", "prior", "policy_agreement", "advantage", "coverage",
                             "blocked")
                   if any(r.get(k) is not None for r in rs)}
            for name, rs in weights.items()}
        out[variant] = row
    return out


def _common(a: dict[str, Any], b: dict[str, Any], name_a: str,
            name_b: str) -> tuple[float, float]:
    """Means over the seeds both rows have, of eval ``name_a`` of ``a`` and ``name_b`` of b."""
    pa, pb = a["evals"][name_a]["per_seed"], b["evals"][name_b]["per_seed"]
    seeds = sorted(set(pa) & set(pb))
    if not seeds:
        return math.nan, math.nan
    return (statistics.fmean(pa[s] for s in seeds), statistics.fmean(pb[s] for s in seeds))


def acceptance(summary: dict[str, Any]) -> list[dict[str, Any]]:
    """Issue 15's acceptance points that this experiment measures, each with its numbers;
    ``holds`` is None where a variant it needs was not run (or a number is missing)."""
    rows: list[dict[str, Any]] = []

    def add(check: str, value: str, holds: bool | None, *nums: float) -> None:
        rows.append({"check": check, "value": value,
                     "holds": None if any(math.isnan(x) for x in nums) else holds})

    tutor, plain, follower = (summary.get(v) for v in ("tutor", "plain", "follower"))
    for env in ENVS:
        if tutor:
            m = tutor["evals"][f"learned@{env}"]["mean"][0]
            add(f"tutor: learned policy alone ≥ 30 ({env})", f"{m:.2f}", m >= 30, m)
        if tutor and plain:
            t, p = _common(tutor, plain, f"learned@{env}", f"learned@{env}")
            add(f"tutor ≥ 3× plain, learned policy alone, same seeds ({env})",
                f"{t:.2f} vs {p:.2f}", t >= 3 * p and t > 0, t, p)
        if follower:
            f, ft = _common(follower, follower, f"learned@{env}", f"tutor-alone@{env}")
            add(f"follower: learned policy alone ≥ its tutor alone ({env})",
                f"{f:.2f} vs {ft:.2f}", f >= ft, f, ft)
    for name in ("tutor", "follower"):
        row = summary.get(name)
        if row and plain:
            t, p = row["train_25"][0], plain["train_25"][0]
            add(f"{name}: training reward, first 25% ≥ 10× plain", f"{t:.2f} vs {p:.2f}",
                t >= 10 * p and t > 0, t, p)
            gaps = [a - b for a, b in zip(row["after_handover"], plain["after_handover"],
                                          strict=True) if not math.isnan(a - b)]
            low = min(gaps) if gaps else math.nan
            add(f"{name}: training reward ≥ plain after the handover (10 windows)",
                f"lowest gap {low:+.2f}", low >= 0, low)
        if row:
            h = row["handover"]
            add(f"{name}: no handover dip (10% after ≥ 10% before, mean over seeds)",
                f"{h['after']:.2f} vs {h['before']:.2f} (every seed: "
                f"{h['no_dip_every_seed']})", bool(h["no_dip"]), h["after"], h["before"])
    return rows


def plot(jobs: list[Job], steps: int, path: Path) -> None:
    groups: dict[str, list[list[tuple[int, float]]]] = {}
    for j in jobs:
        groups.setdefault(j.variant, []).append(_episodes(j.folder))
    plot_curves(groups, path, window=20, level=90, steps=dict.fromkeys(groups, steps),
                title="Breakout: DQN vs DQN + Tutor4RL (band: 90% CI over seeds)")



def _fmt(mc: tuple[float, float]) -> str:
    m, h = mc
    return "–" if math.isnan(m) else f"{m:.2f} ± {h:.2f}"


def markdown(summary: dict[str, Any], meta: dict[str, Any]) -> str:
    lines = [f"# Breakout: DQN vs DQN + tutor ({meta['steps']:,} steps per run)", "",
             f"Command: `{meta['command']}`", "",
             f"Machine: {meta['machine']}. Wall time: {meta['wall_minutes']:.0f} min for the "
             f"whole experiment ({meta['jobs']} runs at a time, 1 torch thread each); per run: "
             f"{meta['run_minutes']}.", "",
             "Mean training reward per episode over the first 25% / 50% / 100% of steps; "
             "mean over seeds ± 90% CI half-width.", "",
             "| agent | seeds | episodes | first 25% | first 50% | all |",
             "|---|---|---|---|---|---|"]
    for v, r in summary.items():
        lines.append(f"| {v} | {len(r['seeds'])} | {sum(r['episodes'])} | "
                     f"{_fmt(r['train_25'])} | {_fmt(r['train_50'])} | {_fmt(r['train_100'])} |")
    if "plain" in summary and len(summary) > 1:
        base = summary["plain"]
        lines += ["", "Ratio to the plain agent (training reward):", "",
                  "| agent | first 25% | first 50% | all |", "|---|---|---|---|"]
        for v, r in summary.items():
            if v == "plain":
                continue
            cells = [f"{r[k][0] / base[k][0]:.1f}×" if base[k][0] > 0 else "–"
                     for k in ("train_25", "train_50", "train_100")]
            lines.append(f"| {v} | " + " | ".join(cells) + " |")
    lines += ["", f"Evaluation, {meta['eval_episodes']} games per seed at epsilon = "
              f"{meta['eval_epsilon']:g}, in the deterministic paper env and under sticky "
              f"actions (p = {meta['sticky']:g}): the learned policy alone (tau = 0) with the "
              "tutor's constrain masks and without, and the tutor alone (its action, a random "
              "allowed one where it has none; masks on). Mean over seeds ± 90% CI.", "",
              "| agent | " + " | ".join(f"{k} ({e})" for e in ENVS for k in
                                       ("learned, masks", "learned, no masks", "tutor alone"))
              + " |", "|---" * 7 + "|"]
    for v, r in summary.items():
        cells = [_fmt(r["evals"][f"{k}@{e}"]["mean"]) if f"{k}@{e}" in r["evals"] else "–"
                 for e in ENVS for k in ("learned", "no-masks", "tutor-alone")]
        lines.append(f"| {v} | " + " | ".join(cells) + " |")
    lines += ["", "Handover dip: training return over the 10% of steps before tau reaches 0 and "
              "the 10% after (steps weighted; bench/handover_dip.py), mean over seeds:", "",
              "| agent | tau reaches 0 at | before | after | no dip | every seed |",
              "|---|---|---|---|---|---|"]
    for v, r in summary.items():
        h = r["handover"]
        at = sorted({x["handover_step"] for x in h["per_seed"]})
        lines.append(f"| {v} | {', '.join(f'{x:,}' for x in at)} | {h['before']:.2f} | "
                     f"{h['after']:.2f} | {h['no_dip']} | {h['no_dip_every_seed']} |")
    lines += ["", "Issue 15's acceptance points measured here (– : a variant it needs was not "
              "run):", "", "| check | numbers | holds |", "|---|---|---|"]
    for a in meta["acceptance"]:
        holds = "–" if a["holds"] is None else ("yes" if a["holds"] else "**no**")
        lines.append(f"| {a['check']} | {a['value']} | {holds} |")
    lines += ["", "Which rules the tutored agents came to trust (mean over seeds, end of run):",
              "", "| agent | rule | prior | learned weight | policy agreement | advantage | "
              "coverage | blocked |", "|---|---|---|---|---|---|---|---|"]
    for v, r in summary.items():
        for name, s in r["rules"].items():
            def g(k: str, s: dict[str, float] = s) -> str:
                return f"{s[k]:.3g}" if k in s else ""
            lines.append(f"| {v} | {name} | {g('prior')} | {g('weight')} | "
                         f"{g('policy_agreement')} | {g('advantage')} | {g('coverage')} | "
                         f"{g('blocked')} |")
    return "\n".join(lines) + "\n"
