"""The paper's Breakout knowledge as Python knowledge functions (``rules/breakout.yaml`` holds
the same knowledge as YAML rules, and the tests check that both advise identically).

* :func:`follow_ball` — Listing 1 of the paper: FIRE when there is no ball, move toward the
  ball when it is not above the paddle. Where Listing 1 falls through to FIRE with the ball
  above the paddle, this guide abstains: during play FIRE does nothing, so "no opinion" says
  the same honestly and lets other guides decide (the coverage column then means something).
* :func:`landing_point` — move the paddle under the point where the falling ball will reach
  the paddle row (the ``landing_x`` feature, walls included); while the ball rises, under the
  ball. The paddle lags its controls by about half a step and every press moves it ~22 px,
  so the guide aims with a lead of ``LEAD × paddle_dx`` and holds still (NOOP) inside a dead
  band of ``DEAD_BAND`` px: a tighter band makes it oscillate around the target and miss.
  Its prior weight (2) makes it outvote ``follow_ball`` where both speak.
* :func:`wall` — the constrain from the paper's future work: no LEFT with the paddle at the
  left wall, no RIGHT at the right wall (both would be wasted steps).
"""

from __future__ import annotations

import knowfn
from envs_breakout.features import FEATURES
from envs_breakout.frame import FIELD_LEFT, FIELD_RIGHT

#: Breakout's minimal action set, in ALE's order (index = action id).
ACTIONS: tuple[str, ...] = ("NOOP", "FIRE", "RIGHT", "LEFT")

DEAD_BAND: float = 9.0
"""Hold still while the aim is within this many px of the target (the paddle is 16 wide)."""
LEAD: float = 0.5
"""Aim where the paddle will stop: its centre plus this fraction of its last step's move."""


@knowfn.guide(actions=ACTIONS, weight=1.0, tags=("paper",), features=FEATURES)
def follow_ball(ball_x: float | None, paddle_left: int | None,
                paddle_right: int | None) -> str | None:
    """Listing 1: serve when there is no ball, else move toward the ball's column."""
    if ball_x is None:
        return "FIRE"
    if paddle_left is None or paddle_right is None:
        return None
    if ball_x < paddle_left:
        return "LEFT"
    if ball_x > paddle_right:
        return "RIGHT"
    return None


@knowfn.guide(actions=ACTIONS, weight=2.0, features=FEATURES)
def landing_point(ball_x: float | None, landing_x: float | None, paddle_center: float | None,
                  paddle_dx: float | None) -> str | None:
    """Move under the predicted landing point (under the ball while it rises); serve if none."""
    if ball_x is None:
        return "FIRE"
    if paddle_center is None:
        return None
    target = landing_x if landing_x is not None else ball_x
    miss = target - (paddle_center + LEAD * (paddle_dx if paddle_dx is not None else 0.0))
    if miss > DEAD_BAND:
        return "RIGHT"
    if miss < -DEAD_BAND:
        return "LEFT"
    return "NOOP"


@knowfn.constrain(actions=ACTIONS, tags=("paper",), features=FEATURES)
def wall(paddle_left: int | None, paddle_right: int | None) -> list[str] | None:
    """No LEFT at the left wall, no RIGHT at the right wall (the paper's future work)."""
    forbidden = []
    if paddle_left is not None and paddle_left <= FIELD_LEFT:
        forbidden.append("LEFT")
    if paddle_right is not None and paddle_right >= FIELD_RIGHT:
        forbidden.append("RIGHT")
    return forbidden or None


#: The paper's tutor: Listing 1 and the wall constrain.
PAPER: tuple[knowfn.KnowledgeFunction, ...] = (follow_ball, wall)
#: Everything in this module (what ``rules/breakout.yaml`` also holds).
ALL: tuple[knowfn.KnowledgeFunction, ...] = (follow_ball, landing_point, wall)


def tutor(functions: tuple[knowfn.KnowledgeFunction, ...] = ALL, **options: object) -> knowfn.Tutor:
    """A Tutor over ``functions`` with this package's features (options go to the Tutor)."""
    return knowfn.Tutor(functions, features=FEATURES, **options)  # type: ignore[arg-type]
