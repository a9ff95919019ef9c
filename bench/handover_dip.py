"""Issue 15's handover dip on MountainCar-v0 (the metric: :mod:`knowfn.sweep.metrics`).

The dip: when tau reaches 0 the tutor stops playing, and today the training return falls
(MountainCar: about -120 while the tutor plays, -200 at the handover). The metric compares the
training return just before and just after that step::

    handover = config.tau_decay_steps          (tau is exactly tau_end, 0, from there on)
    w        = frac * config.total_steps       (frac = 10%)
    before   = mean return over the steps (handover - w, handover]
    after    = mean return over the steps (handover, handover + w]
    no dip   <=> after >= before               (per seed, and for the mean over seeds)

"Mean return over steps" weights each episode's return by how many of its steps fall inside
the window (an episode spans ``(step - length, step]``), so a long tutor-led Breakout game that
straddles the window still counts, and each window is defined whatever the episode lengths.
Both numbers are NaN where no episode overlaps the window (a run too short to reach it).

This script trains tutored DQN agents (``DQNConfig.classic``, ``knowfn train``) with
``rules/mountaincar.yaml`` (push in the direction of the velocity) on MountainCar-v0 with tau
1 -> 0 over the first half of the run (the issue's 10k of 20k steps), over seeds, and records
the metric per variant: ``tutor`` (the transfer defaults) and ``tutor-paper`` (the paper's
per-step coin flip and nothing else). Resumable: finished runs are reused.

    python bench/handover_dip.py --steps 20000 --seeds 3 --jobs 2 --out runs/handover_dip
"""

from __future__ import annotations

import argparse
import json
import math
import os
import statistics
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from knowfn.sweep.metrics import episode_records, handover_windows  # noqa: E402

RULES = "rules/mountaincar.yaml"
#: The paper's tutoring, the transfer parts off (issue 15's "today's behaviour").
PAPER = ("imitation=0", "n_step=1", "pretrain_updates=0", "handover=coin")
#: name -> (tutored?, --set overrides)
VARIANTS: dict[str, tuple[bool, tuple[str, ...]]] = {
    "tutor": (True, ()),
    "tutor-paper": (True, PAPER),
    "plain": (False, ()),
}
DEFAULT_VARIANTS = ("tutor", "tutor-paper")


# ----------------------------------------------------------------------------- the metric
def handover_dip(folder: Path, frac: float = 0.1) -> dict[str, Any]:
    """The metric of the module docstring for one run folder (its config.json says when tau
    reaches 0 and how long the run is): :func:`knowfn.sweep.metrics.handover_windows`."""
    config = json.loads((folder / "config.json").read_text())
    handover, total = int(config["tau_decay_steps"]), int(config["total_steps"])
    return handover_windows(episode_records(folder), handover, total, frac)


def dip_summary(folders: list[Path], frac: float = 0.1) -> dict[str, Any]:
    """Per seed and over seeds (mean of the per-seed windows): before, after, no dip."""
    runs = [handover_dip(f, frac) for f in folders]

    def mean(key: str) -> float:
        xs = [r[key] for r in runs if not math.isnan(r[key])]
        return statistics.fmean(xs) if xs else math.nan

    before, after = mean("before"), mean("after")
    return {"per_seed": runs, "before": before, "after": after,
            "no_dip": None if math.isnan(before) or math.isnan(after) else after >= before,
            "no_dip_every_seed": all(r["no_dip"] for r in runs) if runs else None}


# ------------------------------------------------------------------------- MountainCar runs
def _train(variant: str, seed: int, args: argparse.Namespace) -> Path:
    folder = args.out / variant / f"seed{seed}"
    try:
        done = json.loads((folder / "run.json").read_text()).get("steps_done") or 0
    except (FileNotFoundError, ValueError):
        done = 0
    if int(done) >= args.steps:
        return folder
    tutored, sets = VARIANTS[variant]
    folder.mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, "-m", "knowfn", "train", "--env", "MountainCar-v0",
           "--preset", "classic", "--steps", str(args.steps), "--seed", str(seed),
           "--out", str(folder), "--label", variant, "--threads", "1", "--no-progress",
           *(["--rules", RULES] if tutored else ["--no-tutor"]),
           # the setting: tau 1 -> 0 over the first half; a warm-up that fits the run
           "--set", f"tau_decay_steps={max(1, args.steps // 2)}",
           "--set", f"learning_starts={max(1, min(1_000, args.steps // 20))}"]
    for s in (*sets, *args.set):
        cmd += ["--set", s]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    with open(folder / "handover_dip.log", "a", encoding="utf-8") as log:
        log.write(f"$ {' '.join(cmd)}\n")
        log.flush()
        rc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT, env=env,
                            cwd=ROOT).returncode
    if rc != 0:
        raise RuntimeError(f"{variant} seed {seed}: `{' '.join(cmd)}` exited {rc}; see "
                           f"{folder / 'handover_dip.log'}")
    print(f"  done {variant} seed {seed}", flush=True)
    return folder


def _fmt(x: float) -> str:
    return "–" if math.isnan(x) else f"{x:.1f}"


def markdown(results: dict[str, Any], meta: dict[str, Any]) -> str:
    at = ", ".join(f"{x:,}" for x in sorted({r["handover_step"] for v in results.values()
                                              for r in v["per_seed"]}))
    lines = [f"# MountainCar-v0: the handover dip ({meta['steps']:,} steps per run)", "",
             f"Command: `{meta['command']}`", "",
             f"Rolling training return over the {meta['frac']:.0%} of steps before tau "
             f"reaches 0 (step {at}) and the {meta['frac']:.0%} after; "
             "mean over seeds (bench/handover_dip.py says how the windows are weighted).", "",
             "| agent | seeds | before | after | no dip (mean) | no dip (every seed) |",
             "|---|---|---|---|---|---|"]
    for v, r in results.items():
        lines.append(f"| {v} | {len(r['per_seed'])} | {_fmt(r['before'])} | "
                     f"{_fmt(r['after'])} | {r['no_dip']} | {r['no_dip_every_seed']} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=20_000, help="agent steps per run")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2, help="runs in parallel")
    ap.add_argument("--variants", default=",".join(DEFAULT_VARIANTS),
                    help=f"comma-separated, from {', '.join(VARIANTS)}")
    ap.add_argument("--frac", type=float, default=0.1,
                    help="window before / after the handover, as a fraction of the run")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="a DQNConfig override for every run")
    ap.add_argument("--out", type=Path, default=Path("runs/handover_dip"))
    args = ap.parse_args(argv)
    args.out = args.out.resolve()
    names = [v.strip() for v in args.variants.split(",") if v.strip()]
    unknown = [v for v in names if v not in VARIANTS]
    if unknown:
        ap.error(f"unknown variants {unknown}; choose from {list(VARIANTS)}")
    jobs = [(v, args.first_seed + s) for s in range(args.seeds) for v in names]
    print(f"{len(jobs)} MountainCar runs of {args.steps:,} steps, {args.jobs} at a time "
          f"-> {args.out}")
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        folders = list(pool.map(lambda j: _train(j[0], j[1], args), jobs))
    results = {v: dip_summary([f for (jv, _), f in zip(jobs, folders, strict=True) if jv == v],
                              args.frac) for v in names}
    meta = {"steps": args.steps, "frac": args.frac, "rules": RULES,
            "command": "python bench/handover_dip.py " + " ".join(argv or sys.argv[1:])}
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.md").write_text(markdown(results, meta))
    (args.out / "results.json").write_text(json.dumps({"meta": meta, "results": results},
                                                      indent=2) + "\n")
    print((args.out / "results.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
