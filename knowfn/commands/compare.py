"""`knowfn compare`: learning curves of several runs side by side, grouped by label.

Runs that share a label (``knowfn train --label``; by default env + rules name) are seeds of
one setting: their curves are averaged, with a confidence band (Student t over seeds; 90% by
default, as in the paper's Figure 3, or ``--ci 95``).
Each run's curve at step s is the mean return of its last ``--window`` episodes ended by s.
``--weights FILE.png`` plots each guide's learned weight over training (the ``weights`` of the
train records; per label, the mean over its runs), leaving out runs that logged none.
Run folders are read through :mod:`knowfn.runs` only (no torch; matplotlib only for the plots).
"""

from __future__ import annotations

import argparse
import math
import statistics
from collections import defaultdict
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from knowfn.commands import _args
from knowfn.sweep.curves import (  # band, curve, t_quantile: re-exported (bench, tests)
    CI_LEVELS,
    RETURN_RANGE,
    band,  # noqa: F401
    curve,  # noqa: F401
    plot_curves,
    t_quantile,  # noqa: F401
)

HELP = "learning curves of run folders side by side (mean and confidence band over seeds)"

def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", type=_args.path,
                        help="run folders")
    parser.add_argument("--plot", metavar="FILE.png", type=_args.path,
                        help="write the curves as a PNG")
    parser.add_argument("--weights", metavar="FILE.png", type=_args.path,
                        help="write each guide's learned weight over training as a PNG")
    parser.add_argument("--window", type=_args.at_least(1), default=20,
                        help="episodes in each run's rolling mean (20, as in the paper)")
    parser.add_argument("--points", type=_args.at_least(2, MAX_POINTS), default=100,
                        help=f"points per curve, 2 to {MAX_POINTS:,} (100)")
    parser.add_argument("--ci", type=int, choices=CI_LEVELS, default=90,
                        help="confidence level of the band, percent (90, as in the paper)")


WeightLog = list[tuple[int, dict[str, float | None]]]
"""A run's guide weights over training: (step, guide name -> weight) per train record."""

MAX_POINTS = 10_000
"""Points per curve at most: far more than a plot's pixels (the grid is built in memory)."""


def mean_weights(logs: list[WeightLog]) -> dict[str, list[tuple[int, float]]]:
    """Per guide, the mean over runs of its weight at each logged step (runs that did not
    log that guide at that step are left out of that point's mean)."""
    values: dict[str, dict[int, list[float]]] = defaultdict(lambda: defaultdict(list))
    for log in logs:
        for step, weights in log:
            for name, w in weights.items():
                if w is not None and math.isfinite(w):
                    values[name][step].append(w)
    return {name: [(s, _fmean(v)) for s, v in sorted(by_step.items())]
            for name, by_step in values.items()}


def plot_weights(groups: dict[str, list[WeightLog]], path: Any, *,
                 title: str | None = None) -> None:
    """See :func:`_plot_weights` (rule names and run labels are text, not TeX: "cost $x" must
    not fail as a formula, and the caller's matplotlib settings stay as they were)."""
    import matplotlib

    with matplotlib.rc_context({"text.parse_math": False}):
        _plot_weights(groups, path, title=title)


