"""Ray's overhead per run against the local pool: the same small sweep on both backends.

The sweep file (default ``sweeps/cartpole.yaml``: 2 variants × 2 seeds) with ``--steps``
per run is run ``--repeats`` times on each backend, alternated (local, ray; ray, local; ...
so a change of the machine's load hits both), each time into a fresh folder (nothing is
reused). Both get ``--cpus`` cores: :class:`knowfn.sweep.LocalBackend` with that many slots,
:class:`knowfn.sweep.RayBackend` on a local ``ray.init(num_cpus=CPUS)``. Per measurement:

* ``wall``: the whole sweep, from submitting the first run to the last result, plus (Ray)
  ``ray.init`` and ``ray.shutdown``, which are also given apart;
* ``seconds per run``: ``wall / runs`` (what a sweep of many runs pays per run);
* ``in-run``: the mean time the runs' own commands took (``knowfn train`` + ``knowfn eval``
  child processes, timed inside the task): the same work on both backends.

The medians over repeats and the ratio ray / local are printed and written, with the CPU model
and the load, to ``OUT/results.json``.

    python bench/sweep_overhead.py --steps 2000 --repeats 3 --cpus 2 --out runs/sweep_overhead
"""

from __future__ import annotations

import argparse
import copy
import io
import json
import shutil
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from machine import scratch_dir  # noqa: E402

from knowfn.rules.loader import read_document  # noqa: E402
from knowfn.sweep import (  # noqa: E402
    LocalBackend,
    Progress,
    RayBackend,
    load_sweep,
    machine,
    plan,
)


def spec_file(spec: Path, steps: int, out: Path) -> Path:
    """``spec`` with ``steps`` per run (rule files made absolute), written into ``out``."""
    data = copy.deepcopy(read_document(spec).data)
    data["steps"] = steps
    data.pop("out", None)
    for v in data["variants"]:
        if v.get("rules"):
            v["rules"] = str((spec.resolve().parent / v["rules"]).resolve())
    out.mkdir(parents=True, exist_ok=True)
    path = out / "spec.yaml"
    path.write_text(f"# bench/sweep_overhead.py: {spec} with steps: {steps}\n"
                    + yaml.safe_dump(data, sort_keys=False), encoding="utf-8")
    return path


def measure(backend: str, sweep: Any, folder: Path, cpus: int) -> dict[str, Any]:
    """One sweep on one backend into a fresh ``folder``; its timings."""
    shutil.rmtree(folder, ignore_errors=True)
    jobs = plan(sweep, folder)
    progress = Progress(len(jobs), cpus, stream=io.StringIO())
    out: dict[str, Any] = {"backend": backend, "runs": len(jobs)}
    t0 = time.perf_counter()
    if backend == "ray":
        import ray

        ray.init(num_cpus=cpus, include_dashboard=False, log_to_driver=False)
        out["init_s"] = time.perf_counter() - t0
        t1 = time.perf_counter()
        outcomes = RayBackend(num_cpus=cpus).run(jobs, progress)  # uses the running Ray
        out["tasks_s"] = time.perf_counter() - t1
        t2 = time.perf_counter()
        ray.shutdown()
        out["shutdown_s"] = time.perf_counter() - t2
    else:
        outcomes = LocalBackend(cpus).run(jobs, progress)
        out["tasks_s"] = time.perf_counter() - t0
    out["wall_s"] = time.perf_counter() - t0
    failed = [k for k, o in outcomes.items() if not o.get("ok")]
    if failed:
        raise SystemExit(f"bench/sweep_overhead.py: {backend}: runs failed: {failed}; see "
                         f"their sweep.log under {folder}")
    out["per_run_s"] = out["wall_s"] / len(jobs)
    out["in_run_s"] = statistics.fmean(o["train_s"] + o["eval_s"] for o in outcomes.values())
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--spec", type=Path, default=ROOT / "sweeps" / "cartpole.yaml")
    ap.add_argument("--steps", type=int, default=2000, help="steps per run")
    ap.add_argument("--repeats", type=int, default=3, help="sweeps per backend")
    ap.add_argument("--cpus", type=int, default=2, help="cores given to either backend")
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "sweep_overhead")
    ap.add_argument("--dry-run", action="store_true", help="print the plan; run nothing")
    args = ap.parse_args(argv)
    out = args.out.resolve()
    order = [("local", "ray") if i % 2 == 0 else ("ray", "local") for i in range(args.repeats)]
    where = scratch_dir("sweep-overhead-") if args.dry_run else out
    sweep = load_sweep(spec_file(args.spec, args.steps, where))
    runs = len(plan(sweep, out))
    print(f"{args.spec}: {runs} runs of {args.steps:,} steps, {args.repeats} repeats per "
          f"backend, {args.cpus} cores each; order: "
          + ", ".join("/".join(p) for p in order))
    if args.dry_run:
        return 0
    start = machine()
    found: list[dict[str, Any]] = []
    for i, pair in enumerate(order):
        for backend in pair:
            m = measure(backend, sweep, out / f"{i}-{backend}", args.cpus)
            found.append({"repeat": i, **m})
            print(f"  repeat {i} {backend:<5} wall {m['wall_s']:6.1f} s  per run "
                  f"{m['per_run_s']:5.1f} s  in-run {m['in_run_s']:5.1f} s"
                  + (f"  (ray.init {m['init_s']:.1f} s, shutdown {m['shutdown_s']:.1f} s)"
                     if backend == "ray" else ""), flush=True)

    def med(backend: str, key: str) -> float:
        return statistics.median(m[key] for m in found if m["backend"] == backend)

    summary = {b: {k: med(b, k) for k in ("wall_s", "per_run_s", "in_run_s", "tasks_s")}
               for b in ("local", "ray")}
    summary["ray"].update(init_s=med("ray", "init_s"), shutdown_s=med("ray", "shutdown_s"))
    ratio = summary["ray"]["per_run_s"] / summary["local"]["per_run_s"]
    extra = summary["ray"]["per_run_s"] - summary["local"]["per_run_s"]
    meta = {"command": "python bench/sweep_overhead.py " + " ".join(
        sys.argv[1:] if argv is None else argv), "spec": str(args.spec), "steps": args.steps,
        "runs": runs, "repeats": args.repeats, "cpus": args.cpus,
        "start": start, "end": machine()}
    result = {"meta": meta, "summary": summary, "ratio": ratio,
              "extra_per_run_s": extra, "measurements": found}
    (out / "results.json").write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    print(f"median seconds per run: local {summary['local']['per_run_s']:.1f}, ray "
          f"{summary['ray']['per_run_s']:.1f} (ratio {ratio:.2f}, {extra:+.1f} s per run; "
          f"ray.init {summary['ray']['init_s']:.1f} s + shutdown "
          f"{summary['ray']['shutdown_s']:.1f} s per sweep)")
    print(f"in-run (train + eval commands): local {summary['local']['in_run_s']:.1f} s, ray "
          f"{summary['ray']['in_run_s']:.1f} s; {start['cpu']}; load {start['load']} -> "
          f"{meta['end']['load']}; {out / 'results.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
