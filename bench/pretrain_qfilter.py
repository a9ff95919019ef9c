"""CartPole with an imperfect (angle-only) tutor: the greedy policy right after pre-training,
and the learned policy alone at the end, per seed (docs/experiment.md, "Pre-training without
the Q-filter").

The setup is the CI check's (tests/agents/test_transfer.py, the bounded "outgrow an
imperfect tutor"): ``DQNConfig.classic`` with 6k steps, warm-up 1,000 (the tutor's play),
500 pre-training updates, tau 1 -> 0 over 3k steps; the tutor is one guide, "push the way the
pole leans", which ignores the pole's velocity (alone it balances ~40 steps). Evaluations:
10 games at epsilon 0.05 (``agent.evaluate``), plus the greedy policy (epsilon 0) right after
pre-training. The code measured is whatever ``agents`` this script imports: run it from the
checkout (or a clone of the commit) to be measured::

    python bench/pretrain_qfilter.py --seeds 5 --out /tmp/pq_cartpole.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

import knowfn  # noqa: E402
from agents import DQN, DQNConfig  # noqa: E402


@knowfn.guide(actions=["left", "right"])
def angle_only(obs: np.ndarray) -> str:
    """Push the way the pole leans (ignores its velocity)."""
    return "right" if obs[2] > 0 else "left"


def config(seed: int) -> DQNConfig:
    """The CI check's configuration."""
    return DQNConfig.classic(total_steps=6000, learning_starts=1000, batch_size=64,
                             target_update_interval=250, tau_decay_steps=3000,
                             epsilon_decay_steps=3000, seed=seed)


def one_seed(seed: int, games: int) -> dict[str, Any]:
    """Train one agent; its greedy return right after pre-training and its learned policy
    alone at the end."""
    cfg = config(seed)
    agent = DQN(gym.make("CartPole-v1"), cfg, tutor=knowfn.Tutor([angle_only], seed=seed))
    start = time.perf_counter()
    agent.learn(cfg.learning_starts + 1)  # the warm-up, then the pre-training at its end
    after_pretraining = agent.evaluate(games, epsilon=0.0, env=gym.make("CartPole-v1"),
                                       seed=10_000 + seed)
    agent.learn(cfg.total_steps - cfg.learning_starts - 1)
    final = agent.evaluate(games, env=gym.make("CartPole-v1"), seed=20_000 + seed)
    return {"seed": seed, "after_pretraining_greedy": float(np.mean(after_pretraining)),
            "learned_alone": float(np.mean(final)), "games": [float(g) for g in final],
            "wall_s": round(time.perf_counter() - start, 1)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=5, help="seeds 0..N-1 (default 5)")
    ap.add_argument("--games", type=int, default=10, help="evaluation games per seed")
    ap.add_argument("--out", type=Path, help="write the per-seed results here (JSON)")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                            capture_output=True, text=True).stdout.strip()
    cpu = next((line.split(":", 1)[1].strip() for line in
                Path("/proc/cpuinfo").read_text().splitlines()
                if line.startswith("model name")), platform.processor())
    rows = []
    for seed in range(args.seeds):
        rows.append(one_seed(seed, args.games))
        r = rows[-1]
        print(f"seed {seed}: greedy after pre-training {r['after_pretraining_greedy']:7.1f}   "
              f"learned alone {r['learned_alone']:7.1f}   ({r['wall_s']} s)", flush=True)
    for key in ("after_pretraining_greedy", "learned_alone"):
        print(f"mean {key}: {statistics.mean(r[key] for r in rows):.1f}")
    if args.out:
        args.out.write_text(json.dumps({"commit": commit, "cpu": cpu,
                                        "threads": os.environ.get("OMP_NUM_THREADS"),
                                        "rows": rows}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