def _plot_weights(groups: dict[str, list[WeightLog]], path: Any, *,
                 title: str | None = None) -> None:
    """Each guide's learned weight over training as a PNG: one line per label and guide
    (the mean over the label's runs), a colour per label and a line style per guide."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=120)
    styles = ("-", "--", ":", "-.")
    guides: dict[str, str] = {}
    for i, (label, logs) in enumerate(groups.items()):
        color = f"C{i % 10}"
        for name, points in mean_weights(logs).items():
            style = guides.setdefault(name, styles[len(guides) % len(styles)])
            ax.plot([s for s, _ in points], [w for _, w in points], style, color=color,
                    label=_args.escape_controls(f"{label}: {name} (n={len(logs)})"))
    ax.set_xlabel("env steps")
    ax.set_ylabel("guide weight (prior × learned accuracy)")
    ax.set_title(title or "learned guide weights (mean over runs)")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _load(run_dir: str) -> dict[str, Any]:
    """A run's label, episode returns (step, return), steps done and eval mean (if any)."""
    from knowfn.errors import KnowfnError
    from knowfn.runs import METRICS_FILE, RunError, RunFolder

    folder = RunFolder(run_dir)
    info = folder.info()
    eps: list[tuple[int, float]] = []
    for n, rec in enumerate(folder.metrics("episode"), 1):
        ret = rec.get("return")
        if not isinstance(ret, (int, float)) or isinstance(ret, bool):
            raise KnowfnError(f"{folder.file(METRICS_FILE)}: episode record {n} (step "
                              f"{rec['step']}): field 'return' must be a number, got {ret!r}")
        eps.append((rec["step"], float(ret)))
    weights: WeightLog = [(rec["step"], rec["weights"]) for rec in folder.metrics("train")
                          if rec.get("weights")]  # knowfn.runs checked their types
    try:
        data = folder.evaluation()
    except RunError:  # a damaged eval.json only loses the eval column
        data = None
    mean = data.get("mean") if data is not None else None
    evaluation = float(mean) if isinstance(mean, (int, float)) and not isinstance(
        mean, bool) and math.isfinite(mean) else None
    left_out = _eval_left_out(folder, info, data) if data is not None and evaluation is not None \
        else None
    label = info.get("label")
    steps_done = info.get("steps_done")
    return {"dir": str(folder.path), "setup": _setup_hash(folder, info),
            "env": str(info.get("env", "")),
            "label": _args.escape_controls(str(label) if label else str(folder.path)),
            "episodes": eps, "weights": weights,
            "steps": int(steps_done or (eps[-1][0] if eps else 0)),
            "seed": info.get("seed"), "status": info.get("status"),
            "total_steps": info.get("total_steps"),
            "eval": None if left_out else evaluation, "eval_left_out": left_out}


def _eval_left_out(folder: Any, info: dict[str, Any], data: dict[str, Any]) -> str | None:
    """Why the run's eval.json is not its eval column, or None: it evaluated an earlier
    checkpoint (the run trained on since), or another setting than the run's own
    (:func:`knowfn.runs.foreign_evaluation`: an older knowfn eval wrote every result there)."""
    from knowfn.runs import foreign_evaluation

    trained, done = data.get("steps_trained"), info.get("steps_done")
    if trained != done:
        return (f"evaluated at {trained:,} steps, the run has {done:,} now" if isinstance(
            trained, int) and isinstance(done, int) else "no steps_trained in it")
    try:
        config = folder.config_data()
        own, masks = config.get("eval_epsilon", 0.05), config.get("use_masks", True) is not False
    except Exception:  # noqa: BLE001 - an unreadable config: the epsilon can't be checked
        own, masks = data.get("epsilon"), True
    return foreign_evaluation(info, own, data, masks)


def _check_png(path: Any, what: str) -> None:
    """The plots are PNGs: a path must end in .png (matplotlib would otherwise fail deep
    inside on .txt, or write ``noext.png`` where ``noext`` was asked for)."""
    from knowfn.errors import KnowfnError

    if Path(path).suffix.lower() != ".png" and not Path(path).is_char_device():
        name = Path(path).name
        example = Path(path).with_suffix(".png").name if Path(path).suffix else f"{name}.png"
        raise KnowfnError(f"{what} {path}: the plot is written as a PNG; give a file name "
                          f"ending in .png (e.g. {example if name != '.png' else 'curves.png'})")


def _expand(run_dirs: list[str]) -> list[str]:
    """A sweep folder (``knowfn sweep``: no run.json, a sweep.yaml) stands for its run
    folders, ``VARIANT/seedN``, each labelled by its variant; other paths stay as given."""
    from pathlib import Path

    from knowfn.runs import RUN_FILE

    out: list[str] = []
    for d in run_dirs:
        p = Path(d)
        if not (p / RUN_FILE).is_file() and (p / "sweep.yaml").is_file():
            out += sorted(str(r.parent) for r in p.glob(f"*/*/{RUN_FILE}"))
        else:
            out.append(d)
    return out


