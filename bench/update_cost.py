"""CPU time of one Breakout update: knowfn's ``Learner.step`` against SB3's ``DQN.train``.

Measures in this process's CPU time (one torch thread), so the figure is the update's own
work whatever else the machine runs: a warm-up, then the best of ``--blocks`` blocks of
``--updates`` updates each, batch 32, 84×84×4 frames, for knowfn with and without
channels-last and Double DQN (the cpu preset's defaults otherwise), and SB3's ``CnnPolicy``
DQN. Where SB3's update costs about what knowfn's does, the overlapped schedule's ceiling
is the update process's share of it (docs/speed.md, the Zen 2 section).

    python bench/update_cost.py [--updates 30] [--blocks 3] [--no-sb3]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent
sys.path[:0] = [str(ROOT.parent), str(ROOT)]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--updates", type=int, default=30)
    p.add_argument("--blocks", type=int, default=3)
    p.add_argument("--no-sb3", action="store_true", help="knowfn's rows only")
    p.add_argument("--dry-run", action="store_true", help="print the plan and exit")
    a = p.parse_args(argv)
    rows = [f"knowfn channels_last={cl} double_dqn={dd}" for cl in ("on", "off")
            for dd in (True, False)] + ([] if a.no_sb3 else ["sb3 CnnPolicy train(1)"])
    if a.dry_run:
        print("\n".join(rows))
        return 0
    import torch
    from machine import cpu_ms, cpu_name

    import envs_breakout
    from agents import DQN, DQNConfig

    torch.set_num_threads(1)
    env = envs_breakout.make_env("standard", seed=0)
    print(f"# CPU: {cpu_name()}; 1 torch thread; best of {a.blocks} blocks of {a.updates}")
    for cl in ("on", "off"):
        for dd in (True, False):
            cfg = DQNConfig.cpu(2000, learning_starts=1000, buffer_size=5000,
                                checkpoint_replay=False, overlap_update="off",
                                channels_last=cl, double_dqn=dd)
            agent = DQN(env, cfg)
            agent.learn(1001)

            def update(agent: DQN = agent) -> None:
                agent.learner.step(agent.replay.sample(32, agent.replay_rng), 0.0, 0)

            ms = cpu_ms(update, a.updates, a.blocks)
            print(f"knowfn channels_last={cl} double_dqn={dd}: {min(ms):.1f} ms "
                  f"({', '.join(f'{x:.1f}' for x in ms)})", flush=True)
    if not a.no_sb3:
        from stable_baselines3 import DQN as SB3DQN

        model = SB3DQN("CnnPolicy", env, learning_rate=2.5e-4, buffer_size=5000,
                       learning_starts=1000, batch_size=32, train_freq=4, gradient_steps=1,
                       seed=0, device="cpu", verbose=0,
                       policy_kwargs={"optimizer_kwargs": {"eps": 1e-7}})
        from stable_baselines3.common.logger import Logger

        model.set_logger(Logger(folder=None, output_formats=[]))  # no /tmp/SB3-<date> folder
        model.learn(1001)
        ms = cpu_ms(lambda: model.train(gradient_steps=1, batch_size=32), a.updates, a.blocks)
        print(f"sb3 CnnPolicy train(1): {min(ms):.1f} ms ({', '.join(f'{x:.1f}' for x in ms)})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
