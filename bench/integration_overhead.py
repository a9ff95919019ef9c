"""Per-step cost of knowfn's Gymnasium wrappers: CartPole-v1 bare vs TutorAdvice / ConstrainMask.

Each variant steps CartPole with a fixed action sequence (episodes reset as they end) for
``--steps`` steps; ConstrainMask also calls ``action_masks()`` before each step, as
MaskablePPO does. The variants are interleaved (bare, advice, mask, bare, ...) so machine
noise hits all alike, and the median of ``--repeats`` runs is reported, with the overhead per
step (variant minus bare, in µs). Rules: rules/cartpole.yaml (2 guides, 1 constrain, 2
inline features).

    python bench/integration_overhead.py [--steps 20000] [--repeats 5] [--dry-run]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from machine import cpu_name

import knowfn
from knowfn.integrations import ConstrainMask, TutorAdvice

ROOT = Path(__file__).resolve().parents[1]


def make(kind: str) -> Any:
    env = gym.make("CartPole-v1")
    if kind == "bare":
        return env
    tutor = knowfn.Tutor(knowfn.load_rules(ROOT / "rules" / "cartpole.yaml"))
    return TutorAdvice(env, tutor) if kind == "advice" else ConstrainMask(env, tutor)


def steps_per_second(kind: str, steps: int, actions: np.ndarray) -> float:
    env = make(kind)
    env.reset(seed=0)
    masks = kind == "mask"
    start = time.perf_counter()
    for t in range(steps):
        if masks:
            env.action_masks()
        _, _, term, trunc, _ = env.step(int(actions[t]))
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--dry-run", action="store_true",
                        help="print the plan and exit (the docs' block test uses it)")
    args = parser.parse_args()
    if args.dry_run:
        print(f"would time bare / TutorAdvice / ConstrainMask on CartPole-v1: {args.steps:,} "
              f"steps each, median of {args.repeats} interleaved repeats")
        return
    actions = np.random.default_rng(0).integers(0, 2, args.steps)
    kinds = ("bare", "advice", "mask")
    results: dict[str, list[float]] = {k: [] for k in kinds}
    for _ in range(args.repeats):
        for k in kinds:
            results[k].append(steps_per_second(k, args.steps, actions))
    median = {k: statistics.median(v) for k, v in results.items()}
    print(f"CPU: {cpu_name()}; CartPole-v1, {args.steps:,} steps, median of {args.repeats}")
    names = {"bare": "bare env", "advice": "TutorAdvice", "mask": "ConstrainMask + action_masks()"}
    for k in kinds:
        extra = "" if k == "bare" else (
            f"  +{1e6 / median[k] - 1e6 / median['bare']:.1f} µs/step")
        print(f"  {names[k]:32} {median[k]:>10,.0f} steps/s{extra}")


if __name__ == "__main__":
    main()
