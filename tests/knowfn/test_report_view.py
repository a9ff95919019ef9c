"""Issue 16, the agent's view: intervals, polarity, own agreement, trust, blocked vs untried,
and their state (resume exactness, old state dicts)."""

from __future__ import annotations

import math

import numpy as np
import pytest

import knowfn
from knowfn.accuracy import AccuracyTracker, GuideStats, t95, t_interval

A = ["a", "b", "c"]
AGREE_Q, DISAGREE_Q = [1.0, 0.0], [0.0, 1.0]


def test_t95_table_and_expansion_meet() -> None:
    assert t95(1) == pytest.approx(6.3138, abs=1e-4) and t95(2) == pytest.approx(2.9200, abs=1e-4)
    assert t95(30) == pytest.approx(1.6973, abs=1e-4)
    assert t95(31) == pytest.approx(1.6955, abs=2e-4)   # exact: 1.69552
    assert t95(120) == pytest.approx(1.6577, abs=2e-4)  # exact: 1.65765
    assert t95(10 ** 6) == pytest.approx(1.64485, abs=1e-4)
    with pytest.raises(ValueError, match="degrees of freedom"):
        t95(0)


def test_t_interval_by_hand() -> None:
    assert t_interval(0.5, 1, 0.0) is None
    # values 1, 0.5, 1, 1: mean 0.875, m2 = 3 * 0.125**2 + 0.375**2 = 0.1875, s = 0.25
    lo, hi = t_interval(0.875, 4, 0.1875)  # type: ignore[misc]
    half = 2.3533634348 * 0.25 / 2  # t(0.95, 3 dof)
    assert (lo, hi) == pytest.approx((0.875 - half, 0.875 + half))


def _tracker(block_size: int = 2) -> AccuracyTracker:
    return AccuracyTracker.for_functions({"g": 1.0}, ["c"], n_actions=2, block_size=block_size)


def test_batch_means_intervals_by_hand() -> None:
    t = _tracker()
    g = t.guides["g"]
    for i, q in enumerate([AGREE_Q] * 3 + [DISAGREE_Q] + [AGREE_Q] * 4):
        t.update({"g": (1.0, 0.0)}, {}, [True, True], 0, q, False, None)
        if i < 3:
            assert g.agreement_interval() is None and g.advantage_interval() is None
    # blocks of 2: agreement means 1, .5, 1, 1 (s = .25); advantage (+-0.5 each) .5, 0, .5, .5
    half = 2.3533634348 * 0.25 / 2  # t(0.95, 3 dof)
    assert g.blocks == 4 and g.block_n == 0
    lo, hi = g.agreement_interval()  # type: ignore[misc]
    assert lo == pytest.approx(0.875 - half) and hi == 1.0  # clipped to [0, 1]
    assert g.advantage_interval() == pytest.approx((0.375 - half, 0.375 + half))
    # an unfinished block moves the point (the mean of all states), not the spread
    t.update({"g": (1.0, 0.0)}, {}, [True, True], 0, DISAGREE_Q, False, None)
    assert g.blocks == 4 and g.block_n == 1
    assert g.advantage_interval() == pytest.approx(((3.5 - 1.0) / 9 - half,
                                                    (3.5 - 1.0) / 9 + half))


def _guides() -> list[knowfn.KnowledgeFunction]:
    g1 = knowfn.guide(actions=A, name="g1", weight=2.0)(
        lambda obs: ["a", "b", "a", None][obs % 4])
    g2 = knowfn.guide(actions=A, name="g2")(lambda obs: {"b": 1.0, "c": 3.0})
    c = knowfn.constrain(actions=A, name="c")(lambda obs: ["c"] if obs % 2 else None)
    return [g1, g2, c]


def test_polarity_of_guides_and_constrains() -> None:
    t = knowfn.Tutor(_guides())
    for s in range(8):
        t.advise(s)
    t.advise(1, record=False)  # evaluation queries are not counted
    rep = t.report()
    # g1's top vote: a, b, a, (abstain), a, b, a, - : a 4 of 6, b 2 of 6 — largest first
    assert rep.row("g1")["polarity"] == {"a": 4 / 6, "b": 2 / 6}
    assert list(rep.row("g1")["polarity"]) == ["a", "b"]
    assert rep.row("g2")["polarity"] == {"c": 1.0}
    assert rep.row("c")["polarity"] == {"c": 1.0}  # forbids c in each of its 4 states
    assert "a 67% b 33%" in rep.to_csv() and "a 67% b 33%" in rep.to_markdown()
    assert '"polarity": {' in rep.to_json()


def test_trust_is_the_learned_factor_prior_free() -> None:
    t = knowfn.Tutor(_guides())
    for s in range(300):
        t.feedback(t.advise(s), action=0, q_values=[1.0, 0.0, 0.5])
    rep = t.report()
    for name in ("g1", "g2"):
        row = rep.row(name)
        assert row["trust"] == pytest.approx(row["weight"] / row["prior"])
    assert rep.row("g1")["trust"] > 1.0 > rep.row("g2")["trust"]  # a agrees, c does not
    assert rep.row("c")["trust"] is None


