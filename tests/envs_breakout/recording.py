"""Record real Breakout frames with ale-py, with ground truth read from the game's RAM.

The RAM addresses (ball x = 99, ball y = 101, paddle x = 72, as in AtariARI's
``atari_dict``) were related to the pixels by experiment here:

* the ball's first column is ``ram[99] - 49``; ``ram[101] == 0`` means no ball in play;
* its 4 rows start at ``ram[101] + 9`` in the open field under the bricks (rows ≥ 93) and
  one row *higher* from row 92 up (the game draws the upper part of the screen with another
  kernel), so a ball that straddles row 92/93 is drawn 5 rows tall;
* the paddle's first column is ``ram[72] - 47`` and its width ``2 * ram[108]`` (16, then
  12 once the ball has hit the top wall; found by comparing RAM across both widths).

That is an oracle independent of the parser's pixel rules, which is what its tests need.
The player also reads the RAM (so the recording does not depend on the code under test) and
plays well enough to break through the wall and shrink the paddle; it is deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

NOOP, FIRE, RIGHT, LEFT = 0, 1, 2, 3
KERNEL_SPLIT = 92
"""Rows up to here draw the ball one row higher than its RAM position says."""


@dataclass(frozen=True)
class Record:
    """One agent step: the env's info (raw frames, lives), RAM truth, the action taken."""

    step: int
    info: dict[str, Any] = field(repr=False)
    ram: npt.NDArray[np.uint8] = field(repr=False)
    action: int
    reward: float

    @property
    def rgb(self) -> npt.NDArray[np.uint8]:
        return self.info["rgb"]  # type: ignore[no-any-return]

    @property
    def lives(self) -> int:
        return int(self.info["lives"])

    @property
    def ball_in_play(self) -> bool:
        return int(self.ram[101]) != 0

    @property
    def ball_xy(self) -> tuple[int, int]:
        """The ball's first column and first row per RAM (open-field convention)."""
        return int(self.ram[99]) - 49, int(self.ram[101]) + 9

    def ball_pixels(self) -> list[tuple[int, int]]:
        """(row, column) of every pixel the ball is drawn on, walls and bricks ignored."""
        x, y = self.ball_xy
        rows = [r for r in range(y - 1, y + 4)
                if (r <= KERNEL_SPLIT and r <= y + 2) or (r > KERNEL_SPLIT and r >= y)]
        return [(r, c) for r in rows for c in (x, x + 1)]

    @property
    def paddle_left(self) -> int:
        return int(self.ram[72]) - 47

    @property
    def paddle_width(self) -> int:
        return 2 * int(self.ram[108])

    @property
    def paddle_right(self) -> int:
        """The last column of the whole paddle (it can be under the right wall)."""
        return self.paddle_left + self.paddle_width - 1


def _landing(x: float, y: float, dx: float, dy: float) -> float:
    """Where a falling ball's left column meets the paddle row, bouncing off the walls."""
    straight = x + dx * (185 - y) / dy
    lo, hi = 8.0, 150.0
    m = (straight - lo) % (2 * (hi - lo))
    return lo + (m if m <= hi - lo else 2 * (hi - lo) - m)


def _cheat_action(ram: npt.NDArray[np.uint8], prev: npt.NDArray[np.uint8] | None,
                  t: int) -> int:
    """A landing-point player on RAM truth; before the first serve it visits both walls."""
    if t <= 12:
        return LEFT
    if t <= 26:
        return RIGHT
    bx, by, px = int(ram[99]) - 49, int(ram[101]) + 9, int(ram[72]) - 47
    if int(ram[101]) == 0:
        return FIRE
    if prev is None or int(prev[101]) == 0:
        return NOOP
    dx, dy = bx - (int(prev[99]) - 49), by - (int(prev[101]) + 9)
    pdx = px - (int(prev[72]) - 47)
    target = (_landing(bx, by, dx, dy) if dy > 0 else bx) + 1
    miss = target - (px + 8 + 0.5 * pdx)
    return RIGHT if miss > 8 else LEFT if miss < -8 else NOOP


def record_game(seed: int = 0, max_steps: int = 3000) -> list[Record]:
    """Play one game in the paper preset and keep every step (reset included, step 0).

    The first 26 steps drive the paddle to the left wall and then the right one (frames
    before the first serve); then the RAM-reading landing-point player takes over, until
    the game ends (it loses its five lives at about step 1,900 for seed 0).
    """
    from envs_breakout import make_env

    env = make_env("paper")
    _, info = env.reset(seed=seed)
    ram = env.ale.getRAM().copy()
    out = [Record(0, info, ram, NOOP, 0.0)]
    prev_ram: npt.NDArray[np.uint8] | None = None
    for t in range(1, max_steps + 1):
        a = _cheat_action(ram, prev_ram, t)
        _, reward, term, trunc, info = env.step(a)
        prev_ram, ram = ram, env.ale.getRAM().copy()
        out.append(Record(t, info, ram, a, float(reward)))
        if term or trunc:
            break
    env.close()
    return out
