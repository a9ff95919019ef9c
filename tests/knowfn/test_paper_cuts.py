"""Issue 17's paper cuts on knowfn's side, one regression test each."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

import knowfn
from knowfn.cli import main
from knowfn.protocol import actions_problem


def test_features_may_be_a_module_of_features() -> None:
    import envs_breakout.features as feats

    @knowfn.guide(actions=["NOOP", "FIRE", "RIGHT", "LEFT"])
    def serve(ball_x):
        return "FIRE" if ball_x is None else None

    tutor = knowfn.Tutor([serve], features=feats)  # was: TypeError 'module' object ...
    assert "ball_x" in {f.name for f in tutor._options["features"]}
    with pytest.raises(TypeError, match="features= takes Feature objects"):
        knowfn.Tutor([serve], features=[42])
    with pytest.raises(TypeError, match="defines no features"):
        knowfn.Tutor([serve], features=pytest)


def test_the_action_count_suggestion_is_a_valid_rule_file(tmp_path: Path, capsys: Any) -> None:
    problem = actions_problem(("left", "right"), 3, None)
    assert problem is not None
    line = problem.split("`")[1]
    assert line == "actions: [a0, a1, a2]"
    path = tmp_path / "r.yaml"
    path.write_text(f"knowfn: 1\nname: r\n{line}\nrules:\n  - name: go\n    when: obs[1] > 0\n"
                    f"    prefer: a2\n")
    assert main(["check", str(path)]) == 0, capsys.readouterr().err


def test_play_says_the_paper_env_is_deterministic(capsys: Any) -> None:
    assert main(["play", "--env", "breakout", "--rules", "rules/breakout.yaml", "--episodes",
                 "1", "--max-steps", "20", "--seed", "3"]) == 0
    assert "deterministic" in capsys.readouterr().err
    assert main(["play", "--env", "breakout", "--rules", "rules/breakout.yaml", "--episodes",
                 "1", "--max-steps", "20", "--sticky", "0.25"]) == 0
    assert "deterministic" not in capsys.readouterr().err


def test_one_check_of_a_tutors_actions_against_its_env() -> None:
    ale = ["NOOP", "FIRE", "RIGHT", "LEFT"]
    assert actions_problem(ale, 4, ale) is None
    assert actions_problem(["a", "b"], 2, None) is None  # a numbered env: the count only
    swapped = actions_problem(["NOOP", "FIRE", "LEFT", "RIGHT"], 4, ale)
    assert swapped is not None and "at its position" in swapped
    assert swapped.endswith("write the rules' actions as [NOOP, FIRE, RIGHT, LEFT] (the env's "
                            "names, in its order)")
    fewer = actions_problem(["NOOP", "FIRE"], 4, ale)
    assert fewer is not None and fewer.startswith("the tutor knows 2 actions ['NOOP', 'FIRE'], "
                                                  "the env has 4 ['NOOP'")
    assert "at its position" not in fewer  # (a count mismatch is not a reordering)
    more = actions_problem(["a", "b", "c"], 2, None)
    assert more is not None and "the env has 2 (numbered 0..1)" in more
