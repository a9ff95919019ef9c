"""A request-level discrete-event simulation of the autoscaled service, on SimPy: the oracle.

The same service as :mod:`envs_autoscale.model`: Poisson arrivals at ``lam`` req/s, ``c``
replicas behind one FIFO queue (the load balancer), exponential service at ``mu`` req/s each.
Every request is simulated; the response times of the requests that *arrive* in the measured
window are returned, with the queue length at the window's end.
"""

from __future__ import annotations

from collections.abc import Generator
from dataclasses import dataclass
from typing import Any

import numpy as np
import simpy


@dataclass(frozen=True)
class Measured:
    latencies: np.ndarray
    queue_at_end: int

    @property
    def mean(self) -> float:
        return float(self.latencies.mean())

    @property
    def p95(self) -> float:
        return float(np.quantile(self.latencies, 0.95))


def simulate(lam: float, c: int, mu: float, *, start: float, stop: float, backlog: int = 0,
             seed: int = 0) -> Measured:
    """Simulate from time 0 with ``backlog`` requests already queued; measure arrivals in
    ``[start, stop)`` and the queue length (waiting, not in service) at ``stop``."""
    rng = np.random.default_rng(seed)
    env = simpy.Environment()
    servers = simpy.Resource(env, capacity=c)
    out: list[float] = []
    queue_at_end: list[int] = []

    def request(arrived: float, record: bool) -> Generator[Any, Any, None]:
        with servers.request() as req:
            yield req
            yield env.timeout(rng.exponential(1.0 / mu))
        if record:
            out.append(env.now - arrived)

    def arrivals() -> Generator[Any, Any, None]:
        for _ in range(backlog):
            env.process(request(0.0, False))
        while True:
            yield env.timeout(rng.exponential(1.0 / lam))
            if env.now >= stop:
                return
            env.process(request(env.now, env.now >= start))

    def snapshot() -> Generator[Any, Any, None]:
        yield env.timeout(stop)
        queue_at_end.append(len(servers.queue))

    env.process(arrivals())
    env.process(snapshot())
    env.run()
    return Measured(np.asarray(out), queue_at_end[0])
