"""Microseconds per ``Tutor.advise`` with rules/breakout.yaml on 300 recorded paper-Breakout
frames (median of 7 passes over them): run it from two checkouts, alternating, to compare a
change to the tutor's hot path, e.g. ``(cd /tmp/base && PYTHONPATH=. python
/path/to/bench/advise_cost.py base)``. The machine's CPU model is printed with the figure."""

from __future__ import annotations

import statistics
import sys
import time
import warnings
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path.cwd()))  # (the checkout it is run from, not this file's)
sys.path.insert(1, str(Path(__file__).resolve().parent))  # (bench/machine.py)

from machine import cpu_name

import envs_breakout
import knowfn

FRAMES, PASSES = 300, 7


def frames(tutor: knowfn.Tutor) -> list[tuple[Any, Any]]:
    """States of a game the tutor plays itself (FIRE where it has no advice)."""
    env = envs_breakout.make_env(preset="paper", seed=0)
    obs, info = env.reset(seed=0)
    out = []
    for _ in range(FRAMES):
        action = tutor.advise(obs, info).action
        obs, _r, term, trunc, info = env.step(1 if action is None else action)
        out.append((obs, info))
        if term or trunc:
            obs, info = env.reset()
    env.close()
    return out


def main(label: str) -> None:
    warnings.simplefilter("ignore")
    tutor = knowfn.Tutor(knowfn.load_rules("rules/breakout.yaml"))
    states = frames(tutor)
    per_call = []
    for _ in range(PASSES):
        t0 = time.perf_counter()
        for obs, info in states:
            tutor.advise(obs, info)
        per_call.append((time.perf_counter() - t0) / len(states) * 1e6)
    runs = ", ".join(f"{x:.1f}" for x in per_call)
    print(f"{label}: median {statistics.median(per_call):.1f} µs per advise ({runs}); "
          f"{cpu_name()}")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else str(Path.cwd()))
