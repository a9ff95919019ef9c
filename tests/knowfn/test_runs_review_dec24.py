"""Run folders after the review of 2026-12-24: --force keeps the user's own files, a resumed
run keeps its label."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from knowfn.cli import main

CARTPOLE = Path(__file__).resolve().parents[2] / "rules" / "cartpole.yaml"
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


@pytest.fixture(scope="module")
def tutored_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run = tmp_path_factory.mktemp("review") / "r1"
    assert main(["train", *QUICK, "--rules", str(CARTPOLE), "--steps", "300",
                 "--out", str(run)]) == 0
    return run


def test_compare_refuses_a_non_finite_return_with_its_line(
        tutored_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    copy = tmp_path / "edited"
    shutil.copytree(tutored_run, copy)
    lines = (copy / "metrics.jsonl").read_text().splitlines()
    n = next(i for i, ln in enumerate(lines) if '"type": "episode"' in ln)
    rec = json.loads(lines[n])
    rec["return"] = float("inf")
    lines[n] = json.dumps(rec)  # json writes Infinity, which json reads back
    (copy / "metrics.jsonl").write_text("\n".join(lines) + "\n")
    assert main(["compare", str(copy)]) != 0
    err = capsys.readouterr().err
    assert f"metrics.jsonl:{n + 1}: field 'return' must be a finite number or null" in err
    assert "Traceback" not in err


def test_compare_counts_each_seed_once_and_names_a_run_cut_short(
        tutored_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    backup = tmp_path / "r1-backup"
    shutil.copytree(tutored_run, backup)
    assert main(["compare", str(tutored_run), str(backup)]) != 0
    err = capsys.readouterr().err
    assert "are the same seed (0) of" in err and "give it its own --label" in err
    info = json.loads((backup / "run.json").read_text())
    info.update(seed=1, status="interrupted", steps_done=200)
    (backup / "run.json").write_text(json.dumps(info))
    assert main(["compare", str(tutored_run), str(backup)]) == 0
    captured = capsys.readouterr()
    assert f"note: {backup}" in captured.err and "is interrupted at 200 steps" in captured.err


def test_the_html_report_shows_the_ablations_effects_as_the_text_report_does(
        tutored_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "ab"
    shutil.copytree(tutored_run, run)
    rows = json.loads((run / "report.json").read_text())["rows"]
    names = [r["name"] for r in rows if r.get("kind") != "feature"]
    (run / "ablation.json").write_text(json.dumps({
        "env": "CartPole-v1", "rules": [{"name": n, "effect": 777.25 + i, "effect_lo": 1.0,
                                         "effect_hi": 900.0} for i, n in enumerate(names)]}))
    assert main(["report", str(run), "--format", "csv"]) == 0
    assert ",effect," in capsys.readouterr().out.splitlines()[0] + ","
    assert main(["report", str(run), "--html"]) == 0
    page = (run / "report.html").read_text()
    # (the page had no effects before), and its rows are sorted by them, as elsewhere
    assert "<td>779.2</td>" in page and "<td>777.2</td>" in page
    assert page.index(f'<td class="t">{names[-1]}</td>') < page.index(
        f'<td class="t">{names[0]}</td>')


def test_eval_checks_eval_json_is_writable_only_where_it_will_write_it(
        tutored_run: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from knowfn.commands import _args

    checked: list[str] = []
    real = _args.check_output_file
    monkeypatch.setattr(_args, "check_output_file",
                        lambda f, what: (checked.append(str(f)), real(f, what))[1])
    run = tmp_path / "r"
    shutil.copytree(tutored_run, run)
    for extra in (["--epsilon", "0.3"], ["--no-masks"]):  # not the run's own settings
        assert main(["eval", str(run), "--episodes", "1", *extra]) == 0
        assert not any(c.endswith("eval.json") for c in checked), extra
    assert main(["eval", str(run), "--episodes", "1"]) == 0
    assert any(c.endswith("eval.json") for c in checked)


def test_resuming_over_an_emptied_metrics_file_is_refused(
        tutored_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "r"
    shutil.copytree(tutored_run, run)
    kept = (run / "metrics.jsonl").read_text()
    (run / "metrics.jsonl").write_text("")
    assert main(["train", *QUICK, "--rules", str(CARTPOLE), "--steps", "400",
                 "--out", str(run)]) != 0
    err = capsys.readouterr().err
    assert "metrics.jsonl holds 0 of the" in err and "episodes the checkpoint at step 300" in err
    assert (run / "metrics.jsonl").read_text() == ""  # nothing appended, nothing trained
    (run / "metrics.jsonl").write_text(kept)  # restored: the run resumes
    assert main(["train", *QUICK, "--rules", str(CARTPOLE), "--steps", "400",
                 "--out", str(run)]) == 0
    assert json.loads((run / "run.json").read_text())["steps_done"] == 400
