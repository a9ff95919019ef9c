"""Denormal floats in a trained agent, and what they cost an update (``flush_denormal``).

Loads a run folder's checkpoint (its full state: weights, Adam's moments, the replay), counts
the denormal values (0 < |x| < 1.2e-38) in the weights and in Adam's state, and times
in-process updates with flushing off and on — each on a fresh load, alternating, because one
flushed update already zeroes them.

    python bench/denormals.py runs/overlap_learning/breakout-off-s1 --env breakout
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def _denormals(t: object) -> int:
    import torch

    assert isinstance(t, torch.Tensor)
    a = t.detach().float().abs()
    return int(((a > 0) & (a < torch.finfo(torch.float32).tiny)).sum())


def worker(run: str, env_name: str, flush: bool, updates: int) -> None:
    import torch

    from agents.run import RunFolder, load_agent
    from knowfn.envs import make

    torch.set_num_threads(1)
    folder = RunFolder(run)
    agent = load_agent(run, make(env_name, **folder.info().get("env_kwargs", {})), None,
                       weights_only=False)
    state = agent.optimizer.state_dict()["state"]
    moments = sum(_denormals(v) for s in state.values() for k, v in s.items() if k != "step")
    weights = sum(_denormals(p) for p in agent.q_net.parameters())
    total = sum(p.numel() for p in agent.q_net.parameters())
    torch.set_flush_denormal(flush)  # after counting: with it on, denormals read as 0

    def update() -> None:  # one in-process update, as the sequential loop runs it
        agent.learner.step(agent.replay.sample(agent.config.batch_size, agent.replay_rng), 0.0,
                           agent.step)

    update()  # warm
    started = time.perf_counter()
    for _ in range(updates):
        update()
    ms = 1000 * (time.perf_counter() - started) / updates
    print(f"RESULT {ms:.2f} {moments} {weights} {total}")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run")
    p.add_argument("--env", default="breakout")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--updates", type=int, default=30)
    p.add_argument("--worker", choices=["on", "off"])
    a = p.parse_args()
    if a.worker:
        worker(a.run, a.env, a.worker == "on", a.updates)
        return 0
    times: dict[str, list[float]] = {"off": [], "on": []}
    counts = ""
    for _ in range(a.rounds):
        for mode in ("off", "on"):
            out = subprocess.run([sys.executable, __file__, a.run, "--env", a.env, "--updates",
                                  str(a.updates), "--worker", mode], capture_output=True,
                                 text=True, check=True, cwd=ROOT).stdout
            ms, moments, weights, total = next(
                x for x in out.splitlines() if x.startswith("RESULT ")).split()[1:]
            times[mode].append(float(ms))
            counts = (f"denormals in the checkpoint: {int(moments):,} in Adam's moments, "
                      f"{int(weights):,} in the weights ({int(total):,} weights)")
    print(f"# {a.run}: {counts}")
    for mode, ts in times.items():
        print(f"flush_denormal {mode:3s}: {statistics.median(ts):.1f} ms per update "
              f"(runs {', '.join(f'{t:.1f}' for t in ts)})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
