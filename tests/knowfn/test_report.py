"""The report: Snorkel-style coverage/overlaps/conflicts and the same columns in every format."""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

import knowfn
from knowfn.errors import KnowfnError
from knowfn.report import COLUMNS, AccuracyReport, attach_effects, load_effects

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
    # the terminal table is a compact subset (rule, kind, ..., cover%) with a legend
    table = str(report).splitlines()
    assert table[0].split()[:2] == ["rule", "kind"] and "cover%" in table[0]
    assert table[2].startswith("g1")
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


# ----------------------------------------------------------------------------- issue 16
BREAKOUT_META = {"advised": 100_000, "no_advice": 12, "all_forbidden": 0, "feedback": 99_000,
                 "evidence_steps": 98_000, "dropped_q": 0, "handover_feedback": 50_000,
                 "informed_min": 990, "taken": {"NOOP": 5000, "FIRE": 3000, "RIGHT": 40_000,
                                                "LEFT": 12},
                 "actions": ["NOOP", "FIRE", "RIGHT", "LEFT"]}
ABLATION = {"kind": "knowfn-ablation", "version": 1, "method": "leave-one-out",
            "env": "breakout", "episodes": 10, "seeds": [0, 1], "sticky": 0.25,
            "baseline": {"mean": 10.0, "lo": 8.0, "hi": 12.0}, "future_key": [1],
            "rules": [{"name": "follow_ball_when_moving", "kind": "guide", "effect": 12.3,
                       "lo": 8.1, "hi": 16.5, "n": 20},
                      {"name": "saboteur_pushes_wrong", "kind": "guide", "effect": -23.4,
                       "lo": -29.5, "hi": -17.3, "n": 20},
                      {"name": "no_left_at_the_left_wall", "kind": "constrain",
                       "effect": 0.4, "lo": -1.2, "hi": 2.0, "n": 20},
                      {"name": "not_in_this_report", "effect": 1.0}]}


def breakout_like(**extra: object) -> AccuracyReport:
    """A Breakout run's report with every column the terminal shows filled (fake rows,
    ~20-character names) — what must fit 100 columns."""
    rows = [
        dict(name="never_votes_at_all_xx", kind="guide", coverage=0.0, undefined=5000,
             faults=0, weight=1.0, trust=1.0, prior=1.0, evidence=0),
        dict(name="saboteur_pushes_wrong", kind="guide", coverage=0.5, faults=1234,
             weight=0.34, trust=0.17, prior=2.0, policy_agreement=0.34, agreement_lo=0.30,
             agreement_hi=0.38, own_agreement=0.12, advantage=-1.234, advantage_lo=-1.5,
             advantage_hi=-0.9, polarity={"LEFT": 1.0}, evidence=50_000),
        dict(name="follow_ball_when_moving", kind="guide", coverage=0.91, faults=0,
             weight=1.234, trust=1.234, prior=1.0, policy_agreement=0.56, agreement_lo=0.51,
             agreement_hi=0.60, own_agreement=0.55, advantage=0.0123, advantage_lo=0.0081,
             advantage_hi=0.0165, polarity={"RIGHT": 0.45, "LEFT": 0.40, "FIRE": 0.15},
             evidence=90_000),
        dict(name="no_left_at_the_left_wall", kind="constrain", coverage=0.12, faults=0,
             blocked=18_935, untried=64, polarity={"LEFT": 1.0}),
        dict(name="ball_x", kind="feature", coverage=0.97, undefined=300, faults=0),
        *extra.get("rows", []),  # type: ignore[misc]
    ]
    return AccuracyReport.from_records(rows, BREAKOUT_META)


def test_terminal_report_of_a_breakout_run_fits_100_columns_with_a_legend() -> None:
    report = attach_effects(breakout_like(), ABLATION)
    for text in (str(report), report.to_table(features=True)):
        lines = text.splitlines()
        assert max(map(len, lines)) <= 100, max(lines, key=len)
    lines = str(report).splitlines()
    header = lines[0].split()
    assert header == ["rule", "kind", "effect", "weight", "trust", "agree%", "own%", "adv",
                      "cover%", "blk/untr", "faults"]
    # one legend line per shown column, right under the table (after one blank line)
    legend = lines[2 + 4 + 1:2 + 4 + 1 + len(header)]
    assert [ln.split()[0] for ln in legend] == header
    assert "masked actions are never learned" in str(report)
    assert "--no-masks" in str(report)
    row = next(ln for ln in lines if ln.startswith("follow_ball"))
    assert "56 [51–60]" in row and "+12±4" in row and "+0.012±0.004" in row
    assert "18935/64" in next(ln for ln in lines if ln.startswith("no_left"))
    assert "1 features not shown" in str(report)
    assert "ball_x" in report.to_table(features=True)
    # long names are cut in the table, never in the findings
    long = breakout_like(rows=[dict(name="x" * 60, kind="guide", coverage=0.0, weight=1.0)])
    text = str(attach_effects(long, ABLATION))
    assert max(map(len, text.splitlines())) <= 100 and "x" * 60 in text.replace("\n  ", "")


