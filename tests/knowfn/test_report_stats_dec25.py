"""What the report says about the rules, after the statistics review of 2026-12-25: one
regression test each, on small fakes computed by hand."""

from __future__ import annotations

import warnings
from typing import Any

import pytest

import knowfn

A = ["left", "right", "noop"]


def _rows(tutor: knowfn.Tutor) -> dict[str, dict[str, Any]]:
    return {r["name"]: r for r in tutor.report().to_records()}


def test_a_forbidden_actions_q_is_no_evidence_for_or_against_a_guide() -> None:
    @knowfn.guide(actions=A)
    def go_right(obs: Any) -> str:
        return "right"

    @knowfn.guide(actions=A)
    def right_or_noop(obs: Any) -> dict[str, float]:
        return {"right": 1.0, "noop": 1.0}

    @knowfn.constrain(actions=A)
    def no_right(obs: Any) -> list[str]:
        return ["right"]

    tutor = knowfn.Tutor([go_right, right_or_noop, no_right])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(50):  # right's Q (5) is untrained: the mask never lets it be taken
            tutor.feedback(tutor.advise([0.0]), action=0, q_values=[1.0, 5.0, 0.0])
    rows = _rows(tutor)
    # was: advantage 4.5 (5 - mean of all three), agreement 0, trust 1 forever
    assert rows["go_right"]["evidence"] == 0 and rows["go_right"]["advantage"] is None
    # right_or_noop over the allowed actions: all of its vote on noop; A = 0 - (1 + 0) / 2
    assert rows["right_or_noop"]["advantage"] == pytest.approx(-0.5)
    assert rows["right_or_noop"]["policy_agreement"] == 0.0  # greedy (left) is not noop
    assert rows["right_or_noop"]["trust"] < 1.0


def test_an_action_tried_enough_when_it_was_forbidden_is_not_called_never_tried() -> None:
    @knowfn.guide(actions=A)
    def go_left(obs: Any) -> str:
        return "left"

    @knowfn.constrain(actions=A)
    def no_right_late(obs: Any) -> list[str] | None:
        return ["right"] if obs[0] > 0 else None

    tutor = knowfn.Tutor([go_left, no_right_late])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(150):  # right taken 150× (informed: the minimum is 100 this early)
            tutor.feedback(tutor.advise([0.0]), action=1, q_values=[0.0, 1.0, 0.0])
        for _ in range(19_850):  # then forbidden where the agent's Q wants it
            tutor.feedback(tutor.advise([1.0]), action=0, q_values=[0.5, 1.0, 0.0])
    text = str(tutor.report())
    assert "forbade the action the agent wanted, and had tried, in 14850 states" in text
    assert "never tried" not in text  # (was: both, about the same action)


def test_an_action_taken_a_few_times_is_tried_too_rarely_not_never() -> None:
    from knowfn.report_text import _constrain_findings

    row = {"name": "c", "kind": "constrain", "polarity": {"right": 1.0}, "blocked": 0}
    found = _constrain_findings(row, {"right": 7}, 200, 20_000)
    assert found[0].startswith("`c` forbids an action the agent tried too rarely (fewer than "
                               "the 200 times an action's Q needs): right (taken 7×): its Q "
                               "is hardly learned")
    assert "never tried: right (taken 0×): its Q is never learned" in _constrain_findings(
        row, {"right": 0}, 200, 20_000)[0]


def test_the_effect_cell_and_its_finding_give_the_same_numbers() -> None:
    from knowfn.report_text import _effect_finding, _pm

    # (was: the cell -300±100, whose interval [-400, -200] misses the real [-471.5, -228])
    assert _pm(-349.8, -471.5, -228.0) == "-350±120"
    row = {"name": "wrong_push", "effect": -349.8, "effect_lo": -471.5, "effect_hi": -228.0}
    assert _effect_finding(row) == ["`wrong_push` lowers the tutor's return by 350 ± 120: "
                                    "consider removing it"]
    assert _pm(23.0, -9.0, 55.0) == "+23±32" and _pm(0.42, 0.37, 0.47) == "+0.42±0.05"


def test_a_tutor_asked_nothing_yet_shows_no_data_not_zero() -> None:
    @knowfn.feature
    def x(obs: Any) -> float:
        return float(obs[0])

    @knowfn.guide(actions=["left", "right"])
    def g(x: float) -> str | None:
        return "left" if x > 0 else None

    report = knowfn.Tutor([g], features=[x]).report()
    assert report.row("g")["coverage"] is None and report.row("g")["overlaps"] is None
    assert report.row("x")["coverage"] is None  # (was: 0% defined beside 0 undefined)


def test_the_run_folders_report_md_is_the_report_as_knowfn_report_shows_it(
        tmp_path: Any) -> None:
    import json

    from knowfn.ablation.result import Ablation
    from knowfn.report import AccuracyReport
    from knowfn.runs import RunFolder

    @knowfn.guide(actions=A)
    def light(obs: Any) -> str:
        return "left"

    @knowfn.guide(actions=A, weight=3.0)
    def heavy(obs: Any) -> str:
        return "noop"

    report = knowfn.Tutor([light, heavy]).report()
    folder = RunFolder(tmp_path)
    # the ablation played before training (train --ablate): light helps, heavy hurts
    rules = [{"name": n, "kind": "guide", "effect": e, "lo": e - 5, "hi": e + 5, "n": 9}
             for n, e in (("light", 40.0), ("heavy", -30.0))]
    played = tmp_path / "played.json"
    played.write_text(json.dumps({
        "kind": "knowfn-ablation", "version": 1, "method": "leave-one-out",
        "env": "CartPole-v1", "episodes": 3, "seeds": [0, 1, 2], "sticky": None,
        "baseline": {"mean": 50.0, "lo": 40.0, "hi": 60.0}, "rules": rules}))
    folder.write_report(report)  # a checkpoint's, then the ablation saved (train --ablate)
    Ablation.load(played).save(tmp_path)
    md = (tmp_path / "report.md").read_text()
    # as knowfn report shows it: with the effects, sorted by them (was: none, by weight)
    assert md.index("| light |") < md.index("| heavy |")
    assert "| 40 | 35 | 45 |" in md and "| -30 | -35 | -25 |" in md
    stored = json.loads((tmp_path / "report.json").read_text())
    assert AccuracyReport.from_records(stored["rows"], stored["meta"]).rows  # still the data


