"""parse_frame on real frames, checked against the game's RAM (see recording.py)."""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import pytest

from envs_breakout import Frame, parse_frame
from envs_breakout.frame import (
    FIELD_BOTTOM,
    FIELD_LEFT,
    FIELD_RIGHT,
    FIELD_TOP,
    PADDLE_BOTTOM,
    PADDLE_TOP,
)
from tests.envs_breakout.recording import Record

FULL, NARROW = 16, 12


def _intact(rgb: npt.NDArray[np.uint8], row: int, col: int) -> bool:
    """Whether (row, col) lies in a brick cell whose 6×8 pixels are all coloured."""
    if not 57 <= row <= 92:
        return False
    r0, c0 = 57 + (row - 57) // 6 * 6, 8 + (col - 8) // 8 * 8
    return bool((rgb[r0:r0 + 6, c0:c0 + 8, 0] != 0).all())


def _on_paddle(rec: Record, row: int, col: int) -> bool:
    """Same colour as the ball: a ball pixel on the paddle is invisible."""
    return PADDLE_TOP <= row <= PADDLE_BOTTOM and rec.paddle_left <= col <= rec.paddle_right


def expected_ball(rec: Record) -> tuple[float, float] | None:
    """Centre of the ball pixels that RAM says are drawn and that nothing hides."""
    if not rec.ball_in_play:
        return None
    seen = [(r, c) for r, c in rec.ball_pixels()
            if FIELD_LEFT <= c <= FIELD_RIGHT and FIELD_TOP <= r <= FIELD_BOTTOM
            and not _intact(rec.rgb, r, c) and not _on_paddle(rec, r, c)]
    if not seen:
        return None
    rows, cols = [r for r, _ in seen], [c for _, c in seen]
    return (min(cols) + max(cols)) / 2, (min(rows) + max(rows)) / 2


def _merged_with_paddle(rec: Record) -> bool:
    """The one ambiguous case: a ball level with the paddle rows and touching the paddle."""
    x, y = rec.ball_xy
    return y == PADDLE_TOP and (x + 2 == rec.paddle_left or x - 1 == rec.paddle_right)


def test_ball_matches_the_ram_oracle_on_every_frame(game: list[Record]) -> None:
    wrong = []
    for rec in game:
        if _merged_with_paddle(rec):
            continue
        f = parse_frame(rec.rgb)
        got = None if f.ball_x is None else (f.ball_x, f.ball_y)
        if got != expected_ball(rec):
            wrong.append((rec.step, rec.ball_xy, got, expected_ball(rec)))
    assert not wrong, f"{len(wrong)} frames disagree, first: {wrong[:5]}"
    merged = sum(_merged_with_paddle(r) for r in game)
    assert merged <= 3


def test_paddle_matches_the_ram_oracle(game: list[Record]) -> None:
    for rec in game:
        if _merged_with_paddle(rec):
            continue
        f = parse_frame(rec.rgb)
        assert f.paddle_left == rec.paddle_left, rec.step
        assert f.paddle_right is not None
        # The part under the right wall (columns > 151) is not visible.
        assert f.paddle_right == min(rec.paddle_right, FIELD_RIGHT), rec.step


def _count(game: list[Record], pred: object) -> int:
    return sum(1 for r in game if pred(r))  # type: ignore[operator]


def test_the_recording_holds_the_special_cases(game: list[Record]) -> None:
    """If the player changes and a case disappears, the oracle tests above lose teeth."""
    cases = {
        "before the first FIRE": lambda r: r.step < 27 and not r.ball_in_play,
        "after a lost life": lambda r: r.step > 27 and not r.ball_in_play and r.lives < 5,
        "ball hidden by intact bricks": lambda r: r.ball_in_play and r.ball_xy[1] < 93
        and expected_ball(r) is None,
        "ball partly hidden by bricks": lambda r: r.ball_in_play and 57 <= r.ball_xy[1] <= 92
        and expected_ball(r) is not None
        and any(_intact(r.rgb, y, x) for y, x in r.ball_pixels()),
        "ball above the bricks": lambda r: r.ball_in_play and 32 <= r.ball_xy[1] <= 50,
        "ball in the left wall": lambda r: r.ball_in_play and r.ball_xy[0] < FIELD_LEFT,
        "ball inside the right wall": lambda r: r.ball_in_play and r.ball_xy[0] > FIELD_RIGHT,
        "ball at the right wall": lambda r: r.ball_in_play and r.ball_xy[0] == FIELD_RIGHT - 1,
        "ball below the paddle top": lambda r: r.ball_in_play and r.ball_xy[1] > PADDLE_TOP,
        "paddle at the left wall": lambda r: r.paddle_left == FIELD_LEFT,
        "paddle under the right wall": lambda r: r.paddle_left == 144,
        "narrow paddle": lambda r: r.paddle_width == NARROW,
        "narrow paddle at the right wall": lambda r: r.paddle_width == NARROW
        and r.paddle_right >= FIELD_RIGHT,
    }
    missing = [name for name, pred in cases.items() if _count(game, pred) == 0]
    assert not missing, f"the recording lacks: {missing}"


def test_no_ball_before_the_serve_and_after_a_lost_life(game: list[Record]) -> None:
    idle = [r for r in game if not r.ball_in_play]
    assert any(r.step == 0 for r in idle) and any(r.lives < 5 for r in idle)
    for r in idle:
        f = parse_frame(r.rgb)
        assert f.ball_x is None and f.ball_y is None and not f.ball_visible
        assert f.paddle_left is not None


def test_the_paddle_narrows_after_the_ball_reaches_the_top(game: list[Record]) -> None:
    first = next(i for i, r in enumerate(game) if r.paddle_width == NARROW)
    top = min(r.ball_xy[1] for r in game[:first] if r.ball_in_play)
    assert top <= 33, "the ball must have touched the top wall (rows 17–31) before"
    assert all(r.paddle_width == FULL for r in game[:first])
    f = parse_frame(game[first].rgb)
    assert f.paddle_width == NARROW or f.paddle_right == FIELD_RIGHT


def test_parse_does_not_touch_its_input(game: list[Record]) -> None:
    rgb = game[500].rgb
    before = rgb.copy()
    parse_frame(rgb)
    assert np.array_equal(rgb, before)


def test_synthetic_frames() -> None:
    black = np.zeros((210, 160, 3), np.uint8)
    assert parse_frame(black) == Frame()
    frame = black.copy()
    frame[189:193, 40:56] = (200, 72, 72)  # paddle
    frame[120:124, 70:72] = (200, 72, 72)  # ball
    f = parse_frame(frame)
    assert (f.ball_x, f.ball_y, f.paddle_left, f.paddle_right) == (70.5, 121.5, 40, 55)
    assert f.paddle_center == 47.5 and f.paddle_width == 16


@pytest.mark.parametrize("bad", [np.zeros((105, 105), np.uint8), np.zeros((4, 84, 84)),
                                 [[0] * 160] * 210])
def test_bad_input_says_what_was_expected(bad: object) -> None:
    with pytest.raises(ValueError, match=r"210, 160, 3.*info\['rgb'\]"):
        parse_frame(bad)  # type: ignore[arg-type]
