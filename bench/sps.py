"""Training steps/s on Breakout: this agent vs stable-baselines3's DQN, same env, same settings.

Every run is a fresh subprocess (so runs don't share allocator, thread-pool or cache state),
and the runs alternate (SB3, ours, ours + tutor, SB3, ...) so machine noise hits all alike.
Each run trains ``--warmup`` steps (random-ish acting, no updates), then times the next
``--steps`` steps, in which an update runs every 4 steps: the update's cost is what's compared.

Fairness: both agents get the very same env object (``envs_breakout.make_env``: the
``standard`` preset is 84×84×4 greyscale with max-pooled frames and up to 30 noop starts; the
``paper`` preset is 105×105×4), the Nature CNN, batch 32, one update every 4 steps, the same
replay capacity, warm-up, epsilon (0.3 → 0.1, linear over the run), Adam lr 2.5e-4, Huber
loss, the same torch thread count. Differences, all in SB3's favour: our agent runs Double
DQN (one more forward per update; SB3's DQN has none) as the paper preset says; SB3's
gradient clipping is the one extra op it does. The "ours + tutor" row also asks
``rules/breakout.yaml`` for advice and gives it feedback every step.

    python bench/sps.py                      # 84×84, 3 rounds, 1 torch thread
    python bench/sps.py --quick              # 1 round, shorter window
    python bench/sps.py --size 105 --threads 2 --rounds 2
    python bench/sps.py --buffer-memory      # RSS of a full 1M-transition FrameReplay
    python bench/sps.py --env cartpole --kinds sb3,ours   # the MLP path, train every step
    python bench/sps.py --contend --kinds ours --variant "off:overlap_update=off"  # a core busy

Report the load (``uptime``) with every figure: other processes on the machine skew both.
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
RULES = ROOT / "rules" / "breakout.yaml"
KINDS = ("sb3", "ours", "tutor", "base", "sb3flush")
LABELS = {"sb3": "stable-baselines3 DQN", "sb3flush": "stable-baselines3 DQN + flush denormals",
          "ours": "knowfn DQN (no tutor)",
          "tutor": "knowfn DQN + rules/breakout.yaml", "base": "knowfn DQN, --baseline code"}


def _env(size: int) -> Any:
    from envs_breakout import make_env

    return make_env("paper" if size == 105 else "standard", seed=0,
                    **({} if size in (84, 105) else {"size": size}))


def _quiet(model: Any) -> None:
    """SB3's own logger for verbose 0, without the empty /tmp/SB3-<date> folder its
    ``learn()`` makes on every run otherwise (the same outputs: none)."""
    from stable_baselines3.common.logger import Logger

    model.set_logger(Logger(folder=None, output_formats=[]))


def _sb3_clock(warmup: int) -> Any:
    """An SB3 callback class that notes the wall and CPU clocks when the warm-up ends."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Clock(BaseCallback):
        start = 0.0
        cpu = 0.0

        def _on_step(self) -> bool:
            if self.num_timesteps == warmup:
                Clock.start = time.perf_counter()
                Clock.cpu = time.process_time()
            return True

    return Clock


