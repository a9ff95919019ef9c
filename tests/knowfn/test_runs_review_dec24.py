"""Run folders after the review of 2026-12-24: --force keeps the user's own files, a resumed
run keeps its label."""

from __future__ import annotations

import json
from pathlib import Path

from knowfn.cli import main

QUICK = ["--env", "CartPole-v1", "--threads", "1", "--no-progress",
         "--set", "learning_starts=100", "--set", "checkpoint_interval=100"]


def test_force_discards_the_runs_rules_copy_but_not_the_users_python_files(
        tmp_path: Path) -> None:
    run = tmp_path / "run"
    rules = tmp_path / "my_rules.py"
    rules.write_text("import knowfn\n\n@knowfn.guide(actions=['left', 'right'])\n"
                     "def lean(obs):\n    return 'right' if obs[2] > 0 else 'left'\n")
    assert main(["train", *QUICK, "--rules", str(rules), "--steps", "200", "--out", str(run)]) == 0
    assert json.loads((run / "run.json").read_text())["rules_copy"] == "my_rules.py"
    (run / "analysis.py").write_text("print('mine')\n")
    assert main(["train", *QUICK, "--no-tutor", "--steps", "200", "--out", str(run),
                 "--force"]) == 0
    assert not (run / "my_rules.py").exists()  # the previous run's copy of its rules
    assert (run / "analysis.py").read_text() == "print('mine')\n"  # the user's file


def test_a_resumed_run_keeps_its_label_unless_given_another(tmp_path: Path) -> None:
    run = tmp_path / "run"
    assert main(["train", *QUICK, "--no-tutor", "--steps", "200", "--out", str(run),
                 "--label", "mylabel"]) == 0
    assert main(["train", *QUICK, "--no-tutor", "--steps", "300", "--out", str(run)]) == 0
    assert json.loads((run / "run.json").read_text())["label"] == "mylabel"
    assert main(["train", *QUICK, "--no-tutor", "--steps", "400", "--out", str(run),
                 "--label", "renamed"]) == 0
    assert json.loads((run / "run.json").read_text())["label"] == "renamed"
