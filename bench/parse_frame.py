"""``envs_breakout.parse_frame`` per frame, on the real frames of one recorded game.

The timing half of what tests/envs_breakout/test_frame.py checks (the test checks the parse
against the game's RAM; a time bound there failed on a loaded CI machine, so the figure lives
here): one deterministic game (seed 0, ~1,900 steps, ~1.5 s to record), every 4th frame, the
best of ``--repeats`` passes, in this process's CPU time.

    python bench/parse_frame.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent
sys.path[:0] = [str(ROOT.parent), str(ROOT)]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeats", type=int, default=5)
    a = p.parse_args(argv)
    from machine import cpu_name

    from envs_breakout.frame import parse_frame
    from tests.envs_breakout.recording import record_game

    frames = [r.rgb for r in record_game(seed=0)[::4]]
    best = float("inf")
    for _ in range(a.repeats):
        t0 = time.process_time()
        for rgb in frames:
            parse_frame(rgb)
        best = min(best, (time.process_time() - t0) / len(frames))
    print(f"{cpu_name()}: parse_frame {best * 1e6:.1f} µs per frame (best of {a.repeats} "
          f"passes over {len(frames)} real frames, CPU time)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