def cartpole_worker(kind: str, warmup: int, steps: int, buffer: int,
                    overrides: list[str]) -> tuple[float, float, int]:
    """CartPole-v1, one update every step, batch 64, a 128×128 MLP, both agents."""
    import gymnasium as gym

    env = gym.make("CartPole-v1")
    total = warmup + steps
    if kind in ("sb3", "sb3flush"):
        from stable_baselines3 import DQN as SB3DQN

        clock = _sb3_clock(warmup)
        model = SB3DQN("MlpPolicy", env, learning_rate=1e-3, buffer_size=buffer,
                       learning_starts=warmup, batch_size=64, gamma=0.99, train_freq=1,
                       gradient_steps=1, target_update_interval=500,
                       exploration_fraction=0.5, exploration_final_eps=0.05,
                       policy_kwargs={"net_arch": [128, 128]}, seed=0, device="cpu",
                       verbose=0)
        _quiet(model)
        model.learn(total_timesteps=total, callback=clock())
        return (time.perf_counter() - clock.start, time.process_time() - clock.cpu,
                int(model._n_updates))
    from agents import DQN, DQNConfig

    cfg = DQNConfig(total_steps=total, learning_starts=warmup, buffer_size=buffer,
                    batch_size=64, train_freq=1, target_update_interval=500,
                    mlp_hidden=(128, 128), epsilon_decay_steps=total // 2,
                    checkpoint_replay=False)
    if kind != "base":
        cfg = cfg.with_overrides(overrides)
    agent = DQN(env, cfg)
    agent.learn(warmup)
    started, cpu = time.perf_counter(), time.process_time()
    agent.learn(steps)
    return time.perf_counter() - started, time.process_time() - cpu, agent.updates


