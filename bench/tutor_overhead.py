"""Cost of ``Tutor.advise`` and ``Tutor.feedback`` on the agent's hot path.

The target: 3 guides + 1 constrain over 3 features costs a few tens of microseconds.
The same knowledge is timed as hand-written Python functions and, when a YAML rule file is
given (the default is the one written next to this script), as compiled rules; the ratio
compiled / Python must stay within 1.5×. Median of several repeats, interleaved (A B A B) so
machine noise hits both alike.

    python bench/tutor_overhead.py [--repeats 7] [--number 20000]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import timeit
from pathlib import Path

import numpy as np

import knowfn

ACTIONS = ["NOOP", "FIRE", "RIGHT", "LEFT"]


@knowfn.feature
def ball_x(obs):
    return obs[0] if obs[0] >= 0 else None


@knowfn.feature
def paddle_left(obs):
    return obs[1]


@knowfn.feature
def paddle_right(paddle_left):
    return paddle_left + 16


@knowfn.guide(actions=ACTIONS)
def serve(ball_x):
    return "FIRE" if ball_x is None else None


@knowfn.guide(actions=ACTIONS)
def chase_left(ball_x, paddle_left):
    if ball_x is not None and ball_x < paddle_left:
        return "LEFT"
    return None


@knowfn.guide(actions=ACTIONS)
def chase_right(ball_x, paddle_right):
    if ball_x is not None and ball_x > paddle_right:
        return "RIGHT"
    return None


@knowfn.constrain(actions=ACTIONS)
def wall_left(paddle_left):
    return ["LEFT"] if paddle_left <= 8 else None


YAML = """\
knowfn: 1
name: bench
actions: [NOOP, FIRE, RIGHT, LEFT]
features:
  define:
    ball_x: obs[0] if obs[0] >= 0 else None
    paddle_left: obs[1]
    paddle_right: paddle_left + 16
rules:
  - name: serve
    when: ball_x is None
    prefer: FIRE
  - name: chase_left
    when: ball_x is not None and ball_x < paddle_left
    prefer: LEFT
  - name: chase_right
    when: ball_x is not None and ball_x > paddle_right
    prefer: RIGHT
  - name: wall_left
    when: paddle_left <= 8
    forbid: [LEFT]
"""


def states(n: int = 256) -> list[list[int]]:
    rng = np.random.default_rng(0)
    return [[int(rng.integers(-20, 150)), int(rng.integers(0, 140))] for _ in range(n)]


def time_advise(tutor: knowfn.Tutor, obs: list[list[int]], number: int) -> float:
    it = iter(range(number))
    n = len(obs)
    return timeit.timeit(lambda: tutor.advise(obs[next(it) % n]), number=number) / number * 1e6


def time_feedback(tutor: knowfn.Tutor, obs: list[list[int]], number: int) -> float:
    advice = [tutor.advise(o) for o in obs]
    q = np.array([0.1, 0.4, 0.3, 0.2], dtype=np.float32)
    it = iter(range(number))
    n = len(obs)

    def one() -> None:
        a = advice[next(it) % n]
        tutor.feedback(a, action=a.action or 0, q_values=q, followed=True)

    return timeit.timeit(one, number=number) / number * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--number", type=int, default=20000)
    args = ap.parse_args()
    obs = states()
    python = knowfn.Tutor([serve, chase_left, chase_right, wall_left],
                          features=[ball_x, paddle_left, paddle_right])
    compiled = None
    try:
        with tempfile.TemporaryDirectory() as d:
            path = Path(d) / "bench.yaml"
            path.write_text(YAML)
            compiled = knowfn.Tutor(knowfn.load_rules(path))
    except ImportError:
        print("YAML rules not available (knowfn.rules missing); timing Python only")
    if compiled is not None:
        for o in obs:  # same knowledge, same advice
            a, b = python.advise(o), compiled.advise(o)
            assert a.action == b.action and a.mask.tolist() == b.mask.tolist(), o
    py_t, yaml_t, fb_t = [], [], []
    for _ in range(args.repeats):
        py_t.append(time_advise(python, obs, args.number))
        if compiled is not None:
            yaml_t.append(time_advise(compiled, obs, args.number))
        fb_t.append(time_feedback(python, obs, args.number))
    med = statistics.median
    print(f"advise, 3 guides + 1 constrain over 3 features (Python): {med(py_t):6.2f} us "
          f"(runs: {', '.join(f'{x:.2f}' for x in py_t)})")
    if yaml_t:
        print(f"advise, the same as compiled YAML rules:                 {med(yaml_t):6.2f} us "
              f"(runs: {', '.join(f'{x:.2f}' for x in yaml_t)})")
        ratios = [y / p for y, p in zip(yaml_t, py_t, strict=True)]
        print(f"compiled / Python: median ratio {med(ratios):.2f}x (target <= 1.5x)")
    print(f"feedback (4 Q-values):                                   {med(fb_t):6.2f} us")


if __name__ == "__main__":
    main()
