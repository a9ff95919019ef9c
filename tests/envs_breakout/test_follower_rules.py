"""Issue 15's rule files: rules/breakout-follower.yaml (the deliberately imperfect Breakout
tutor) and rules/mountaincar.yaml (the velocity rule of the handover-dip check)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import knowfn
from envs_breakout import knowledge as kb
from knowfn.cli import main
from tests.envs_breakout.recording import Record

ROOT = Path(__file__).resolve().parents[2]
FOLLOWER = ROOT / "rules" / "breakout-follower.yaml"
BREAKOUT = ROOT / "rules" / "breakout.yaml"
MOUNTAINCAR = ROOT / "rules" / "mountaincar.yaml"


def _advice(tutor: knowfn.Tutor, game: list[Record]) -> list[tuple[object, ...]]:
    out: list[tuple[object, ...]] = []
    for rec in game:
        a = tutor.advise(None, rec.info)
        out.append((a.action, tuple(np.round(a.weights, 12)), tuple(a.mask.tolist())))
    return out


@pytest.mark.parametrize("path", [FOLLOWER, MOUNTAINCAR])
def test_the_rule_files_check(path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", str(path)]) == 0, capsys.readouterr().err


def test_the_follower_is_listing_1_and_the_wall_only() -> None:
    rules = knowfn.load_rules(FOLLOWER)
    assert [r.name for r in rules] == ["serve", "chase_left", "chase_right", "wall_left",
                                       "wall_right"]
    # the same rules, word for word, as rules/breakout.yaml's paper part: no landing point
    paper = {r.name: r for r in knowfn.load_rules(BREAKOUT)
             if set(r.tags) & {"follow_ball", "wall"}}
    assert set(paper) == {r.name for r in rules}
    assert not any("landing_point" in r.tags for r in rules)


def test_the_follower_advises_as_the_python_paper_tutor(game: list[Record]) -> None:
    """envs_breakout.knowledge.PAPER (Listing 1 + wall) and the follower file agree on every
    state of a real game, guide and masks."""
    ya = _advice(knowfn.Tutor(knowfn.load_rules(FOLLOWER), actions=kb.ACTIONS, seed=3), game)
    py = _advice(kb.tutor(kb.PAPER, seed=3), game)
    diff = [(i, p, y) for i, (p, y) in enumerate(zip(py, ya, strict=True)) if p != y]
    assert not diff, f"{len(diff)} states differ, first: {diff[:3]}"
    assert {a[0] for a in ya} >= {1, 2, 3}  # FIRE, RIGHT, LEFT all advised


def test_the_follower_is_worse_than_the_full_tutor() -> None:
    """What makes it the "imperfect tutor": it chases the ball instead of its landing point,
    so it loses the deterministic game (66 points, ~1,400 steps) while rules/breakout.yaml
    is still playing at 1,600 steps, and ahead (~90; it ends near 360)."""
    from envs_breakout import make_env

    def play(path: Path, steps: int) -> tuple[float, bool, int]:
        env = make_env("paper", seed=0)
        tutor = knowfn.Tutor(knowfn.load_rules(path), seed=0)
        _, info = env.reset(seed=0)
        total = 0.0
        for n in range(1, steps + 1):
            a = tutor.advise(None, info, record=False).action
            _, r, term, trunc, info = env.step(0 if a is None else a)
            total += float(r)
            if term or trunc:
                return total, True, n
        return total, False, steps

    follower, over, _ = play(FOLLOWER, 1_600)
    assert over and follower > 10
    full, full_over, _ = play(BREAKOUT, 1_600)
    assert not full_over and full > follower


def test_the_velocity_rule_climbs_the_mountain() -> None:
    """Pushing along the velocity reaches the flag within MountainCar's 200 steps."""
    import gymnasium as gym

    tutor = knowfn.Tutor(knowfn.load_rules(MOUNTAINCAR), seed=0)
    assert tutor.actions == ("left", "none", "right")
    env = gym.make("MountainCar-v0")
    for seed in range(3):
        obs, info = env.reset(seed=seed)
        total, over = 0.0, False
        while not over:
            a = tutor.advise(obs, info, record=False).action
            assert a in (0, 2)
            obs, r, term, trunc, info = env.step(a)
            total, over = total + float(r), bool(term or trunc)
        assert term and total > -200, (seed, total)
