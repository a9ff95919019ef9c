"""knowfn report's knowledge-transfer lines (knowfn.runs.transfer), from synthetic metrics."""

from __future__ import annotations

from knowfn.runs.transfer import summary

CONFIG = {"imitation": 1.0, "qfilter": 0.0, "n_step": 10, "pretrain_updates": 2000,
          "handover": "coin", "margin_loss": 0.0, "tau_decay_steps": 500}


def _rows() -> list[dict[str, float]]:
    rows = []
    for step in range(100, 1001, 100):  # imitation's share falls, the Q-filter's rises
        rows.append({"step": step, "imitation_share": 1.0 - step / 1000,
                     "labelled": 1.0, "stepped_aside": step / 1000})
    return rows


def test_the_summary_names_the_settings_and_three_phases() -> None:
    lines = summary(CONFIG, _rows())
    assert lines[0] == ("knowledge transfer: imitation=1.0, qfilter=0.0, n_step=10, "
                        "pretrain_updates=2000, handover=coin, margin_loss=0.0")
    first, handover, last = lines[2], lines[3], lines[4]
    assert first.split()[-3:] == ["90%", "100%", "10%"]
    assert "handover" in handover and handover.split()[-3:] == ["50%", "100%", "50%"]
    assert last.split()[-3:] == ["0%", "100%", "100%"]


def test_without_imitation_records_it_says_so_or_stays_silent() -> None:
    assert summary({}, _rows()) == []  # a folder from before the transfer fields
    lines = summary(CONFIG, [{"step": 100, "loss": 0.1}])
    assert lines[1].strip() == "no imitation recorded (no update had a labelled state)"
    assert len(summary(dict(CONFIG, imitation=0.0), [])) == 1
