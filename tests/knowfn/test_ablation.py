"""The effect of each rule on the tutor's return (issue 16): knowfn.ablation and play --ablate.

The games are real (Gymnasium's CartPole-v1 and MountainCar-v0), capped at 200 steps so that
each ablation takes about a second; the rule files are the ones a user would write
(tests/knowfn/rules/cartpole_mixed.yaml, mountaincar_start_left.yaml).
"""

from __future__ import annotations

import json
import math
import random
import re
from pathlib import Path
from typing import Any

import gymnasium as gym
import pytest

import knowfn
from knowfn.ablation import (
    ABLATION_FILE,
    Ablation,
    Interval,
    RuleEffect,
    ablate,
    game_seed,
    t_interval,
    t_quantile,
)
from knowfn.cli import main
from knowfn.errors import KnowfnError
from knowfn.playing import NoRules, play_game

RULES = Path(__file__).parent / "rules"
CARTPOLE = RULES / "cartpole_mixed.yaml"
MOUNTAINCAR = RULES / "mountaincar_start_left.yaml"


def cartpole() -> Any:
    return gym.make("CartPole-v1")


def by_name(result: Ablation) -> dict[str, RuleEffect]:
    return {r.name: r for r in result.rows}


def cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    capsys.readouterr()
    rc = main(list(argv))
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return rc, out, err


# -- the acceptance cases ---------------------------------------------------------------
def test_cartpole_ablation_ranks_good_above_useless_above_wrong() -> None:
    # fallback "random": with "noop" the fallback is action 0 = left, which is exactly what
    # good_left says, so good_left would change nothing (next test).
    result = ablate(knowfn.load_rules(CARTPOLE), cartpole, episodes=10, seeds=(0, 1, 2),
                    max_steps=200, fallback="random")
    rows = by_name(result)
    assert result.method == "leave-one-out" and result.env == "CartPole-v1"
    assert {r.n for r in result.rows} == {30}
    good = [rows["good_right"], rows["good_left"]]
    useless, wrong = rows["useless_edge"], rows["wrong_push"]
    # separated intervals: every good rule's lies above the useless rule's, which lies above
    # the wrong rule's; the useless rule's covers 0
    assert min(g.lo for g in good) > useless.hi >= 0 >= useless.lo > wrong.hi
    assert [r.name for r in result.sorted_rows()][-2:] == ["useless_edge", "wrong_push"]
    text = str(result)
    assert re.search(r"`wrong_push` lowers the tutor's return by \d+ ± \d+: consider "
                     r"removing it", text)
    assert "`good_right` raises the tutor's return by" in text
    assert max(len(line) for line in text.splitlines()) <= 100


def test_a_rule_that_repeats_the_fallback_changes_no_score() -> None:
    result = ablate(knowfn.load_rules(CARTPOLE), cartpole, episodes=3, seeds=(0, 1),
                    max_steps=100, fallback="noop")
    left = by_name(result)["good_left"]
    assert left.effect == left.lo == left.hi == 0.0
    assert "`good_left` changes no score" in str(result)
    assert by_name(result)["good_right"].effect > 0


def _mean_score(out: str) -> float:
    match = re.search(r"mean score over \d+ games: (-?[\d.]+)", out)
    assert match, out
    return float(match.group(1))


def test_mountaincar_playing_without_start_left_scores_higher(
        capsys: pytest.CaptureFixture[str]) -> None:
    """The issue's manual ablation with --only: the tutor does better without start_left."""
    common = ("play", "--env", "MountainCar-v0", "--rules", str(MOUNTAINCAR), "--episodes",
              "10", "--max-steps", "200")
    rc, with_it, _ = cli(capsys, *common)
    assert rc == 0
    rc, without, _ = cli(capsys, *common, "--only", "push_right,push_left")
    assert rc == 0
    assert _mean_score(without) > _mean_score(with_it) + 10


