"""Learning with and without the overlapped update (issue 6: "learning quality unchanged").

Trains the same setting with ``overlap_update=off`` (the sequential loop) and ``on`` for a few
seeds, one run at a time (an overlapped run uses both cores), through ``knowfn train``, and
prints each run's mean episode return per window of steps plus its loss / mean Q at three
points. The overlapped loop acts with weights one update older; this shows what that does to
the learning curve, next to the seed-to-seed spread.

    python bench/overlap_learning.py breakout --steps 20000 --seeds 0 1
    python bench/overlap_learning.py cartpole --steps 10000 --seeds 0 1
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

SETTINGS = {
    "breakout": ["--env", "breakout", "--rules", str(ROOT / "rules" / "breakout.yaml"),
                 "--preset", "cpu"],
    "cartpole": ["--env", "CartPole-v1", "--no-tutor"],
}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("setting", choices=sorted(SETTINGS))
    p.add_argument("--steps", type=int, default=20_000)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    p.add_argument("--windows", type=int, default=4, help="windows the run is cut into")
    p.add_argument("--out", default="runs/overlap_learning")
    a = p.parse_args()
    from agents.run import RunFolder

    rows = []
    for seed in a.seeds:
        for mode in ("off", "on"):
            out = Path(a.out) / f"{a.setting}-{mode}-s{seed}"
            folder = RunFolder(out)
            started = time.perf_counter()
            if folder.exists() and folder.info().get("status") == "finished" and \
                    folder.info().get("steps_done") == a.steps:
                print(f"# {out}: finished before, reused", file=sys.stderr)
                reused = True
            else:
                reused = False
                subprocess.run([sys.executable, "-m", "knowfn", "train", *SETTINGS[a.setting],
                                "--steps", str(a.steps), "--seed", str(seed), "--out",
                                str(out), "--set", f"overlap_update={mode}", "--no-progress",
                                "--force"], check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
            wall = time.perf_counter() - started if not reused else None
            episodes = folder.metrics("episode")
            train = [m for m in folder.metrics("train") if m.get("loss") is not None]
            width = a.steps / a.windows
            cells = []
            for w in range(a.windows):
                rets = [e["return"] for e in episodes if w * width < e["step"] <= (w + 1) * width]
                cells.append(f"{sum(rets) / len(rets):.1f} ({len(rets)})" if rets else "-")
            marks = [train[int(i * (len(train) - 1) / 2)] for i in range(3)] if train else []
            lq = ", ".join(f"{m['loss']:.4f} / {m['q_mean']:.3f} @{m['step']}" for m in marks)
            rows.append((f"{mode}, seed {seed}", cells, lq, wall))
            print(f"# {mode} seed {seed}: {wall or 0:.0f} s", file=sys.stderr)
    width = a.steps // a.windows
    heads = [f"{w * width / 1000:g}–{(w + 1) * width / 1000:g}k" for w in range(a.windows)]
    print(f"| {a.setting}, overlap_update | " + " | ".join(heads) + " | loss / mean Q | wall |")
    print("|---" * (a.windows + 3) + "|")
    for name, cells, lq, wall in rows:
        shown = f"{wall:.0f} s" if wall is not None else "(earlier)"
        print(f"| {name} | " + " | ".join(cells) + f" | {lq} | {shown} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
