"""Ablations after the review of 2026-12-24: --save never replaces a file that is not an
ablation, effects are shown only for the rules (and the whole set) they measured, a refused
training keeps its ablation, counts are whole numbers."""

from __future__ import annotations

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import knowfn
from knowfn.ablation import ablate
from knowfn.cli import main
from knowfn.errors import KnowfnError

ROOT = Path(__file__).resolve().parents[2]
CARTPOLE = ROOT / "rules" / "cartpole.yaml"
PLAY = ["play", "--env", "CartPole-v1", "--ablate", "--episodes", "1", "--seeds", "2",
        "--max-steps", "40"]


def test_save_refuses_a_file_that_is_not_an_ablation(tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    mine = tmp_path / "mine.yaml"
    mine.write_text(CARTPOLE.read_text())
    assert main([*PLAY, "--rules", str(mine), "--save", str(mine)]) == 1
    assert "exists and is not a knowfn ablation" in capsys.readouterr().err
    assert mine.read_text() == CARTPOLE.read_text()  # the rules are still there
    out = tmp_path / "a.json"
    assert main([*PLAY, "--rules", str(mine), "--save", str(out)]) == 0
    assert main([*PLAY, "--rules", str(mine), "--save", str(out)]) == 0  # an older ablation
    assert json.loads(out.read_text())["rules_sha256"]


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("abl") / "run"
    assert main(["train", "--env", "CartPole-v1", "--rules", str(CARTPOLE), "--steps", "200",
                 "--set", "learning_starts=100", "--threads", "1", "--no-progress",
                 "--out", str(folder)]) == 0
    return folder


def test_effects_of_other_rules_or_a_subset_are_not_shown_nor_saved_into_a_run(
        run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    other = tmp_path / "other.yaml"
    other.write_text(CARTPOLE.read_text().replace("0.5 * obs[3]", "0.4 * obs[3]"))
    assert main([*PLAY, "--rules", str(other), "--save", f"{run}/"]) == 1
    assert "it measured other rules than the run" in capsys.readouterr().err
    assert not (run / "ablation.json").exists()
    subset = tmp_path / "subset.json"
    assert main([*PLAY, "--rules", str(CARTPOLE), "--only", "push_under,push_under_left",
                 "--save", str(subset)]) == 0
    (run / "ablation.json").write_text(subset.read_text())
    capsys.readouterr()
    assert main(["report", str(run)]) == 0
    assert "it measured a subset of the rules (--only push_under,push_under_left)" in \
        capsys.readouterr().out
    assert main([*PLAY, "--rules", str(CARTPOLE), "--save", f"{run}/"]) == 0
    capsys.readouterr()
    assert main(["report", str(run), "--format", "csv"]) == 0
    assert ",effect," in capsys.readouterr().out.splitlines()[0] + ","
    (run / "ablation.json").unlink()


def test_a_refused_training_keeps_the_ablation_it_played(
        run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["train", "--env", "CartPole-v1", "--rules", str(CARTPOLE), "--steps", "200",
                 "--set", "learning_starts=100", "--set", "lr=0.01", "--threads", "1",
                 "--no-progress", "--ablate", "1", "--out", str(run)]) == 1
    err = capsys.readouterr().err
    kept = run.parent / "run-ablation.json"
    assert f"kept in {kept}" in err and json.loads(kept.read_text())["kind"] == "knowfn-ablation"


def test_ablation_counts_are_whole_numbers_not_bools() -> None:
    rules = knowfn.load_rules(CARTPOLE)
    with pytest.raises(KnowfnError, match="episodes must be an integer"):
        ablate(rules, lambda: gym.make("CartPole-v1"), episodes=True, seeds=(0, 1),
               max_steps=20)
    with pytest.raises(KnowfnError, match="max_steps must be an integer"):
        ablate(rules, lambda: gym.make("CartPole-v1"), episodes=1, seeds=(0, 1), max_steps=True)
    result = ablate(rules, lambda: gym.make("CartPole-v1"), episodes=np.int64(1), seeds=(0, 1),
                    max_steps=np.int64(20))
    assert json.loads(result.to_json())["episodes"] == 1


def test_breakout_seeds_and_frames_are_checked() -> None:
    import envs_breakout
    from envs_breakout.frame import FRAME_SHAPE, parse_frame

    for seed in (1.5, True, "abc", -1):
        with pytest.raises(ValueError, match="seed must be an integer from 0 to 2\\*\\*32 - 1"):
            envs_breakout.make_env(seed=seed)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"a uint8 array .*\(float64\)"):
        parse_frame(np.zeros(FRAME_SHAPE))