def test_empty_columns_are_left_out_of_the_terminal_table() -> None:
    rows = [dict(name="g", kind="guide", coverage=0.5, weight=1.0, trust=1.0, faults=0)]
    header = str(AccuracyReport.from_records(rows, {})).splitlines()[0].split()
    assert header == ["rule", "kind", "weight", "trust", "cover%", "faults"]


def _findings(report: AccuracyReport) -> str:
    text = str(report)
    return " ".join(text[text.index("\nfindings\n"):].split())


def test_findings_say_what_the_numbers_mean() -> None:
    found = _findings(attach_effects(breakout_like(), ABLATION))
    assert ("`saboteur_pushes_wrong` lowers the tutor's return by 23 ± 6: consider "
            "removing it") in found
    assert "`follow_ball_when_moving` raises the tutor's return by 12 ± 4" in found
    assert "`saboteur_pushes_wrong` is contradicted by the agent in 66% of its states" in found
    # it blocked LEFT where the agent wanted it and had tried it (then): so LEFT was tried,
    # whatever its count now (the "never tried" finding: tests/knowfn/test_report_stats_dec25)
    assert ("`no_left_at_the_left_wall` forbade the action the agent wanted, and had tried, in "
            "18935 states") in found and "never tried" not in found
    assert "`saboteur_pushes_wrong` faulted in 1234 states" in found
    assert "`never_votes_at_all_xx` never voted in 100000 advised states" in found
    # an effect interval that holds 0 says nothing; agreement within [.5, 1] neither
    assert "no_left_at_the_left_wall` lowers" not in found and "raises the tutor's return by 0" \
        not in found
    assert "follow_ball_when_moving` is contradicted" not in found


def test_rows_sort_by_effect_when_known_else_by_weight_features_last() -> None:
    plain = breakout_like()
    assert [r["name"] for r in plain.sorted().rows] == [
        "follow_ball_when_moving", "never_votes_at_all_xx", "saboteur_pushes_wrong",
        "no_left_at_the_left_wall", "ball_x"]
    with_effects = attach_effects(plain, ABLATION)
    assert [r["name"] for r in with_effects.rows] == [
        "follow_ball_when_moving", "no_left_at_the_left_wall", "saboteur_pushes_wrong",
        "never_votes_at_all_xx", "ball_x"]
    assert with_effects.row("saboteur_pushes_wrong")["effect_lo"] == -29.5
    assert with_effects.meta["ablation"]["baseline"] == {"mean": 10.0, "lo": 8.0, "hi": 12.0}
    assert "future_key" not in with_effects.meta["ablation"]
    # the tutor's own report is sorted: by weight, constrains after guides
    g_low = knowfn.guide(actions=A, name="low", weight=0.5)(lambda obs: "a")
    c = knowfn.constrain(actions=A, name="c")(lambda obs: None)
    g_high = knowfn.guide(actions=A, name="high", weight=2.0)(lambda obs: "b")
    t = knowfn.Tutor([g_low, c, g_high])
    assert [r["name"] for r in t.report().rows] == ["high", "low", "c"]


def test_attach_effects_is_tolerant_but_rejects_what_is_no_ablation() -> None:
    partial = {"rules": [{"name": "saboteur_pushes_wrong", "effect": "n/a", "lo": None},
                         {"effect": 3.0}, "junk"]}
    row = attach_effects(breakout_like(), partial).row("saboteur_pushes_wrong")
    assert (row["effect"], row["effect_lo"], row["effect_hi"]) == (None, None, None)
    for bad in ([1, 2], {"kind": "something-else", "rules": []}, {"rules": 3}):
        with pytest.raises(KnowfnError, match=r"ablation\.json: not a knowfn ablation"):
            attach_effects(breakout_like(), bad)


def test_load_effects_from_a_run_folder(tmp_path) -> None:
    report = breakout_like()
    assert load_effects(report, tmp_path) == (report, None)
    (tmp_path / "ablation.json").write_text(json.dumps(ABLATION))
    with_effects, note = load_effects(report, tmp_path)
    assert note is None and with_effects.row("saboteur_pushes_wrong")["effect"] == -23.4
    (tmp_path / "ablation.json").write_text("{broken")
    same, note = load_effects(report, tmp_path)
    assert same is report and note is not None and "ablation.json" in note


def test_every_format_keeps_the_new_columns() -> None:
    report = attach_effects(breakout_like(), ABLATION)
    for col in ("trust", "agreement_lo", "agreement_hi", "advantage_lo", "advantage_hi",
                "own_agreement", "polarity", "untried", "effect", "effect_lo", "effect_hi"):
        assert col in COLUMNS
    rows = list(csv.DictReader(io.StringIO(report.to_csv())))
    assert rows[0]["polarity"] == "RIGHT 45% LEFT 40% FIRE 15%"
    data = json.loads(report.to_json())
    assert data["rows"][0]["polarity"] == {"RIGHT": 0.45, "LEFT": 0.40, "FIRE": 0.15}
    assert AccuracyReport.from_json(report.to_json()).to_records() == report.to_records()
    assert "RIGHT 45% LEFT 40% FIRE 15%" in report.to_markdown()


