"""`knowfn report RUN_DIR`: the terminal table, legend and findings; --features; the
ablation's effects from the run folder in every format; --html."""

from __future__ import annotations

import csv
import io
import json
import sys
import types
from pathlib import Path

import pytest

from knowfn.cli import main
from tests.knowfn.test_runs import _run_folder

ABLATION = {"kind": "knowfn-ablation", "version": 1, "method": "leave-one-out",
            "env": "CartPole-v1", "episodes": 5, "seeds": [0], "sticky": 0.0,
            "baseline": {"mean": 50.0, "lo": 45.0, "hi": 55.0},
            "rules": [{"name": "lean", "kind": "guide", "effect": -23.0, "lo": -29.0,
                       "hi": -17.0, "n": 5}]}


def _report(capsys: pytest.CaptureFixture[str], *argv: str) -> str:
    assert main(["report", *argv]) == 0
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return out


def test_table_legend_and_features(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = _run_folder(tmp_path / "run")
    out = _report(capsys, str(run))
    assert out.splitlines()[0].split()[:2] == ["rule", "kind"]
    assert "cover%  % of advised states" in out and "polarity" in out
    assert "lean" in out and "effect" not in out.splitlines()[0]  # no ablation: no column
    assert max(map(len, out.splitlines())) <= 100


def test_effects_from_the_run_folders_ablation(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    run = _run_folder(tmp_path / "run")
    (run / "ablation.json").write_text(json.dumps(ABLATION))
    out = _report(capsys, str(run))
    assert out.splitlines()[0].split()[2] == "effect" and "-23±6" in out
    assert "`lean` lowers the tutor's return by 23 ± 6: consider removing it" in out
    data = json.loads(_report(capsys, str(run), "--format", "json"))
    assert data["rows"][0]["effect"] == -23.0 and data["meta"]["ablation"]["env"] == \
        "CartPole-v1"
    rows = list(csv.DictReader(io.StringIO(_report(capsys, str(run), "--format", "csv"))))
    assert rows[0]["effect_lo"] == "-29.0"
    # a damaged ablation: the report stands, with a line saying why effects are missing
    (run / "ablation.json").write_text("[1, 2]")
    out = _report(capsys, str(run))
    assert "rule effects: not shown" in out and "not a knowfn ablation" in out


def test_html_writes_into_the_run_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    run = _run_folder(tmp_path / "run")
    calls: list[Path] = []

    def write_html(run_dir: Path) -> Path:  # stands in for knowfn.html_report's
        calls.append(Path(run_dir))
        return Path(run_dir) / "report.html"

    monkeypatch.setitem(sys.modules, "knowfn.html_report",
                        types.SimpleNamespace(write_html=write_html))
    out = _report(capsys, str(run), "--html")
    assert calls == [run] and out.strip() == str(run / "report.html")
