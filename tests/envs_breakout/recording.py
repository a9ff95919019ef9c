"""Record real Breakout frames with ale-py, with ground truth read from the game's RAM.

The RAM addresses (ball x = 99, ball y = 101, paddle x = 72; see e.g. AtariARI's
``atari_dict``) were checked here by experiment: for a ball fully in the open field the
drawn ball's first column is ``ram[99] - 49`` and its first row ``ram[101] + 9``; the paddle's
first column is ``ram[72] - 47``; ``ram[101] == 0`` means no ball is in play. They are an
oracle independent of the pixels, which is what the parser tests need.

The player cheats (it reads the RAM) so that it survives long enough to break through the
wall, shrink the paddle and visit both walls; it is deterministic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

NOOP, FIRE, RIGHT, LEFT = 0, 1, 2, 3


@dataclass(frozen=True)
class Record:
    """One agent step: the last raw frame, RAM truth, lives, and the action that led here."""

    step: int
    rgb: npt.NDArray[np.uint8]
    prev_rgb: npt.NDArray[np.uint8] | None
    ram: npt.NDArray[np.uint8]
    lives: int
    action: int

    @property
    def ball_in_play(self) -> bool:
        return int(self.ram[101]) != 0

    @property
    def ball_box(self) -> tuple[int, int, int, int]:
        """(left, top, right, bottom) of the whole ball per RAM, inclusive."""
        x, y = int(self.ram[99]) - 49, int(self.ram[101]) + 9
        return x, y, x + 1, y + 3

    @property
    def paddle_left(self) -> int:
        return int(self.ram[72]) - 47


def _cheat_action(ram: npt.NDArray[np.uint8], prev: npt.NDArray[np.uint8] | None, t: int) -> int:
    bx, by, px = int(ram[99]) - 49, int(ram[101]) + 9, int(ram[72]) - 47
    if int(ram[101]) == 0:
        return FIRE
    # Every 400 steps spend 40 steps pinned to a wall (both walls in turn).
    phase = t % 400
    if 200 <= phase < 240:
        return LEFT if (t // 400) % 2 == 0 else RIGHT
    target = bx + 1.0
    if prev is not None and int(prev[101]) != 0:
        dx, dy = bx - (int(prev[99]) - 49), by - (int(prev[101]) + 9)
        if dy > 0:
            n = (189 - 4 - by) / dy
            x = bx + dx * n
            lo, hi = 8.0, 150.0
            period = 2 * (hi - lo)
            m = (x - lo) % period
            target = lo + (m if m <= hi - lo else period - m) + 1
    center = px + 8
    err = target - center
    if err > 6:
        return RIGHT
    if err < -6:
        return LEFT
    return NOOP


def record_game(seed: int = 0, max_steps: int = 3000) -> list[Record]:
    """Play one deterministic game (paper settings) and keep every step."""
    import ale_py
    import gymnasium as gym

    gym.register_envs(ale_py)
    env = gym.make("ALE/Breakout-v5", frameskip=4, repeat_action_probability=0.0)
    rgb, info = env.reset(seed=seed)
    ale = env.unwrapped.ale
    ram = ale.getRAM().copy()
    out = [Record(0, rgb, None, ram, int(info["lives"]), NOOP)]
    prev_ram: npt.NDArray[np.uint8] | None = None
    for t in range(1, max_steps + 1):
        a = _cheat_action(ram, prev_ram, t)
        prev_rgb = rgb
        rgb, _, term, trunc, info = env.step(a)
        prev_ram, ram = ram, ale.getRAM().copy()
        out.append(Record(t, rgb, prev_rgb, ram, int(info["lives"]), a))
        if term or trunc:
            break
    env.close()
    return out
