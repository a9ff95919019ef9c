"""`knowfn compare`: learning curves of several runs side by side, grouped by label.

Runs that share a label (``knowfn train --label``; by default env + rules name) are seeds of
one setting: their curves are averaged, with a confidence band (Student t over seeds; 90% by
default, as in the paper's Figure 3, or ``--ci 95``).
Each run's curve at step s is the mean return of its last ``--window`` episodes ended by s.
Run folders are read through :mod:`knowfn.runs` only (no torch; matplotlib only for --plot).
"""

from __future__ import annotations

import argparse
import math
import statistics
from collections import defaultdict
from typing import Any

from knowfn.commands import _args

HELP = "learning curves of run folders side by side (mean and confidence band over seeds)"

# Two-sided Student t quantiles by degrees of freedom (a table: no scipy dependency).
_T = {
    90: {1: 6.314, 2: 2.920, 3: 2.353, 4: 2.132, 5: 2.015, 6: 1.943, 7: 1.895, 8: 1.860,
         9: 1.833, 10: 1.812, 15: 1.753, 20: 1.725, 30: 1.697},
    95: {1: 12.71, 2: 4.30, 3: 3.18, 4: 2.78, 5: 2.57, 6: 2.45, 7: 2.36, 8: 2.31, 9: 2.26,
         10: 2.23, 15: 2.13, 20: 2.09, 30: 2.04},
}
_Z = {90: 1.645, 95: 1.96}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dirs", nargs="+", metavar="RUN_DIR", type=_args.path,
                        help="run folders")
    parser.add_argument("--plot", metavar="FILE.png", type=_args.path,
                        help="write the curves as a PNG")
    parser.add_argument("--window", type=_args.at_least(1), default=20,
                        help="episodes in each run's rolling mean (20, as in the paper)")
    parser.add_argument("--points", type=_args.at_least(2), default=100,
                        help="points per curve, at least 2 (100)")
    parser.add_argument("--ci", type=int, choices=sorted(_T), default=90,
                        help="confidence level of the band, percent (90, as in the paper)")


def t_quantile(dof: int, level: int = 90) -> float:
    """Two-sided Student t quantile for a ``level`` % interval (conservative between rows)."""
    if dof <= 0:
        return 0.0
    table = _T[level]
    keys = [k for k in sorted(table) if k <= dof]
    return table[keys[-1]] if dof <= 30 else _Z[level]


def curve(episodes: list[tuple[int, float]], grid: list[int], window: int) -> list[float]:
    """Rolling mean of the last ``window`` returns of episodes ended by each grid step."""
    out, i, recent = [], 0, []
    for s in grid:
        while i < len(episodes) and episodes[i][0] <= s:
            recent.append(episodes[i][1])
            i += 1
        tail = recent[-window:]
        out.append(statistics.fmean(tail) if tail else math.nan)
    return out


def band(values: list[list[float]], level: int = 90) -> tuple[list[float], list[float]]:
    """Mean over runs and the half-width of the ``level`` % confidence interval, per point."""
    means, halves = [], []
    for column in zip(*values, strict=True):
        col = [v for v in column if not math.isnan(v)]
        if not col:
            means.append(math.nan)
            halves.append(math.nan)
            continue
        means.append(statistics.fmean(col))
        halves.append(t_quantile(len(col) - 1, level) * statistics.stdev(col) / math.sqrt(len(col))
                      if len(col) > 1 else 0.0)
    return means, halves


