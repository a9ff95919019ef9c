"""The policies operators actually run, and one table to compare any policy on scenarios.

A *policy* is a callable ``policy(obs, info) -> action index``; one with a ``reset()`` method
is reset at each episode start (HPA keeps its recommendation history). Baselines read the raw
values in ``info`` (see :class:`envs_autoscale.env.AutoscaleEnv`).

**Kubernetes HPA** (:class:`HPA`), as the Kubernetes documentation's algorithm details and
``replica_calculator.go`` state it:

* ``ratio = utilisation / target`` over the ready pods that served the interval (``info``'s
  ``served``; a pod whose start-up ended with the interval has no reading yet and counts as
  not ready, as Kubernetes sets aside pods without metrics); within the tolerance
  (``|ratio − 1| <= 0.1``) nothing changes;
* ``desired = ceil(ready × ratio)``; when pods are still starting (not ready) and the ratio
  says scale up, the average is recomputed with the starting pods counted at 0% utilisation,
  ``desired = ceil((ready + starting) × new_ratio)``, and if the new ratio is within the
  tolerance or reverses the direction, nothing changes (a scale-down ignores starting pods);
* scale-down stabilisation: the applied recommendation is the **maximum** of the
  recommendations of the last ``window`` intervals (Kubernetes' 300 s: 10 intervals of the
  default 30 s; :func:`window_for` sizes it for another ``dt``, as the scorecard and
  :func:`calibrate_hpa` do); scale-up is immediate (Kubernetes' default scale-up
  stabilisation is 0 s);
* the target defaults to Kubernetes' own, 80% CPU (``DefaultCPUUtilization = 80`` in
  ``pkg/apis/autoscaling``), which an HPA without metrics gets;
* clamped to ``[min_replicas, max_replicas]``.

The env's actions move at most 2 replicas per 30 s interval, so ``desired − current`` is
**clipped to ±2**: HPA's own default rate limits (up by max(100%, 4 pods) per 15 s) are looser,
so this is the one departure, and it is the env's, not the algorithm's.

Utilisation is what the pods used of their CPU *request*, and in this env a pod's limit is its
request (Kubernetes' Guaranteed QoS), so it is **at most 1**: an overloaded service reads 100%,
and ``utilisation/target`` is at most ``1/target`` — a Kubernetes HPA over such pods sees the
same. Pods allowed to burst above their request would read more than 100% when overloaded,
and an HPA over them scales up harder (at target 0.8 on ``eval-bursty``: 19% of intervals
violating instead of 29%, a review's measurement of 2026-12-25); the calibrated target 0.40 is
never near the cap. A target of ``1/(1 + tolerance)`` or more could never scale up, and is
refused.
"""

from __future__ import annotations

import math
import numbers
from collections import deque
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from envs_autoscale.checks import count, non_empty, real
from envs_autoscale.env import DELTAS
from envs_autoscale.traces import DT

Policy = Callable[[Any, Mapping[str, Any]], int]
HOLD = DELTAS.index(0)


def action_for(delta: int) -> int:
    """The action index of a replica change, clipped to the env's ±2."""
    return DELTAS.index(max(-2, min(2, int(delta))))


def hpa_desired(ready: int, starting: int, utilisation: float, target: float,
                tolerance: float = 0.1) -> int:
    """HPA's replica recommendation from one metric reading (see the module doc).

    ``ready`` pods report ``utilisation`` (0..1, of their CPU request); ``starting`` pods are
    not ready. Returns the desired total (ready + starting) before stabilisation and bounds.
    """
    current = ready + starting
    if ready == 0:
        return current
    ratio = utilisation / target
    if abs(ratio - 1.0) <= tolerance:
        return current
    if starting == 0 or ratio < 1.0:
        desired = math.ceil(ready * ratio - 1e-12)
        # replica_calculator: a scale-down never recommends more than current, and vice versa
        return current if (ratio < 1.0 and desired > current) else desired
    new_ratio = utilisation * ready / (ready + starting) / target
    if abs(new_ratio - 1.0) <= tolerance or new_ratio < 1.0:
        return current
    desired = math.ceil((ready + starting) * new_ratio - 1e-12)
    return max(desired, current)


