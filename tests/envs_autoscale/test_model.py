"""The fast queueing model: known Erlang-C values, batch == scalar, and the SimPy oracle.

Tolerances against the request-level simulation (``oracle.py``, fixed seeds, a few thousand
requests per case so the whole file takes seconds): stationary M/M/c mean and p95 latency
within 15% (3,000 requests at ρ = 0.3, 8,000 at ρ = 0.8, where the queue mixes slowly: at
3,000 the simulation's own sampling error of the p95 reaches 15%); one interval with a
backlog (growing or draining) within 25% for latency and queue length (the fluid model
ignores the random walk of the queue, which matters most near ρ = 1). SLO flags must agree
wherever the simulated p95 is more than 15% away from the SLO.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from envs_autoscale.model import (
    _tail,
    erlang_c,
    erlang_c_batch,
    response_p95,
    step_batch,
    step_one,
)
from tests.envs_autoscale.oracle import simulate

MU, DT, SLO = 10.0, 30.0, 0.5


def test_erlang_c_known_values() -> None:
    assert erlang_c(1, 0.7) == pytest.approx(0.7)          # M/M/1: P(wait) = rho
    assert erlang_c(2, 1.0) == pytest.approx(1 / 3)        # B(2,1) = 0.2, C = 0.2 / 0.6
    assert erlang_c(3, 3.0) == 1.0 and erlang_c(3, 4.5) == 1.0
    assert erlang_c(10, 0.0) == 0.0


def test_p95_of_mm1_response_time_is_exponential() -> None:
    """M/M/1 response time is Exp(mu - lam): p95 = ln 20 / (mu - lam)."""
    lam = 6.0
    got = response_p95(MU, MU - lam, erlang_c(1, lam / MU))
    assert got == pytest.approx(math.log(20) / (MU - lam), rel=1e-9)


@pytest.mark.parametrize("c", [1, 2, 5, 20, 60])
def test_p95_is_the_root_of_the_tail(c: int) -> None:
    for rho in (0.01, 0.1, 0.5, 0.9, 0.99, 0.999):
        lam = rho * c * MU
        theta, cw = c * MU - lam, erlang_c(c, lam / MU)
        t = response_p95(MU, theta, cw)
        assert _tail(t, MU, theta, cw)[0] == pytest.approx(0.05, rel=1e-9), (c, rho)


def _grid() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    ready = rng.integers(1, 40, 500)
    lam = ready * MU * rng.uniform(0.0, 1.6, 500)
    backlog = np.where(rng.random(500) < 0.3, rng.uniform(0, 2000, 500), 0.0)
    lam[:3], ready[:3], backlog[:3] = (0.0, 10.0, 20.0), (1, 1, 2), (0.0, 0.0, 50.0)  # edges
    return lam, ready, backlog


def test_batch_equals_scalar() -> None:
    lam, ready, backlog = _grid()
    batch = step_batch(lam, ready, backlog, mu=MU, dt=DT)
    for i in range(len(lam)):
        one = step_one(float(lam[i]), int(ready[i]), float(backlog[i]), mu=MU, dt=DT)
        for key in ("p95", "mean", "utilisation", "backlog"):
            assert batch[key][i] == pytest.approx(getattr(one, key), rel=1e-9, abs=1e-12), (
                key, lam[i], ready[i], backlog[i])
    assert np.allclose(erlang_c_batch(ready, lam / MU),
                       [erlang_c(int(c), a) for c, a in zip(ready, lam / MU, strict=True)])


STATIONARY = [(c, rho) for c in (1, 3, 8) for rho in (0.3, 0.8)]


@pytest.mark.parametrize(("c", "rho"), STATIONARY)
def test_stationary_latency_matches_simpy(c: int, rho: float) -> None:
    lam = rho * c * MU
    horizon = (3000 if rho < 0.5 else 8000) / lam   # heavy load: slower mixing, more samples
    sim = simulate(lam, c, MU, start=0.05 * horizon, stop=horizon, seed=c * 10 + int(rho * 10))
    model = step_one(lam, c, 0.0, mu=MU, dt=DT)
    assert model.mean == pytest.approx(sim.mean, rel=0.15)
    assert model.p95 == pytest.approx(sim.p95, rel=0.15)
    assert model.backlog == 0.0 and model.utilisation == pytest.approx(rho)
    if abs(sim.p95 / SLO - 1) > 0.15:
        assert (model.p95 > SLO) == (sim.p95 > SLO)


@pytest.mark.parametrize(("c", "overload", "backlog"),
                         [(2, 1.5, 0), (4, 2.0, 0), (4, 1.3, 200), (4, 0.6, 600)])
def test_interval_with_backlog_matches_simpy(c: int, overload: float, backlog: int) -> None:
    """One 30 s interval from a given queue: growing (overload) or draining (0.6)."""
    lam = overload * c * MU
    sim = simulate(lam, c, MU, start=0.0, stop=DT, backlog=backlog, seed=c)
    model = step_one(lam, c, float(backlog), mu=MU, dt=DT)
    assert model.mean == pytest.approx(sim.mean, rel=0.25)
    assert model.p95 == pytest.approx(sim.p95, rel=0.25)
    assert model.backlog == pytest.approx(sim.queue_at_end, rel=0.25, abs=15)
    assert model.p95 > SLO and sim.p95 > SLO
    assert model.utilisation == pytest.approx(1.0)
