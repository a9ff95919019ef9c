"""The paper's knowledge on real frames; the Python functions and rules/breakout.yaml agree."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import knowfn
from envs_breakout import knowledge as kb
from envs_breakout.frame import FIELD_LEFT, FIELD_RIGHT, parse_frame
from tests.envs_breakout.recording import Record

RULES = Path(__file__).resolve().parents[2] / "rules" / "breakout.yaml"
NOOP, FIRE, RIGHT, LEFT = range(4)


@pytest.fixture(scope="module")
def rules() -> list[knowfn.KnowledgeFunction]:
    return knowfn.load_rules(RULES)


def test_follow_ball_is_listing_1(game: list[Record]) -> None:
    seen = set()
    for rec in game:
        f = parse_frame(rec.rgb)
        got = kb.follow_ball(f.ball_x, f.paddle_left, f.paddle_right)
        if f.ball_x is None:
            want = "FIRE"
        elif f.ball_x < f.paddle_left:  # type: ignore[operator]
            want = "LEFT"
        elif f.ball_x > f.paddle_right:  # type: ignore[operator]
            want = "RIGHT"
        else:
            want = None
        assert got == want
        seen.add(got)
    assert seen == {"FIRE", "LEFT", "RIGHT", None}


def test_the_serve_happens_before_the_first_fire_and_after_each_lost_life(
        game: list[Record]) -> None:
    tutor = kb.tutor()
    idle = [r for r in game if not r.ball_in_play]
    assert len({r.lives for r in idle}) >= 5
    for rec in idle:
        assert tutor.advise(None, rec.info).action == FIRE


def test_wall_constrain_on_real_frames(game: list[Record]) -> None:
    counts = {"LEFT": 0, "RIGHT": 0, "none": 0}
    for rec in game:
        f = parse_frame(rec.rgb)
        got = kb.wall(f.paddle_left, f.paddle_right)
        if rec.paddle_left == FIELD_LEFT:
            assert got == ["LEFT"]
            counts["LEFT"] += 1
        elif rec.paddle_right >= FIELD_RIGHT:
            assert got == ["RIGHT"]
            counts["RIGHT"] += 1
        else:
            assert got is None
            counts["none"] += 1
    assert min(counts.values()) > 20


def test_landing_point_holds_inside_the_dead_band() -> None:
    g = kb.landing_point
    assert g(ball_x=None, landing_x=None, paddle_center=80.0, paddle_dx=0.0) == "FIRE"
    assert g(ball_x=50.0, landing_x=None, paddle_center=None, paddle_dx=None) is None
    assert g(ball_x=100.0, landing_x=80.0 + kb.DEAD_BAND, paddle_center=80.0,
             paddle_dx=0.0) == "NOOP"
    assert g(ball_x=100.0, landing_x=80.0 + kb.DEAD_BAND + 1, paddle_center=80.0,
             paddle_dx=0.0) == "RIGHT"
    # Gliding right by ~11 px already: hold still rather than push on.
    assert g(ball_x=100.0, landing_x=95.0, paddle_center=80.0, paddle_dx=22.0) == "NOOP"
    # Rising ball (no landing point): go under the ball.
    assert g(ball_x=20.0, landing_x=None, paddle_center=80.0, paddle_dx=0.0) == "LEFT"


def test_landing_point_aims_at_the_landing_point_on_real_frames(game: list[Record]) -> None:
    tutor = kb.tutor((kb.landing_point,))
    acts = [tutor.advise(None, r.info).action for r in game]
    assert set(acts) == {NOOP, FIRE, RIGHT, LEFT}


def _advice_stream(tutor: knowfn.Tutor, game: list[Record]) -> list[tuple[object, ...]]:
    out = []
    for rec in game:
        a = tutor.advise(None, rec.info)
        out.append((a.action, tuple(np.round(a.weights, 12)), tuple(a.mask.tolist())))
    return out


@pytest.mark.parametrize(("python", "tags"), [
    (kb.ALL, None),
    (kb.PAPER, {"follow_ball", "wall"}),
    ((kb.landing_point, kb.wall), {"landing_point", "wall"}),
])
def test_python_and_yaml_give_identical_advice(
        game: list[Record], rules: list[knowfn.KnowledgeFunction],
        python: tuple[knowfn.KnowledgeFunction, ...], tags: set[str] | None) -> None:
    yaml_fns = [r for r in rules if tags is None or set(r.tags) & tags]
    py = _advice_stream(kb.tutor(python, seed=3), game)
    ya = _advice_stream(knowfn.Tutor(yaml_fns, actions=kb.ACTIONS, seed=3), game)
    diff = [(i, p, y) for i, (p, y) in enumerate(zip(py, ya, strict=True)) if p != y]
    assert not diff, f"{len(diff)} states differ, first: {diff[:3]}"
    assert len({p[0] for p in py}) >= 3


def test_the_rule_file_is_valid() -> None:
    from knowfn.cli import main

    assert main(["check", str(RULES)]) == 0
