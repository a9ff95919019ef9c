"""The paper's experiment and issue 15's: ``sweeps/breakout.yaml``, plus issue 15's checks.

The experiment is a sweep (docs/sweep.md): ``knowfn sweep sweeps/breakout.yaml --publish
docs/experiment`` trains every (variant, seed), evaluates each run six ways and writes the
table (training return over the first 25/50/100% of steps, the evaluations, the handover
windows, the rules' weights; mean ± 90% CI over seeds) and the curves. This script is a thin
call of the same thing (:func:`knowfn.sweep.run_sweep`, local backend) that adds only what is
issue 15's: its acceptance points, checked on the sweep's own results (``results.json``), in
``acceptance.md`` / ``acceptance.json`` beside them:

* tutor: the learned policy alone scores ≥ 30 (deterministic env, and under sticky actions);
* tutor ≥ 3× plain, learned policy alone, over the seeds both have;
* follower: its learned policy alone ≥ its tutor alone (the same seeds);
  these and the ≥ 30 rows also say how far the seeds' spread lets them be read (the standard
  error of the per-seed difference: "level" within two of them, "above" / "below" beyond);
* tutor and follower: training return over the first 25% of steps ≥ 10× plain's, ≥ plain's
  in each of the 10 windows after the handover, and no handover dip (the 10% of steps after
  tau reaches 0 ≥ the 10% before, mean over seeds).

Three ways in::

    # the checks on a finished sweep's own results (after knowfn sweep sweeps/breakout.yaml)
    python bench/experiment.py --from runs/experiment --publish docs/experiment
    # run (or finish: finished runs are reused, interrupted ones resume) a sweep, then check
    python bench/experiment.py --steps 30000 --seeds 1 --variants tutor,plain --out runs/x
    # one table and the checks over the finished runs of several sweep folders, and runs kept
    # only as a record (FILE; VARIANT:SEED:FILE for one that does not name its run, e.g.
    # docs/experiment/breakout_100k_seed1.json)
    python bench/experiment.py --from runs/a --from runs/b --record FILE --out runs/all

Without ``--steps``/``--seeds``/``--variants``/``--paper``/``--set`` the sweep file is run as
it is; with them a derived sweep file is written to ``OUT/experiment.yaml`` and run.
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import re
import statistics
import sys
from pathlib import Path
from typing import Any

import yaml

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from machine import scratch_dir  # noqa: E402

from knowfn.rules import RuleError  # noqa: E402
from knowfn.rules.loader import read_document  # noqa: E402
from knowfn.sweep import (  # noqa: E402
    LocalBackend,
    ResultsError,
    RunResult,
    aggregate,
    finished,
    load_sweep,
    plan,
    publish,
    run_sweep,
)
from knowfn.sweep.results import yes_no  # noqa: E402  (the results page's cells)
from knowfn.sweep.spec import ACCEPTANCE  # noqa: E402  (acceptance.md / .json)

SPEC = ROOT / "sweeps" / "breakout.yaml"
ENVS = ("det", "sticky")
DERIVED = "experiment.yaml"


# ---------------------------------------------------------------------- the sweep to run
def derived_spec(spec: Path, args: argparse.Namespace) -> dict[str, Any] | None:
    """The sweep file's data with the command line's changes (None: no change asked)."""
    if not (args.steps or args.seeds or args.first_seed is not None or args.variants
            or args.seeds_for or args.set or args.paper):
        return None
    data = copy.deepcopy(read_document(spec).data)
    base = spec.resolve().parent
    if args.paper:
        data["preset"] = "paper"
        data["steps"] = 1_750_000
    if args.steps:
        data["steps"] = args.steps
    if args.seeds:
        data["seeds"] = args.seeds
    if args.first_seed is not None:
        if isinstance(data.get("seeds"), list):
            data["seeds"] = len(data["seeds"])
        data["first_seed"] = args.first_seed
    variants = data["variants"]
    if args.variants:
        names = [v.strip() for v in args.variants.split(",") if v.strip()]
        known = [v["name"] for v in variants]
        unknown = [n for n in names if n not in known]
        if unknown:
            raise SystemExit(f"bench/experiment.py: unknown variants {unknown}; {spec} has "
                             f"{known}")
        variants = [next(v for v in variants if v["name"] == n) for n in names]
    per = {}
    for item in args.seeds_for:
        name, _, n = item.partition("=")
        if name not in {v["name"] for v in variants} or not n.isdigit():
            raise SystemExit(f"bench/experiment.py: --seeds-for expects VARIANT=N with a "
                             f"variant of the sweep, got {item!r}")
        per[name] = int(n)
    for v in variants:
        if v.get("rules"):
            v["rules"] = str((base / v["rules"]).resolve())  # the derived file lives elsewhere
        if v["name"] in per:
            v["seeds"] = per[v["name"]]
        if args.paper:
            v.pop("preset", None)
    data["variants"] = variants
    for item in args.set:
        key, eq, value = item.partition("=")
        if not eq:
            raise SystemExit(f"bench/experiment.py: --set expects NAME=VALUE, got {item!r}")
        data.setdefault("set", {})[key] = yaml.safe_load(value)
    data.pop("out", None)
    return data


def sweep_for(args: argparse.Namespace) -> Any:
    """The sweep to run, validated (set: entries against DQNConfig too); a derived file is
    written to OUT/experiment.yaml (to a scratch folder with --dry-run)."""
    from knowfn.commands.sweep import validate

    data = derived_spec(args.spec, args)
    if data is None:
        return validate(str(args.spec))
    where = scratch_dir("experiment-") if args.dry_run else args.out
    where.mkdir(parents=True, exist_ok=True)
    path = where / DERIVED
    text = yaml.safe_dump(data, sort_keys=False, allow_unicode=True)
    path.write_text(f"# bench/experiment.py {' '.join(args.argv)}\n# from {args.spec}\n"
                    + text, encoding="utf-8")
    return validate(str(path))


# -------------------------------------------------------------------- issue 15's checks
def _n(x: Any) -> float:
    return math.nan if x is None else float(x)


def _per_seed(row: dict[str, Any], name: str) -> dict[str, float]:
    return (row["evals"].get(name) or {}).get("per_seed") or {}


def _common(a: dict[str, Any], b: dict[str, Any], name_a: str,
            name_b: str) -> tuple[float, float]:
    """Means over the seeds both rows have, of eval ``name_a`` of ``a`` and ``name_b`` of b."""
    pa, pb = _per_seed(a, name_a), _per_seed(b, name_b)
    seeds = sorted(set(pa) & set(pb))
    if not seeds:
        return math.nan, math.nan
    return (statistics.fmean(pa[s] for s in seeds), statistics.fmean(pb[s] for s in seeds))


def _se(values: list[float]) -> float:
    """Standard error of the mean of ``values`` (nan for fewer than two)."""
    return statistics.stdev(values) / math.sqrt(len(values)) if len(values) > 1 else math.nan


def reading(diff: float, se: float) -> str:
    """Where a difference stands against its standard error: "above" / "below" beyond two
    standard errors, "level" within them, "" where there is no standard error (one seed)."""
    if math.isnan(diff) or math.isnan(se):
        return ""
    return "above" if diff > 2 * se else "below" if diff < -2 * se else "level"


def _noise(diffs: list[float]) -> str:
    """`` (… standard error over N seeds: level)``: how far the seeds' own spread lets a
    mean (or a paired difference) be read. A per-seed score is a mean of a few games, so its
    spread over seeds holds both the games' noise and the training's."""
    se = _se(diffs)
    if math.isnan(se):
        return ""
    mean = statistics.fmean(diffs)
    return (f" (difference {mean:+.2f} ± {se:.2f}, standard error over {len(diffs)} seeds: "
            f"{reading(mean, se)})")


#: A variant the issue does not name: the follower's, trained under sticky actions (to test
#: whether a policy trained on the deterministic env is what fails under sticky ones).
STICKY_FOLLOWER = "follower-sticky"
#: Another variant the issue does not name: the transfer defaults with JSRL's handover
#: (``handover=stretch``) instead of the per-step coin, the comparison its point 5 asks for.
STRETCH = "tutor-stretch"
#: And the coin with a cosine tau (``tau_schedule=cosine``: linear's budget, a flat arrival at
#: 0, so that the handover removes few tutor actions).
COSINE = "tutor-cosine"
HANDOVERS = (STRETCH, COSINE)


def acceptance(summary: dict[str, Any]) -> list[dict[str, Any]]:
    """Issue 15's acceptance points, each with its numbers, on a sweep's summary
    (results.json); ``holds`` is None where a variant it needs was not run. ``issue``: the
    point is the issue's own (False: shown, not required — the transfer against the paper's
    tutoring, the follower's training return, which the issue does not bound, and every
    check of the sticky-trained follower)."""
    rows: list[dict[str, Any]] = []

    def add(check: str, value: str, holds: bool | None, *nums: float,
            issue: bool = True) -> None:
        rows.append({"check": check, "value": value, "issue": issue,
                     "holds": None if any(math.isnan(x) for x in nums) else holds})

    tutor, plain, paper = (summary.get(v) for v in ("tutor", "plain", "tutor-paper"))
    for env in ENVS:
        if tutor:
            m = _n(((tutor["evals"].get(f"learned@{env}") or {}).get("mean") or [None])[0])
            above = [v - 30 for v in _per_seed(tutor, f"learned@{env}").values()]
            add(f"tutor: learned policy alone ≥ 30 ({env})", f"{m:.2f}{_noise(above)}",
                m >= 30, m)
        if tutor and plain:
            t, p = _common(tutor, plain, f"learned@{env}", f"learned@{env}")
            add(f"tutor ≥ 3× plain, learned policy alone, same seeds ({env})",
                f"{t:.2f} vs {p:.2f}", t >= 3 * p and t > 0, t, p)
        if tutor and paper:
            t, p = _common(tutor, paper, f"learned@{env}", f"learned@{env}")
            add(f"tutor > tutor-paper (the paper's tutoring alone), learned policy alone, "
                f"same seeds ({env})", f"{t:.2f} vs {p:.2f}", t > p, t, p, issue=False)
        for name in HANDOVERS:
            if tutor and summary.get(name):
                st, t = _common(summary[name], tutor, f"learned@{env}", f"learned@{env}")
                add(f"{name} ≥ tutor (the coin handover, linear tau), learned policy alone, "
                    f"same seeds ({env})", f"{st:.2f} vs {t:.2f}", st >= t, st, t, issue=False)
        for name in ("follower", STICKY_FOLLOWER):
            row = summary.get(name)
            if row:
                f, ft = _common(row, row, f"learned@{env}", f"tutor-alone@{env}")
                own = _per_seed(row, f"learned@{env}")
                its = _per_seed(row, f"tutor-alone@{env}")
                diffs = [own[s] - its[s] for s in sorted(set(own) & set(its))]
                add(f"{name}: learned policy alone ≥ its tutor alone ({env})",
                    f"{f:.2f} vs {ft:.2f}{_noise(diffs)}", f >= ft, f, ft,
                    issue=name == "follower")
    for name in ("tutor", "follower", *HANDOVERS):
        row = summary.get(name)
        asked = name == "tutor"  # the issue bounds the tutored agent's training return only
        if row and plain:
            t, p = _n(row["train_25"]["mean"][0]), _n(plain["train_25"]["mean"][0])
            add(f"{name}: training return, first 25% ≥ 10× plain", f"{t:.2f} vs {p:.2f}",
                t >= 10 * p and t > 0, t, p, issue=asked)
            mine = (row.get("handover") or {}).get("after_handover") or []
            base = (plain.get("handover") or {}).get("after_handover") or []
            gaps = [_n(a) - _n(b) for a, b in zip(mine, base, strict=False)]
            gaps = [g for g in gaps if not math.isnan(g)]
            low = min(gaps) if gaps else math.nan
            add(f"{name}: training return ≥ plain after the handover (each of "
                f"{len(gaps)} windows)", f"lowest gap {low:+.2f}", low >= 0, low, issue=asked)
        h = (row or {}).get("handover")
        if h:
            before, after = _n(h["before"][0]), _n(h["after"][0])
            add(f"{name}: no handover dip (10% after ≥ 10% before, mean over seeds)",
                f"{after:.2f} vs {before:.2f} (no dip on every seed: "
                f"{yes_no(h['no_dip_every_seed'])})",
                after >= before, after, before, issue=asked)
    return rows


def acceptance_markdown(rows: list[dict[str, Any]], source: str) -> str:
    lines = ["# Issue 15's acceptance points", "",
             f"On the sweep's results (`results.json` beside this file, made in `{source}`); "
             "– : a variant it needs was not run. "
             "\"shown\": a check the issue does not ask for (the transfer against the paper's "
             "tutoring; the follower's training return; the follower trained under sticky "
             "actions; the stretch handover and the cosine tau). \"holds\" reads the means, "
             "as the issue does; \"difference d ± se\" (from the bar, or between the two "
             "scores: the standard error of the per-seed differences) says how far the seeds' "
             "spread lets them be read (a per-seed score is a mean of 10 games): \"level\" is "
             "within two standard errors of the bar, \"above\" / \"below\" beyond them.",
             "",
             "| check | numbers | holds | asked by the issue |", "|---|---|---|---|"]
    for a in rows:
        lines.append(f"| {a['check']} | {a['value']} | {yes_no(a['holds'])} | "
                     f"{'yes' if a.get('issue', True) else 'shown'} |")
    return "\n".join(lines) + "\n"


def check(out: Path, publish_to: Path | None) -> int:
    """Write acceptance.md/json from ``out/results.json``; print them; copy if asked."""
    results = out / "results.json"
    summary = json.loads(results.read_text(encoding="utf-8"))["summary"]
    rows = acceptance(summary)
    (out / "acceptance.json").write_text(json.dumps(rows, indent=2) + "\n", encoding="utf-8")
    shown = results.resolve()
    shown = shown.relative_to(ROOT) if shown.is_relative_to(ROOT) else shown
    (out / "acceptance.md").write_text(acceptance_markdown(rows, str(shown.parent)),
                                       encoding="utf-8")
    print((out / "acceptance.md").read_text(encoding="utf-8"))
    if publish_to:
        copied = publish(out, publish_to)
        for name in ACCEPTANCE:
            (publish_to / name).write_bytes((out / name).read_bytes())
            copied.append(publish_to / name)
        print("published: " + ", ".join(str(p) for p in copied))
    return 0


# ------------------------------------------------------------- runs kept only as records
_WINDOW_AT = re.compile(r"\((\d+)k-(\d+)k\)")


def legacy_record(path: Path, variant: str | None = None, seed: int | None = None
                  ) -> RunResult:
    """A run record of an earlier session (docs/experiment/breakout_100k_seed0_2026-12-18.json: its
    ``evaluations`` and ``training_return`` windows, no episodes), or a RunResult record.
    ``variant``/``seed`` may be left out for a record that names its own."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise SystemExit(f"bench/experiment.py: --record {path}: not JSON ({exc})") from None
    named = isinstance(data, dict) and "variant" in data and "seed" in data
    if variant is None or seed is None:
        if not named:
            raise SystemExit(f"bench/experiment.py: --record {path}: the file does not name "
                             f"its variant and seed (an earlier session's record): give "
                             f"VARIANT:SEED:{path}")
        return RunResult.from_record(data, str(path))
    if "windows" in data or "variant" in data:
        return RunResult.from_record({"variant": variant, "seed": seed, **data}, str(path))
    train = data.get("training_return") or {}
    if "evaluations" not in data or not train:
        raise SystemExit(f"bench/experiment.py: {path}: neither a run record "
                         f"(RunResult.to_record) nor an earlier session's record "
                         f"(evaluations, training_return)")
    steps = re.search(r"([\d,]+) steps", str(data.get("run", "")))
    record: dict[str, Any] = {
        "variant": variant, "seed": seed, "source": str(path),
        "steps": int(steps.group(1).replace(",", "")) if steps else 0,
        "evals": data["evaluations"], "windows": {}, "tutored": variant != "plain"}
    for key, value in train.items():
        if key.startswith("first 25%"):
            record["windows"]["train_25"] = value["mean"]
        elif key.startswith("10% before"):
            before = value["mean"]
            at = _WINDOW_AT.search(key)
            record["handover"] = {"handover_step": int(at.group(2)) * 1000 if at else 0,
                                  "before": before, "after": None, "no_dip": None}
    after = next((v["mean"] for k, v in train.items() if k.startswith("10% after")), None)
    if "handover" in record and after is not None:
        record["handover"].update(after=after, no_dip=after >= record["handover"]["before"])
    return RunResult.from_record(record, str(path))


