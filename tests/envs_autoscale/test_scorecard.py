"""envs_autoscale.scorecard: names to scenarios and baselines, one table for any policies, and
its four formats (``knowfn scorecard`` end to end: tests/agents/test_autoscale_cli.py)."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path
from typing import Any

import pytest

from envs_autoscale import DELTAS, EVAL, TRAIN
from envs_autoscale import baselines as b
from envs_autoscale import scorecard as sc
from knowfn.errors import KnowfnError

ROOT = Path(__file__).resolve().parents[2]
RULES = ROOT / "rules" / "autoscale.yaml"
HOLD = DELTAS.index(0)


def hold(obs: Any, info: Any) -> int:
    return HOLD


def test_scenario_groups_and_names() -> None:
    assert sc.scenario_names("held-out") == EVAL
    assert sc.scenario_names("train") == TRAIN
    assert set(EVAL).isdisjoint(TRAIN)
    assert sc.scenario_names("eval-flash, train-ramp,eval-flash") == ("eval-flash", "train-ramp")
    assert sc.scenario_names(["eval-ramp"]) == ("eval-ramp",)


@pytest.mark.parametrize(("spec", "said"), [
    ("eval-flsh", "did you mean 'eval-flash'?"),
    ("held_out", "did you mean 'held-out'?"),
    (" , ", "no scenario named"),
    ("missing.csv", "no such CSV trace file"),
])
def test_bad_scenarios_say_what_is_known(spec: str, said: str) -> None:
    with pytest.raises(KnowfnError, match="--scenarios") as err:
        sc.scenario_names(spec)
    assert said in str(err.value)


def test_a_csv_trace_is_a_scenario(tmp_path: Path) -> None:
    trace = tmp_path / "mine.csv"
    trace.write_text("timestamp,requests\n" + "".join(f"{30 * i},{900 + 30 * i}\n"
                                                       for i in range(40)))
    card = sc.score([sc.Entry("hold", hold)], sc.scenario_names(str(trace)), [0])
    assert card.scenarios == (str(trace),)
    assert card.row("hold", str(trace)).cost > 0


def test_baseline_names() -> None:
    assert sc.baseline_names("hpa,step,hpa") == ("hpa", "step")
    assert sc.baseline_names("none") == ()
    assert sc.baseline_names("") == ()
    with pytest.raises(KnowfnError, match="did you mean 'hpa-calibrated'") as err:
        sc.baseline_names("hpa,hpa-calibratd")
    assert "hpa, hpa-calibrated, static, step" in str(err.value)
    with pytest.raises(KnowfnError, match="unknown baseline 'ppo'"):
        sc.baseline("ppo")


def test_the_card_is_evaluate_policy_per_scenario_plus_summaries() -> None:
    scenarios, seeds = ("eval-flash", "eval-steady"), (0, 1)
    hpa = sc.baseline("hpa")
    card = sc.score([sc.Entry("hold", hold), hpa], scenarios, seeds, reference="hpa")
    assert [(r.policy, r.scenario) for r in card.rows] == [
        ("hold", "eval-flash"), ("hold", "eval-steady"), ("hpa", "eval-flash"),
        ("hpa", "eval-steady"), ("hold", "all (mean)"), ("hpa", "all (mean)")]
    direct = b.evaluate_policy(b.HPA(), scenarios, seeds)
    for r in direct.rows:  # the same episodes as the library's own evaluation
        row = card.row("hpa", r.scenario)
        assert (row.cost, row.slo_violation_pct, row.scaling_actions,
                row.constrain_violations) == (r.cost, r.slo_violation_pct, r.scaling_actions,
                                              r.constrain_violations)
        assert row.cost_vs_reference_pct == 0.0 and row.slo_vs_reference_pp == 0.0
    for s in scenarios:
        mine, ref = card.row("hold", s), card.row("hpa", s)
        assert mine.cost_vs_reference_pct == pytest.approx(100 * (mine.cost / ref.cost - 1))
        assert mine.slo_vs_reference_pp == pytest.approx(mine.slo_violation_pct
                                                         - ref.slo_violation_pct)
        assert mine.scaling_actions == 0  # holding never scales
    total = card.row("hold")
    assert total.summary and total.cost == pytest.approx(
        (card.row("hold", scenarios[0]).cost + card.row("hold", scenarios[1]).cost) / 2)
    ref_total = card.row("hpa").cost
    assert total.cost_vs_reference_pct == pytest.approx(100 * (total.cost / ref_total - 1))
    assert card.reference == "hpa"


def test_without_the_reference_there_is_no_relative_column() -> None:
    card = sc.score([sc.Entry("hold", hold)], ["eval-flash"], [0])
    assert card.reference is None
    assert all(r.cost_vs_reference_pct is None for r in card.rows)
    assert "vs ref" not in card.format("table")


def test_the_four_formats_hold_the_same_rows() -> None:
    card = sc.score([sc.Entry("hold", hold, "holds"), sc.baseline("step")], ["eval-flash"],
                    [0], reference="step")
    data = json.loads(card.format("json"))
    assert data["rows"] == card.to_records() and data["reference"] == "step"
    assert [p["name"] for p in data["policies"]] == ["hold", "step"]
    rows = list(csv.DictReader(io.StringIO(card.format("csv"))))
    assert [(r["policy"], r["scenario"]) for r in rows] == [
        (r.policy, r.scenario) for r in card.rows]
    assert float(rows[0]["cost"]) == card.rows[0].cost
    md = card.format("markdown").splitlines()
    assert md[0].startswith("| policy | scenario | cost |") and md[1].startswith("|---|")
    assert sum(line.startswith("| ") for line in md) == 1 + len(card.rows)
    table = card.format("table")
    assert "hold: holds" in table and "all (mean)" in table
    with pytest.raises(KnowfnError, match="did you mean 'json'"):
        card.format("jsn")


def test_names_must_be_unique_and_something_must_play() -> None:
    with pytest.raises(KnowfnError, match="both named 'x'"):
        sc.score([sc.Entry("x", hold), sc.Entry("x", hold)], ["eval-flash"], [0])
    with pytest.raises(KnowfnError, match="nothing to score"):
        sc.score([], ["eval-flash"], [0])
    with pytest.raises(KnowfnError, match="--seeds: at least one seed"):
        sc.score([sc.Entry("x", hold)], ["eval-flash"], [])
    # no scenario made a summary row of NaNs (the mean of nothing)
    with pytest.raises(KnowfnError, match="--scenarios: no scenario to play on; name at least "
                                          "one"):
        sc.score([sc.Entry("x", hold)], (), [0])


def test_static_stays_within_the_env_bounds() -> None:
    wide, narrow = sc.static_baseline(), sc.static_baseline({"max_replicas": 10})
    assert wide.replicas > 10 and narrow.replicas == 10
    card = sc.score([sc.Entry("static", narrow)], ["eval-steady"], [0],
                    env_options={"max_replicas": 10})
    assert card.row("static").constrain_violations == 0  # never pushes past max_replicas


def test_the_rules_alone_never_break_a_constrain() -> None:
    rules = sc.rules_policy(str(RULES))
    assert rules.name == "rules:autoscale"
    card = sc.score([rules], ["eval-flash", "eval-bursty"], [0])
    assert all(r.constrain_violations == 0 for r in card.rows)
    assert card.row("rules:autoscale").scaling_actions > 0


def test_rules_for_another_env_are_refused() -> None:
    with pytest.raises(KnowfnError, match="not autoscaling rules"):
        sc.rules_policy(str(ROOT / "rules" / "cartpole.yaml"))