def worker(kind: str, size: int, warmup: int, steps: int, buffer: int, threads: int,
           overrides: list[str], env_name: str = "breakout") -> dict[str, Any]:
    import torch

    torch.set_num_threads(threads)
    if kind == "sb3flush":
        torch.set_flush_denormal(True)
    if env_name == "cartpole":
        if kind == "tutor":
            raise SystemExit("--env cartpole has no tutor row (use --kinds sb3,ours)")
        seconds, cpu, updates = cartpole_worker(kind, warmup, steps, buffer, overrides)
        return {"kind": kind, "sps": steps / seconds, "seconds": seconds, "updates": updates,
                "cpu_ms_per_step": cpu / steps * 1e3}
    env = _env(size)
    total = warmup + steps
    if kind in ("sb3", "sb3flush"):
        from stable_baselines3 import DQN as SB3DQN

        clock = _sb3_clock(warmup)
        model = SB3DQN("CnnPolicy", env, learning_rate=2.5e-4, buffer_size=buffer,
                       learning_starts=warmup, batch_size=32, gamma=0.99, train_freq=4,
                       gradient_steps=1, target_update_interval=max(500, total // 50),
                       exploration_initial_eps=0.3, exploration_final_eps=0.1,
                       exploration_fraction=1.0, optimize_memory_usage=False,
                       policy_kwargs={"optimizer_kwargs": {"eps": 1e-7}}, seed=0, device="cpu",
                       verbose=0)
        _quiet(model)
        model.learn(total_timesteps=total, callback=clock())
        seconds = time.perf_counter() - clock.start
        cpu = time.process_time() - clock.cpu
        updates = int(model._n_updates)
    else:
        import knowfn
        from agents import DQN, DQNConfig

        cfg = DQNConfig.cpu(total, learning_starts=warmup, buffer_size=buffer,
                            checkpoint_replay=False)
        if kind != "base":
            cfg = cfg.with_overrides(overrides)
        tutor = knowfn.Tutor(knowfn.load_rules(RULES), seed=0) if kind == "tutor" else None
        agent = DQN(env, cfg, tutor=tutor)
        # with a tutor the cpu preset pre-trains (pretrain_updates) on the step after the
        # warm-up: untimed, as the warm-up is, so the row times training steps
        agent.learn(warmup + (1 if tutor is not None and cfg.pretrain_updates else 0))
        started, cpu0 = time.perf_counter(), time.process_time()
        agent.learn(steps)
        seconds = time.perf_counter() - started
        cpu = time.process_time() - cpu0
        updates = agent.updates
    # CPU time of this process only: a forked update process's time is not in it
    return {"kind": kind, "sps": steps / seconds, "seconds": seconds, "updates": updates,
            "cpu_ms_per_step": cpu / steps * 1e3}


def _load() -> str:
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "?"


def buffer_memory(size: int, capacity: int) -> None:
    """Fill a FrameReplay of ``capacity`` transitions at ``size``×``size`` (one long episode
    of changing frames, so every page is touched) and report its arrays and the process RSS."""
    import numpy as np

    from agents.replay import FrameReplay

    def rss() -> int:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) * 1024
        return 0

    before = rss()
    buf = FrameReplay(capacity, (4, size, size), 4, store_masks=True)
    allocated = rss()
    rng = np.random.default_rng(0)
    frames = rng.integers(0, 255, (64, size, size), dtype=np.uint8)
    stack = frames[:4].copy()
    started = time.perf_counter()
    for i in range(capacity):
        nxt = np.concatenate([stack[1:], frames[(i + 4) % 64][None]])
        buf.add(stack, i % 4, 0.0, nxt, False, None, i == 0)
        stack = nxt
    filled = rss()
    gib = 2.0 ** 30
    print(f"FrameReplay capacity {capacity:,} at {size}×{size}×4 (frames stored once, "
          f"{buf.frame_capacity:,} frame slots): arrays {buf.nbytes() / gib:.2f} GiB; "
          f"process RSS {before / gib:.2f} GiB before, {allocated / gib:.2f} GiB after "
          f"allocating (pages are lazy), {filled / gib:.2f} GiB full "
          f"(filled in {time.perf_counter() - started:.0f} s)")
    naive = capacity * 2 * 4 * size * size
    print(f"for comparison, obs + next_obs stacks stored whole: {naive / gib:.1f} GiB")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--size", type=int, default=84, help="frame size: 84 (standard) or 105 "
                   "(the paper's preset)")
    p.add_argument("--threads", type=int, default=1, help="torch threads, both agents")
    p.add_argument("--rounds", type=int, default=3, help="A B C rounds (median reported)")
    p.add_argument("--warmup", type=int, default=1_000, help="steps before the first update")
    p.add_argument("--steps", type=int, default=6_000, help="timed steps after the warm-up")
    p.add_argument("--buffer", type=int, default=10_000, help="replay capacity, both agents")
    p.add_argument("--kinds", default="sb3,ours,tutor",
                   help="which rows: sb3,ours,tutor (and sb3flush: SB3 with denormals flushed)")
    p.add_argument("--variant", action="append", default=[], metavar="LABEL:NAME=VALUE,...",
                   help="an extra row of our agent with these overrides, e.g. "
                        "'no overlap:overlap_update=off' (repeatable: A/B in one run)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="DQNConfig override for our agent (e.g. precision=fp32)")
    p.add_argument("--baseline", metavar="DIR", help="also time the agent of another checkout "
                   "(e.g. `git worktree add /tmp/base HEAD~1`) as a 'base' row, same settings")
    p.add_argument("--quick", action="store_true", help="1 round of 2,000 timed steps")
    p.add_argument("--buffer-memory", action="store_true",
                   help="only measure a full FrameReplay's memory (--capacity, --size)")
    p.add_argument("--capacity", type=int, default=1_000_000)
    p.add_argument("--env", choices=("breakout", "cartpole"), default="breakout",
                   help="cartpole: CartPole-v1, train every step, batch 64, 128×128 MLP")
    p.add_argument("--contend", action="store_true",
                   help="hold one core busy with a spinning process for the whole benchmark "
                        "(another job on the machine)")
    p.add_argument("--worker", choices=KINDS, help=argparse.SUPPRESS)
    a = p.parse_args(argv)
    if a.buffer_memory:
        buffer_memory(a.size, a.capacity)
        return 0
    if a.worker:
        out = worker(a.worker, a.size, a.warmup, a.steps, a.buffer, a.threads, a.set, a.env)
        print("RESULT " + json.dumps(out))
        return 0
    if a.quick:
        a.rounds, a.steps = 1, 2_000
    # rows: (key, worker kind, label, extra overrides)
    rows: list[tuple[str, str, str, list[str]]] = [
        (k.strip(), k.strip(), LABELS[k.strip()], []) for k in a.kinds.split(",")
        if k.strip() and k.strip() != "base"]
    for v in a.variant:
        label, _, sets = v.partition(":")
        rows.append((label, "ours", f"knowfn DQN, {label}", [x for x in sets.split(",") if x]))
    if a.baseline:
        rows.append(("base", "base", LABELS["base"], []))
    sys.path.insert(0, str(ROOT))
    sys.path.insert(0, str(ROOT / "bench"))
    from machine import scratch_dir

    from agents.speed import cpu_info

    # SB3's learn() makes a log folder each call (/tmp/SB3-<time>, unless SB3_LOGDIR): the
    # workers inherit one scratch folder, removed when this process exits
    os.environ.setdefault("SB3_LOGDIR", str(scratch_dir("sps-sb3-")))

    cpu = cpu_info()
    what = ("CartPole-v1, 128×128 MLP, batch 64, train every step" if a.env == "cartpole"
            else f"Breakout {a.size}×{a.size}×4, batch 32, train every 4")
    print(f"# {what}, warm-up {a.warmup}, timed {a.steps} steps, buffer {a.buffer}, "
          f"{a.threads} torch thread(s); overrides {a.set or 'none'}"
          f"{'; one core held busy by a spinning process' if a.contend else ''}\n"
          f"# CPU: {cpu.model}, {cpu.cores} usable of {os.cpu_count()} CPUs; flags: "
          f"{cpu.short_flags()}; {platform.platform()}")
    spinner = subprocess.Popen([sys.executable, "-c", "while True: pass"]) if a.contend \
        else None
    try:
        return _rounds(a, rows)
    finally:
        if spinner is not None:
            spinner.kill()
            spinner.wait()


def _rounds(a: argparse.Namespace, rows: list[tuple[str, str, str, list[str]]]) -> int:
    kinds = [key for key, *_ in rows]
    labels = {key: label for key, _, label, _ in rows}
    results: dict[str, list[float]] = {k: [] for k in kinds}
    for r in range(a.rounds):
        for key, kind, label, extra in rows:
            script, cwd, env = Path(__file__).resolve(), ROOT, dict(os.environ)
            if kind == "base":
                cwd = Path(a.baseline).resolve()
                env["PYTHONPATH"] = str(cwd)
            cmd = [sys.executable, str(script), "--worker", kind, "--size", str(a.size),
                   "--warmup", str(a.warmup), "--steps", str(a.steps), "--buffer",
                   str(a.buffer), "--threads", str(a.threads), "--env", a.env]
            for s in [*a.set, *extra]:
                cmd += ["--set", s]
            env["OMP_NUM_THREADS"] = str(a.threads)
            load = _load()
            proc = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=cwd,
                                  check=False)
            line = next((x for x in proc.stdout.splitlines() if x.startswith("RESULT ")), None)
            if proc.returncode != 0 or line is None:
                print(proc.stdout[-2000:], proc.stderr[-4000:], file=sys.stderr)
                return 1
            res = json.loads(line.removeprefix("RESULT "))
            results[key].append(res["sps"])
            cpu = (f", {res['cpu_ms_per_step']:.2f} ms CPU/step" if "cpu_ms_per_step" in res
                   else "")
            print(f"round {r + 1} {label:34s} {res['sps']:7.1f} steps/s "
                  f"({res['updates']} updates, {res['seconds']:.1f} s{cpu}; load before "
                  f"{load})", flush=True)
    print("\n| agent | steps/s (median) | runs |\n|---|---|---|")
    med = {k: statistics.median(v) for k, v in results.items()}
    for k in kinds:
        print(f"| {labels[k]} | {med[k]:.1f} | {', '.join(f'{x:.1f}' for x in results[k])} |")
    if "sb3" in med:
        for k in kinds:
            if k != "sb3":
                print(f"ratio {labels[k]} / SB3: {med[k] / med['sb3']:.2f}×")
    print(f"load after: {_load()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
