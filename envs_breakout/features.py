"""Breakout state features for knowledge functions and YAML rules.

Every feature reads the env's ``info`` (see :func:`envs_breakout.make_env`), never the agent's
downscaled observation: ``info["rgb"]`` is the raw frame the step ended on, ``info["prev_rgb"]``
the one the previous step ended on (None right after a reset). Keeping the previous frame *in
the state* makes velocities plain functions of the state — no hidden memory in a feature that
would break when the tutor is asked about states out of order (replay, tests, evaluation).

The tutor computes each feature at most once per state, so :data:`frame` (the parse of the
current frame) is shared by every feature and function that reads it.

Coordinates are raw-frame pixels (x = column 0–159, y = row 0–209, y grows downwards);
velocities are pixels per agent step (4 emulator frames in both presets). A feature is None
where it is undefined: no ball on screen, no previous frame.

``landing_x`` is only defined while the ball comes **down** (``ball_dy > 0``) and is still
above the paddle: a rising ball will hit bricks or the ceiling first, and predicting those
bounces would need the brick layout — a knowledge function that wants a target while the ball
rises can fall back on ``ball_x`` (as :func:`envs_breakout.knowledge.landing_point` does).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import knowfn
from envs_breakout.frame import (
    BALL_H,
    FIELD_LEFT,
    FIELD_RIGHT,
    PADDLE_TOP,
    Frame,
    parse_frame,
)

#: The ball centre's row when the paddle sends it back: its bottom row is just above the paddle.
CATCH_Y: float = PADDLE_TOP - (BALL_H + 1) / 2
#: The ball centre's range between the walls. It turns with one column inside a wall (its
#: first column runs from 7 to 151, measured), so these are one column wider than the field.
BALL_X_MIN: float = FIELD_LEFT - 0.5
BALL_X_MAX: float = FIELD_RIGHT + 0.5


def _frame_of(info: Mapping[str, Any] | None, key: str) -> Frame | None:
    if info is None or key not in info:
        raise KeyError(
            f"Breakout features read the raw frame from info[{key!r}], but the info mapping "
            f"has {sorted(info) if info is not None else None}; build the env with "
            f"envs_breakout.make_env(), which puts 'rgb' and 'prev_rgb' into info"
        )
    rgb = info[key]
    return None if rgb is None else parse_frame(rgb)


@knowfn.feature
def frame(info: Mapping[str, Any]) -> Frame | None:
    """The parse of the current raw frame (ball and paddle), shared by all other features."""
    return _frame_of(info, "rgb")


@knowfn.feature
def prev_frame(info: Mapping[str, Any]) -> Frame | None:
    """The parse of the previous step's frame; None right after a reset."""
    return _frame_of(info, "prev_rgb")


@knowfn.feature
def ball_x(frame: Frame | None) -> float | None:
    """Column of the ball's centre; None when no ball is visible."""
    return None if frame is None else frame.ball_x


@knowfn.feature
def ball_y(frame: Frame | None) -> float | None:
    """Row of the ball's centre (grows downwards); None when no ball is visible."""
    return None if frame is None else frame.ball_y


@knowfn.feature
def ball_visible(frame: Frame | None) -> bool:
    """Whether a ball is on screen (False before a serve, after a lost life, in a wall)."""
    return frame is not None and frame.ball_x is not None


@knowfn.feature
def ball_dx(frame: Frame | None, prev_frame: Frame | None) -> float | None:
    """Horizontal ball velocity (px per step, + = right); None unless seen in both frames."""
    if frame is None or prev_frame is None or frame.ball_x is None or prev_frame.ball_x is None:
        return None
    return frame.ball_x - prev_frame.ball_x


@knowfn.feature
def ball_dy(frame: Frame | None, prev_frame: Frame | None) -> float | None:
    """Vertical ball velocity (px per step, + = down); None unless seen in both frames."""
    if frame is None or prev_frame is None or frame.ball_y is None or prev_frame.ball_y is None:
        return None
    return frame.ball_y - prev_frame.ball_y


@knowfn.feature
def paddle_left(frame: Frame | None) -> int | None:
    """First visible column of the paddle."""
    return None if frame is None else frame.paddle_left


@knowfn.feature
def paddle_right(frame: Frame | None) -> int | None:
    """Last visible column of the paddle (it can slide 8 px under the right wall)."""
    return None if frame is None else frame.paddle_right


@knowfn.feature
def paddle_center(frame: Frame | None) -> float | None:
    """Centre column of the visible paddle."""
    return None if frame is None else frame.paddle_center


@knowfn.feature
def paddle_dx(frame: Frame | None, prev_frame: Frame | None) -> float | None:
    """How far the paddle's centre moved in the last step (px, + = right).

    The paddle lags its controls by about half a step: after a move it glides on by about
    half this amount, which is why guides lead their aim by ``paddle_dx / 2``.
    """
    if frame is None or prev_frame is None:
        return None
    now, before = frame.paddle_center, prev_frame.paddle_center
    return None if now is None or before is None else now - before


def predict_landing(x: float, y: float, dx: float, dy: float) -> float | None:
    """The ball centre's column when it reaches the paddle, bouncing off the side walls.

    None unless the ball moves down and is still above the paddle. The walls fold the
    straight-line prediction back into ``[BALL_X_MIN, BALL_X_MAX]``.
    """
    if dy <= 0 or y > CATCH_Y:
        return None
    straight = x + dx * (CATCH_Y - y) / dy
    width = BALL_X_MAX - BALL_X_MIN
    m = (straight - BALL_X_MIN) % (2 * width)
    return BALL_X_MIN + (m if m <= width else 2 * width - m)


@knowfn.feature
def landing_x(ball_x: float | None, ball_y: float | None, ball_dx: float | None,
              ball_dy: float | None) -> float | None:
    """Predicted column where the falling ball meets the paddle row (wall bounces included).

    None while the ball rises (bricks decide where it comes back), once it is below the
    paddle's top, or when it is not visible in this frame and the previous one.
    """
    if ball_x is None or ball_y is None or ball_dx is None or ball_dy is None:
        return None
    return predict_landing(ball_x, ball_y, ball_dx, ball_dy)


@knowfn.feature
def lives(info: Mapping[str, Any]) -> int | None:
    """Lives left (ALE's count, 5 at the start of a game)."""
    value = info.get("lives") if info is not None else None
    return None if value is None else int(value)


#: Every feature of this module, for ``knowfn.Tutor(..., features=FEATURES)``.
FEATURES: tuple[knowfn.Feature, ...] = (
    frame, prev_frame, ball_x, ball_y, ball_visible, ball_dx, ball_dy, paddle_left,
    paddle_right, paddle_center, paddle_dx, landing_x, lives,
)
