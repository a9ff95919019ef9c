"""`knowfn play`: the tutor alone plays Breakout or a Gymnasium env."""

from __future__ import annotations

from pathlib import Path

import pytest

from knowfn.cli import main

RULES = str(Path(__file__).resolve().parents[2] / "rules" / "breakout.yaml")

CARTPOLE = """\
knowfn: 1
name: cartpole
actions: [push_left, push_right]
features:
  define:
    lean: obs[2] + 0.5 * obs[3]
rules:
  - name: left
    when: lean < 0
    prefer: push_left
  - name: right
    when: lean >= 0
    prefer: push_right
"""


def test_play_breakout_prints_scores_mean_and_report(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["play", "--env", "breakout", "--rules", RULES, "--episodes", "2",
                 "--max-steps", "150", "--seed", "1"]) == 0
    out = capsys.readouterr().out
    assert "game 1: score" in out and "game 2: score" in out
    assert "capped at --max-steps 150" in out
    assert "mean score over 2 games" in out
    for name in ("serve", "chase_left", "land_hold", "wall_left", "cover%"):
        assert name in out


def test_play_only_some_rules_with_sticky_actions(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["play", "--env", "breakout", "--rules", RULES, "--episodes", "1",
                 "--max-steps", "100", "--sticky", "0.25", "--only", "follow_ball,wall",
                 "--fallback", "random", "--format", "markdown"]) == 0
    out = capsys.readouterr().out
    assert "| serve" in out and "land_hold" not in out


def test_play_the_python_knowledge_module(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["play", "--env", "breakout", "--rules", "envs_breakout.knowledge",
                 "--episodes", "1", "--max-steps", "120", "--only", "follow_ball,wall"]) == 0
    out = capsys.readouterr().out
    assert "follow_ball" in out and "wall" in out and "landing_point" not in out


def test_play_a_gymnasium_env(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rules = tmp_path / "cartpole.yaml"
    rules.write_text(CARTPOLE)
    assert main(["play", "--env", "CartPole-v1", "--rules", str(rules), "--episodes", "2"]) == 0
    out = capsys.readouterr().out
    scores = [float(line.split("score ")[1].split()[0]) for line in out.splitlines()
              if line.startswith("game ")]
    assert len(scores) == 2 and min(scores) > 100  # random play scores ~20


def test_play_errors_are_one_clear_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                        ) -> None:
    assert main(["play", "--env", "breakout", "--rules", RULES, "--only", "nope"]) == 1
    assert "has no rule or tag ['nope']" in capsys.readouterr().err
    rules = tmp_path / "cartpole.yaml"
    rules.write_text(CARTPOLE)
    assert main(["play", "--env", "breakout", "--rules", str(rules)]) == 1
    assert ("cartpole.yaml, for breakout: the tutor knows 2 actions ['push_left', 'push_right'], "
            "the env has 4 ['NOOP', 'FIRE', 'RIGHT', 'LEFT']; write the rules' actions as [NOOP, "
            "FIRE, RIGHT, LEFT]") in capsys.readouterr().err
    assert main(["play", "--env", "CartPole-v1", "--rules", str(rules), "--sticky", "0.2"]) == 1
    assert ("--sticky 0.2 is ALE's repeat_action_probability; 'CartPole-v1' (--env) is not an "
            "Atari env") in capsys.readouterr().err
    assert main(["play", "--env", "breakout", "--rules", "no.such.module"]) == 1
    assert "not an importable module" in capsys.readouterr().err


def test_play_rules_that_are_a_module_raising_or_a_package_folder(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "kf_play_boom.py").write_text("raise RuntimeError('boom')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert main(["play", "--env", "CartPole-v1", "--rules", "kf_play_boom"]) == 1
    _, err = capsys.readouterr()
    assert err.strip().splitlines() == [
        "knowfn play: error: --rules kf_play_boom: importing the module failed "
        "(RuntimeError: boom)"]
    # From the repository root, envs_breakout is a folder and a package: it is the package.
    monkeypatch.chdir(Path(__file__).resolve().parents[2])
    assert main(["play", "--env", "breakout", "--rules", "envs_breakout",
                 "--episodes", "1", "--max-steps", "5"]) == 1
    _, err = capsys.readouterr()
    assert "the module defines no knowledge functions" in err and "folder" not in err
    (tmp_path / "plain").mkdir()
    assert main(["play", "--env", "breakout", "--rules", str(tmp_path / "plain")]) == 1
    _, err = capsys.readouterr()
    assert "a folder, not a rule file, not an importable module" in err
    assert "Traceback" not in err
