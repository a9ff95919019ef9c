"""The report: Snorkel-style coverage/overlaps/conflicts and the same columns in every format."""

from __future__ import annotations

import csv
import io
import json

import pytest

import knowfn
from knowfn.errors import KnowfnError
from knowfn.report import COLUMNS, AccuracyReport

A = ["a", "b", "c"]


@pytest.fixture
def report() -> AccuracyReport:
    # States 0..3: g1 votes a always; g2 votes a, b, abstains, b; g3 votes only in state 3 (c).
    g1 = knowfn.guide(actions=A, name="g1")(lambda obs: "a")
    g2 = knowfn.guide(actions=A, name="g2")(lambda obs: [ "a", "b", None, "b"][obs])
    g3 = knowfn.guide(actions=A, name="g3")(lambda obs: "c" if obs == 3 else None)
    c = knowfn.constrain(actions=A, name="c")(lambda obs: ["c"] if obs % 2 else None)
    t = knowfn.Tutor([g1, g2, g3, c])
    for s in range(4):
        t.advise(s)
    return t.report()


def test_snorkel_style_columns(report: AccuracyReport) -> None:
    g1, g2, g3, c = (report.row(n) for n in ("g1", "g2", "g3", "c"))
    assert g1["coverage"] == 1.0 and g1["overlaps"] == 0.75 and g1["conflicts"] == 0.5
    assert g2["coverage"] == 0.75 and g2["overlaps"] == 0.75 and g2["conflicts"] == 0.5
    assert g3["coverage"] == 0.25 and g3["overlaps"] == 0.25 and g3["conflicts"] == 0.25
    assert c["kind"] == "constrain" and c["coverage"] == 0.5 and c["blocked"] == 0
    assert c["overlaps"] is None and c["weight"] is None
    assert g1["weight"] == 1.0 and g1["prior"] == 1.0 and g1["followed"] == 0
    assert report.meta["advised"] == 4


def test_every_format_has_the_same_columns(report: AccuracyReport) -> None:
    records = report.to_records()
    assert [list(r) for r in records] == [list(COLUMNS)] * 4
    for col in ("name", "kind", "coverage", "overlaps", "conflicts", "undefined", "faults",
                "followed", "policy_agreement", "advantage", "weight", "blocked"):
        assert col in COLUMNS
    md = report.to_markdown().splitlines()
    assert md[0].split("|")[1].strip() == "name" and len(md[0].split("|")) == len(COLUMNS) + 2
    assert md[2].startswith("| g1 | guide | 1.000 |")
    rows = list(csv.DictReader(io.StringIO(report.to_csv())))
    assert list(rows[0]) == list(COLUMNS) and rows[3]["name"] == "c" and rows[3]["weight"] == ""
    table = str(report).splitlines()
    assert table[0].split()[:3] == ["name", "kind", "coverage"] and table[2].startswith("g1")
    assert json.loads(report.to_json())["columns"] == list(COLUMNS)


def test_json_round_trip_and_load(report: AccuracyReport, tmp_path) -> None:
    assert AccuracyReport.from_json(report.to_json()).to_records() == report.to_records()
    path = tmp_path / "report.json"
    report.save(path)
    assert AccuracyReport.load(path).to_records() == report.to_records()
    assert report.format("csv") == report.to_csv()
    with pytest.raises(KnowfnError, match="unknown report format"):
        report.format("xml")


def test_bad_report_json_is_a_clear_error(tmp_path) -> None:
    bad = tmp_path / "report.json"
    bad.write_text('{"rows": 3}')
    with pytest.raises(KnowfnError, match=r"report\.json: not a knowfn report"):
        AccuracyReport.load(bad)
