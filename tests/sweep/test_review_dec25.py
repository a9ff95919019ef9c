"""A review of ``knowfn sweep`` (2026-12-25): problems hidden behind an unknown key, dry runs
that accepted what the run refuses, a number written otherwise read as another experiment,
interrupted runs not checked, variant names that are the sweep folder's own files, and runs
only evaluated again counted as trained."""

from __future__ import annotations

import json
from pathlib import Path

import filelock
import pytest

from knowfn.sweep import LOCK_FILE, busy, conflict, load_sweep, plan
from knowfn.sweep.plan import identity_differences, same_identity
from knowfn.sweep.results import markdown
from tests.sweep.conftest import TINY, run_command


def _write(tmp_path: Path, text: str, name: str = "s.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_every_problem_is_said_at_once_after_an_unknown_key(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = _write(tmp_path, TINY.replace("seeds: 2", "seedz: 2")
                  .replace("set: {tau_decay_steps: 300}", "set: {tau_decay_stepz: 300}")
                  .replace("rules: ", "rules: missing-"))
    assert run_command(str(spec), "--dry-run") == 1
    err = capsys.readouterr().err
    assert "unknown field 'seedz'" in err
    assert "rule file" in err and "not found" in err
    assert "tau_decay_stepz" in err and "did you mean 'tau_decay_steps'" in err
    # a value out of range too
    spec = _write(tmp_path, TINY.replace("seeds: 2", "seeds: 0").replace("rules: ",
                                                                          "rules: missing-"))
    assert run_command(str(spec), "--dry-run") == 1
    err = capsys.readouterr().err
    assert "seeds: expected greater than or equal to 1, got 0" in err and "not found" in err
    # a missing required field still stops there (nothing to check the rest against)
    spec = _write(tmp_path, TINY.replace("steps: 600\n", "").replace("rules: ",
                                                                    "rules: missing-"))
    assert run_command(str(spec), "--dry-run") == 1
    err = capsys.readouterr().err
    assert "missing required field 'steps'" in err and "not found" not in err


