"""Why the overlapped update is a process, not a thread: an update's time in a thread while
another thread of the same process does the training loop's kinds of work.

Times batch-32 updates (84×84 Breakout, the defaults, in-process) in a second thread while the
main thread runs, in turn: nothing, env steps, acting forwards, a pure-Python loop, numpy
copies. Every operator of the update takes the GIL to dispatch, so whatever holds the GIL in
the other thread stretches the update; a forked child (agents/overlap.py) has its own GIL.

    python bench/gil_update.py [--switch 0.005] [--updates 60]
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--switch", type=float, default=sys.getswitchinterval(),
                   help="sys.setswitchinterval (Python's default: 0.005 s)")
    p.add_argument("--updates", type=int, default=60)
    a = p.parse_args()
    import numpy as np
    import torch

    from agents import DQN, DQNConfig
    from envs_breakout import make_env

    torch.set_num_threads(1)
    sys.setswitchinterval(a.switch)
    env = make_env("standard", seed=0)
    agent = DQN(env, DQNConfig.cpu(6000, learning_starts=1000, buffer_size=10_000,
                                   checkpoint_replay=False, overlap_update="off"))
    agent.learn(1100)
    obs, _ = env.reset(seed=1)
    rng = np.random.default_rng(0)
    buffer = np.zeros((1, *obs.shape), obs.dtype)  # like the agent's single-state input

    def busy(kind: str, stop: threading.Event) -> None:
        while not stop.is_set():
            if kind == "env steps":
                _, _, terminated, truncated, _ = env.step(int(rng.integers(4)))
                if terminated or truncated:
                    env.reset()
            elif kind == "acting forwards":
                agent.q_values(obs)
            elif kind == "pure-Python loop":
                sum(range(1000))
            elif kind == "numpy copies":
                np.copyto(buffer[0], obs)

    def updates(out: list[float]) -> None:
        torch.set_num_threads(1)  # per-thread setting
        started = time.perf_counter()
        for _ in range(a.updates):  # one in-process update, as the sequential loop runs it
            agent.learner.step(agent.replay.sample(agent.config.batch_size, agent.replay_rng),
                               0.0, 0)
        out.append(1000 * (time.perf_counter() - started) / a.updates)

    print(f"# ms per update in a thread, switch interval {a.switch} s, {a.updates} updates")
    for kind in ("nothing", "env steps", "acting forwards", "pure-Python loop", "numpy copies",
                 "nothing"):
        out: list[float] = []
        stop = threading.Event()
        other = threading.Thread(target=busy, args=(kind, stop)) if kind != "nothing" else None
        if other is not None:
            other.start()
        worker = threading.Thread(target=updates, args=(out,))
        worker.start()
        worker.join()
        stop.set()
        if other is not None:
            other.join()
        print(f"{'next to ' + kind:30s} {out[0]:7.1f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