def test_own_agreement_counts_after_the_handover_only() -> None:
    t = knowfn.Tutor(_guides())
    for s in range(4):  # before the handover: not counted
        t.feedback(t.advise(s), action=0, q_values=[1.0, 0.0, 0.0])
    assert t.report().row("g1")["own_agreement"] is None
    t.mark_handover()
    for s, action in [(0, 0), (1, 1), (2, 2), (3, 0), (4, 0)]:  # g1 votes in 0, 1, 2, 4
        t.feedback(t.advise(s), action=action, q_values=[1.0, 0.0, 0.0])
    t.mark_handover()  # idempotent: the first mark counts
    rep = t.report()
    assert rep.row("g1")["own_agreement"] == 3 / 4
    # its top action is c, b where c is forbidden (odd states): c taken in state 2, b in 1
    # (1/5 until 2026-12-25, when its top was read over the forbidden action too)
    assert rep.row("g2")["own_agreement"] == 2 / 5
    assert rep.meta["handover_feedback"] == 4


def test_informed_threshold_grows_with_the_run() -> None:
    t = _tracker()
    assert t.informed_min() == 100
    t.feedback_calls = 25_000
    assert t.informed_min() == 250
    t.taken = [240, 0]
    t.update({}, {"c": (0,)}, [False, True], 1, [1.0, 0.0], False, None)
    assert (t.constrains["c"], t.untried["c"]) == (0, 1)  # 240 < 251 tries
    t.taken[0] = 260
    t.update({}, {"c": (0,)}, [False, True], 1, [1.0, 0.0], False, None)
    assert (t.constrains["c"], t.untried["c"]) == (1, 1)
    t.update({}, {"c": (0,)}, [False, True], 1, [0.0, 1.0], False, None)  # wants b: allowed
    assert (t.constrains["c"], t.untried["c"]) == (1, 1)
    assert t.taken == [260, 3]


def _run(t: knowfn.Tutor, rng: np.random.Generator, steps: int, start: int = 0) -> None:
    for s in range(start, start + steps):
        advice = t.advise(s)
        if s == 1500:
            t.mark_handover()
        t.feedback(advice, action=int(rng.integers(3)), q_values=rng.normal(size=3),
                   followed=bool(s % 2), td_advantage=float(rng.normal()))


def test_resumed_state_reports_exactly_as_the_uninterrupted_one() -> None:
    full = knowfn.Tutor(_guides(), seed=3)
    _run(full, np.random.default_rng(0), 2600)
    first = knowfn.Tutor(_guides(), seed=3)
    rng = np.random.default_rng(0)
    _run(first, rng, 1700)
    resumed = knowfn.Tutor(_guides(), seed=3)
    resumed.load_state_dict(first.state_dict())
    _run(resumed, rng, 900, start=1700)
    a, b = full.report(), resumed.report()
    assert a.to_records() == b.to_records() and a.meta == b.meta
    g1 = a.row("g1")
    assert g1["agreement_lo"] is not None and g1["own_agreement"] is not None
    assert g1["agreement_lo"] <= g1["policy_agreement"] <= g1["agreement_hi"]


def test_an_old_state_dict_without_the_new_fields_still_loads() -> None:
    t = knowfn.Tutor(_guides())
    _run(t, np.random.default_rng(1), 1200)
    state = t.state_dict()
    tracker = state["tracker"]
    for key in ("untried", "taken", "handover_at"):
        tracker.pop(key)
    new_fields = {"block_n", "block_agree", "block_adv", "blocks", "agree_bmean", "agree_bm2",
                  "adv_bmean", "adv_bm2", "own_n", "own_agree"}
    for g in tracker["guides"].values():
        for key in new_fields:
            g.pop(key)
    state.pop("forbade")
    state["votes"].pop("polarity")
    back = knowfn.Tutor(_guides())
    back.load_state_dict(state)
    old, new = t.report(), back.report()
    assert new.row("g1")["policy_agreement"] == old.row("g1")["policy_agreement"]
    assert new.row("g1")["weight"] == old.row("g1")["weight"]
    assert new.row("g1")["agreement_lo"] is None and new.row("g1")["own_agreement"] is None
    assert new.row("c")["untried"] == 0 and back.report().meta["handover_feedback"] is None
    # unknown fields are an error naming the guide (a newer knowfn's state)
    state["tracker"]["guides"]["g1"]["future"] = 1
    with pytest.raises(ValueError, match=r"'g1'.*future"):
        knowfn.Tutor(_guides()).load_state_dict(state)


def test_guide_stats_defaults_are_the_empty_view() -> None:
    g = GuideStats(prior=1.0)
    assert g.agreement_interval() is None and g.advantage_interval() is None
    assert math.isclose(g.factor(20.0), 1.0)


def test_the_legend_promises_an_interval_only_where_a_row_shows_one() -> None:
    from knowfn.report_text import function_table

    row = {"name": "g", "kind": "guide", "policy_agreement": 0.5, "advantage": 0.1,
           "effect": 2.0}
    plain = "\n".join(function_table([row], 200))
    assert "CI" not in plain and "half its interval" not in plain
    assert "agent's greedy action is its top action" in plain  # the legend itself stays
    shown = "\n".join(function_table([{**row, "agreement_lo": 0.4, "agreement_hi": 0.6,
                                       "advantage_lo": 0.0, "advantage_hi": 0.2,
                                       "effect_lo": 1.0, "effect_hi": 3.0}], 200))
    assert "[90% CI]" in shown and "± 90% CI" in shown and "± half its interval" in shown
    assert "50 [40–60]" in shown and "+0.1±0.1" in shown
