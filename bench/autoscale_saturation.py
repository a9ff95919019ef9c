"""The queueing model against the SimPy oracle near capacity (docs/autoscale.md, "Where it is
wrong"): the p95 latency of one 30 s interval at loads ρ = 0.90–1.20, for c = 4 and 10.

    PYTHONPATH=. OMP_NUM_THREADS=1 .venv/bin/python bench/autoscale_saturation.py

Per (c, ρ): the model's p95 for an interval from an empty queue (``step_one``), SimPy's from
an empty queue (the median over 20 seeds, and its range), and SimPy's in the tenth interval
at the same load (the median over 8 seeds). About 3 minutes of CPU; the oracle is the test
suite's (``tests/envs_autoscale/oracle.py``, SimPy from the ``test`` extra).
"""

from __future__ import annotations

import numpy as np
from machine import cpu_name

from envs_autoscale.model import step_one
from tests.envs_autoscale.oracle import simulate

MU, DT = 10.0, 30.0
LOADS = (0.9, 0.95, 0.97, 0.99, 1.0, 1.01, 1.03, 1.05, 1.1, 1.2)


def main() -> None:
    print(f"CPU: {cpu_name()}; mu = {MU}, dt = {DT} s; p95 latency in seconds")
    for c in (4, 10):
        for rho in LOADS:
            lam = rho * c * MU
            empty = [simulate(lam, c, MU, start=0.0, stop=DT, seed=s).p95 for s in range(20)]
            tenth = [simulate(lam, c, MU, start=9 * DT, stop=10 * DT, seed=100 + s).p95
                     for s in range(8)]
            model = step_one(lam, c, 0.0, mu=MU, dt=DT).p95
            print(f"c={c:2d} rho={rho:.2f}  model {model:6.2f}  SimPy from empty "
                  f"{np.median(empty):6.2f} [{min(empty):.2f}-{max(empty):.2f}]  "
                  f"SimPy tenth interval {np.median(tenth):6.2f}")


if __name__ == "__main__":
    main()
