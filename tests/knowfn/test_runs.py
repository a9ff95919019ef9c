"""knowfn.runs: the run folder without torch — atomic writes, readers, status, the resume rule.

These tests never train (that is tests/agents/test_run.py): they write folders by hand, so
they run without torch, and one checks in a fresh interpreter that ``import knowfn.runs``,
``knowfn report`` and ``knowfn compare`` import neither torch nor ``agents``.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import filelock
import pytest

import knowfn
from knowfn import runs
from knowfn.errors import KnowfnError
from knowfn.runs import RunError, RunFolder, atomic_file, atomic_write, check_resumable

ROOT = Path(__file__).resolve().parents[2]
CONFIG = {"lr": 1e-3, "seed": 0, "log_interval": 1000, "update_threads": 0,
          "overlap_update": "auto", "precision": "auto", "total_steps": 5000}


def _settings(**config: Any) -> dict[str, Any]:
    return runs.settings("CartPole-v1", {}, "abc", {**CONFIG, **config})


def _run_folder(path: Path, *, tutor: bool = True) -> Path:
    """A finished run folder written by hand: run.json, config.json, metrics, a report."""
    folder = RunFolder(path)
    path.mkdir()
    folder.write_info({"env": "CartPole-v1", "label": "by hand", "tutor": tutor,
                       "status": "finished", "steps_done": 40, "seed": 0,
                       "settings": _settings()})
    folder.write_text(runs.CONFIG_FILE, json.dumps(CONFIG))
    lines = [{"type": "episode", "step": 10 * (i + 1), "episode": i, "return": float(i),
              "length": 10, "tutor_share": 0.5} for i in range(4)]
    lines.insert(2, {"type": "train", "step": 20, "loss": None, "q_mean": 1.0,
                     "epsilon": 0.5, "tau": 0.5, "tutor_share": 0.5, "recent_return": 1.0,
                     "updates": 3, "episodes": 2})
    folder.write_text(runs.METRICS_FILE, "".join(json.dumps(r) + "\n" for r in lines))
    if tutor:
        lean = knowfn.guide(actions=["left", "right"], name="lean")(
            lambda obs: "right" if obs > 0 else "left")
        t = knowfn.Tutor([lean])
        for obs in (-1, 1, 1):
            t.advise(obs)
        folder.write_report(t.report())
    return path


# --- atomic writes ------------------------------------------------------------------------
def test_atomic_write_replaces_the_file_and_leaves_no_temp_file(tmp_path: Path) -> None:
    p = tmp_path / "f.json"
    atomic_write(p, "one")
    atomic_write(p, b"two")
    assert p.read_text() == "two" and sorted(os.listdir(tmp_path)) == ["f.json"]
    atomic_write(p, "three", unique=True)
    assert p.read_text() == "three" and sorted(os.listdir(tmp_path)) == ["f.json"]


def test_a_failed_write_keeps_the_previous_file(tmp_path: Path) -> None:
    p = tmp_path / "f.json"
    atomic_write(p, "kept")
    with pytest.raises(RuntimeError), atomic_file(p) as f:
        f.write(b"half of it")
        raise RuntimeError("the writer failed")
    assert p.read_text() == "kept" and not runs.temp_path(p).exists()


def test_unwritable_reason(tmp_path: Path) -> None:
    assert runs.unwritable_reason(tmp_path) is None
    (tmp_path / "file").write_text("x")
    assert runs.unwritable_reason(tmp_path / "file" / "sub") is not None


# --- reading a folder ---------------------------------------------------------------------
def test_reading_a_folder_by_hand(tmp_path: Path) -> None:
    folder = RunFolder(_run_folder(tmp_path / "r"))
    assert folder.info()["status"] == "finished"
    assert [r["step"] for r in folder.metrics("episode")] == [10, 20, 30, 40]
    assert [r["step"] for r in folder.metrics("train")] == [20]
    assert folder.config_data() == CONFIG
    assert folder.evaluation() is None
    folder.write_evaluation({"mean": 3.5})
    assert folder.evaluation() == {"mean": 3.5}
    report = knowfn.AccuracyReport.load(folder.report_file())
    assert [r["name"] for r in report.to_records()] == ["lean"]
    folder.truncate_metrics(20)
    assert [r["step"] for r in folder.metrics()] == [10, 20, 20]


def test_running_without_the_lock_reads_as_interrupted(tmp_path: Path) -> None:
    folder = RunFolder(_run_folder(tmp_path / "r"))
    info = folder.info()
    folder.write_info({**info, "status": "running"})
    assert folder.info()["status"] == "interrupted" and not folder.is_locked()
    folder.lock()
    try:
        assert folder.info()["status"] == "running" and folder.is_locked()
        with pytest.raises(RunError, match="another process"):
            RunFolder(folder.path).lock()
    finally:
        folder.unlock()
    held = filelock.FileLock(str(folder.file(runs.LOCK_FILE)))
    held.acquire(timeout=0)
    try:
        assert folder.info()["status"] == "running"
    finally:
        held.release()


def test_run_errors_are_knowfn_errors_naming_the_file(tmp_path: Path) -> None:
    with pytest.raises(RunError, match="not a run folder"):
        RunFolder(tmp_path).info()
    folder = RunFolder(_run_folder(tmp_path / "r"))
    folder.file(runs.CONFIG_FILE).write_text("[1]")
    with pytest.raises(KnowfnError, match=r"config.json: damaged \(expected a JSON object "
                                          r"of config fields, got list\)"):
        folder.config_data()
    with pytest.raises(RunError, match="without a tutor"):
        RunFolder(_run_folder(tmp_path / "plain", tutor=False)).report_file()


# --- the resume rule ----------------------------------------------------------------------
@pytest.mark.parametrize("field", ["log_interval", "update_threads", "total_steps",
                                   "precision"])
def test_speed_and_bookkeeping_fields_may_change_on_resume(field: str) -> None:
    new = {"log_interval": 250, "update_threads": 2, "total_steps": 9000,
           "precision": "fp32"}[field]
    changes = check_resumable("R", _settings(), _settings(**{field: new}))
    if field == "total_steps":  # not even recorded in the settings: a run may grow
        assert changes == []
    else:
        assert [(c.field, c.new) for c in changes] == [(field, new)]
        assert changes[0].arithmetic == (field in runs.ARITHMETIC_FIELDS)


@pytest.mark.parametrize(("field", "value"), [("lr", 0.01), ("seed", 1),
                                              ("overlap_update", "off")])
def test_other_fields_make_a_different_run_named_in_the_message(field: str,
                                                                value: Any) -> None:
    with pytest.raises(RunError, match=rf"R holds a different run \({field}: .* there, "
                                       rf".* now\).*--force"):
        check_resumable("R", _settings(), _settings(**{field: value}, log_interval=5))


def test_env_and_rules_are_part_of_the_run() -> None:
    other = runs.settings("Acrobot-v1", {}, "abc", CONFIG)
    with pytest.raises(RunError, match="env: 'CartPole-v1' there, 'Acrobot-v1' now"):
        check_resumable("R", _settings(), other)
    other = runs.settings("CartPole-v1", {}, "def", CONFIG)
    with pytest.raises(RunError, match="rules_sha256"):
        check_resumable("R", _settings(), other)


def test_the_resumable_fields_are_documented() -> None:
    doc = runs.resume.__doc__ or ""
    for name in (*runs.RESUMABLE_FIELDS, "overlap_update"):
        assert f"``{name}``" in doc, name
    assert "overlap_update" not in runs.RESUMABLE_FIELDS


def test_settings_of_an_older_folder_take_the_new_fields_defaults() -> None:
    old = _settings()
    del old["config"]["precision"]
    said: list[str] = []
    filled = runs.with_new_fields(old, {"precision": "auto", "lr": 1.0}, said.append)
    assert filled == _settings() and said == [
        "this run folder predates config fields precision; they take their defaults"]


# --- no torch -----------------------------------------------------------------------------
def test_report_and_compare_import_no_torch(tmp_path: Path) -> None:
    run = _run_folder(tmp_path / "r")
    code = f"""
