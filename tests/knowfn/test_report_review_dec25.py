"""``knowfn report`` on an interrupted run (review of 2026-12-25): it says so, and its
knowledge-transfer lines read only the log records up to the checkpoint the report is of."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from knowfn.cli import main
from tests.agents.fakes import train_cartpole_run


def test_the_report_of_an_interrupted_run_says_so_and_stops_at_its_checkpoint(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = train_cartpole_run(tmp_path, 3000)
    capsys.readouterr()
    assert main(["report", str(run)]) == 0
    finished = capsys.readouterr()
    assert "note:" not in finished.err and "knowledge transfer" in finished.out
    info = json.loads((run / "run.json").read_text())
    # as a run killed after its checkpoint at step 1,000 leaves it: records past it
    info.update(status="interrupted", steps_done=1000)
    (run / "run.json").write_text(json.dumps(info))
    metrics = [json.loads(ln) for ln in (run / "metrics.jsonl").read_text().splitlines()]
    assert any(m["type"] == "train" and m["step"] > 1000 for m in metrics)
    for fmt in ("table", "json"):
        assert main(["report", str(run), "--format", fmt]) == 0
        out = capsys.readouterr()
        assert "is interrupted: this report is of its last checkpoint, step 1,000 of 3,000" \
            in out.err
        if fmt == "json":
            json.loads(out.out)  # (the note stays out of the parseable output)
    # the transfer lines are the same as those of the records up to step 1,000 alone
    from knowfn.runs import RunFolder
    from knowfn.runs.transfer import summary

    folder = RunFolder(run)
    upto = [r for r in folder.metrics("train") if r["step"] <= 1000]
    assert main(["report", str(run)]) == 0
    text = capsys.readouterr().out
    expected = summary(folder.config_data(), upto)
    assert expected and all(line in text for line in expected)
    assert expected != summary(folder.config_data(), folder.metrics("train"))


def test_the_html_page_of_an_interrupted_run_stops_at_its_checkpoint(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import knowfn.html_report as html

    run = train_cartpole_run(tmp_path, 2000)
    seen: dict[str, float] = {}
    real_returns, real_weights = html.return_series, html.weight_series

    def returns(episodes: Any, window: int = 20) -> Any:
        seen["episodes"] = max(float(r["step"]) for r in episodes)
        return real_returns(episodes, window)

    def weights(train: Any) -> Any:
        seen["train"] = max(float(r["step"]) for r in train)
        return real_weights(train)

    monkeypatch.setattr(html, "return_series", returns)
    monkeypatch.setattr(html, "weight_series", weights)
    html.write_html(run)
    assert seen["episodes"] > 1000 and seen["train"] > 1000  # (finished: every record)
    info = json.loads((run / "run.json").read_text())
    info.update(status="interrupted", steps_done=1000)
    (run / "run.json").write_text(json.dumps(info))
    html.write_html(run)
    assert seen["episodes"] <= 1000 and seen["train"] <= 1000