def _record(spec: str) -> RunResult:
    """``VARIANT:SEED:FILE``, or ``FILE`` alone for a record that names its own variant and
    seed (:meth:`RunResult.to_record` writes them)."""
    variant, _, rest = spec.partition(":")
    seed, _, file = rest.partition(":")
    if variant and seed.isdigit() and file:
        return legacy_record(Path(file), variant, int(seed))
    if Path(spec).is_file():
        return legacy_record(Path(spec))
    raise SystemExit(f"bench/experiment.py: --record expects VARIANT:SEED:FILE or the FILE of "
                     f"a record that names its variant and seed, got {spec!r}")


# ------------------------------------------------------------------------------- main
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--spec", type=Path, default=SPEC, help="the sweep file (default: %(default)s)")
    ap.add_argument("--steps", type=int, default=None, help="steps per run (the file's: 100k)")
    ap.add_argument("--seeds", type=int, default=None, help="seeds per variant (the file's)")
    ap.add_argument("--first-seed", type=int, default=None)
    ap.add_argument("--variants", default=None, help="comma-separated, of the sweep file's")
    ap.add_argument("--seeds-for", action="append", default=[], metavar="VARIANT=N",
                    help="fewer (or more) seeds for one variant")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="a DQNConfig override for every run")
    ap.add_argument("--paper", action="store_true",
                    help="the paper's protocol: preset paper (Table 1), 1.75M steps")
    ap.add_argument("--jobs", type=int, default=None,
                    help="cores to use (default: all; a Breakout run counts two)")
    ap.add_argument("--out", type=Path, default=None,
                    help="sweep folder (default: the file's out, runs/experiment)")
    ap.add_argument("--from", dest="sources", action="append", type=Path, default=[],
                    metavar="SWEEP_DIR", help="no training: one table and the checks from the "
                    "finished runs of these sweep folders (repeat it) into --out")
    ap.add_argument("--record", action="append", default=[], metavar="[VARIANT:SEED:]FILE",
                    help="one more run, kept only as a JSON record (VARIANT:SEED: for a "
                    "record that does not name them)")
    ap.add_argument("--publish", type=Path, default=None,
                    help="also copy results.md/json, curves.png and acceptance.md/json here")
    ap.add_argument("--dry-run", action="store_true",
                    help="validate and list the runs (done / to do); run nothing")
    args = ap.parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    command = "python bench/experiment.py " + " ".join(args.argv)
    one = args.sources[0].resolve() if len(args.sources) == 1 else None
    if one and not args.record and (args.out is None or args.out.resolve() == one):
        if args.dry_run:  # the sweep's own results: only the checks, beside them
            print(f"would check {one / 'results.json'}")
            return 0
        if not (one / "results.json").is_file():
            print(f"bench/experiment.py: {one} has no results.json; run the sweep first "
                  f"(knowfn sweep sweeps/breakout.yaml)", file=sys.stderr)
            return 1
        return check(one, args.publish)
    if args.sources or args.record:
        if not args.out:
            ap.error("--from several folders (or --record) writes one table: give --out DIR")
        if args.dry_run:
            print(f"would combine {[str(s) for s in args.sources]} and {args.record} "
                  f"into {args.out}")
            return 0
        records = [_record(r) for r in args.record]
        try:
            aggregate(args.sources, args.out, records=records, meta={"command": command},
                      spec=args.spec)
        except ResultsError as exc:
            print(f"bench/experiment.py: {exc}", file=sys.stderr)
            return 1
        print((args.out / "results.md").read_text(encoding="utf-8"))
        return check(args.out.resolve(), args.publish)
    try:
        if args.out is None:
            default = load_sweep(args.spec).default_out()
            args.out = default or ROOT / "runs" / "experiment"
        args.out = args.out.resolve()
        sweep = sweep_for(args)
    except RuleError as exc:
        for p in exc.problems:
            print(p, file=sys.stderr)
        return 1
    jobs = plan(sweep, args.out)
    print(f"{len(jobs)} runs of {sweep.spec.steps:,} steps -> {args.out}")
    if args.dry_run:
        for job in jobs:
            print(f"  {job.key:<28} {'done' if finished(job) else 'to do':<6} "
                  f"{job.cpus} core(s)")
        return 0
    result = run_sweep(sweep, args.out, LocalBackend(args.jobs), meta={"command": command})
    if result["failed"]:
        print(f"bench/experiment.py: {len(result['failed'])} runs failed: "
              f"{', '.join(result['failed'])}; see each run's sweep.log, then rerun the same "
              f"command (finished runs are reused)", file=sys.stderr)
        return 1
    print(result["results"].read_text(encoding="utf-8"))
    return check(args.out, args.publish)


if __name__ == "__main__":
    raise SystemExit(main())
