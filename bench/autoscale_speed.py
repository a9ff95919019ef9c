"""Steps per second of the autoscaling env in one process (the issue asks for >= 20,000).

    OMP_NUM_THREADS=1 .venv/bin/python bench/autoscale_speed.py [--steps N] [--scenario NAME]

Plays ``N`` steps of a fixed pseudo-random action sequence (resetting at episode ends), three
times, and prints the best run's rate (per wall second and per CPU second of the process: on
a busy machine the second is the one to compare) with the CPU model; also times the vectorised model
(:func:`envs_autoscale.model.step_batch`) on a batch of states.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from machine import cpu_name

from envs_autoscale import make_env
from envs_autoscale.model import step_batch


def env_rate(scenario: str, steps: int) -> tuple[float, float]:
    """Steps per wall second and per CPU second of this process (the second is what a
    machine shared with other work still shows)."""
    env = make_env(scenario, seed=0)
    actions = np.random.default_rng(0).integers(0, 5, steps).tolist()
    env.reset(seed=0)
    wall, cpu = time.perf_counter(), time.process_time()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - wall), steps / (time.process_time() - cpu)


def batch_rate(n: int) -> float:
    rng = np.random.default_rng(0)
    ready = rng.integers(1, 40, n)
    lam = ready * 10.0 * rng.uniform(0.1, 1.3, n)
    start = time.perf_counter()
    step_batch(lam, ready, np.zeros(n), mu=10.0, dt=30.0)
    return n / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=50_000)
    parser.add_argument("--scenario", default="train-diurnal")
    args = parser.parse_args()
    runs = [env_rate(args.scenario, args.steps) for _ in range(3)]
    wall, cpu = max(r[0] for r in runs), max(r[1] for r in runs)
    print(f"env: {wall:,.0f} steps/s wall, {cpu:,.0f} steps per CPU second "
          f"({args.scenario}, {args.steps:,} steps, best of 3)")
    print(f"step_batch: {batch_rate(100_000):,.0f} states/s (one call, 100,000 states)")
    print(f"CPU: {cpu_name()}")


if __name__ == "__main__":
    main()