import sys
import knowfn.runs
assert not [m for m in sys.modules if m.split(".")[0] in ("torch", "agents")], "runs"
from knowfn.cli import main
assert main(["report", {str(run)!r}]) == 0
assert main(["compare", {str(run)!r}, {str(run)!r}]) == 0
bad = sorted(m for m in sys.modules if m.split(".")[0] in ("torch", "agents"))
print("IMPORTED:", bad)
sys.exit(1 if bad else 0)
"""
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "lean" in proc.stdout and "by hand" in proc.stdout
    assert "IMPORTED: []" in proc.stdout


def test_a_folder_the_lock_created_goes_again_when_nothing_was_written(tmp_path: Path) -> None:
    new = RunFolder(tmp_path / "new")
    new.lock()
    new.unlock()  # (a run refused before its first file)
    assert not (tmp_path / "new").exists()
    kept = RunFolder(tmp_path / "kept")
    kept.lock()
    kept.write_text("config.json", "{}")
    kept.unlock()
    assert (tmp_path / "kept" / "config.json").is_file()
    (tmp_path / "mine").mkdir()  # an empty folder of the user's: not the lock's to remove
    mine = RunFolder(tmp_path / "mine")
    mine.lock()
    mine.unlock()
    assert (tmp_path / "mine").is_dir()
