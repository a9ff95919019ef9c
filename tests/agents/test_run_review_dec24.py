"""A review of resuming and of damaged run folders (2026-12-24, evening): each case is what a
reviewer did to a run folder, and what the run now says or keeps."""

from __future__ import annotations

import errno
import json
import shutil
from pathlib import Path
from typing import Any

import gymnasium as gym
import pytest
import torch

from agents import DQN, checkpoint
from agents.run import RunError, RunFolder, train
from knowfn import runs
from tests.agents.test_run import CFG, make_tutor

pytestmark = pytest.mark.filterwarnings("ignore::agents.overrides.RunLengthWarning")


def _train(out: Path, **kw: Any) -> DQN:
    cfg = kw.pop("config", CFG)
    agent, _ = train(out, gym.make("CartPole-v1"), cfg, tutor=make_tutor(),
                     env_name="CartPole-v1", progress=False, log=kw.pop("log", lambda m: None),
                     **kw)
    return agent


@pytest.fixture(scope="module")
def cut(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A run stopped at step 1,000 of 1,500 (its checkpoint at an episode end past 800)."""
    out = tmp_path_factory.mktemp("cut") / "run"
    _train(out, stop_after=1000)
    return out


def copy_of(cut: Path, tmp_path: Path) -> Path:
    out = tmp_path / "run"
    shutil.copytree(cut, out)
    return out


# -- a checkpoint write that fails: the cause, not torch's wrapper of it ------------------------

class _FailingFile:
    def __init__(self, exc: BaseException, after: int) -> None:
        self.exc, self.left = exc, after

    def write(self, data: bytes) -> int:
        self.left -= 1
        if self.left < 0:
            raise self.exc
        return len(data)

    def flush(self) -> None:
        pass


@pytest.mark.parametrize("exc", [KeyboardInterrupt(), OSError(errno.ENOSPC, "No space left")])
def test_a_checkpoint_write_that_fails_raises_its_cause(tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch,
                                                        exc: BaseException) -> None:
    """torch's zip writer reported a Ctrl-C or a full disk inside our write() as
    ``RuntimeError: [enforce fail at inline_container.cc...]``: the run was marked "failed"
    with that text, and a Ctrl-C did not say how to resume."""
    real = checkpoint._HashingWriter.__init__

    def failing(self: Any, f: Any) -> None:
        real(self, _FailingFile(exc, after=3))

    monkeypatch.setattr(checkpoint._HashingWriter, "__init__", failing)
    target = tmp_path / "agent.pt"
    target.write_bytes(b"the previous checkpoint")
    with pytest.raises(type(exc)) as info:
        checkpoint.save(target, {"meta": {"step": 1}, "q_net": torch.nn.Linear(2, 2).state_dict()})
    assert target.read_bytes() == b"the previous checkpoint"  # kept
    assert not runs.temp_path(target).exists()
    if isinstance(exc, OSError):  # named by the file asked for
        assert isinstance(info.value, OSError) and info.value.filename == str(target)


def test_ctrl_c_in_a_checkpoint_write_marks_the_run_interrupted(
        cut: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = copy_of(cut, tmp_path)
    real = checkpoint._HashingWriter.__init__
    monkeypatch.setattr(checkpoint._HashingWriter, "__init__",
                        lambda self, f: real(self, _FailingFile(KeyboardInterrupt(), after=3)))
    said: list[str] = []
    with pytest.raises(KeyboardInterrupt):
        _train(out, log=said.append)
    info = RunFolder(out).info()
    assert info["status"] == "interrupted" and "error" not in info
    assert any("run the same command again to resume" in m for m in said), said


def test_a_write_that_fails_after_opening_names_the_file(tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    import os

    def full(fd: int) -> None:
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full)
    target = tmp_path / "metrics.jsonl"
    target.write_text("old\n")
    with pytest.raises(OSError) as info:
        runs.atomic_write(target, "new\n")
    assert info.value.filename == str(target) and info.value.errno == errno.ENOSPC
    assert target.read_text() == "old\n"


def test_the_cli_says_what_to_do_about_a_full_disk(monkeypatch: pytest.MonkeyPatch,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    from knowfn import cli
    from knowfn.commands import check as check_command

    def full(args: Any) -> int:
        raise OSError(errno.ENOSPC, "No space left on device", "runs/x/checkpoint.pt")

    monkeypatch.setattr(check_command, "run", full)
    assert cli.main(["check", "rules/breakout.yaml"]) == 1
    err = capsys.readouterr().err
    assert "runs/x/checkpoint.pt: No space left on device; free space" in err
    assert "Traceback" not in err


# -- damaged or hand-made run folders ------------------------------------------------------------

def test_a_damaged_settings_config_in_run_json_is_named(cut: Path, tmp_path: Path) -> None:
    out = copy_of(cut, tmp_path)
    data = json.loads((out / "run.json").read_text())
    data["settings"]["config"] = "x"
    (out / "run.json").write_text(json.dumps(data))
    with pytest.raises(RunError, match=r"run\.json: field 'settings\.config' must be an object"):
        _train(out)


def test_a_final_checkpoint_with_a_short_record_is_refused_not_recorded_finished(
        cut: Path, tmp_path: Path) -> None:
    """A checkpoint of the run's last step beside a metrics.jsonl that stops earlier (a
    checkpoint copied in from another folder) was recorded as finished."""
    full = tmp_path / "full"
    _train(full)
    out = copy_of(cut, tmp_path)
    shutil.copy(full / runs.CHECKPOINT_FILE, out / runs.CHECKPOINT_FILE)
    with pytest.raises(RunError, match=r"metrics\.jsonl holds \d+ of the \d+ episodes"):
        _train(out)
    assert RunFolder(out).info()["status"] == "interrupted"


def test_fewer_steps_than_the_checkpoint_holds_are_refused(cut: Path, tmp_path: Path) -> None:
    out = copy_of(cut, tmp_path)
    at = RunFolder(out).info()["steps_done"]
    with pytest.raises(RunError, match=rf"checkpoint is at step {at:,}, past the 300 steps "
                                       rf"asked for; ask for at least {at:,} --steps"):
        _train(out, config=CFG.replace(total_steps=300))
    assert RunFolder(out).info()["status"] == "interrupted"


def test_asking_for_exactly_the_checkpoints_steps_finishes_the_run_at_them(
        cut: Path, tmp_path: Path) -> None:
    out = copy_of(cut, tmp_path)
    at = RunFolder(out).info()["steps_done"]
    _train(out, config=CFG.replace(total_steps=at))
    folder = RunFolder(out)
    assert folder.info()["status"] == "finished" and folder.info()["steps_done"] == at
    assert folder.config().total_steps == at  # config.json says what the run is now


def test_a_duplicated_metrics_line_is_refused_on_resume(cut: Path, tmp_path: Path) -> None:
    out = copy_of(cut, tmp_path)
    lines = (out / runs.METRICS_FILE).read_text().splitlines(keepends=True)
    first_train = next(i for i, ln in enumerate(lines) if '"type": "train"' in ln)
    lines.insert(first_train + 1, lines[first_train])
    (out / runs.METRICS_FILE).write_text("".join(lines))
    with pytest.raises(RunError, match=r"has a train record at step 250 after one at step 250"):
        _train(out)


# -- checkpoint_interval is part of the overlapped schedule ---------------------------------------

def test_changing_checkpoint_interval_on_resume_is_noted() -> None:
    [change] = runs.check_resumable(
        "runs/x", {"config": {"checkpoint_interval": 100}},
        {"config": {"checkpoint_interval": 1000}})
    assert change.field == "checkpoint_interval" and not change.arithmetic
    assert "a checkpoint finishes the update in flight early" in change.note
    assert "checkpoint_interval" in runs.SCHEDULE_FIELDS
    assert "checkpoint_interval" not in runs.BOOKKEEPING_FIELDS
    [log_change] = runs.check_resumable("runs/x", {"config": {"log_interval": 1}},
                                        {"config": {"log_interval": 2}})
    assert log_change.note == ""


def test_a_hand_edited_config_json_is_named_as_the_edited_file(cut: Path, tmp_path: Path) -> None:
    """An edited config.json read as "a different run (lr: ... there, ... now)": "now" was the
    edited file, which the message never named."""
    out = copy_of(cut, tmp_path)
    data = json.loads((out / runs.CONFIG_FILE).read_text())
    data["lr"] = 0.5
    (out / runs.CONFIG_FILE).write_text(json.dumps(data))
    with pytest.raises(RunError, match=r"config\.json disagrees with the run's run\.json "
                                       r"\(lr: 0\.001 in run\.json, 0\.5 here\): one of them "
                                       r"was edited"):
        RunFolder(out).config()
    data["lr"], data["log_interval"] = CFG.lr, 7  # a resumable field may differ
    (out / runs.CONFIG_FILE).write_text(json.dumps(data))
    assert RunFolder(out).config().log_interval == 7


def test_a_resume_whose_rules_copy_was_deleted_says_how_to_go_on(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from knowfn.cli import main

    out = tmp_path / "r"
    args = ["train", "--env", "CartPole-v1", "--out", str(out), "--no-progress",
            "--set", "learning_starts=100", "--steps", "200"]
    assert main([*args, "--rules", "rules/cartpole.yaml"]) == 0
    (out / runs.RULES_COPY).unlink()
    capsys.readouterr()
    assert main([*args[:-1], "400"]) == 1
    err = capsys.readouterr().err
    assert "rules.yaml: the run's copy of its rules is missing" in err
    assert "--rules FILE (cartpole.yaml;" in err and "Traceback" not in err
    assert main([*args[:-1], "400", "--rules", "rules/cartpole.yaml"]) == 0  # as it says