#: Config fields that differ between the seeds of one setup, left out of its hash.
_PER_RUN = ("seed",)


def _setup_hash(folder: Any, info: dict[str, Any]) -> str:
    """A short hash of what defines a run's setup: its config (but the seed), env, env
    arguments and rules — so runs of different setups never average under one label."""
    import hashlib
    import json

    try:
        config = {k: v for k, v in folder.config_data().items() if k not in _PER_RUN}
    except Exception:  # noqa: BLE001 - a run without a readable config still compares
        config = {}
    key = {"config": config, "env": info.get("env"), "env_kwargs": info.get("env_kwargs"),
           "rules": info.get("rules_sha256")}
    return hashlib.sha256(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()[:8]


def _bounds(runs: list[dict[str, Any]]) -> tuple[float, float] | None:
    """The return range shared by every run's env (None when one of them is unknown)."""
    ranges = {RETURN_RANGE.get(r["env"]) for r in runs}
    if len(ranges) != 1 or None in ranges:
        return None
    return next(iter(ranges))


def _group(runs: list[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    """Runs grouped by label and setup. A label that holds several setups is split (its
    groups named ``label [setup hash]``) with a warning: averaging them would mix
    different experiments into one mean and band."""
    import sys

    by_label: dict[str, dict[str, list[dict[str, Any]]]] = defaultdict(dict)
    for r in runs:
        by_label[r["label"]].setdefault(r["setup"], []).append(r)
    groups: dict[str, list[dict[str, Any]]] = {}
    for label, setups in by_label.items():
        if len(setups) == 1:
            groups[label] = next(iter(setups.values()))
            continue
        print(_args.escape_controls(
            f"knowfn compare: warning: label {label!r} holds {len(setups)} different setups "
            f"(config, env or rules differ); they are shown apart as "
            f"{', '.join(f'{label} [{h}]' for h in setups)} — give each its own --label"),
            file=sys.stderr)
        for h, members in setups.items():
            groups[f"{label} [{h}]"] = members
    return groups


def _check_members(groups: Mapping[str, list[dict[str, Any]]]) -> None:
    """A group averages its seeds: the same seed twice (a copied folder) is refused, and a
    run that stopped short (interrupted), which cuts the whole group to its steps, is named."""
    import sys

    from knowfn.errors import KnowfnError

    for label, members in groups.items():
        by_seed: dict[Any, list[str]] = defaultdict(list)
        for r in members:
            by_seed[r["seed"]].append(r["dir"])
        twice = {seed: dirs for seed, dirs in by_seed.items() if len(dirs) > 1 and seed is not None}
        if twice:
            seed, dirs = next(iter(twice.items()))
            raise KnowfnError(_args.escape_controls(
                f"{' and '.join(dirs)} are the same seed ({seed}) of {label!r}, with the same "
                f"setup (a copy?); a group's mean and band count each seed once: leave one "
                f"out, or give it its own --label"))
        longest = max(r["steps"] for r in members)
        for r in members:
            if r["steps"] < longest and r["status"] != "finished":
                print(_args.escape_controls(
                    f"knowfn compare: note: {r['dir']} ({label}) is {r['status'] or 'unfinished'}"
                    f" at {r['steps']:,} steps; the group is compared over its first "
                    f"{min(m['steps'] for m in members):,} steps"), file=sys.stderr)


def _fmt(x: float | None) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.1f}"


def _mean_in(episodes: list[tuple[int, float]], lo: float, hi: float) -> float:
    vals = [r for s, r in episodes if lo < s <= hi]
    return _fmean(vals) if vals else math.nan


def _fmean(vals: list[float]) -> float:
    """``statistics.fmean``, also for finite values near the float limit (a broken env's
    returns), whose sum overflows: there it raises OverflowError, not a table."""
    try:
        return statistics.fmean(vals)
    except OverflowError:
        return sum(v / len(vals) for v in vals)


def run(args: argparse.Namespace) -> int:
    from knowfn.errors import KnowfnError

    for option in ("plot", "weights"):  # before any work: the plots are written last
        if getattr(args, option, None):
            _args.check_output_file(getattr(args, option), f"--{option}", note_replaced=True)
            _check_png(getattr(args, option), f"--{option}")
    if args.plot and args.weights and Path(args.plot).resolve() == Path(args.weights).resolve():
        raise KnowfnError(f"--plot and --weights both name {args.plot}: the second plot would "
                          f"overwrite the first; give two files")
    runs = [_load(d) for d in _args.unique_runs(_expand(args.run_dirs), "compare")]
    groups = _group(runs)
    empty = [r["dir"] for r in runs if not r["episodes"]]
    if len(empty) == len(runs):
        raise KnowfnError("none of the runs has finished an episode yet; nothing to compare")

    _check_members(groups)
    rows = []
    for label, members in groups.items():
        steps = min(r["steps"] for r in members)
        early = [_mean_in(r["episodes"], 0, 0.1 * steps) for r in members]
        late = [_mean_in(r["episodes"], 0.9 * steps, steps) for r in members]
        overall = [_mean_in(r["episodes"], 0, steps) for r in members]
        evals = [r["eval"] for r in members if r["eval"] is not None]

        def m(xs: list[float]) -> float:
            xs = [x for x in xs if not math.isnan(x)]
            return _fmean(xs) if xs else math.nan

        rows.append([label, str(len(members)), f"{steps:,}",
                     str(round(_fmean(
                         [sum(1 for s, _ in r["episodes"] if s <= steps) for r in members]))),
                     _fmt(m(early)), _fmt(m(overall)), _fmt(m(late)),
                     _fmt(_fmean(evals)) if evals else "-"])
    header = ["label", "runs", "steps", "episodes", "first 10%", "all", "last 10%", "eval"]
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    print("  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)))
    print("  ".join("-" * w for w in widths))
    for row in rows:
        print(_args.escape_controls("  ".join(c.ljust(w)
                                              for c, w in zip(row, widths, strict=True))))
    print("(mean episode return during training over the run's first 10% / all / last 10% of "
          "steps, averaged over runs; eval = mean of `knowfn eval` of the run as it is now, "
          "at its own eval_epsilon with its masks)")
    if empty:
        print(_args.escape_controls("no episodes yet: " + ", ".join(empty)))
    for r in runs:
        if r["eval_left_out"]:
            print(_args.escape_controls(f"eval of {r['dir']} left out: {r['eval_left_out']} "
                                        f"(knowfn eval {r['dir']} evaluates it again)"))

    if args.plot:
        plot_curves({label: [r["episodes"] for r in members] for label, members in
                     groups.items()}, args.plot, window=args.window, points=args.points,
                    level=args.ci, steps={label: min(r["steps"] for r in members)
                                          for label, members in groups.items()},
                    bounds=_bounds(runs))
        print(_args.escape_controls(f"plot: {args.plot}"))
    if getattr(args, "weights", None):
        _write_weights(groups, args.weights)
    return 0


def _write_weights(groups: dict[str, list[dict[str, Any]]], path: Any) -> None:
    """``--weights``: the plot of the runs that logged guide weights, or a note when none
    did (plain runs, runs trained before knowfn logged weights, tutors without weights)."""
    logged = {label: [r["weights"] for r in members if r["weights"]]
              for label, members in groups.items()}
    logged = {label: logs for label, logs in logged.items() if logs}
    if not logged:
        print("weights: none of the runs logged guide weights (trained without a tutor, "
              "or before knowfn logged them); no weights plot written")
        return
    plot_weights(logged, path)
    without = [r["dir"] for members in groups.values() for r in members if not r["weights"]]
    print(_args.escape_controls(f"weights: {path}" + (
        f" (no weights logged: {', '.join(without)})" if without else "")))