def test_play_ablate_finds_start_left_harmful(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    rc, out, err = cli(capsys, "play", "--env", "MountainCar-v0", "--rules", str(MOUNTAINCAR),
                       "--ablate", "--episodes", "10", "--max-steps", "200",
                       "--save", str(tmp_path))
    assert rc == 0, err
    assert re.search(r"`start_left` lowers the tutor's return by \d+ ± \d+: consider "
                     r"removing it", out)
    assert "game 1:" not in out  # the table replaces the per-game list
    assert "without 'start_left'" in err  # progress goes to stderr
    saved = Ablation.load(tmp_path)  # a folder: its ablation.json
    start_left = by_name(saved)["start_left"]
    assert start_left.hi < 0 and start_left.n == 30
    assert saved.seeds == (0, 1, 2) and saved.episodes == 10 and saved.sticky is None
    assert by_name(saved)["push_right"].lo > 0


# -- Shapley ----------------------------------------------------------------------------
def _empty_mean(games: list[int], max_steps: int, fallback: str) -> float:
    """The fallback alone (no rule at all) on the same games."""
    env = cartpole()
    scores = [play_game(NoRules(2), env, seed=g, max_steps=max_steps, fallback=fallback,
                        rng=random.Random(g)).score for g in games]
    env.close()
    return sum(scores) / len(scores)


def test_shapley_effects_add_up_to_the_baseline_minus_no_rules() -> None:
    seeds, episodes, steps = (0, 1), 3, 120
    games = [game_seed(s, e) for s in seeds for e in range(episodes)]
    result = ablate(knowfn.load_rules(CARTPOLE), cartpole, episodes=episodes, seeds=seeds,
                    max_steps=steps, fallback="random", shapley_samples=2 * len(games))
    assert result.method == "shapley"
    assert {r.n for r in result.rows} == {2 * len(games)}
    total = sum(r.effect for r in result.rows)
    # every sample's contributions add up to return(all) - return(none) on its game, and the
    # samples cover each game twice
    assert total == pytest.approx(result.baseline.mean - _empty_mean(games, steps, "random"))
    rows = by_name(result)
    assert rows["wrong_push"].hi < 0 < rows["good_right"].lo
    assert "Shapley" in str(result)


def test_shapley_of_one_rule_is_its_leave_one_out_effect() -> None:
    rules = [r for r in knowfn.load_rules(CARTPOLE) if r.name == "good_right"]
    kw: dict[str, Any] = dict(actions=["left", "right"], episodes=2, seeds=(3, 4),
                              max_steps=60, fallback="random")
    loo, shap = ablate(rules, cartpole, **kw), ablate(rules, cartpole, shapley_samples=4, **kw)
    assert loo.rows[0].effect == pytest.approx(shap.rows[0].effect)
    assert loo.baseline == shap.baseline


def test_more_than_ten_rules_switch_to_shapley() -> None:
    lines = ["knowfn: 1", "name: many", "actions: [left, right]", "rules:"]
    for i in range(11):
        lines += [f"  - name: r{i}", f"    when: obs[2] > {i / 100 - 0.05}",
                  f"    prefer: {'right' if i % 2 else 'left'}"]
    rules = knowfn.load_rules(text="\n".join(lines) + "\n", name="many.yaml")
    result = ablate(rules, cartpole, episodes=1, seeds=(0, 1), max_steps=20)
    assert result.method == "shapley" and len(result.rows) == 11
    assert {r.n for r in result.rows} == {2}  # default: one sample per game


# -- the file ---------------------------------------------------------------------------
def _small() -> Ablation:
    return Ablation(Interval(10.0, 8.0, 12.0),
                    (RuleEffect("a", "guide", 30.0, 24.0, 36.0, 6),
                     RuleEffect("wall", "constrain", -2.0, -3.0, -1.0, 6)),
                    "leave-one-out", 3, (0, 1), "CartPole-v1", 0.25)


def test_json_round_trip(tmp_path: Path) -> None:
    result = _small()
    file = result.save(tmp_path / "x.json")
    assert Ablation.load(file) == result
    assert result.save(tmp_path) == tmp_path / ABLATION_FILE  # a folder: its ablation.json
    assert Ablation.load(tmp_path) == result
    assert sorted(p.name for p in tmp_path.iterdir()) == [ABLATION_FILE, "x.json"]  # no .tmp
    doc = json.loads(file.read_text())
    assert list(doc) == ["kind", "version", "method", "env", "episodes", "seeds", "sticky",
                         "baseline", "rules"]
    assert doc["kind"] == "knowfn-ablation" and doc["version"] == 1
    assert doc["baseline"] == {"mean": 10.0, "lo": 8.0, "hi": 12.0}
    assert doc["rules"][1] == {"name": "wall", "kind": "constrain", "effect": -2.0, "lo": -3.0,
                               "hi": -1.0, "n": 6}


def test_the_table_is_sorted_and_has_findings() -> None:
    text = str(_small())
    assert text.index("\na ") < text.index("\nwall ")
    assert "`a` raises the tutor's return by 30 ± 6: keep it" in text
    assert "`wall` lowers the tutor's return by 2 ± 1: consider removing it" in text
    assert "sticky actions 0.25" in text


@pytest.mark.parametrize(("content", "says"), [
    (b"{broken", "not a readable ablation file"),
    (b"\xff\xfe", "not a readable ablation file"),
    (b"[1, 2]", "knowfn-ablation"),
    (b'{"kind": "knowfn-report"}', "knowfn-ablation"),
    (None, "version 2"),
    (None, "rules[1]"),
    (None, "baseline"),
])
def test_a_damaged_file_is_one_clear_error(tmp_path: Path, content: bytes | None,
                                           says: str) -> None:
    file = tmp_path / ABLATION_FILE
    if content is None:
        doc = _small().to_dict()
        if says == "version 2":
            doc["version"] = 2
        elif says == "rules[1]":
            del doc["rules"][1]["n"]
        else:
            doc["baseline"]["lo"] = "low"
        content = json.dumps(doc).encode()
    file.write_bytes(content)
    with pytest.raises(KnowfnError) as caught:
        Ablation.load(file)
    message = str(caught.value)
    assert str(file) in message and says in message and "\n" not in message


# -- bad input --------------------------------------------------------------------------
@pytest.mark.parametrize(("options", "says"), [
    (dict(episodes=0), "episodes"),
    (dict(seeds=(0, 0)), "seeds must differ"),
    (dict(seeds=()), "seeds"),
    (dict(episodes=1, seeds=(0,)), "at least 2 games"),
    (dict(max_steps=0), "max_steps"),
    (dict(fallback="left"), "fallback"),
    (dict(method="exact"), "method"),
    (dict(shapley_samples=1), "shapley_samples"),
])
def test_bad_arguments(options: dict[str, Any], says: str) -> None:
    played: list[int] = []

    def make() -> Any:
        played.append(1)
        return cartpole()

    with pytest.raises(KnowfnError, match=says):
        ablate(knowfn.load_rules(CARTPOLE), make, **options)
    assert played == []  # checked before any env is built


def test_rules_for_another_env() -> None:
    with pytest.raises(KnowfnError, match="3 actions"):
        ablate(knowfn.load_rules(MOUNTAINCAR), cartpole, episodes=2, max_steps=5)


@pytest.mark.parametrize(("extra", "rc", "says"), [
    (("--only", "nope"), 1, "--only 'nope'"),
    (("--episodes", "0"), 2, "--episodes"),
    (("--seeds", "0"), 2, "--seeds"),
    (("--shapley", "1"), 2, "--shapley"),
    (("--format", "csv"), 1, "table or json"),
    (("--episodes", "1", "--seeds", "1"), 1, "at least 2 games"),
    (("--seed", str(2**32 - 2), "--seeds", "3"), 1, "lower --seed"),
])
def test_play_ablate_bad_input(capsys: pytest.CaptureFixture[str], extra: tuple[str, ...],
                               rc: int, says: str) -> None:
    code, out, err = cli(capsys, "play", "--env", "CartPole-v1", "--rules", str(CARTPOLE),
                         "--ablate", "--max-steps", "5", *extra)
    assert code == rc and out == ""
    assert len(err.strip().splitlines()) == 1 and says in err


def test_ablation_options_need_ablate(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = cli(capsys, "play", "--env", "CartPole-v1", "--rules", str(CARTPOLE),
                       "--seeds", "2", "--save", "x.json")
    assert code == 1 and "--seeds, --save: only with --ablate" in err


def test_breakout_ablation_plays_with_sticky_actions(capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    root = Path(__file__).resolve().parents[2]
    code, out, err = cli(capsys, "play", "--env", "breakout", "--rules",
                         str(root / "rules" / "breakout-follower.yaml"), "--ablate",
                         "--only", "serve,wall_left", "--episodes", "1", "--seeds", "2",
                         "--max-steps", "30", "--format", "json")
    assert code == 0, err
    assert "sticky actions 0.25" in err
    doc = json.loads(out)
    assert doc["sticky"] == 0.25 and doc["env"] == "breakout"
    assert [(r["name"], r["kind"], r["n"]) for r in doc["rules"]] == [
        ("serve", "guide", 2), ("wall_left", "constrain", 2)]


# -- the interval -----------------------------------------------------------------------
@pytest.mark.parametrize(("dof", "level", "expected"), [
    (1, 0.90, 6.314), (2, 0.90, 2.920), (9, 0.90, 1.833), (29, 0.90, 1.699),
    (120, 0.90, 1.658), (4, 0.95, 2.776), (10**6, 0.90, 1.645),
])
def test_t_quantile_matches_the_table(dof: int, level: float, expected: float) -> None:
    assert t_quantile(dof, level) == pytest.approx(expected, abs=6e-4)


def test_t_interval() -> None:
    mean, lo, hi = t_interval([1.0, 2.0, 3.0, 4.0])
    half = 2.353 * math.sqrt(5 / 3) / 2
    assert mean == 2.5 and lo == pytest.approx(2.5 - half, abs=1e-3)
    assert hi == pytest.approx(2.5 + half, abs=1e-3)
    assert t_interval([5.0, 5.0]) == (5.0, 5.0, 5.0)


def test_ablation_sticky_is_the_given_probability_else_breakouts_default() -> None:
    """``play --ablate`` and ``train --ablate`` share one rule: breakout (deterministic) plays
    with sticky actions 0.25 unless the caller chose a probability, which the report records;
    an ALE id keeps its own default and an env without sticky actions records none."""
    from knowfn.commands._config_file import ABLATE_BREAKOUT_STICKY, ablation_sticky

    assert ablation_sticky("breakout", {"preset": "paper"}) == (
        {"preset": "paper", "sticky_actions": ABLATE_BREAKOUT_STICKY}, ABLATE_BREAKOUT_STICKY)
    assert ablation_sticky("breakout", {"sticky_actions": 0.0}) == ({"sticky_actions": 0.0}, 0.0)
    assert ablation_sticky("ALE/Pong-v5", {}) == ({}, None)
    assert ablation_sticky("ALE/Pong-v5", {"repeat_action_probability": 0.1}) == (
        {"repeat_action_probability": 0.1}, 0.1)
    assert ablation_sticky("CartPole-v1", {"a": 1}) == ({"a": 1}, None)


def test_play_sticky_of_one_is_refused_before_anything_runs(
        capsys: pytest.CaptureFixture[str]) -> None:
    root = Path(__file__).resolve().parents[2]
    code, _, err = cli(capsys, "play", "--env", "breakout", "--rules",
                       str(root / "rules" / "breakout-follower.yaml"), "--sticky", "1")
    assert code == 2 and "argument --sticky: a repeat-action probability is below 1" in err


def test_an_ablation_is_never_saved_over_a_run_folders_own_file(tmp_path: Path) -> None:
    from knowfn.ablation.result import save_target
    from knowfn.errors import KnowfnError

    for name in ("checkpoint.pt", "report.json", "metrics.jsonl", "run.json"):
        with pytest.raises(KnowfnError, match=f"{name} is a run folder's own file"):
            save_target(tmp_path / name)
    assert save_target(f"{tmp_path}/") == tmp_path / "ablation.json"
    assert save_target(tmp_path / "effects.json") == tmp_path / "effects.json"
