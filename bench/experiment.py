"""The paper's experiment: plain DQN vs DQN + tutor on Breakout, over seeds, at CPU scale.

Runs every (variant, seed) as ``knowfn train`` in its own run folder — ``--jobs`` at a time,
one torch thread each — then ``knowfn eval`` (the learned policy alone: tau = 0, epsilon
0.05, 10 games), and writes, into ``--out``:

* ``curves.png`` — mean episode reward vs steps, rolling mean of 20 episodes, 90% confidence
  band over seeds (the paper's Figure 3 style);
* ``results.md`` — the protocol, mean training reward over the first 25% / 50% / 100% of
  steps (the "3× early" claim), the learned policy alone, and which rules the tutored agents
  came to trust (their learned weights);
* ``results.json`` — the same numbers, raw; the run folders keep the raw metrics.

Resumable: a finished, evaluated run is skipped; an interrupted one resumes from its
checkpoint (``knowfn train`` does that by itself). Protocol: ``docs/experiment.md``.

    python bench/experiment.py --steps 50000 --seeds 3 --jobs 2 --out runs/experiment \\
        --publish docs/experiment
    python bench/experiment.py --paper ...     # Table 1 as published: 1.75M steps per run
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import statistics
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from knowfn.commands.compare import plot_curves, t_quantile

RULES = "rules/breakout.yaml"

#: name -> (rules file or None, --set overrides). The first tutored variant is "the tutor".
VARIANTS: dict[str, tuple[str | None, tuple[str, ...]]] = {
    "plain": (None, ()),
    "tutor": (RULES, ()),
    "tutor-uncertainty": (RULES, ("tau_schedule=uncertainty",)),
    "tutor-performance": (RULES, ("tau_schedule=performance",)),
    "tutor-margin": (RULES, ("margin_loss=1.0",)),
}
DEFAULT_VARIANTS = ("plain", "tutor")


@dataclass(frozen=True)
class Job:
    variant: str
    seed: int
    folder: Path


def _knowfn(*args: str) -> list[str]:
    return [sys.executable, "-m", "knowfn", *args]


def _done(job: Job, steps: int) -> bool:
    try:
        info = json.loads((job.folder / "run.json").read_text())
    except (FileNotFoundError, ValueError):
        return False
    return int(info.get("steps_done") or 0) >= steps and (job.folder / "eval.json").is_file()


def run_job(job: Job, args: argparse.Namespace) -> dict[str, Any]:
    """Train then evaluate one run; returns its wall times. Logs go to the run folder."""
    if _done(job, args.steps):
        return {"skipped": True}
    rules, sets = VARIANTS[job.variant]
    job.folder.mkdir(parents=True, exist_ok=True)
    train = _knowfn("train", "--env", "breakout", "--steps", str(args.steps),
                    "--seed", str(job.seed), "--out", str(job.folder), "--label", job.variant,
                    "--preset", "paper" if args.paper else "cpu", "--threads", "1",
                    "--no-progress", *(["--rules", rules] if rules else ["--no-tutor"]))
    for s in (*sets, *args.set):
        train += ["--set", s]
    for e in args.env_arg:
        train += ["--env-arg", e]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    times: dict[str, Any] = {}
    with open(job.folder / "experiment.log", "a", encoding="utf-8") as log:
        for name, cmd in (("train", train), ("eval", _knowfn(
                "eval", str(job.folder), "--episodes", str(args.eval_episodes), "--json"))):
            log.write(f"$ {' '.join(cmd)}\n")
            log.flush()
            t0 = time.perf_counter()
            rc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, env=env).returncode
            times[name] = time.perf_counter() - t0
            if rc != 0:
                raise RuntimeError(f"{job.variant} seed {job.seed}: `{' '.join(cmd)}` exited "
                                   f"{rc}; see {job.folder / 'experiment.log'}")
    print(f"  done {job.variant} seed {job.seed}: train {times['train'] / 60:.1f} min, "
          f"eval {times['eval'] / 60:.1f} min", flush=True)
    return times


def _episodes(folder: Path) -> list[tuple[int, float]]:
    out = []
    for line in (folder / "metrics.jsonl").read_text().splitlines():
        rec = json.loads(line)
        if rec.get("type") == "episode":
            out.append((int(rec["step"]), float(rec["return"])))
    return out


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
    """Per variant: training reward over the first 25/50/100% of steps, eval, rule weights."""
    out: dict[str, Any] = {}
    for variant in dict.fromkeys(j.variant for j in jobs):
        mine = [j for j in jobs if j.variant == variant]
        eps = [_episodes(j.folder) for j in mine]
        evals = [json.loads((j.folder / "eval.json").read_text()) for j in mine]
        row: dict[str, Any] = {"seeds": [j.seed for j in mine],
                               "episodes": [len(e) for e in eps]}
        for frac in (0.25, 0.5, 1.0):
            row[f"train_{int(frac * 100)}"] = _mean_ci([_window_mean(e, frac * steps)
                                                        for e in eps])
        row["eval"] = _mean_ci([float(e["mean"]) for e in evals])
        row["eval_games"] = [r for e in evals for r in e["returns"]]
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


def plot(jobs: list[Job], steps: int, path: Path) -> None:
    groups: dict[str, list[list[tuple[int, float]]]] = {}
    for j in jobs:
        groups.setdefault(j.variant, []).append(_episodes(j.folder))
    plot_curves(groups, path, window=20, level=90, steps=dict.fromkeys(groups, steps),
                title="Breakout: DQN vs DQN + Tutor4RL (band: 90% CI over seeds)")


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _fmt(mc: tuple[float, float]) -> str:
    m, h = mc
    return "–" if math.isnan(m) else f"{m:.2f} ± {h:.2f}"


def markdown(summary: dict[str, Any], meta: dict[str, Any]) -> str:
    lines = [f"# Breakout: DQN vs DQN + tutor ({meta['steps']:,} steps per run)", "",
             f"Command: `{meta['command']}`", "",
             f"Machine: {meta['machine']}. Wall time: {meta['wall_minutes']:.0f} min for the "
             f"whole experiment ({meta['jobs']} runs at a time, 1 torch thread each); per run: "
             f"{meta['run_minutes']}.", "",
             "Mean training reward per episode over the first 25% / 50% / 100% of steps, and the "
             "learned policy alone (tau = 0, epsilon = 0.05, "
             f"{meta['eval_episodes']} games per seed, constrain masks on for tutored runs); "
             "mean over seeds ± 90% CI half-width.", "",
             "| agent | seeds | episodes | first 25% | first 50% | all | learned policy alone |",
             "|---|---|---|---|---|---|---|"]
    for v, r in summary.items():
        lines.append(f"| {v} | {len(r['seeds'])} | {sum(r['episodes'])} | "
                     f"{_fmt(r['train_25'])} | {_fmt(r['train_50'])} | {_fmt(r['train_100'])} | "
                     f"{_fmt(r['eval'])} |")
    if "plain" in summary:
        base = summary["plain"]
        lines += ["", "Ratio to the plain agent (training reward):", "",
                  "| agent | first 25% | first 50% | all |", "|---|---|---|---|"]
        for v, r in summary.items():
            if v == "plain":
                continue
            cells = [f"{r[k][0] / base[k][0]:.1f}×" if base[k][0] > 0 else "–"
                     for k in ("train_25", "train_50", "train_100")]
            lines.append(f"| {v} | " + " | ".join(cells) + " |")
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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=50_000, help="agent steps per run")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2,
                    help="runs in parallel (one per core; an overlapped run also has an update "
                         "process, so with --jobs = cores the cores stay busy either way)")
    ap.add_argument("--variants", default=",".join(DEFAULT_VARIANTS),
                    help=f"comma-separated, from {', '.join(VARIANTS)}")
    ap.add_argument("--seeds-for", action="append", default=[], metavar="VARIANT=N",
                    help="fewer (or more) seeds for one variant, e.g. tutor-margin=2")
    ap.add_argument("--eval-episodes", type=int, default=10)
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="a DQNConfig override for every run")
    ap.add_argument("--env-arg", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--paper", action="store_true",
                    help="the paper's protocol: preset paper (Table 1) instead of cpu")
    ap.add_argument("--out", type=Path, default=Path("runs/experiment"))
    ap.add_argument("--publish", type=Path, default=None,
                    help="also copy curves.png, results.md and results.json here")
    args = ap.parse_args(argv)
    if args.paper and args.steps == 50_000:
        args.steps = 1_750_000
    names = [v.strip() for v in args.variants.split(",") if v.strip()]
    unknown = [v for v in names if v not in VARIANTS]
    if unknown:
        ap.error(f"unknown variants {unknown}; choose from {list(VARIANTS)}")
    n_seeds = {v: args.seeds for v in names}
    for spec in args.seeds_for:
        v, _, n = spec.partition("=")
        if v not in n_seeds or not n.isdigit():
            ap.error(f"--seeds-for expects VARIANT=N with a chosen variant, got {spec!r}")
        n_seeds[v] = int(n)
    # Interleave variants so that a cut-short experiment still has every variant's first seeds.
    jobs = [Job(v, args.first_seed + s, args.out / v / f"seed{args.first_seed + s}")
            for s in range(max(n_seeds.values())) for v in names if s < n_seeds[v]]
    print(f"{len(jobs)} runs of {args.steps:,} steps, {args.jobs} at a time -> {args.out}")
    t0 = time.perf_counter()
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        times = list(pool.map(lambda j: run_job(j, args), jobs))
    wall = (time.perf_counter() - t0) / 60
    train_min = [t["train"] / 60 for t in times if "train" in t]
    summary = summarise(jobs, args.steps)
    meta = {"steps": args.steps, "jobs": args.jobs, "eval_episodes": args.eval_episodes,
            "command": "python bench/experiment.py " + " ".join(argv or sys.argv[1:]),
            "machine": f"{_cpu_name()}, {os.cpu_count()} cores, no GPU",
            "wall_minutes": wall,
            "run_minutes": (f"{min(train_min):.0f}–{max(train_min):.0f} min training"
                            if train_min else "resumed from finished runs")}
    args.out.mkdir(parents=True, exist_ok=True)
    plot(jobs, args.steps, args.out / "curves.png")
    (args.out / "results.md").write_text(markdown(summary, meta))
    (args.out / "results.json").write_text(json.dumps({"meta": meta, "summary": summary},
                                                      indent=2) + "\n")
    print((args.out / "results.md").read_text())
    if args.publish:
        args.publish.mkdir(parents=True, exist_ok=True)
        for name in ("curves.png", "results.md", "results.json"):
            shutil.copy(args.out / name, args.publish / name)
        print(f"published to {args.publish}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
