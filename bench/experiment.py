"""The paper's experiment and issue 15's: plain DQN vs DQN + tutor on Breakout, over seeds.

Runs every (variant, seed) as ``knowfn train`` in its own run folder — ``--jobs`` at a time,
one torch thread each — then ``knowfn eval`` six ways (tau = 0, epsilon 0.05, 10 games, each in
the deterministic paper env and under sticky actions, ``--sticky`` 0.25): the learned policy
with the tutor's constrain masks, the learned policy with ``--no-masks``, and the tutor alone
(``--tutor-alone``, the same epsilon and masks: "beats its tutor" is a fair comparison).
Variants (``VARIANTS``): ``plain``; ``tutor-paper``, the paper's tutoring and nothing else
(linear tau, per-step coin flip, no imitation, one-step TD, no pre-training); ``tutor``, the
transfer defaults with ``rules/breakout.yaml``; ``follower``, the same defaults with the
deliberately imperfect ``rules/breakout-follower.yaml``. It writes, into ``--out``:

* ``curves.png`` — mean episode reward vs steps, rolling mean of 20 episodes, 90% confidence
  band over seeds (the paper's Figure 3 style);
* ``results.md`` — the protocol, mean training reward over the first 25% / 50% / 100% of
  steps and its ratio to the plain agent (the "3× early" claim), the six evaluations, the
  handover dip (``bench/handover_dip.py``: training return over the 10% of steps after tau
  reaches 0 vs the 10% before), whether issue 15's acceptance points hold, and which rules
  the tutored agents came to trust;
* ``results.json`` — the same numbers, raw; the run folders keep the raw metrics and each
  run's evaluations (``experiment-evals.json``; eval.json is the masked deterministic one).

Resumable: a trained run is not trained again, an evaluation already in its
``experiment-evals.json`` at the run's step count is not played again, and an interrupted
run resumes from its checkpoint (``knowfn train`` does that by itself). Protocol:
``docs/experiment.md``.

    python bench/experiment.py --steps 100000 --seeds 3 --jobs 2 --out runs/experiment \\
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

sys.path.insert(0, str(Path(__file__).resolve().parent))

from handover_dip import PAPER, after_handover, dip_summary, episodes

from knowfn.commands.compare import plot_curves, t_quantile

ROOT = Path(__file__).resolve().parent.parent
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


def _knowfn(*args: str) -> list[str]:
    return [sys.executable, "-m", "knowfn", *args]


def _read(path: Path) -> dict[str, Any]:
    """A JSON object file; {} when it is missing or damaged (then the work is redone)."""
    try:
        data = json.loads(path.read_text())
    except (FileNotFoundError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _evals(job: Job) -> dict[str, Any]:
    return _read(job.folder / EVALS_FILE)


def _eval_names(job: Job) -> list[str]:
    """``learned@det``, ``tutor-alone@sticky``...: every evaluation this run gets."""
    kinds = [k for k in EVALS if VARIANTS[job.variant][0] is not None or k == "learned"]
    return sorted((f"{k}@{e}" for k in kinds for e in ENVS), key=lambda n: n == "learned@det")


def _run(cmd: list[str], log: Any, env: dict[str, str], what: str,
         job: Job) -> tuple[str, float]:
    """Run ``cmd`` (stderr to the log), return (stdout, seconds); raise if it fails."""
    log.write(f"$ {' '.join(cmd)}\n")
    log.flush()
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=log, env=env, cwd=ROOT,
                          text=True)
    log.write(proc.stdout)
    log.flush()
    if proc.returncode != 0:
        raise RuntimeError(f"{job.variant} seed {job.seed}: {what} `{' '.join(cmd)}` exited "
                           f"{proc.returncode}; see {job.folder / 'experiment.log'}")
    return proc.stdout, time.perf_counter() - t0


def run_job(job: Job, args: argparse.Namespace) -> dict[str, Any]:
    """Train (unless trained) then evaluate (what is not evaluated yet) one run; returns its
    wall times. Logs go to the run folder."""
    rules, sets = VARIANTS[job.variant]
    evals = _evals(job)

    def steps_done() -> int:
        return int(_read(job.folder / "run.json").get("steps_done") or 0)

    def todo() -> list[str]:  # an evaluation of fewer steps (a run since extended) is redone
        return [n for n in _eval_names(job)
                if (evals.get(n) or {}).get("steps_trained") != steps_done()]

    trained = steps_done() >= args.steps
    if trained and not todo():
        return {"skipped": True}
    job.folder.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    times: dict[str, Any] = {"eval": 0.0}
    with open(job.folder / "experiment.log", "a", encoding="utf-8") as log:
        if not trained:
            train = _knowfn("train", "--env", "breakout", "--steps", str(args.steps),
                            "--seed", str(job.seed), "--out", str(job.folder), "--label",
                            job.variant, "--preset", "paper" if args.paper else "cpu",
                            "--threads", "1", "--no-progress",
                            *(["--rules", rules] if rules else ["--no-tutor"]))
            for s in (*sets, *args.set):
                train += ["--set", s]
            for e in args.env_arg:
                train += ["--env-arg", e]
            _, times["train"] = _run(train, log, env, "training", job)
        names = todo()
        for name in names:
            kind, _, where = name.partition("@")
            # name the rules: a run folder's copy may not import Python (envs_breakout)
            cmd = _knowfn("eval", str(job.folder), "--episodes", str(args.eval_episodes),
                          "--epsilon", str(args.eval_epsilon), "--json", *EVALS[kind],
                          *(["--rules", rules] if rules and kind != "no-masks" else []),
                          *(["--sticky", str(args.sticky)] if where == "sticky" else []))
            out, seconds = _run(cmd, log, env, f"evaluation {name}", job)
            times["eval"] += seconds
            lines = [ln for ln in out.splitlines() if ln.startswith("{")]
            evals[name] = json.loads(lines[-1])
            tmp = job.folder / (EVALS_FILE + ".tmp")
            tmp.write_text(json.dumps(evals, indent=2) + "\n")
            tmp.replace(job.folder / EVALS_FILE)  # atomic: an interrupted eval is redone
    train_min = f"train {times['train'] / 60:.1f} min, " if "train" in times else ""
    print(f"  done {job.variant} seed {job.seed}: {train_min}{len(names)} evals "
          f"{times['eval'] / 60:.1f} min", flush=True)
    return times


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
        for name in _eval_names(mine[0]):
            per_seed = {str(j.seed): float(_evals(j)[name]["mean"]) for j in mine}
            row["evals"][name] = {"mean": _mean_ci(list(per_seed.values())),
                                  "per_seed": per_seed,
                                  "games": [r for j in mine for r in _evals(j)[name]["returns"]]}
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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=None,
                    help="agent steps per run (100,000; 1.75M with --paper)")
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
    ap.add_argument("--eval-epsilon", type=float, default=0.05)
    ap.add_argument("--sticky", type=float, default=0.25,
                    help="ALE repeat-action probability of the sticky evaluations")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="a DQNConfig override for every run")
    ap.add_argument("--env-arg", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--paper", action="store_true",
                    help="the paper's protocol: preset paper (Table 1) instead of cpu")
    ap.add_argument("--out", type=Path, default=Path("runs/experiment"))
    ap.add_argument("--publish", type=Path, default=None,
                    help="also copy curves.png, results.md and results.json here")
    args = ap.parse_args(argv)
    if args.steps is None:
        args.steps = 1_750_000 if args.paper else 100_000
    args.out = args.out.resolve()  # the commands run in the repository root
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
            "eval_epsilon": args.eval_epsilon, "sticky": args.sticky,
            "acceptance": acceptance(summary),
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
