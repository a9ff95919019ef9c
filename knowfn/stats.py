"""Student t quantiles and intervals without scipy: the one implementation behind every
interval knowfn prints (the ablation's effects, the report's batch means, ``knowfn eval``,
``knowfn compare``'s bands and the sweep tables).

``t_quantile`` inverts Student's t CDF (the regularised incomplete beta function, evaluated
by its continued fraction, then bisection), so any degrees of freedom and level are exact to
float precision, unlike a table with gaps.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from functools import lru_cache
from typing import NamedTuple

#: The confidence level of every interval here (the project's default band).
LEVEL = 0.90


def _beta_cf(a: float, b: float, x: float) -> float:
    """The continued fraction of the incomplete beta function (modified Lentz)."""
    tiny, qab, qap, qam = 1e-300, a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 300):
        for aa in (m * (b - m) * x / ((qam + 2 * m) * (a + 2 * m)),
                   -(a + m) * (qab + m) * x / ((a + 2 * m) * (qap + 2 * m))):
            d = 1.0 + aa * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + aa / c
            c = c if abs(c) > tiny else tiny
            h *= d * c
        if abs(d * c - 1.0) < 1e-15:
            break
    return h


def _t_tail(t: float, dof: int) -> float:
    """P(T > t) for Student's t with ``dof`` degrees of freedom, t >= 0."""
    x = dof / (dof + t * t)
    a, b = dof / 2.0, 0.5
    front = math.exp(math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b)
                     + a * math.log(x) + b * math.log1p(-x)) if 0 < x < 1 else 0.0
    if x >= 1:
        return 0.5
    if x < (a + 1) / (a + b + 2):
        return 0.5 * front * _beta_cf(a, b, x) / a
    return 0.5 * (1.0 - front * _beta_cf(b, a, 1.0 - x) / b)


@lru_cache(maxsize=256)
def t_quantile(dof: int, level: float = LEVEL) -> float:
    """The two-sided Student t quantile: P(|T| <= t) = ``level`` (no scipy needed)."""
    if dof < 1 or not 0 < level < 1:
        raise ValueError(f"t_quantile needs dof >= 1 and 0 < level < 1, got {dof}, {level}")
    target, lo, hi = (1.0 - level) / 2.0, 0.0, 1.0
    while _t_tail(hi, dof) > target:
        hi *= 2.0
    for _ in range(80):
        mid = (lo + hi) / 2.0
        lo, hi = (mid, hi) if _t_tail(mid, dof) > target else (lo, mid)
    return hi


class Interval(NamedTuple):
    """A mean and its two-sided :data:`LEVEL` confidence interval."""

    mean: float
    lo: float
    hi: float


def t_interval(values: Sequence[float], level: float = LEVEL) -> Interval:
    """``mean ± t · sd / sqrt(n)`` over ``values`` (at least two, treated as independent)."""
    if len(values) < 2:
        raise ValueError(f"an interval needs at least 2 values, got {len(values)}")
    mean = statistics.fmean(values)
    half = t_quantile(len(values) - 1, level) * statistics.stdev(values) / math.sqrt(
        len(values))
    return Interval(mean, mean - half, mean + half)