@dataclass
class HPA:
    """The Kubernetes Horizontal Pod Autoscaler on CPU utilisation (see the module doc).

    ``window`` counts intervals (10: 300 s of the env's default 30 s): under another ``dt``
    give ``window=window_for(dt)``, as the scorecard and :func:`calibrate_hpa` do."""

    target: float = 0.8
    tolerance: float = 0.1
    window: int = 10
    name: str = "hpa"
    _history: deque[int] = field(default_factory=deque, init=False, repr=False)

    def __post_init__(self) -> None:
        # ratio = utilisation / target: a target of 0 divides by zero, NaN never scales, and
        # a negative or above-1 one (utilisation is a fraction of the CPU request, at most 1
        # here) always scales down to the minimum; calibrate_hpa's grid is 0.30..0.90.
        if isinstance(self.target, bool) or not isinstance(self.target, numbers.Real) \
                or not 0 < self.target <= 1:
            raise ValueError(f"HPA: target is the CPU utilisation to hold, a fraction in "
                             f"(0, 1] (0.6 for 60%), got {self.target!r}")
        self.tolerance = real("HPA: tolerance", self.tolerance,
                              what="how far utilisation/target may stray from 1 unscaled")
        if self.target * (1.0 + self.tolerance) >= 1.0:  # (utilisation is at most 1 here)
            raise ValueError(
                f"HPA: target {self.target!r} can never scale up: the env's utilisation is "
                f"at most 1 (a pod's CPU limit is its request), so utilisation/target is at "
                f"most {1 / self.target:.3f}, inside the tolerance of {self.tolerance!r}; use a "
                f"target below 1/(1 + tolerance) = {1 / (1 + self.tolerance):.3f}")
        self.window = count("HPA: window", self.window, low=0,
                            what="scale-down stabilisation, intervals")

    def reset(self) -> None:
        self._history.clear()

    def recommend(self, info: Mapping[str, Any]) -> int:
        """The stabilised, bounded desired total for this state (records the recommendation)."""
        ready, starting = int(info["replicas"]), int(info["starting"])
        # The pods whose start-up ended with the interval report no utilisation for it: they
        # count as not yet ready, as Kubernetes sets aside pods without a metric reading.
        served = min(ready, int(info.get("served", ready)))
        raw = hpa_desired(served, starting + ready - served, float(info["utilisation"]),
                          self.target, self.tolerance)
        self._history.append(raw)
        while len(self._history) > max(1, self.window):
            self._history.popleft()
        current = ready + starting
        stable = raw if raw >= current else min(current, max(self._history))
        return min(int(info["max_replicas"]), max(int(info["min_replicas"]), stable))

    def __call__(self, obs: Any, info: Mapping[str, Any]) -> int:
        return action_for(self.recommend(info) - int(info["total"]))


@dataclass
class Static:
    """A fixed, over-provisioned replica count: scale to ``replicas`` and stay there."""

    replicas: int
    name: str = "static"

    def __call__(self, obs: Any, info: Mapping[str, Any]) -> int:
        return action_for(self.replicas - int(info["total"]))


def static_for(peak_rate: float, mu: float = 10.0, utilisation: float = 0.7) -> Static:
    """The static count that serves ``peak_rate`` req/s at ``utilisation`` (operators size
    for the peak with head-room)."""
    return Static(max(1, math.ceil(peak_rate / (mu * utilisation))), name="static")


@dataclass
class StepScaling:
    """AWS-style step scaling on utilisation; a scale-down waits ``cooldown`` intervals
    after any scaling action (a scale-up never waits).

    ``up`` and ``down`` are ``(threshold, delta)`` steps: the first whose threshold the
    utilisation is at or above (``up``, highest first) or at or below (``down``) applies.
    """

    up: Sequence[tuple[float, int]] = ((0.85, 2), (0.7, 1))
    down: Sequence[tuple[float, int]] = ((0.25, -2), (0.4, -1))
    cooldown: int = 4
    name: str = "step"
    _wait: int = field(default=0, init=False, repr=False)

    def reset(self) -> None:
        self._wait = 0

    def __call__(self, obs: Any, info: Mapping[str, Any]) -> int:
        util = float(info["utilisation"])
        delta = next((d for t, d in self.up if util >= t), 0)
        if delta == 0 and self._wait <= 0:
            delta = next((d for t, d in self.down if util <= t), 0)
        self._wait = self.cooldown if delta else self._wait - 1
        return action_for(delta)


def tutor_policy(tutor: Any, fallback: int = HOLD) -> Policy:
    """The tutor alone as a policy: its advice, else ``fallback`` if allowed, else the first
    allowed action (as ``knowfn play`` does)."""

    def act(obs: Any, info: Mapping[str, Any]) -> int:
        advice = tutor.advise(obs, info)
        if advice.action is not None:
            return int(advice.action)
        allowed = np.flatnonzero(advice.mask)
        return fallback if advice.mask[fallback] else int(allowed[0])

    return act


@dataclass(frozen=True)
class Row:
    """One scenario's figures, averaged over its seeds (per episode)."""

    scenario: str
    cost: float
    """Replica cost per episode (replica-intervals × replica_cost)."""
    slo_violation_pct: float
    """Percent of intervals whose p95 latency exceeded the SLO."""
    scaling_actions: float
    """Actions that changed the replica count, per episode."""
    constrain_violations: float
    """Unsafe scale-downs (below what the load needs) + steps past min/max, per episode."""
    reward: float


