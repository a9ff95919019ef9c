"""`knowfn train / report / eval / compare` on CartPole."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from knowfn.cli import main
from tests.agents.fakes import CARTPOLE_RULES as RULES


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("cli")
    rules = tmp / "cartpole.yaml"
    rules.write_text(RULES)
    out = tmp / "run"
    assert main(["train", "--env", "CartPole-v1", "--rules", str(rules), "--steps", "3000",
                 "--out", str(out), "--no-progress"]) == 0
    return rules, out


def test_train_report_eval(trained: tuple[Path, Path], capsys: pytest.CaptureFixture[str]
                           ) -> None:
    _rules, out = trained
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "finished" and info["steps_done"] == 3000
    assert (out / "rules.yaml").read_text() == RULES
    capsys.readouterr()
    assert main(["report", str(out)]) == 0
    table = capsys.readouterr().out
    assert "push_right" in table and "not_right_when_fast" in table
    for fmt, check in [("json", lambda s: json.loads(s)["rows"]), ("csv", lambda s: s.count(
            "\n") >= 4), ("markdown", lambda s: "|" in s)]:
        assert main(["report", str(out), "--format", fmt]) == 0
        assert check(capsys.readouterr().out)
    assert main(["eval", str(out), "--episodes", "3"]) == 0
    text = capsys.readouterr().out
    assert "learned policy alone" in text and "mean" in text
    ev = json.loads((out / "eval.json").read_text())
    assert len(ev["returns"]) == 3 and ev["epsilon"] == 0.05


def test_train_refuses_finished_or_different_runs(trained: tuple[Path, Path],
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    rules, out = trained
    assert main(["train", "--env", "CartPole-v1", "--rules", str(rules), "--steps", "3000",
                 "--out", str(out), "--no-progress"]) == 1
    assert "finished run" in capsys.readouterr().err
    assert main(["train", "--env", "CartPole-v1", "--rules", str(rules), "--steps", "3000",
                 "--out", str(out), "--set", "lr=0.01", "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "different run" in err and "--force" in err
    assert main(["train", "--env", "CartPole-v1", "--steps", "100", "--out",
                 str(out.parent / "x"), "--no-progress"]) == 1
    assert "--no-tutor" in capsys.readouterr().err
    assert main(["train", "--env", "CartPole-v1", "--no-tutor", "--steps", "100", "--out",
                 str(out.parent / "x"), "--set", "lrr=1", "--no-progress"]) == 1
    assert "did you mean 'lr'" in capsys.readouterr().err


def test_resume_continues_a_longer_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                       ) -> None:
    out = tmp_path / "plain"
    base = ["train", "--env", "CartPole-v1", "--no-tutor", "--out", str(out), "--no-progress",
            "--set", "learning_starts=200", "--set", "train_freq=4", "--seed", "2"]
    assert main([*base, "--steps", "600", "--set", "lr=3e-4"]) == 0
    # the run's own config is the default when resuming: --set lr is not needed again;
    # a bookkeeping field may change on resume, the learning rate may not
    assert main([*base, "--steps", "900", "--set", "lr=1e-3"]) == 1
    assert "different run (lr: 0.0003 there, 0.001 now)" in capsys.readouterr().err
    assert main([*base, "--steps", "900", "--set", "log_interval=300"]) == 0
    err = capsys.readouterr().err
    assert "resuming" in err and "step 600" in err
    assert "resuming with log_interval 1000 -> 300" in err
    assert json.loads((out / "run.json").read_text())["steps_done"] == 900
    # no tutor, no report: a clear error
    assert main(["report", str(out)]) == 1
    assert "without a tutor" in capsys.readouterr().err


def test_compare_prints_a_table_and_plots(trained: tuple[Path, Path], tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    _, out = trained
    plain = []
    for seed in (0, 1):
        d = tmp_path / f"plain{seed}"
        assert main(["train", "--env", "CartPole-v1", "--no-tutor", "--steps", "800", "--out",
                     str(d), "--seed", str(seed), "--label", "plain", "--no-progress",
                     "--set", "train_freq=4"]) == 0
        plain.append(str(d))
    png = tmp_path / "curves.png"
    capsys.readouterr()
    assert main(["compare", str(out), *plain, "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    assert "plain" in text and "CartPole-v1 + cartpole" in text
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["compare", str(tmp_path / "nope")]) == 1


def test_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["eval", str(tmp_path)]) == 1
    assert "not a run folder" in capsys.readouterr().err
    assert main(["train", "--env", "NoSuchEnv-v0", "--no-tutor", "--steps", "10", "--out",
                 str(tmp_path / "r"), "--no-progress"]) == 1
    assert "unknown environment" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["--help"], ["train", "--help"], ["eval", "--help"],
                                  ["report", "--help"], ["compare", "--help"]])
def test_help_renders(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 0 and "usage" in capsys.readouterr().out