def test_the_dry_run_refuses_what_the_run_would(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = _write(tmp_path, TINY)
    out = tmp_path / "out"
    for extra, says in ((["--address", "auto"], "--address is for --backend ray"),
                        (["--retries", "2"], "--retries is for --backend ray")):
        with pytest.raises(Exception, match=says):
            run_command(str(spec), "--out", str(out), "--dry-run", *extra)
    afile = tmp_path / "afile"
    afile.write_text("x")
    with pytest.raises(Exception, match="cannot write there"):
        run_command(str(spec), "--out", str(out), "--dry-run", "--publish", str(afile / "x"))
    out.mkdir()
    assert not busy(out)  # (no lock file: free, and none made)
    assert not (out / LOCK_FILE).exists()
    lock = filelock.FileLock(str(out / LOCK_FILE))
    lock.acquire(timeout=0)
    try:
        assert busy(out)
        assert run_command(str(spec), "--out", str(out), "--dry-run") == 1
        assert "is in use by another knowfn sweep" in capsys.readouterr().err
    finally:
        lock.release()
    assert not busy(out)
    assert run_command(str(spec), "--out", str(out), "--dry-run") == 0


def test_a_number_written_otherwise_is_the_same_experiment() -> None:
    a = {"command": "train", "--set": {"tau_decay_steps": "200", "gamma": "0.99"}}
    b = {"command": "train", "--set": {"tau_decay_steps": "2.0e2", "gamma": "0.99"}}
    assert same_identity(a, b)
    c = {"command": "train", "--set": {"tau_decay_steps": "200", "gamma": "0.9"}}
    assert identity_differences(a, c) == ["--set gamma: 0.99 there, 0.9 now"]
    d = {"command": "train", "--set": {"tau_decay_steps": "200"}, "--preset": "cpu"}
    assert identity_differences(a, d) == ["--preset: not given there, cpu now",
                                          "--set gamma: 0.99 there, not given now"]


def test_an_interrupted_run_past_the_sweeps_steps_is_a_conflict(tmp_path: Path) -> None:
    spec = _write(tmp_path, TINY)
    job = plan(load_sweep(spec), tmp_path / "out")[0]
    job.folder.mkdir(parents=True)
    (job.folder / "run.json").write_text(json.dumps({"status": "interrupted",
                                                     "steps_done": 900}))
    clash = conflict(job)
    assert clash is not None and "a run interrupted at step 900" in clash
    assert "asks for 600" in clash
    (job.folder / "run.json").write_text(json.dumps({"status": "interrupted",
                                                     "steps_done": 300}))
    assert conflict(job) is None  # (fewer steps: it resumes)


@pytest.mark.parametrize("name", ["sweep.yaml", "Results.md", "curves.png", "sweep.lock"])
def test_a_variant_may_not_be_named_like_the_sweep_folders_own_files(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str) -> None:
    spec = _write(tmp_path, TINY.replace("name: plain", f"name: {name}"))
    assert run_command(str(spec), "--dry-run") == 1
    err = capsys.readouterr().err
    assert f"variant name {name!r} is the name of one of the sweep folder's own files" in err


def test_runs_only_evaluated_again_are_not_counted_as_trained() -> None:
    meta = {"wall_s": 3.0, "cores": 2, "backend": "local", "runs_trained": 0,
            "runs_evaluated": 4, "runs_reused": 0}
    text = markdown({}, meta, title="t", steps=600)
    assert "0 runs trained now, 4 evaluated again (trained before), 0 reused." in text


def test_a_shipped_name_as_a_variants_rules_is_explained_and_python_is_checked(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "mine.py").write_text("import knowfn\n\n@knowfn.guide(actions=['l', 'r'])\n"
                                      "def g(speed):\n    return 'l'\n")
    spec = _write(tmp_path, TINY.replace("name: plain\n    tutor: false",
                                         "name: python\n    rules: mine.py")
                  .replace(f"rules: {TINY.split('rules: ')[1].splitlines()[0]}",
                           "rules: cartpole"))
    assert run_command(str(spec), "--dry-run") == 1
    err = capsys.readouterr().err
    # a Python file of knowledge functions is loaded as its runs would load it
    assert f"{tmp_path / 'mine.py'}:1:1: guide 'g' (" in err and "reads 'speed'" in err
    assert "'cartpole' names a rule file that ships with knowfn" in err
    assert "cartpole.yaml" in err


def test_a_variant_may_take_a_python_file_of_knowledge_functions(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Sweeps took YAML rule files only; a Python file now runs as `knowfn train --rules
    mine.py` runs it (its evaluations name it, so no --trust-run-rules is needed)."""
    (tmp_path / "lean.py").write_text(
        "import knowfn\n\n@knowfn.guide(actions=['left', 'right'])\n"
        "def lean(obs):\n    return 'left' if obs[2] < 0 else 'right'\n")
    text = (TINY.replace("seeds: 2", "seeds: 1")
            .replace("name: plain\n    tutor: false", "name: python\n    rules: lean.py")
            .replace("steps: 600", "steps: 400"))
    text = text[:text.index("  - name: tutor")] + text[text.index("evaluation:"):]
    spec = _write(tmp_path, text)
    out = tmp_path / "out"
    assert run_command(str(spec), "--out", str(out), "--dry-run") == 0
    assert "python/seed0" in capsys.readouterr().out
    (job,) = plan(load_sweep(spec), out)
    assert job.train[job.train.index("--rules") + 1] == str(tmp_path / "lean.py")
    assert all("--rules" in cmd for _, cmd in job.evals)
    assert run_command(str(spec), "--out", str(out)) == 0
    run = out / "python" / "seed0"
    info = json.loads((run / "run.json").read_text())
    assert info["status"] == "finished" and info["rules_copy"] == "lean.py"
    assert json.loads((run / "eval.json").read_text())["episodes"] == 1
    from knowfn.sweep.spec import load_rule_files

    (problem,) = load_rule_files(load_sweep(spec), allow_imports=False)[1]
    assert problem.file == str(tmp_path / "lean.py")
    assert problem.message.endswith("--no-imports checks YAML rule files only")


def test_a_python_rule_files_hash_is_read_without_running_it(tmp_path: Path) -> None:
    """Each run's check re-ran the file: one that registers a feature failed the second
    time, read as edited, and its finished run was trained again."""
    from knowfn.sources import load_knowledge, python_file_sha256

    p = tmp_path / "reg.py"
    p.write_text("import knowfn\n\n@knowfn.feature\ndef dec25_tilt(obs):\n    return obs[2]\n\n"
                 "knowfn.register(dec25_tilt)\n\n@knowfn.guide(actions=['left', 'right'])\n"
                 "def lean(dec25_tilt):\n    return 'left' if dec25_tilt < 0 else 'right'\n")
    assert python_file_sha256(p) == load_knowledge(str(p)).sha256
    assert python_file_sha256(p) == python_file_sha256(p)  # (and it ran nothing again)
