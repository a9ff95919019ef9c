"""Where the time of ``DQN.learn`` goes on Breakout, after the warm-up (cProfile, by part).

Trains ``--warmup`` steps untimed, then profiles ``--steps`` steps and prints ms per env step
spent in: the env, the tutor's advice and feedback, the acting forward, replay add, and the
update split into replay sampling, the forwards, backward and optimizer — the categories of
``docs/speed.md``. ``--torch`` adds a torch.profiler table of one update's operators.
With the overlapped update (the default for Breakout) the update runs in a child process that
cProfile does not see: the table then shows the loop's side (starting an update, waiting for
it); ``--set overlap_update=off`` gives the update's own breakdown.

    python bench/profile_learn.py [--size 84] [--tutor] [--steps 2000] [--set precision=fp32]
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

# (label, file suffix, function name): cumulative time of these functions
PARTS = [
    ("env step", "envs_breakout/env.py", "step"),
    ("env reset", "envs_breakout/env.py", "reset"),
    ("tutor advise", "", "advise"),
    ("tutor feedback", "", "feedback"),
    ("acting forward (_q_values)", "agents/dqn.py", "_q_values"),
    ("replay add", "agents/replay.py", "add"),
    ("update: submit (in-process: all of it)", "agents/updaters.py", "submit"),
    ("  the update itself (Learner.step)", "agents/learner.py", "step"),
    ("  waiting for the update process", "agents/overlap.py", "result"),
    ("  replay sample", "agents/replay.py", "sample"),
    ("  forward passes (network forward)", "agents/networks.py", "forward"),
    ("  backward", "torch/_tensor.py", "backward"),
    ("  optimizer step", "torch/optim/optimizer.py", "wrapper"),
    ("  zero_grad", "torch/_compile.py", "_fn"),
    ("target copy (load_state_dict)", "torch/nn/modules/module.py", "load_state_dict"),
]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--size", type=int, default=84)
    p.add_argument("--tutor", action="store_true", help="with rules/breakout.yaml")
    p.add_argument("--warmup", type=int, default=1_000)
    p.add_argument("--steps", type=int, default=2_000)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    p.add_argument("--torch", action="store_true", help="torch.profiler table of updates")
    a = p.parse_args(argv)

    import torch

    import knowfn
    from agents import DQN, DQNConfig
    from envs_breakout import make_env

    torch.set_num_threads(a.threads)
    env = make_env("paper" if a.size == 105 else "standard", seed=0)
    cfg = DQNConfig.cpu(a.warmup + a.steps, learning_starts=a.warmup, buffer_size=10_000,
                        checkpoint_replay=False).with_overrides(a.set)
    tutor = knowfn.Tutor(knowfn.load_rules(ROOT / "rules" / "breakout.yaml"), seed=0) \
        if a.tutor else None
    agent = DQN(env, cfg, tutor=tutor)
    agent.learn(a.warmup)
    prof = cProfile.Profile()
    started = time.perf_counter()
    prof.enable()
    agent.learn(a.steps)
    prof.disable()
    wall = time.perf_counter() - started
    stats = pstats.Stats(prof).stats  # type: ignore[attr-defined]
    print(f"# {a.size}×{a.size}, tutor {'yes' if a.tutor else 'no'}, {a.threads} thread(s), "
          f"{a.steps} steps after a {a.warmup}-step warm-up, overrides {a.set or 'none'}: "
          f"{a.steps / wall:.1f} steps/s under cProfile ({agent.updates} updates)")
    print(f"{'part':38s} {'ms/step':>8s} {'share':>6s} {'calls':>7s}")
    for label, file, name in PARTS:
        total, calls = 0.0, 0
        for (fname, _, func), (_, ncalls, _, cum, _) in stats.items():
            if func == name and fname.replace("\\", "/").endswith(file or fname[-40:]) and (
                    file or "knowfn" in fname):
                total += cum
                calls += ncalls
        print(f"{label:38s} {1000 * total / a.steps:8.3f} {100 * total / wall:5.1f}% "
              f"{calls:7d}")
    print(f"{'wall (all of learn)':38s} {1000 * wall / a.steps:8.3f} 100.0%")
    if a.torch:
        from torch.profiler import ProfilerActivity, profile

        with profile(activities=[ProfilerActivity.CPU], record_shapes=True) as tp:
            for _ in range(20):
                agent.learner.step(agent.replay.sample(agent.config.batch_size,
                                                       agent.replay_rng), 0.0, agent.step)
        rows = sorted(tp.key_averages(group_by_input_shape=True),
                      key=lambda e: -e.self_cpu_time_total)[:15]
        print("\n# torch.profiler, 20 updates: top operators by self time")
        for e in rows:
            print(f"{e.key:32s} {e.self_cpu_time_total / 1000 / 20:6.2f} ms/update "
                  f"x{e.count // 20:<3d} {str(e.input_shapes)[:70]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