def test_the_agents_own_agreement_reads_the_allowed_actions_as_agreement_does() -> None:
    @knowfn.guide(actions=A)
    def right_else_noop(obs: Any) -> dict[str, float]:
        return {"right": 1.0, "noop": 0.5}

    @knowfn.constrain(actions=A)
    def no_right(obs: Any) -> list[str]:
        return ["right"]

    tutor = knowfn.Tutor([right_else_noop, no_right])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for step in range(100):
            if step == 50:
                tutor.mark_handover()
            # the agent's greedy (allowed) action is noop, the guide's best allowed one
            tutor.feedback(tutor.advise([0.0]), action=2, q_values=[0.0, 5.0, 1.0],
                           followed=step < 50)
    row = _rows(tutor)["right_else_noop"]
    assert row["policy_agreement"] == 1.0
    assert row["own_agreement"] == 1.0 and row["followed"] == 50  # (was: 0.0 and 0)


@pytest.mark.parametrize("order", [["left", "right", "noop"], ["right", "left", "noop"]])
def test_a_guide_whose_top_actions_tie_is_read_the_same_in_any_action_order(
        order: list[str]) -> None:
    @knowfn.guide(actions=order)
    def both(obs: Any) -> list[str]:
        return ["left", "right"]

    @knowfn.guide(actions=order)
    def right(obs: Any) -> str:
        return "right"

    @knowfn.guide(actions=order)
    def noop(obs: Any) -> str | None:
        return "noop" if obs[0] > 0 else None

    tutor = knowfn.Tutor([both, right, noop])
    for s in range(10):  # noop votes in 5 of the 10 states
        tutor.advise([float(s % 2)])
    rows = _rows(tutor)
    # right is one of both's top actions: no conflict between them (was: 1.0 or 0.0 by the
    # order of the actions); noop shares none of them: a conflict where it votes
    assert rows["both"]["conflicts"] == 0.5 and rows["right"]["conflicts"] == 0.5
    assert rows["noop"]["conflicts"] == 0.5
    assert rows["both"]["polarity"] == {"left": 0.5, "right": 0.5}  # (was: all on the first)
    assert rows["right"]["polarity"] == {"right": 1.0}


def test_tied_votes_survive_the_logs_folding_and_a_resume() -> None:
    from knowfn.analysis import VoteLog, tie_code

    log = VoteLog(["guide", "guide"], chunk_rows=2, n_actions=3)
    both = tie_code(0b011, 3)  # left and right
    for row in ([both, 1], [both, 2], [0, 1], [both, -1], [2, 1]):
        log.append(row)  # (folded every 2 rows)
    again = VoteLog(["guide", "guide"], chunk_rows=2, n_actions=3)
    again.load_state_dict(log.state_dict())
    for copy in (log, again):
        # guide 0 against guide 1, row by row: {l, r} / r share r; {l, r} / n, l / r and
        # n / r share nothing (conflicts); guide 1 abstains in row 4
        assert copy.summaries()[0].conflicts == pytest.approx(3 / 5)
        assert copy.polarity()[0].tolist() == pytest.approx([0.5 * 3 + 1, 0.5 * 3, 1.0])


def _forbidden_right(steps: int, td: float | None = None) -> knowfn.Tutor:
    """A guide for right (and noop), a constrain forbidding right, and an agent trained
    without masks that takes right ``steps`` times after the handover."""
    g = knowfn.guide(actions=A, name="g")(lambda obs: {"right": 1.0, "noop": 0.5})
    c = knowfn.constrain(actions=A, name="c")(lambda obs: ["right"])
    tutor = knowfn.Tutor([g, c])
    tutor.mark_handover()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(steps):
            tutor.feedback(tutor.advise([0.0]), action=1, q_values=[0.0, 5.0, 1.0],
                           td_advantage=td)
    return tutor


def test_a_forbidden_action_taken_is_not_agreement_with_the_guides_allowed_top() -> None:
    tutor = _forbidden_right(10)
    assert _rows(tutor)["g"]["own_agreement"] == 0.0  # noop is its top among the allowed


def test_a_forbidden_action_taken_does_not_move_a_guides_trust_by_its_td() -> None:
    def trust(td: float | None) -> float:  # (its TD is about no allowed vote: review 25b)
        return float(_rows(_forbidden_right(200, td))["g"]["trust"])

    assert trust(3.0) == pytest.approx(trust(None))
    assert trust(-3.0) == pytest.approx(trust(None))


def test_a_forbidden_actions_td_does_not_rescale_the_allowed_ones() -> None:
    def trust(td: float | None) -> float:  # (50 forbidden steps, then 50 allowed, TD 1)
        tutor = _forbidden_right(50, td)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            for _ in range(50):
                tutor.feedback(tutor.advise([0.0]), action=2, q_values=[0.0, 5.0, 1.0],
                               td_advantage=1.0)
        return float(_rows(tutor)["g"]["trust"])

    assert trust(1000.0) == pytest.approx(trust(None))
