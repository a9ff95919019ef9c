"""The newcomer's-path review of 2026-12-24 (round 8): a folder named like a shipped rule set
shadows nothing (a module does, and `check` says so), the cpu preset's short-run advice, the
"0 gradient updates" summary, a Python rules file's failing line, the transfer summary of a
short run, a smaller evaluation replacing eval.json is said, typos get suggestions, errors
name the rules and the env, and read-only or missing folders say so."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import pytest

from knowfn.cli import main
from knowfn.runs import atomic


@pytest.fixture()
def here(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.chdir(tmp_path)
    return tmp_path


def test_a_folder_named_like_a_shipped_rule_set_shadows_nothing(
        here: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (here / "cartpole").mkdir()  # e.g. the run folder of `--out cartpole`
    assert main(["play", "--env", "CartPole-v1", "--rules", "cartpole", "--episodes", "1"]) == 0
    assert "game 1: score" in capsys.readouterr().out
    assert main(["check", "cartpole"]) == 0
    assert "shipped_rules/cartpole.yaml: ok" in capsys.readouterr().out
    (here / "cartpole.py").write_text("import knowfn\n")
    assert main(["check", "cartpole"]) == 1
    err = capsys.readouterr().err
    assert "--rules cartpole loads the Python module cartpole.py here" in err


def test_the_cpu_presets_short_run_advice_is_not_the_cpu_preset() -> None:
    from agents import DQNConfig
    from agents.overrides import run_length_problems

    with pytest.warns(Warning):
        cfg = DQNConfig.cpu(total_steps=800)
    text = " ".join(run_length_problems(cfg.resolved()))
    assert "--set learning_starts=40" in text and "or more --steps" in text
    assert "use a preset that fits the run" not in text
    # (it once said to regenerate a config file with the very command that wrote it)
    assert "knowfn config show --preset cpu" not in text


def test_a_run_without_gradient_updates_says_so(here: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["train", "--env", "CartPole-v1", "--no-tutor", "--steps", "60",
                 "--out", str(here / "run"), "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert "0 gradient updates — no gradient update (the warm-up, learning_starts" in captured.out
    assert "learning_starts=1,000 is not shorter than the run" in captured.err


def test_a_python_rules_file_that_fails_names_its_line(here: Path) -> None:
    from knowfn.errors import KnowfnError
    from knowfn.sources import load_knowledge

    (here / "kf_nameerr_rules.py").write_text(
        "import knowfn\n\n\n@knowfn.guide(actions=['l', 'r'])\ndef lean(obs):\n"
        "    return 'l'\n\n\nTHRESH = thresh * 2\n")
    with pytest.raises(KnowfnError, match=r"kf_nameerr_rules.py:9: running the file failed "
                                          r"\(NameError"):
        load_knowledge("kf_nameerr_rules.py")


def test_the_transfer_summary_of_a_short_run_is_one_row() -> None:
    from knowfn.runs.transfer import summary

    rec = {"step": 1000, "imitation_share": 0.15, "labelled": 0.99, "stepped_aside": 0.1}
    lines = summary({"imitation": 1.0}, [rec])
    assert any("whole run (1 log record)" in line for line in lines)
    assert not any("first 10%" in line for line in lines)
    many = summary({"imitation": 1.0}, [{**rec, "step": 1000 * i} for i in range(1, 11)])
    assert any("first 10% of the log records" in line for line in many)


def test_a_smaller_evaluation_replacing_eval_json_is_said(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from knowfn.commands.eval import _say_replaced
    from knowfn.runs import RunFolder

    folder = RunFolder(tmp_path)
    (tmp_path / "eval.json").write_text(json.dumps({"episodes": 10, "mean": 3.5}))
    _say_replaced(folder, {"episodes": 2, "mean": 1.0})
    assert "replaced an evaluation of 10 games (mean 3.5) with this one of 2" in \
        capsys.readouterr().err
    _say_replaced(folder, {"episodes": 10, "mean": 1.0})
    assert capsys.readouterr().err == ""


def test_typos_in_rules_and_env_names_get_suggestions(
        here: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["play", "--env", "CartPole-v1", "--rules", "cartpol", "--episodes", "1"]) != 0
    assert "did you mean 'cartpole'?" in capsys.readouterr().err
    assert main(["play", "--env", "breakot", "--rules", "cartpole", "--episodes", "1"]) != 0
    assert "did you mean 'breakout'?" in capsys.readouterr().err


def test_trains_action_mismatch_names_the_rules_and_the_env(
        here: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["train", "--env", "CartPole-v1", "--rules", "mountaincar", "--steps", "100",
                 "--out", str(here / "run"), "--no-progress"]) != 0
    assert "mountaincar, for CartPole-v1: the tutor knows 3 actions" in capsys.readouterr().err


def test_a_read_only_folder_and_a_failed_atomic_write_say_what(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    class _Ro:
        f_flag = os.ST_RDONLY

    def no_access(*args: Any, **kwargs: Any) -> bool:
        return False

    def read_only(*args: Any) -> _Ro:
        return _Ro()

    with monkeypatch.context() as m:
        m.setattr(os, "access", no_access)
        m.setattr(os, "statvfs", read_only)
        assert atomic.unwritable_reason(tmp_path) == "read-only file system"
    with pytest.raises(OSError) as err:
        atomic.atomic_write(tmp_path / "missing" / "report.html", "x")
    assert str(err.value.filename).endswith("report.html")   # not report.html.tmp


def test_eval_of_a_run_trained_without_masks_says_and_keeps_its_own_setting(
        here: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = here / "run"
    assert main(["train", "--env", "CartPole-v1", "--rules", "cartpole", "--steps", "300",
                 "--set", "use_masks=false", "--set", "learning_starts=100", "--out", str(run),
                 "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["eval", str(run), "--episodes", "1"]) == 0
    assert "no masks" in capsys.readouterr().out
    assert json.loads((run / "eval.json").read_text())["masks"] is False   # its own: written
    assert main(["eval", str(run), "--episodes", "1", "--rules", "cartpole"]) == 0
    captured = capsys.readouterr()
    assert "with the tutor's constrain masks" in captured.out
    assert "which the run trained without" in captured.err                  # not its own


def test_registry_remove_of_a_kind_it_does_not_hold_is_an_error() -> None:
    import knowfn
    from knowfn.errors import RegistryError

    reg = knowfn.Registry("r")
    reg.add(knowfn.guide(actions=["L", "R"], name="x")(lambda obs: "L"))
    with pytest.raises(RegistryError, match="has no feature called 'x'"):
        reg.remove("x", kind="feature")
    assert "x" in reg


def test_a_second_faulting_feature_warns_at_the_users_call() -> None:
    import warnings

    import knowfn

    @knowfn.feature
    def one(obs: Any) -> float:
        raise KeyError("one")

    @knowfn.feature
    def two(obs: Any) -> float:
        raise KeyError("two")

    g = knowfn.guide(actions=["L", "R"], name="g")(lambda one, two: "L")
    tutor = knowfn.Tutor([g], features=[one, two])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        tutor.advise(None)
    assert len(caught) == 2 and all(w.filename == __file__ for w in caught)
