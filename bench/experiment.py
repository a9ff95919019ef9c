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
import os
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

from experiment_results import (
    DEFAULT_VARIANTS,
    EVALS,
    EVALS_FILE,
    VARIANTS,
    Job,
    acceptance,
    eval_names,
    load_evals,
    markdown,
    plot,
    read_json,
    summarise,
)
from machine import cpu_name

ROOT = Path(__file__).resolve().parent.parent
def _knowfn(*args: str) -> list[str]:
    return [sys.executable, "-m", "knowfn", *args]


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
    evals = load_evals(job)

    def steps_done() -> int:
        return int(read_json(job.folder / "run.json").get("steps_done") or 0)

    def todo() -> list[str]:  # an evaluation of fewer steps (a run since extended) is redone
        return [n for n in eval_names(job)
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
    ap.add_argument("--dry-run", action="store_true",
                    help="print the runs this command would train and exit (the docs test "
                         "checks every documented command this way)")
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
    if args.dry_run:
        for job in jobs:
            print(f"  {job.variant} seed {job.seed} -> {job.folder}")
        return 0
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
            "machine": f"{cpu_name()}, {os.cpu_count()} cores, no GPU",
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
