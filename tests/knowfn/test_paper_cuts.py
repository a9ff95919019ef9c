"""Issue 17's paper cuts on knowfn's side, one regression test each."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

import knowfn
from knowfn.cli import main
from knowfn.commands.play import _check_actions
from knowfn.errors import KnowfnError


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
    with pytest.raises(KnowfnError) as err:
        _check_actions(("left", "right"), ("0", "1", "2"), "r.yaml", "MountainCar-v0")
    line = str(err.value).split("`")[1]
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
