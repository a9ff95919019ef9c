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
