"""The service's per-interval queueing model: M/M/c (Erlang-C) plus a fluid backlog.

A replicated service behind a load balancer is modelled as one M/M/c queue: Poisson arrivals
at ``lam`` requests/s, ``c`` ready replicas each serving ``mu`` requests/s (exponential service
times), one shared FIFO queue (the balancer). Per control interval of ``dt`` seconds:

* **Fluid backlog.** When arrivals exceed capacity (``lam >= c*mu``), or a backlog ``B``
  (requests) is left from earlier intervals, the queue is a fluid: ``B(t) = max(0, B + (lam -
  c*mu) t)``. A request arriving at ``t`` waits ``B(t) / (c*mu)`` for the backlog ahead of it.
* **Erlang-C.** On top of that, while ``lam < c*mu`` the stationary M/M/c wait applies: with
  ``a = lam/mu``, ``C = ErlangC(c, a)`` (probability of waiting) and ``theta = c*mu - lam``,
  ``P(W > t) = C e^(-theta t)`` and the response time ``T = W + S`` has
  ``P(T > t) = (1-C) e^(-mu t) + C (theta e^(-mu t) - mu e^(-theta t)) / (theta - mu)``.
  Its 95th percentile is found by safeguarded Newton steps in a bracket that always holds it.
* **Interval figures.** Mean latency = mean fluid wait + ``E[T]``; p95 latency = p95 of the
  fluid wait (``B(t)`` is monotone in ``t`` over the interval, so its quantile over uniform
  arrival times is ``B`` at 5% or 95% of the interval) + p95 of ``T`` — exact when either part
  is zero and a slight over-estimate when both are present. Utilisation = work served /
  capacity. When ``lam >= c*mu`` the Erlang-C part is the service time alone (the backlog
  carries the waiting).

:func:`step_one` is the scalar model (pure Python floats: the env calls it every step, and
NumPy's per-call overhead would cost more than the arithmetic); :func:`step_batch` computes
the same figures for arrays of states at once, with identical formulas and iteration counts
(the tests check that the two agree to 1e-9).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]

#: Safeguarded Newton steps for the p95 (see :func:`response_p95`).
NEWTON_STEPS = 12
#: The quantile the SLO is stated on.
QUANTILE = 0.95
_TAIL = 1.0 - QUANTILE
_LN_TAIL = math.log(1.0 / _TAIL)          # ln 20: p95 of an exponential is ln 20 / rate
_LN_HALF_TAIL = math.log(2.0 / _TAIL)     # ln 40: the bracket's upper end (see _p95_bracket)


@dataclass(frozen=True)
class Interval:
    """What one control interval did (the scalar model's result)."""

    p95: float
    """95th percentile of the response time of requests arriving in the interval (s)."""
    mean: float
    """Their mean response time (s)."""
    utilisation: float
    """Work served / capacity of the ready replicas, 0..1 (CPU utilisation)."""
    backlog: float
    """Requests still queued at the end of the interval (the fluid backlog)."""


def erlang_c(c: int, a: float) -> float:
    """Probability that an arrival waits in M/M/c with offered load ``a = lam/mu`` (< c).

    Erlang-B by its stable recurrence ``B_k = a B_{k-1} / (k + a B_{k-1})``, then
    ``C = B / (1 - rho (1 - B))``; 1.0 when ``a >= c`` (every arrival waits).
    """
    if a >= c:
        return 1.0
    b = 1.0
    for k in range(1, c + 1):
        b = a * b / (k + a * b)
    rho = a / c
    return b / (1.0 - rho * (1.0 - b))


def _tail(t: float, mu: float, theta: float, cw: float) -> tuple[float, float]:
    """P(T > t) for T = W + S (see the module doc), and T's density at ``t``."""
    es = math.exp(-mu * t)
    if abs(theta - mu) < 1e-9 * mu:
        hypo, dens = (1.0 + mu * t) * es, mu * mu * t * es
    else:
        ew = math.exp(-theta * t)
        hypo = (theta * es - mu * ew) / (theta - mu)
        dens = mu * theta * (es - ew) / (theta - mu)
    return (1.0 - cw) * es + cw * hypo, (1.0 - cw) * mu * es + cw * dens


def response_p95(mu: float, theta: float, cw: float) -> float:
    """The 95th percentile of T = W + S, by safeguarded Newton steps in a bracket.

    Bracket: T > S and T > W give ``P(T > t) >= e^(-mu t)`` and ``>= C e^(-theta t)``, so the
    p95 is at least ``ln 20 / mu`` and ``ln(20 C) / theta``; ``{W+S > a+b} ⊂ {W > a} ∪ {S >
    b}`` with ``a = ln 40 / theta`` and ``b = ln 40 / mu`` gives ``P(T > a + b) <= 5%``.
    Each step narrows the bracket and takes the Newton step where it stays inside it, else
    bisects; :data:`NEWTON_STEPS` steps reach ~1e-12 relative (the tests check the root).
    """
    lo = _LN_TAIL / mu
    if cw <= 0.0:
        return lo
    if cw > _TAIL:
        lo = max(lo, math.log(cw / _TAIL) / theta)
    hi = _LN_HALF_TAIL * (1.0 / mu + 1.0 / theta)
    t = lo  # the tail is convex past the density's mode: Newton from the left doesn't overshoot
    for _ in range(NEWTON_STEPS):
        tail, dens = _tail(t, mu, theta, cw)
        f = tail - _TAIL
        if f > 0.0:
            lo = t
        else:
            hi = t
        nt = t + f / dens if dens > 0.0 else lo
        if abs(nt - t) <= 1e-13 * t:  # converged (the batch form runs every step: same root)
            return nt
        t = nt if lo <= nt <= hi else 0.5 * (lo + hi)
    return t


def step_one(lam: float, ready: int, backlog: float, *, mu: float, dt: float) -> Interval:
    """One interval of ``dt`` s with arrival rate ``lam``, ``ready`` replicas and a backlog."""
    cap = ready * mu
    net = lam - cap
    end = max(0.0, backlog + net * dt)
    # The fluid wait: mean over the interval and the quantile over uniform arrival times.
    if net >= 0.0:
        mean_b = backlog + 0.5 * net * dt
        q_b = backlog + QUANTILE * net * dt
    elif backlog > 0.0:
        t0 = min(dt, backlog / -net)              # the backlog drains at t0
        mean_b = (backlog * t0 - 0.5 * -net * t0 * t0) / dt
        q_b = max(0.0, backlog + _TAIL * net * dt)
    else:
        mean_b = q_b = 0.0
    if net < 0.0:
        theta = -net
        cw = erlang_c(ready, lam / mu)
        mean_t = cw / theta + 1.0 / mu
        p95_t = response_p95(mu, theta, cw)
    else:
        mean_t, p95_t = 1.0 / mu, _LN_TAIL / mu
    served = lam * dt + backlog - end
    util = min(1.0, served / (cap * dt)) if cap > 0 else 1.0
    return Interval(p95=q_b / cap + p95_t, mean=mean_b / cap + mean_t, utilisation=util,
                    backlog=end)


def erlang_c_batch(c: npt.ArrayLike, a: npt.ArrayLike) -> Array:
    """:func:`erlang_c` for arrays (broadcast together)."""
    c_arr, a_arr = np.broadcast_arrays(np.asarray(c, np.int64), np.asarray(a, np.float64))
    b = np.ones(c_arr.shape)
    for k in range(1, int(c_arr.max(initial=0)) + 1):
        nb = a_arr * b / (k + a_arr * b)
        b = np.where(k <= c_arr, nb, b)
    rho = a_arr / np.maximum(c_arr, 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        cw = b / (1.0 - rho * (1.0 - b))
    return np.where(a_arr >= c_arr, 1.0, cw)


def _tail_batch(t: Array, mu: Array, theta: Array, cw: Array) -> tuple[Array, Array]:
    es = np.exp(-mu * t)
    ew = np.exp(-theta * t)
    close = np.abs(theta - mu) < 1e-9 * mu
    gap = np.where(close, 1.0, theta - mu)
    hypo = np.where(close, (1.0 + mu * t) * es, (theta * es - mu * ew) / gap)
    dens = np.where(close, mu * mu * t * es, mu * theta * (es - ew) / gap)
    return (1.0 - cw) * es + cw * hypo, (1.0 - cw) * mu * es + cw * dens


def step_batch(lam: npt.ArrayLike, ready: npt.ArrayLike, backlog: npt.ArrayLike, *,
               mu: float, dt: float) -> dict[str, Array]:
    """:func:`step_one` for arrays of states: keys ``p95, mean, utilisation, backlog``."""
    lam_a, ready_a, b0 = np.broadcast_arrays(np.asarray(lam, np.float64),
                                             np.asarray(ready, np.int64),
                                             np.asarray(backlog, np.float64))
    cap = ready_a * mu
    net = lam_a - cap
    end = np.maximum(0.0, b0 + net * dt)
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = np.minimum(dt, b0 / np.where(net < 0, -net, 1.0))
    drain_mean = (b0 * t0 - 0.5 * -net * t0 * t0) / dt
    mean_b = np.where(net >= 0, b0 + 0.5 * net * dt, np.where(b0 > 0, drain_mean, 0.0))
    q_b = np.where(net >= 0, b0 + QUANTILE * net * dt,
                   np.where(b0 > 0, np.maximum(0.0, b0 + _TAIL * net * dt), 0.0))
    stable = net < 0
    theta = np.where(stable, -net, 1.0)
    cw = np.where(stable, erlang_c_batch(ready_a, lam_a / mu), 0.0)
    mu_a = np.full(lam_a.shape, mu)
    lo = np.full(lam_a.shape, _LN_TAIL / mu)
    with np.errstate(divide="ignore"):
        lo = np.where(cw > _TAIL, np.maximum(lo, np.log(np.maximum(cw, _TAIL) / _TAIL) / theta),
                      lo)
    hi = _LN_HALF_TAIL * (1.0 / mu + 1.0 / theta)
    t = lo  # the tail is convex past the density's mode: Newton from the left doesn't overshoot
    for _ in range(NEWTON_STEPS):
        tail, dens = _tail_batch(t, mu_a, theta, cw)
        f = tail - _TAIL
        lo, hi = np.where(f > 0, t, lo), np.where(f > 0, hi, t)
        with np.errstate(divide="ignore", invalid="ignore"):
            nt = np.where(dens > 0, t + f / np.where(dens > 0, dens, 1.0), lo)
        t = np.where((lo <= nt) & (nt <= hi), nt, 0.5 * (lo + hi))
    p95_t = np.where(cw > 0, t, _LN_TAIL / mu)
    mean_t = np.where(stable, cw / theta + 1.0 / mu, 1.0 / mu)
    served = lam_a * dt + b0 - end
    with np.errstate(divide="ignore", invalid="ignore"):
        util = np.where(cap > 0, np.minimum(1.0, served / (cap * dt)), 1.0)
        p95 = q_b / cap + p95_t
        mean = mean_b / cap + mean_t
    return {"p95": p95, "mean": mean, "utilisation": util, "backlog": end}