def plot_curves(groups: dict[str, list[list[tuple[int, float]]]], path: Any, *,
                window: int = 20, points: int = 100, level: int = 90,
                steps: dict[str, int] | None = None, title: str | None = None) -> None:
    """Learning curves as a PNG: per group the mean over its runs of each run's rolling
    mean of ``window`` episode returns, with a ``level`` % confidence band over runs."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=120)
    means_seen: list[float] = []
    for label, runs in groups.items():
        last = (steps or {}).get(label) or max((e[-1][0] for e in runs if e), default=1)
        n = max(2, points)
        grid = [round(last * (i + 1) / n) for i in range(n)]
        mean, half = band([curve(e, grid, window) for e in runs], level)
        means_seen += mean
        line = ax.plot(grid, mean, label=f"{label} (n={len(runs)})")[0]
        if len(runs) > 1:
            ax.fill_between(grid, [a - b for a, b in zip(mean, half, strict=True)],
                            [a + b for a, b in zip(mean, half, strict=True)],
                            color=line.get_color(), alpha=0.2, linewidth=0)
    if all(m >= 0 for m in means_seen if not math.isnan(m)):
        ax.set_ylim(bottom=0)  # scores are never negative: a band below 0 only hides the curves
    ax.set_xlabel("env steps")
    ax.set_ylabel(f"episode return (rolling mean of {window})")
    ax.set_title(title or f"learning curves (band: {level}% CI over runs)")
    ax.grid(alpha=0.3)
    ax.legend(loc="upper left", fontsize="small")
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
    try:
        data = folder.evaluation()
    except RunError:  # a damaged eval.json only loses the eval column
        data = None
    mean = data.get("mean") if data is not None else None
    evaluation = float(mean) if isinstance(mean, (int, float)) and not isinstance(
        mean, bool) and math.isfinite(mean) else None
    label = info.get("label")
    steps_done = info.get("steps_done")
    return {"dir": str(folder.path),
            "label": _args.escape_controls(str(label) if label else str(folder.path)),
            "episodes": eps, "steps": int(steps_done or (eps[-1][0] if eps else 0)),
            "eval": evaluation}


def _fmt(x: float | None) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.1f}"


def _mean_in(episodes: list[tuple[int, float]], lo: float, hi: float) -> float:
    vals = [r for s, r in episodes if lo < s <= hi]
    return statistics.fmean(vals) if vals else math.nan


def run(args: argparse.Namespace) -> int:
    from knowfn.errors import KnowfnError

    if args.plot:  # before any work: the plot is written last
        _args.check_output_file(args.plot, "--plot")
    runs = [_load(d) for d in args.run_dirs]
    groups: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in runs:
        groups[r["label"]].append(r)
    empty = [r["dir"] for r in runs if not r["episodes"]]
    if len(empty) == len(runs):
        raise KnowfnError("none of the runs has finished an episode yet; nothing to compare")

    rows = []
    for label, members in groups.items():
        steps = min(r["steps"] for r in members)
        early = [_mean_in(r["episodes"], 0, 0.1 * steps) for r in members]
        late = [_mean_in(r["episodes"], 0.9 * steps, steps) for r in members]
        overall = [_mean_in(r["episodes"], 0, steps) for r in members]
        evals = [r["eval"] for r in members if r["eval"] is not None]

        def m(xs: list[float]) -> float:
            xs = [x for x in xs if not math.isnan(x)]
            return statistics.fmean(xs) if xs else math.nan

        rows.append([label, str(len(members)), f"{steps:,}",
                     str(round(statistics.fmean(
                         sum(1 for s, _ in r["episodes"] if s <= steps) for r in members))),
                     _fmt(m(early)), _fmt(m(overall)), _fmt(m(late)),
                     _fmt(statistics.fmean(evals)) if evals else "-"])
    header = ["label", "runs", "steps", "episodes", "first 10%", "all", "last 10%", "eval"]
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    print("  ".join(h.ljust(w) for h, w in zip(header, widths, strict=True)))
    print("  ".join("-" * w for w in widths))
    for row in rows:
        print("  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)))
    print("(mean episode return during training over the run's first 10% / all / last 10% of "
          "steps, averaged over runs; eval = mean of `knowfn eval`)")
    if empty:
        print(_args.escape_controls("no episodes yet: " + ", ".join(empty)))

    if args.plot:
        plot_curves({label: [r["episodes"] for r in members] for label, members in
                     groups.items()}, args.plot, window=args.window, points=args.points,
                    level=args.ci, steps={label: min(r["steps"] for r in members)
                                          for label, members in groups.items()})
        print(f"plot: {args.plot}")
    return 0