def test_to_pandas() -> None:
    import pandas as pd  # an optional extra for users; the dev extra (make test, CI) brings it
    df = attach_effects(breakout_like(), ABLATION).to_pandas()
    assert isinstance(df, pd.DataFrame) and list(df.columns) == list(COLUMNS)
    assert df.loc[df["name"] == "saboteur_pushes_wrong", "effect"].item() == -23.4
    assert df.attrs["advised"] == 100_000


def test_to_pandas_without_pandas_names_the_install(monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib

    real = importlib.import_module

    def no_pandas(name: str, *a: object) -> object:
        if name == "pandas":
            raise ImportError("No module named 'pandas'")
        return real(name, *a)  # type: ignore[arg-type]

    monkeypatch.setattr(importlib, "import_module", no_pandas)
    with pytest.raises(KnowfnError, match="pip install pandas"):
        breakout_like().to_pandas()


@pytest.mark.parametrize(("edit", "said"), [
    (lambda d: d["rows"][0].update(coverage="abc"), "'coverage' must be a finite number"),
    (lambda d: d["rows"][0].update(polarity=3), "'polarity' must map action names"),
    (lambda d: d["rows"][0].update(kind="wizard"), "'kind' must be one of guide, constrain"),
    (lambda d: d["meta"].update(advised="x"), "meta.advised must be a whole number"),
    (lambda d: d.update(meta=[1]), "'meta' must be an object"),
])
def test_a_damaged_report_file_is_one_line_naming_the_field(
        edit: Callable[[dict[str, Any]], None], said: str) -> None:
    row = {"name": "lean", "kind": "guide", "coverage": 0.5, "polarity": {"a": 1.0}}
    data: dict[str, Any] = {"rows": [row], "meta": {"advised": 10, "actions": ["a", "b"]}}
    AccuracyReport.from_json(json.dumps(data))  # (the undamaged file loads)
    edit(data)
    with pytest.raises(KnowfnError, match="edited or damaged") as err:
        AccuracyReport.from_json(json.dumps(data), source="r/report.json")
    assert str(err.value).startswith("r/report.json: ") and said in str(err.value)


def test_a_pipe_in_a_rule_name_stays_one_markdown_cell() -> None:
    @knowfn.guide(actions=A, name="left|right")
    def rule(obs: Any) -> str:
        return "a"

    row = knowfn.Tutor([rule]).report().to_markdown().splitlines()[2]
    assert row.startswith("| left\\|right | guide |")
    assert row.count(" | ") == len(COLUMNS) - 1  # (one cell per column)


def test_findings_tell_a_condition_that_raised_from_a_missing_value() -> None:
    from knowfn.report_text import findings

    row = {c: None for c in COLUMNS} | {"name": "far", "kind": "guide", "coverage": 0.0,
                                        "undefined": 30}
    first = "rule 'far' (r.yaml:5:5): cannot evaluate 'when': IndexError: index 9 is out of bounds"
    raised = AccuracyReport((row,), {"advised": 30, "condition_errors": {
        "far": {"states": 30, "first": first}}})
    (said,) = findings(raised)
    assert "never voted in 30 advised states (undefined in 30: its condition raised in 30 of " \
           "them; first: rule 'far'" in said
    (said,) = findings(AccuracyReport((row,), {"advised": 30}))
    assert "a value it reads was missing, a None feature or NaN" in said
    covered = AccuracyReport(({**row, "coverage": 0.5, "undefined": 10},), {
        "advised": 30, "condition_errors": {"far": {"states": 4, "first": first}}})
    assert any("`far`'s condition raised in 4 of its 10 undefined states" in f
               for f in findings(covered))


def test_an_ablation_of_another_env_or_other_rules_is_not_attached(tmp_path: Path) -> None:
    from knowfn.runs import RunFolder

    report = breakout_like()
    RunFolder(tmp_path).write_info({"env": "breakout", "seed": 0, "steps_done": 1,
                                    "status": "finished", "tutor": True})
    for doc, said in (({**ABLATION, "env": "CartPole-v0"}, "it was played on CartPole-v0, "
                                                           "this run trained on breakout"),
                      ({**ABLATION, "rules": [{"name": "push_left", "effect": 1.0}]},
                       "none of its rules (push_left) is one of this run's")):
        (tmp_path / "ablation.json").write_text(json.dumps(doc))
        same, note = load_effects(report, tmp_path)
        assert same is report and note is not None and said in note
    rules: Any = ABLATION["rules"]
    damaged = {**ABLATION, "rules": [rules[0], {"name": "saboteur_pushes_wrong", "effect": "x"}]}
    (tmp_path / "ablation.json").write_text(json.dumps(damaged))
    attached, note = load_effects(report, tmp_path)
    assert attached.row("follow_ball_when_moving")["effect"] == 12.3
    assert note is not None and "no numbers for saboteur_pushes_wrong" in note
