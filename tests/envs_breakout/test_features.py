"""Features on real frames: velocities from info's previous frame, the landing prediction."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from envs_breakout import features as feats
from envs_breakout.frame import FIELD_LEFT, FIELD_RIGHT, PADDLE_TOP, parse_frame
from tests.envs_breakout.recording import Record


def _values(info: dict[str, object]) -> dict[str, object]:
    """Evaluate every feature the way the tutor does: each once, dependencies first."""
    v: dict[str, object] = {"info": info}
    for feat in feats.FEATURES:
        v[feat.name] = feat(*(v[p] for p in feat.params))
    return v


def _open(rec: Record) -> bool:
    x, y = rec.ball_xy
    return rec.ball_in_play and x >= FIELD_LEFT and x + 1 <= FIELD_RIGHT and 94 <= y <= 184


def test_positions_and_velocities_follow_the_ram(game: list[Record]) -> None:
    checked = 0
    for prev, rec in itertools.pairwise(game):
        if not (_open(prev) and _open(rec)):
            continue
        v = _values(rec.info)
        (x0, y0), (x1, y1) = prev.ball_xy, rec.ball_xy
        assert (v["ball_x"], v["ball_y"]) == (x1 + 0.5, y1 + 1.5)
        assert (v["ball_dx"], v["ball_dy"]) == (x1 - x0, y1 - y0), rec.step
        assert v["ball_visible"] is True
        checked += 1
    assert checked > 500


def test_paddle_features(game: list[Record]) -> None:
    for prev, rec in itertools.pairwise(game[100:401]):
        v = _values(rec.info)
        f = parse_frame(rec.rgb)
        assert v["paddle_left"] == f.paddle_left and v["paddle_right"] == f.paddle_right
        assert v["paddle_center"] == f.paddle_center
        assert v["paddle_dx"] == f.paddle_center - parse_frame(prev.rgb).paddle_center  # type: ignore[operator]
        assert v["lives"] == rec.lives


def test_after_reset_and_without_a_ball_velocities_are_none(game: list[Record]) -> None:
    v = _values(game[0].info)
    assert v["prev_frame"] is None and v["ball_dx"] is None and v["paddle_dx"] is None
    assert v["ball_x"] is None and v["ball_visible"] is False and v["landing_x"] is None
    assert v["paddle_left"] is not None
    idle = [r for r in game if not r.ball_in_play]
    assert all(_values(r.info)["ball_dy"] is None for r in idle)


def test_landing_x_predicts_where_the_ball_reaches_the_paddle(game: list[Record]) -> None:
    """Compare each prediction with where the ball (RAM) really was at the paddle row."""
    errors = []
    for i, rec in enumerate(game[1:], 1):
        v = _values(rec.info)
        dy = v["ball_dy"]
        if dy is None:
            assert v["landing_x"] is None
            continue
        if dy <= 0:  # rising: undefined by design
            assert v["landing_x"] is None
            continue
        if v["landing_x"] is None or not _open(rec) or not _open(game[i - 1]):
            continue
        # Where the ball is when its bottom reaches the row above the paddle (unless
        # something else sent it back up first).
        last_y = rec.ball_xy[1]
        for later in game[i:i + 60]:
            x, y = later.ball_xy
            if not later.ball_in_play or y < last_y:
                break
            last_y = y
            if y + 3 >= PADDLE_TOP - 1:
                errors.append(abs(v["landing_x"] - (x + 0.5)))  # type: ignore[operator]
                break
    assert len(errors) > 200
    # The ball moves in whole steps, so it reaches the row up to one step late: a few px.
    assert np.median(errors) <= 2.0 and np.percentile(errors, 90) <= 6.0


@pytest.mark.parametrize(("x", "dx", "want"), [
    (80.0, 0.0, 80.0),      # straight down
    (80.0, 2.0, 80.0 + 2 * 30),
    (140.0, 4.0, 2 * feats.BALL_X_MAX - (140.0 + 4 * 30)),   # one bounce off the right wall
    (20.0, -4.0, 2 * feats.BALL_X_MIN - (20.0 - 4 * 30)),    # one bounce off the left wall
])
def test_predict_landing_bounces_off_the_walls(x: float, dx: float, want: float) -> None:
    y = feats.CATCH_Y - 30.0  # 30 steps above the paddle at dy = 1
    assert feats.predict_landing(x, y, dx, 1.0) == pytest.approx(want)


def test_predict_landing_is_none_going_up_or_too_late() -> None:
    assert feats.predict_landing(80.0, 100.0, 2.0, -4.0) is None
    assert feats.predict_landing(80.0, 100.0, 2.0, 0.0) is None
    assert feats.predict_landing(80.0, feats.CATCH_Y + 1, 2.0, 4.0) is None
    many = [feats.predict_landing(80.0, 40.0, dx, 1.0) for dx in np.linspace(-9, 9, 37)]
    assert all(p is not None and feats.BALL_X_MIN <= p <= feats.BALL_X_MAX for p in many)


def test_a_plain_gym_info_gets_a_clear_error() -> None:
    with pytest.raises(KeyError, match=r"info\['rgb'\].*envs_breakout\.make_env"):
        feats.frame({"lives": 5})
