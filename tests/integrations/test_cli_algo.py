"""`knowfn train --algo sb3-dqn|maskable-ppo` writes the same run folder (issue 19)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from knowfn.cli import main


def test_train_algo_sb3_writes_a_run_folder_report_reads(tmp_path: Path, capsys: Any) -> None:
    out = tmp_path / "r"
    assert main(["train", "--env", "CartPole-v1", "--rules", "rules/cartpole.yaml", "--algo",
                 "sb3-dqn", "--steps", "600", "--out", str(out), "--set",
                 "learning_starts=100"]) == 0
    assert (out / "sb3_model.zip").is_file()
    assert json.loads((out / "config.json").read_text())["algo"] == "sb3-dqn"
    capsys.readouterr()
    assert main(["report", str(out)]) == 0
    assert "push_under" in capsys.readouterr().out


def test_dqn_only_options_are_refused_with_the_fix(tmp_path: Path, capsys: Any) -> None:
    assert main(["train", "--env", "CartPole-v1", "--rules", "rules/cartpole.yaml", "--algo",
                 "maskable-ppo", "--preset", "cpu", "--out", str(tmp_path / "r")]) == 1
    assert "--set NAME=VALUE" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def _one_line(capsys: Any) -> str:
    err = capsys.readouterr().err.strip()
    assert "Traceback" not in err and err.count("\n") == 0, err
    return err


def test_bad_env_args_and_sb3_keywords_are_one_line_each(tmp_path: Path, capsys: Any) -> None:
    base = ["train", "--env", "CartPole-v1", "--rules", "rules/cartpole.yaml", "--algo",
            "sb3-dqn", "--steps", "300"]
    assert main([*base, "--out", str(tmp_path / "a"), "--env-arg", "bogus=1"]) == 1
    assert "--env-arg: the env 'CartPole-v1' refused bogus=1" in _one_line(capsys)
    assert not (tmp_path / "a").exists()  # (refused before the folder is made)
    assert main([*base, "--out", str(tmp_path / "b"), "--set", "nosuch=1"]) == 1
    line = _one_line(capsys)
    assert "could not be built with nosuch=1" in line and "SB3's DQN constructor" in line
    assert main([*base, "--out", str(tmp_path / "c"), "--set", "tau_start=3"]) == 1
    assert "tau_start is a probability" in _one_line(capsys)


def test_an_sb3_runs_env_args_are_recorded_and_eval_says_what_it_is(tmp_path: Path,
                                                                    capsys: Any) -> None:
    out = tmp_path / "r"
    assert main(["train", "--env", "autoscale:eval-flash", "--rules", "rules/autoscale.yaml",
                 "--algo", "sb3-dqn", "--steps", "200", "--env-arg", "max_replicas=20",
                 "--set", "learning_starts=100", "--out", str(out)]) == 0
    info = json.loads((out / "run.json").read_text())
    assert info["env_kwargs"] == {"max_replicas": 20}
    assert info["settings"]["env_kwargs"] == {"max_replicas": 20}
    capsys.readouterr()
    assert main(["eval", str(out)]) == 1
    line = _one_line(capsys)
    assert "an --algo sb3-dqn run (Stable-Baselines3)" in line
    assert "TutoredDQN.load" in line and "unknown config field" not in line
    assert main(["train", "--env", "autoscale", "--rules", "rules/autoscale.yaml",
                 "--steps", "100", "--out", str(out)]) == 1  # (would resume it as a DQN run)
    assert "--force replaces it" in _one_line(capsys)


def test_maskable_ppo_without_sb3_contrib_says_what_to_install(tmp_path: Path, capsys: Any,
                                                              monkeypatch: Any) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "sb3_contrib", None)  # (import fails: ImportError)
    assert main(["train", "--env", "CartPole-v1", "--rules", "rules/cartpole.yaml", "--algo",
                 "maskable-ppo", "--steps", "100", "--out", str(tmp_path / "r")]) == 1
    assert "pip install 'knowfn[sb3]'" in _one_line(capsys)
    assert not (tmp_path / "r").exists()
