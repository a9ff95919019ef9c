"""CartPole: the paper's linear tau vs the adaptive gates, with and without the margin loss.

An IMPERFECT tutor — one guide that pushes toward the pole's angle only
(``"right" if obs[2] > 0 else "left"``, about 39 points alone over 50 episodes) — tutors a DQN
(``DQNConfig()`` classic preset: tau 1 → 0 over 10k steps, epsilon 1 → 0.05 over 10k, 1k
warm-up) for ``--steps`` env steps. For each tau schedule (``linear``, ``uncertainty``,
``performance``; the gates' budget is the same linear tau) and margin-loss coefficient
(``--margins``, 0 = off), over ``--seeds`` seeds, it reports the return during training (all
episodes, the first and last ``--window`` steps), the share of steps that followed the tutor,
and the learned policy alone at the end (``agent.evaluate``: tau 0, epsilon 0.05, on a
separate env, ``--eval-episodes`` episodes). One torch thread per process.

    OMP_NUM_THREADS=1 python bench/adaptive_cartpole.py --steps 15000 --seeds 0 1 2 --jobs 2
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from multiprocessing import get_context
from typing import Any

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np

import knowfn


@knowfn.guide(actions=["left", "right"])
def angle(obs: Any) -> str:
    """Push toward the side the pole leans to (ignores its angular velocity)."""
    return "right" if obs[2] > 0 else "left"


def tutor_alone(episodes: int = 50) -> float:
    import gymnasium as gym

    env = gym.make("CartPole-v1")
    tutor = knowfn.Tutor([angle])
    total = []
    for i in range(episodes):
        obs, _ = env.reset(seed=i)
        ret, over = 0.0, False
        while not over:
            a = tutor.advise(obs).action
            obs, r, term, trunc, _ = env.step(a)
            ret += float(r)
            over = term or trunc
        total.append(ret)
    return float(np.mean(total))


def one_run(job: tuple[str, float, int, int, int, int]) -> dict[str, Any]:
    schedule, margin, seed, steps, window, eval_episodes = job
    import gymnasium as gym
    import torch

    from agents import DQN, DQNConfig

    torch.set_num_threads(1)
    config = DQNConfig(total_steps=steps, seed=seed, tau_schedule=schedule, margin_loss=margin)
    agent = DQN(gym.make("CartPole-v1"), config, tutor=knowfn.Tutor([angle], seed=seed))
    started = time.perf_counter()
    result = agent.learn()
    seconds = time.perf_counter() - started
    ends = np.array(result.episode_ends)
    rets = np.array(result.episode_returns)
    shares = np.array(result.tutor_share)
    lengths = np.array(result.episode_lengths)
    scores = agent.evaluate(eval_episodes, env=gym.make("CartPole-v1"), seed=10_000 + seed)
    return {
        "schedule": schedule, "margin_loss": margin, "seed": seed, "steps": steps,
        "train_all": float(rets.mean()),
        "train_first": float(rets[ends <= window].mean()),
        "train_last": float(rets[ends > steps - window].mean())
        if (ends > steps - window).any() else float("nan"),
        "tutor_share": float((shares * lengths).sum() / lengths.sum()),
        "eval": float(np.mean(scores)), "episodes": len(rets), "seconds": seconds,
        "describe": agent.tau_schedule.describe(),
    }


def _fmt(values: list[float]) -> str:
    m = statistics.mean(values)
    s = statistics.stdev(values) if len(values) > 1 else 0.0
    return f"{m:.1f} ± {s:.1f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=15_000)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--schedules", nargs="+",
                        default=["linear", "uncertainty", "performance"])
    parser.add_argument("--margins", type=float, nargs="+", default=[0.0, 1.0])
    parser.add_argument("--window", type=int, default=5_000)
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--jobs", type=int, default=2, help="processes (at most 2 here)")
    parser.add_argument("--json", help="also write every run's numbers to this file")
    args = parser.parse_args()

    print(f"tutor alone: {tutor_alone():.1f} (mean of 50 episodes)")
    jobs = [(s, m, seed, args.steps, args.window, args.eval_episodes)
            for s in args.schedules for m in args.margins for seed in args.seeds]
    load_before = os.getloadavg()
    started = time.perf_counter()
    with get_context("spawn").Pool(max(1, args.jobs)) as pool:
        runs = pool.map(one_run, jobs, chunksize=1)
    wall = time.perf_counter() - started
    load_after = os.getloadavg()

    print(f"\n{len(runs)} runs of {args.steps:,} steps, seeds {args.seeds}, {args.jobs} "
          f"processes: {wall:.0f} s wall, {sum(r['seconds'] for r in runs):.0f} s of training; "
          f"load average before {load_before[0]:.2f}, after {load_after[0]:.2f} "
          f"({os.cpu_count()} cores, {platform.processor() or platform.machine()})\n")
    w = args.window
    print(f"| tau schedule | margin loss λ | train return, all | first {w:,} steps | last "
          f"{w:,} steps | tutor share | learned policy alone |")
    print("|---|---|---|---|---|---|---|")
    for s in args.schedules:
        for m in args.margins:
            rs = [r for r in runs if r["schedule"] == s and r["margin_loss"] == m]
            print(f"| {s} | {m:g} | {_fmt([r['train_all'] for r in rs])} | "
                  f"{_fmt([r['train_first'] for r in rs])} | "
                  f"{_fmt([r['train_last'] for r in rs])} | "
                  f"{_fmt([100 * r['tutor_share'] for r in rs])}% | "
                  f"{_fmt([r['eval'] for r in rs])} |")
    print("\nper seed (learned policy alone):")
    for s in args.schedules:
        for m in args.margins:
            rs = [r for r in runs if r["schedule"] == s and r["margin_loss"] == m]
            print(f"  {s:12s} λ={m:g}: " + ", ".join(f"{r['eval']:.0f}" for r in rs))
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump({"args": vars(args), "wall": wall, "load": [load_before, load_after],
                       "runs": runs}, f, indent=2)


if __name__ == "__main__":
    main()