@dataclass(frozen=True)
class Table:
    """:func:`evaluate_policy`'s result: one :class:`Row` per scenario."""

    policy: str
    rows: tuple[Row, ...]

    def row(self, scenario: str) -> Row:
        return next(r for r in self.rows if r.scenario == scenario)

    def to_records(self) -> list[dict[str, Any]]:
        return [{"policy": self.policy, **r.__dict__} for r in self.rows]

    def to_markdown(self) -> str:
        head = ("| policy | scenario | cost | SLO violations % | scaling actions | "
                "constrain violations |\n|---|---|---:|---:|---:|---:|")
        lines = [f"| {self.policy} | {r.scenario} | {r.cost:.0f} | {r.slo_violation_pct:.2f} "
                 f"| {r.scaling_actions:.1f} | {r.constrain_violations:.1f} |" for r in self.rows]
        return "\n".join([head, *lines])

    __str__ = to_markdown


def run_episode(env: Any, policy: Policy, seed: int) -> dict[str, float]:
    """One episode of ``policy`` on ``env`` from ``reset(seed=seed)``: its totals."""
    reset = getattr(policy, "reset", None)
    if callable(reset):
        reset()
    obs, info = env.reset(seed=seed)
    cost = steps = viol = scaled = bad = reward = 0.0
    done = False
    while not done:
        obs, r, term, trunc, info = env.step(policy(obs, info))
        done = bool(term or trunc)
        steps += 1
        cost += info["cost"]
        viol += info["violation"]
        scaled += info["delta"] != 0
        bad += bool(info["unsafe"] or info["out_of_bounds"])  # (one forbidden action, once)
        reward += r
    return {"cost": cost, "violation_pct": 100.0 * viol / steps, "scaled": scaled,
            "bad": bad, "reward": reward}


def evaluate_policy(policy: Policy, scenarios: Iterable[str], seeds: Iterable[int],
                    *, name: str | None = None, **env_options: Any) -> Table:
    """``policy`` on each scenario × seed (one episode each): a :class:`Table`."""
    from envs_autoscale import make_env

    scenarios, seeds = list(scenarios), list(seeds)
    non_empty("evaluate_policy", "scenarios", scenarios, "['eval-steady']")
    non_empty("evaluate_policy", "seeds", seeds, "range(3)")
    rows = []
    for sc in scenarios:
        env = make_env(sc, **env_options)
        runs = [run_episode(env, policy, s) for s in seeds]
        mean = {k: float(np.mean([r[k] for r in runs])) for k in runs[0]}
        rows.append(Row(sc, mean["cost"], mean["violation_pct"], mean["scaled"], mean["bad"],
                        mean["reward"]))
    label = name or str(getattr(policy, "name", getattr(policy, "__name__", "policy")))
    return Table(label, tuple(rows))


STABILISATION_S = 300.0
"""Kubernetes' default scale-down stabilisation window, seconds."""


def window_for(dt: float) -> int:
    """HPA's scale-down stabilisation window in intervals of ``dt`` seconds: 300 s (10
    intervals of the env's default 30 s; 5 of 60 s)."""
    return max(1, math.floor(STABILISATION_S / float(dt) + 0.5))  # (halves up: 120 s → 3)


def calibrate_hpa(scenarios: Iterable[str], seeds: Iterable[int], *,
                  targets: Iterable[float] = tuple(np.round(np.arange(0.30, 0.91, 0.05), 2)),
                  max_violation_pct: float = 1.0, **env_options: Any) -> tuple[HPA, list[Table]]:
    """HPA with its target tuned on (training) scenarios by grid search.

    Objective: the lowest mean replica cost over the scenarios among the targets whose mean
    SLO-violation percentage is at most ``max_violation_pct``; if no target meets the bound,
    the one with the fewest violations. Returns the HPA and every target's table.
    """
    scenarios, seeds, targets = list(scenarios), list(seeds), list(targets)
    non_empty("calibrate_hpa", "scenarios", scenarios, "TRAIN")
    non_empty("calibrate_hpa", "seeds", seeds, "range(2)")
    non_empty("calibrate_hpa", "targets", targets, "(0.4, 0.5, 0.6)")
    tables, best, best_key = [], None, None
    window = window_for(env_options.get("dt", DT))
    for t in targets:
        table = evaluate_policy(HPA(target=float(t), window=window), scenarios, seeds,
                                name=f"hpa@{t:.2f}", **env_options)
        tables.append(table)
        cost = float(np.mean([r.cost for r in table.rows]))
        viol = float(np.mean([r.slo_violation_pct for r in table.rows]))
        key = (0, cost) if viol <= max_violation_pct else (1, viol)
        if best_key is None or key < best_key:
            best, best_key = float(t), key
    assert best is not None  # (targets is not empty)
    return HPA(target=best, window=window, name=f"hpa-calibrated@{best:.2f}"), tables
