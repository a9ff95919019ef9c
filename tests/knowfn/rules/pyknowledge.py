"""Python features and knowledge functions that rule files in these tests import or mirror.

``obs`` is ``[ball_x, paddle_left, paddle_right]`` with a negative ``ball_x`` meaning "no ball".
The guides and constrains here are the Python twins of ``good/breakout_like.yaml``; the
equivalence test checks that both give the same advice.
"""

from __future__ import annotations

from typing import Any

import knowfn
from knowfn.errors import Undefined

ACTIONS = ["NOOP", "FIRE", "RIGHT", "LEFT"]


@knowfn.feature
def ball_x(obs: Any) -> float | None:
    return None if obs[0] < 0 else obs[0]


@knowfn.feature
def paddle_left(obs: Any) -> float:
    return obs[1]


@knowfn.feature
def paddle_right(obs: Any) -> float:
    return obs[2]


@knowfn.feature
def paddle_width(paddle_left: float, paddle_right: float) -> float:
    return paddle_right - paddle_left


def _need(*values: Any) -> None:
    if any(v is None for v in values):
        raise Undefined("a feature is None")


# -- the Python twins of good/breakout_like.yaml ------------------------------------------------
@knowfn.feature
def paddle_center(paddle_left: float, paddle_right: float) -> float | None:
    if paddle_left is None or paddle_right is None:
        return None
    return (paddle_left + paddle_right) / 2


@knowfn.guide(actions=ACTIONS)
def serve(ball_x: float | None) -> str | None:
    return "FIRE" if ball_x is None else None


@knowfn.guide(actions=ACTIONS)
def chase_left(ball_x: float | None, paddle_left: float) -> str | None:
    _need(ball_x, paddle_left)
    return "LEFT" if ball_x < paddle_left else None  # type: ignore[operator]


@knowfn.guide(actions=ACTIONS, weight=2.0)
def chase_right(ball_x: float | None, paddle_right: float) -> dict[str, float] | None:
    _need(ball_x, paddle_right)
    return {"RIGHT": 2.0, "NOOP": 0.5} if ball_x > paddle_right else None  # type: ignore[operator]


@knowfn.guide(actions=ACTIONS, weight=0.5)
def centred(ball_x: float | None, paddle_center: float | None,
            paddle_width: float) -> dict[str, float] | None:
    _need(ball_x, paddle_center, paddle_width)
    if abs(ball_x - paddle_center) <= paddle_width / 4:  # type: ignore[operator]
        return {"NOOP": 1.0, "FIRE": 1.0}
    return None


@knowfn.constrain(actions=ACTIONS)
def wall_left(paddle_left: float) -> list[str] | None:
    _need(paddle_left)
    return ["LEFT"] if paddle_left <= 0 else None


@knowfn.constrain(actions=ACTIONS)
def wall_right(obs: Any) -> list[str] | None:
    return ["NOOP", "FIRE", "LEFT"] if obs[2] >= 150 else None
