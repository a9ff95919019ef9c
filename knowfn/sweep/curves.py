"""Learning curves over seeds: rolling means, Student-t confidence bands, the PNG.

Moved here from ``knowfn compare`` so that sweeps (knowfn's core) and the command line share
one implementation; matplotlib is imported only when a PNG is drawn.
"""

from __future__ import annotations

import math
import statistics
from typing import Any

from knowfn import stats

CI_LEVELS: tuple[int, ...] = (90, 95)
"""Confidence levels (percent) the bands offer (``--ci``)."""


#: The possible episode returns of envs whose range is known (bands are clipped to it):
#: Breakout's maximum game score is 864 (two walls of 432), CartPole-v1 ends at 500 steps,
#: MountainCar-v0 at 200 (-1 a step), Acrobot-v1 at 500.
RETURN_RANGE: dict[str, tuple[float, float]] = {
    "breakout": (0.0, 864.0), "ALE/Breakout-v5": (0.0, 864.0), "CartPole-v1": (0.0, 500.0),
    "CartPole-v0": (0.0, 200.0), "MountainCar-v0": (-200.0, 0.0), "Acrobot-v1": (-500.0, 0.0),
}


def t_quantile(dof: int, level: int = 90) -> float:
    """Two-sided Student t quantile for a ``level`` % interval (0 for no degrees of freedom):
    :func:`knowfn.stats.t_quantile`, with the level in percent as ``--ci`` gives it."""
    return stats.t_quantile(dof, level / 100) if dof > 0 else 0.0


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
                steps: dict[str, int] | None = None, title: str | None = None,
                bounds: tuple[float, float] | None = None) -> None:
    """See :func:`_plot_curves` (rule names and run labels are text, not TeX: "cost $x" must
    not fail as a formula, and the caller's matplotlib settings stay as they were)."""
    import matplotlib

    with matplotlib.rc_context({"text.parse_math": False}):
        _plot_curves(groups, path, window=window, points=points, level=level, steps=steps,
                     title=title, bounds=bounds)


def _plot_curves(groups: dict[str, list[list[tuple[int, float]]]], path: Any, *,
                window: int = 20, points: int = 100, level: int = 90,
                steps: dict[str, int] | None = None, title: str | None = None,
                bounds: tuple[float, float] | None = None) -> None:
    """Learning curves as a PNG: per group the mean over its runs of each run's rolling
    mean of ``window`` episode returns, with a ``level`` % confidence band over runs.
    ``bounds`` (the env's possible returns, where known) clips the bands: an interval that
    reaches past what the env can return says nothing more than the bound itself. The y axis
    fits the mean curves (up to 1.5× the highest): a band past that, as two seeds' 90%
    interval often is, runs off the top rather than flattening every curve to the floor."""
    lo_b, hi_b = bounds if bounds is not None else (-math.inf, math.inf)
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
            ax.fill_between(grid, [max(lo_b, a - b) for a, b in zip(mean, half, strict=True)],
                            [min(hi_b, a + b) for a, b in zip(mean, half, strict=True)],
                            color=line.get_color(), alpha=0.2, linewidth=0)
    finite = [m for m in means_seen if not math.isnan(m)]
    if finite and all(m >= 0 for m in finite):
        ax.set_ylim(bottom=0)  # scores are never negative: a band below 0 only hides the curves
    if finite and max(finite) > 0 and ax.get_ylim()[1] > 1.5 * max(finite):
        ax.set_ylim(top=1.5 * max(finite))
    ax.set_xlabel("env steps")
    ax.set_ylabel(f"episode return (rolling mean of {window})")
    ax.set_title(title or f"learning curves (band: {level}% CI over runs)")
    ax.grid(alpha=0.3)
    if ax.get_lines():
        ax.legend(loc="upper left", fontsize="small")
    else:  # only run records (they keep the numbers, not the curve): say so, don't warn
        ax.text(0.5, 0.5, "no episode curves in these runs", ha="center", va="center",
                transform=ax.transAxes)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def mean_ci(xs: list[float], level: int = 90) -> tuple[float, float]:
    """Mean over seeds and the half-width of its ``level`` % Student-t interval (NaNs left
    out; NaN, NaN when nothing is left; a NaN half-width for one value: one seed gives no
    interval, and "± 0" would claim certainty)."""
    xs = [x for x in xs if not math.isnan(x)]
    if not xs:
        return math.nan, math.nan
    half = (t_quantile(len(xs) - 1, level) * statistics.stdev(xs) / math.sqrt(len(xs))
            if len(xs) > 1 else math.nan)
    return statistics.fmean(xs), half
