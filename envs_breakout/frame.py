"""Find the ball and the paddle in a raw 210×160×3 Breakout frame, in a few tens of µs.

Breakout's screen is simple enough that colours and rows identify everything (measured on
ale-py 0.12.1 frames, checked against the game's RAM in ``tests/envs_breakout``):

* The play field is columns 8–151 (side walls, grey 142, are columns 0–7 and 152–159), from
  row 32 (under the top wall) down.
* Bricks fill rows 57–92: six bands of 6 rows, 18 cells of 8 columns from column 8. Each band
  has one colour; the top band is red (200, 72, 72), like the paddle.
* The paddle is rows 189–192, red, 16 px wide (12 px once the ball has hit the top wall).
  It can slide 8 px *under* the right wall, and rows 189–194 of the right wall are red as
  well, so only columns ≤ 151 of the paddle are visible; ``paddle_right`` is the visible edge.
* The ball is 2×4 px. Outside the brick rows it is red; **inside the brick rows it takes the
  colour of the band it is in** (the Atari draws it with the playfield colour), so it is
  invisible over an intact brick and visible in the holes. From row 92 up it is drawn one
  row higher than below (5 rows tall where it straddles rows 92/93). It disappears in the
  side walls (a ball at the left wall shows one column) and below row 194.

So the parser takes the red channel (every object has R > 0, the background is 0) of the
field, removes what is *not* the ball — intact brick cells (a cell whose top row is coloured
across its 8 columns), the paddle (the longest run of columns that are red in all four paddle
rows) — and what is left is the ball. Everything is a handful of numpy operations on a 164×144
array (~40 µs). One ambiguity is left: a ball exactly level with the paddle rows and touching
its side merges with it (the paddle reads 2 px wider, no ball); the ball is lost by then.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FRAME_SHAPE: tuple[int, int, int] = (210, 160, 3)

FIELD_LEFT, FIELD_RIGHT = 8, 151
"""First and last column of the play field (inclusive); the walls are outside."""
FIELD_TOP, FIELD_BOTTOM = 32, 194
"""First row under the top wall; last row where any part of the ball can still be drawn."""
BRICK_TOP, BRICK_BOTTOM = 57, 92
"""Rows of the brick wall (inclusive): six bands of BRICK_H rows."""
BRICK_H, BRICK_W = 6, 8
PADDLE_TOP, PADDLE_BOTTOM = 189, 192
"""Rows of the paddle (inclusive)."""
BALL_W, BALL_H = 2, 4

_B0, _B1 = BRICK_TOP - FIELD_TOP, BRICK_BOTTOM + 1 - FIELD_TOP
_P0, _P1 = PADDLE_TOP - FIELD_TOP, PADDLE_BOTTOM + 1 - FIELD_TOP
_N_BANDS = (BRICK_BOTTOM + 1 - BRICK_TOP) // BRICK_H
_N_CELLS = (FIELD_RIGHT + 1 - FIELD_LEFT) // BRICK_W
# Near the bricks the ball is drawn one row taller (5 rows): allow that plus one.
_MAX_BALL_H, _MAX_BALL_W = BALL_H + 1, BALL_W
_ALL_LIT = np.uint64(0x0101010101010101)  # eight True bytes


@dataclass(frozen=True, slots=True)
class Frame:
    """What :func:`parse_frame` found, in raw-frame pixels (x = column, y = row).

    ``ball_x`` / ``ball_y`` are the centre of the ball's *visible* pixels (a ball fully in the
    open field at columns 75–76, rows 125–128 is at ``(75.5, 126.5)``);
    None when no ball is visible (before a serve, after a lost life, inside a wall, behind an
    intact brick). ``paddle_left`` / ``paddle_right`` are the paddle's first and last visible
    columns (inclusive); None only if no paddle is drawn.
    """

    ball_x: float | None = None
    ball_y: float | None = None
    paddle_left: int | None = None
    paddle_right: int | None = None

    @property
    def ball_visible(self) -> bool:
        return self.ball_x is not None

    @property
    def paddle_center(self) -> float | None:
        if self.paddle_left is None or self.paddle_right is None:
            return None
        return (self.paddle_left + self.paddle_right) / 2

    @property
    def paddle_width(self) -> int | None:
        if self.paddle_left is None or self.paddle_right is None:
            return None
        return self.paddle_right - self.paddle_left + 1


def _check(rgb: object) -> npt.NDArray[np.uint8]:
    if not isinstance(rgb, np.ndarray) or rgb.shape != FRAME_SHAPE or rgb.dtype != np.uint8:
        shape = getattr(rgb, "shape", None)
        raise ValueError(
            f"parse_frame expects a raw ALE Breakout frame, a uint8 array of shape {FRAME_SHAPE}, "
            f"got {type(rgb).__name__} with shape {shape} ({getattr(rgb, 'dtype', '')}); pass "
            f"info['rgb'] from "
            f"envs_breakout.make_env (the agent's observation is the downscaled grey stack)"
        )
    return rgb


def _longest_run(cols: npt.NDArray[np.bool_]) -> tuple[int, int] | None:
    """First and last index of the longest run of True (the earliest of equal runs)."""
    idx = np.flatnonzero(cols)
    if idx.size == 0:
        return None
    if idx[-1] - idx[0] + 1 == idx.size:  # one run: the common case
        return int(idx[0]), int(idx[-1])
    breaks = np.flatnonzero(np.diff(idx) > 1)
    starts = np.concatenate(([0], breaks + 1))
    ends = np.concatenate((breaks, [idx.size - 1]))
    k = int(np.argmax(ends - starts))
    return int(idx[starts[k]]), int(idx[ends[k]])


def _cluster(idx: npt.NDArray[np.intp]) -> tuple[int, int]:
    """The run of indices (gaps of at most 1) around the median: the ball, not stray pixels."""
    breaks = np.flatnonzero(np.diff(idx) > 2)
    starts = np.concatenate(([0], breaks + 1))
    ends = np.concatenate((breaks, [idx.size - 1]))
    mid = idx.size // 2
    k = int(np.searchsorted(ends, mid))
    return int(idx[starts[k]]), int(idx[ends[k]])


def parse_frame(rgb: npt.NDArray[np.uint8]) -> Frame:
    """Locate the ball and the paddle in a raw RGB frame (see the module doc for how).

    Raises ValueError for anything that is not a 210×160×3 frame.
    """
    red = _check(rgb)[FIELD_TOP:FIELD_BOTTOM + 1, FIELD_LEFT:FIELD_RIGHT + 1, 0]
    lit = red != 0  # a fresh, contiguous bool array we may edit

    # Paddle: columns red in all four paddle rows (the ball is at most 2 of them wide).
    run = _longest_run(lit[_P0:_P1].all(axis=0))
    paddle: tuple[int, int] | None = None
    if run is not None:
        lo, hi = run
        lit[_P0:_P1, lo:hi + 1] = False
        paddle = (lo + FIELD_LEFT, hi + FIELD_LEFT)

    # Bricks: a cell is intact iff one of its rows is coloured across all 8 columns (the
    # ball is 2 px wide, so it never fills one); intact cells hide the ball, so clear them.
    # (Viewing 8 bools as one uint64 tests a whole cell row at once.)
    tops = lit[_B0:_B1:BRICK_H].view(np.uint64) == _ALL_LIT
    if tops.any():
        cells = lit[_B0:_B1].reshape(_N_BANDS, BRICK_H, _N_CELLS, BRICK_W)
        cells &= ~tops[:, None, :, None]  # a view of ``lit``: edits it in place

    rows = np.flatnonzero(lit.view(np.uint64).any(axis=1))
    ball_x: float | None = None
    ball_y: float | None = None
    if rows.size:
        y0, y1 = int(rows[0]), int(rows[-1])
        if y1 - y0 > _MAX_BALL_H:
            y0, y1 = _cluster(rows)
        cols = np.flatnonzero(lit[y0:y1 + 1].any(axis=0))
        x0, x1 = int(cols[0]), int(cols[-1])
        if x1 - x0 > _MAX_BALL_W:
            x0, x1 = _cluster(cols)
        ball_x = (x0 + x1) / 2 + FIELD_LEFT
        ball_y = (y0 + y1) / 2 + FIELD_TOP
    if paddle is None:
        return Frame(ball_x, ball_y)
    return Frame(ball_x, ball_y, paddle[0], paddle[1])
