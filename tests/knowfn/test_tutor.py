"""The tutor ensemble: resolution, return forms, faults, masks, ties, pickling, state."""

from __future__ import annotations

import math
import pickle
import warnings
from typing import Any

import numpy as np
import pytest

import knowfn
from knowfn.errors import KnowfnWarning, KnowledgeFault, ResolutionError, Undefined
from knowfn.protocol import ABSTAIN, FAULT, UNDEFINED, StatefulTutor, TutorProtocol
from tests.knowfn import kf_module

A = ["NOOP", "FIRE", "RIGHT", "LEFT"]


def returning(value: Any, *, kind: str = "guide", name: str = "f") -> knowfn.KnowledgeFunction:
    def fn(obs):
        return value
    deco = knowfn.guide if kind == "guide" else knowfn.constrain
    return deco(actions=A, name=name)(fn)


@pytest.mark.parametrize(
    ("ret", "action", "vote"),
    [
        ("LEFT", 3, (0, 0, 0, 1)),
        (2, 2, (0, 0, 1, 0)),
        (np.int64(1), 1, (0, 1, 0, 0)),
        ([0, 0, 3, 1], 2, (0, 0, 0.75, 0.25)),
        (np.array([1.0, 0, 0, 0]), 0, (1, 0, 0, 0)),
        ({"RIGHT": 1, "LEFT": 3}, 3, (0, 0, 0.25, 0.75)),
        (["FIRE", "LEFT"], None, (0, 0.5, 0, 0.5)),  # a tie, broken by the seeded RNG
    ],
)
def test_guide_return_forms(ret: Any, action: int | None, vote: tuple[float, ...]) -> None:
    advice = knowfn.Tutor([returning(ret)]).advise(None)
    assert advice.votes["f"] == pytest.approx(vote)
    if action is not None:
        assert advice.action == action
    else:
        assert advice.action in (1, 3)
    assert advice.weights.shape == (4,) and advice.mask.all()


@pytest.mark.parametrize(
    ("ret", "detail"),
    [
        (7, "out of range"),
        (-1, "out of range"),
        ("JUMP", "not an action"),
        ([1, 0, 0], "length 4"),
        ([float("nan"), 0, 0, 1], "finite"),
        ([-1, 0, 0, 2], ">= 0"),
        (True, "bool"),
        ({"UP": 1.0}, "not an action"),
        (3.5, "float"),
        (object(), "object"),
    ],
)
def test_malformed_guide_returns_are_counted_faults_naming_the_function(ret: Any,
                                                                         detail: str) -> None:
    t = knowfn.Tutor([returning(ret, name="bad_guide")])
    with pytest.warns(KnowfnWarning, match=rf"guide 'bad_guide'.*{detail}"):
        advice = t.advise(None)
    assert advice.action is None and advice.status == (FAULT,) and not advice.votes
    row = t.report().row("bad_guide")
    assert row["faults"] == 1 and row["coverage"] == 0.0
    with pytest.raises(KnowledgeFault, match="bad_guide"):
        knowfn.Tutor([returning(ret, name="bad_guide")], strict=True).advise(None)


@pytest.mark.parametrize("ret", [[0, 1, 1], [0, 2, 1, 1], 5, "JUMP", {"LEFT"} | {3}])
def test_malformed_constrain_returns_are_faults(ret: Any) -> None:
    t = knowfn.Tutor([returning("FIRE"), returning(ret, kind="constrain", name="bad_mask")])
    with pytest.warns(KnowfnWarning, match="constrain 'bad_mask'"):
        advice = t.advise(None)
    assert advice.mask.all() and advice.action == 1 and advice.status[1] == FAULT


def test_raising_function_abstains_and_is_counted_once_warned() -> None:
    @knowfn.guide(actions=A)
    def explodes(obs):
        raise RuntimeError("boom")

    t = knowfn.Tutor([explodes, returning("FIRE")])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for _ in range(5):
            assert t.advise(None).action == 1
    assert len([w for w in caught if "explodes" in str(w.message)]) == 1
    assert t.report().row("explodes")["faults"] == 5
    with pytest.raises(KnowledgeFault, match=r"explodes.*boom"):
        knowfn.Tutor([explodes], strict=True).advise(None)


def test_undefined_is_counted_apart_from_faults() -> None:
    @knowfn.guide(actions=A)
    def not_here(obs):
        raise Undefined

    t = knowfn.Tutor([not_here])
    assert t.advise(None).status == (UNDEFINED,)
    row = t.report().row("not_here")
    assert row["undefined"] == 1 and row["faults"] == 0


def test_constrain_forms_and_mask_is_and_of_all() -> None:
    t = knowfn.Tutor([
        returning(["RIGHT", "LEFT", "FIRE", "NOOP"], name="g"),
        returning("LEFT", kind="constrain", name="c1"),
        returning([1, 1, 0, 1], kind="constrain", name="c2"),
        returning(np.array([True, True, True, True]), kind="constrain", name="c3"),
        returning(None, kind="constrain", name="c4"),
    ])
    advice = t.advise(None)
    assert advice.mask.tolist() == [True, True, False, False]
    assert advice.forbidden == {"c1": (3,), "c2": (2,)}
    assert advice.status[1:] == (1, 1, 0, ABSTAIN)
    assert advice.action in (0, 1)


def test_never_returns_a_forbidden_action_and_none_when_all_votes_are_forbidden() -> None:
    rng = np.random.default_rng(0)
    for _ in range(300):
        vote = rng.integers(0, 3, size=4).tolist()
        forbid = rng.integers(0, 2, size=4).tolist()
        t = knowfn.Tutor([returning(vote), returning(forbid, kind="constrain", name="c")])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", KnowfnWarning)
            advice = t.advise(None)
        if advice.action is not None:
            assert advice.mask[advice.action]
            allowed = [v for v, ok in zip(vote, advice.mask, strict=True) if ok]
            assert vote[advice.action] == max(allowed)
        else:
            assert all(v == 0 for v, ok in zip(vote, advice.mask, strict=True) if ok)


def test_a_constrain_forbidding_everything_alone_is_a_fault_and_abstains() -> None:
    t = knowfn.Tutor([returning("FIRE"), returning(A, kind="constrain", name="all"),
                      returning(["LEFT"], kind="constrain", name="no_left")])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for _ in range(3):
            advice = t.advise(None)
            assert advice.mask.tolist() == [True, True, True, False] and advice.action == 1
            assert advice.status == (1, FAULT, 1) and set(advice.forbidden) == {"no_left"}
    assert len([w for w in caught if "forbade every action" in str(w.message)]) == 1
    rows = {r["name"]: r for r in t.report().to_records()}
    assert rows["all"]["faults"] == 3 and rows["all"]["overruled"] == 0
    assert rows["no_left"]["faults"] == 0 and t.report().meta["all_forbidden"] == 0
    with pytest.raises(KnowledgeFault, match=r"'all'.*forbade every action"):
        knowfn.Tutor([returning(A, kind="constrain", name="all")], strict=True).advise(None)


def test_constrains_jointly_forbidding_everything_listed_first_take_precedence() -> None:
    t = knowfn.Tutor([returning("FIRE"),
                      returning(["NOOP", "FIRE"], kind="constrain", name="first"),
                      returning(["RIGHT"], kind="constrain", name="second"),
                      returning(["LEFT"], kind="constrain", name="third")])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for _ in range(3):
            advice = t.advise(None)
            # first and second apply; third would leave nothing allowed: overruled
            assert advice.mask.tolist() == [False, False, False, True]
            assert advice.action is None  # the only voted action is forbidden
            assert set(advice.forbidden) == {"first", "second"}
    assert len([w for w in caught if "'third'" in str(w.message)
                and "overruled" in str(w.message)]) == 1
    report = t.report()
    rows = {r["name"]: r for r in report.to_records()}
    assert [rows[c]["overruled"] for c in ("first", "second", "third")] == [0, 0, 3]
    assert rows["third"]["faults"] == 0 and rows["third"]["coverage"] == 0.0
    assert report.meta["all_forbidden"] == 3
    assert not t.advise(None, record=False).mask.all()  # an evaluation query counts nothing
    assert t.report().meta["all_forbidden"] == 3
    # the count survives a checkpoint
    t2 = knowfn.Tutor(t.functions)
    t2.load_state_dict(t.state_dict())
    assert t2.report().to_records() == report.to_records()


def test_ties_are_deterministic_under_a_seed() -> None:
    def run(seed: int) -> list[int | None]:
        t = knowfn.Tutor([returning(["RIGHT", "LEFT"])], seed=seed)
        return [t.advise(None).action for _ in range(40)]

    assert run(1) == run(1)
    assert set(run(1)) == {2, 3}
    assert run(1) != run(2)


def test_weighted_vote_combines_priors() -> None:
    strong = knowfn.guide(actions=A, name="strong", weight=2.0)(lambda obs: "LEFT")
    weak1 = knowfn.guide(actions=A, name="weak1")(lambda obs: "RIGHT")
    weak2 = knowfn.guide(actions=A, name="weak2", weight=0.5)(lambda obs: "RIGHT")
    advice = knowfn.Tutor([strong, weak1, weak2]).advise(None)
    assert advice.action == 3 and advice.weights.tolist() == [0, 0, 1.5, 2.0]
    assert knowfn.Tutor([weak1, weak2]).advise(None).weights.tolist() == [0, 0, 1.5, 0]


def test_every_guide_abstaining_gives_no_action() -> None:
    advice = knowfn.Tutor([returning(None), returning([0, 0, 0, 0], name="zeros")]).advise(None)
    assert advice.action is None and advice.status == (ABSTAIN, ABSTAIN)


def test_features_resolve_by_name_once_per_state_with_dependencies() -> None:
    calls = {"base": 0, "derived": 0}

    @knowfn.feature
    def base(obs):
        calls["base"] += 1
        return obs * 2

    @knowfn.feature
    def derived(base, info):
        calls["derived"] += 1
        return base + info["k"]

    g1 = knowfn.guide(actions=A, name="g1")(lambda base, derived: int(derived > base))
    g2 = knowfn.guide(actions=A, name="g2")(lambda derived: 2)
    c = knowfn.constrain(actions=A, name="c")(lambda base: None)
    t = knowfn.Tutor([g1, g2, c], features=[derived, base])
    t.advise(1, {"k": 1})
    t.advise(2, {"k": 0})
    assert calls == {"base": 2, "derived": 2}


def test_unknown_feature_is_an_error_naming_function_and_feature_with_suggestion() -> None:
    @knowfn.guide(actions=A)
    def chase(bal_x):
        return 0

    with pytest.raises(ResolutionError,
                       match=r"guide 'chase' \(.*test_tutor\.py:\d+\) reads 'bal_x'"
                             r".*did you mean 'ball_x'"):
        knowfn.Tutor([chase], features=[knowfn.feature(name="ball_x")(lambda obs: 1)])


def test_feature_cycle_is_an_error_naming_the_cycle() -> None:
    @knowfn.feature
    def a(b):
        return b

    @knowfn.feature
    def b(a):
        return a

    g = knowfn.guide(actions=A, name="g")(lambda a: 0)
    with pytest.raises(ResolutionError, match=r"guide 'g' \(.*\) reads .* cycle: a -> b -> a"):
        knowfn.Tutor([g], features=[a, b])


def test_features_are_found_in_the_functions_module() -> None:
    t = knowfn.Tutor([kf_module.push_under, kf_module.stay_on_track])
    assert t.advise([0.0, 0.0, -0.1, 0.0]).action == 0
    advice = t.advise([2.5, 0.0, 0.1, 0.0])
    assert advice.mask.tolist() == [True, False] and advice.action is None


def test_features_carried_by_the_decorator_are_looked_up_first() -> None:
    @knowfn.feature
    def level(obs):
        return obs + 1

    @knowfn.guide(actions=A, features=[level])
    def by_level(level):
        return int(level) % 4

    assert by_level.features == (level,)
    assert knowfn.Tutor([by_level]).advise(1).action == 2
    with pytest.raises(knowfn.DefinitionError, match=r"features=\.\.\. must hold"):
        knowfn.guide(actions=A, features=[print])(kf_module.plain)


def test_a_faulting_feature_is_counted_and_what_reads_it_abstains() -> None:
    """A feature's fault is not a fact of the state: the functions that read it, directly or
    through other features, abstain (undefined) instead of acting on the None it left — the
    Breakout rules read a missing ``info["rgb"]`` as "no ball" and voted FIRE everywhere."""
    @knowfn.feature
    def broken(obs):
        return 1 / 0

    @knowfn.feature
    def derived(broken):
        return broken  # None in, None out: "nothing there"

    @knowfn.feature
    def fine(obs):
        return None if obs is None else 1

    g = knowfn.guide(actions=A, name="g")(lambda broken: "FIRE" if broken is None else "LEFT")
    h = knowfn.guide(actions=A, name="h")(lambda derived: "FIRE" if derived is None else "LEFT")
    c = knowfn.constrain(actions=A, name="c")(lambda derived: ["RIGHT"] if derived is None
                                              else None)
    k = knowfn.guide(actions=A, name="k")(lambda fine: "LEFT" if fine is None else "RIGHT")
    t = knowfn.Tutor([g, h, c, k], features=[broken, derived, fine])
    with pytest.warns(KnowfnWarning, match="feature 'broken'"):
        advice = t.advise(None)
    assert advice.action == 3 and list(advice.mask) == [True] * 4   # k alone: LEFT
    assert t.advise(np.zeros(2)).action == 2                          # k: RIGHT
    rep = t.report()
    assert rep.row("broken")["faults"] == 2 and rep.row("derived")["faults"] == 0
    assert rep.row("g")["undefined"] == 2 and rep.row("h")["undefined"] == 2
    assert rep.row("c")["undefined"] == 2 and rep.row("g")["faults"] == 0
    assert rep.row("broken")["kind"] == "feature" and rep.row("broken")["coverage"] == 0.0
    assert "broken" in str(rep) and "broken,feature" in rep.to_csv()


def test_construction_errors() -> None:
    g = returning("FIRE")
    with pytest.raises(ResolutionError, match="two functions are called 'f'"):
        knowfn.Tutor([g, returning("LEFT")])
    with pytest.raises(ResolutionError, match="written for actions"):
        knowfn.Tutor([g, knowfn.guide(actions=["x", "y"], name="h")(lambda obs: 0)])
    with pytest.raises(ResolutionError, match="pass actions="):
        knowfn.Tutor([knowfn.guide(kf_module.plain)])
    with pytest.raises(ResolutionError, match="at least one"):
        knowfn.Tutor([])
    with pytest.raises(ResolutionError, match="got 3"):
        knowfn.Tutor([3])  # type: ignore[list-item]


def test_tutor_implements_the_protocols() -> None:
    t = knowfn.Tutor([returning("FIRE")])
    assert isinstance(t, TutorProtocol) and isinstance(t, StatefulTutor)


def test_pickle_round_trip_keeps_learned_state() -> None:
    t = knowfn.Tutor([kf_module.push_under, kf_module.stay_on_track], seed=3)
    obs = [0.0, 0.0, 0.1, 0.0]
    for _ in range(50):
        t.feedback(t.advise(obs), action=1, q_values=[0.0, 1.0], followed=True)
    back = pickle.loads(pickle.dumps(t))
    assert back.weights() == t.weights()
    assert back.report().to_records() == t.report().to_records()
    assert back.advise(obs).action == t.advise(obs).action == 1


def test_state_dict_round_trip_continues_identically() -> None:
    def make() -> knowfn.Tutor:
        return knowfn.Tutor([returning(["RIGHT", "LEFT"]), returning("FIRE", name="g")], seed=5)

    a = make()
    for i in range(30):
        a.feedback(a.advise(None), action=i % 4, q_values=[0.0, 1.0, 0.5, 0.2])
    b = make()
    b.load_state_dict(a.state_dict())
    assert [a.advise(None).action for _ in range(20)] == [b.advise(None).action for _ in range(20)]
    assert a.report().to_records() == b.report().to_records()
    other = knowfn.Tutor([returning("FIRE", name="zz")])
    with pytest.raises(ValueError, match="same rules"):
        other.load_state_dict(a.state_dict())


def test_non_finite_q_values_never_poison_the_weights() -> None:
    t = knowfn.Tutor([returning("RIGHT", name="right"), returning("LEFT", name="left")])
    with pytest.warns(KnowfnWarning, match="non-finite"):
        t.feedback(t.advise(None), action=2, q_values=np.array([0, 0, 1, np.inf]))
    t.feedback(t.advise(None), action=2, q_values=[0, 0, float("nan"), 0.5],
               td_advantage=float("nan"))
    for _ in range(50):
        t.feedback(t.advise(None), action=2, q_values=[0.0, 0.0, 1.0, 0.0])
    w = t.weights()
    assert all(np.isfinite(list(w.values()))) and w["right"] > w["left"]
    assert t.advise(None).action == 2
    assert t.report().meta["dropped_q"] == 2
    import json
    json.loads(t.report().to_json())  # strict JSON


def test_q_values_whose_spread_overflows_are_no_evidence() -> None:
    """[1e308, -1e308] is finite, but its spread is inf: trust became nan for good."""
    t = knowfn.Tutor([returning("RIGHT", name="right"), returning("LEFT", name="left")])
    t.feedback(t.advise(None), action=2, q_values=[1e308, -1e308, -1e308, -1e308])
    for _ in range(50):
        t.feedback(t.advise(None), action=2, q_values=[0.0, 0.0, 1.0, 0.0])
    w = t.weights()
    assert all(np.isfinite(list(w.values()))) and w["right"] > w["left"]
    assert all(r["trust"] is None or math.isfinite(r["trust"])
               for r in t.report().to_records())


def test_feedback_with_another_tutors_advice_says_so() -> None:
    t = knowfn.Tutor([returning("RIGHT", name="right")])
    u = knowfn.Tutor([returning("LEFT", name="h")])
    with pytest.raises(ValueError, match=r"votes of \['h'\], which this tutor does not have "
                                         r"\(an Advice from another Tutor\?\)"):
        t.feedback(u.advise(None), action=1, q_values=[0.0, 1.0, 0.0, 0.0], followed=True)
    before = t.report().meta["feedback"]
    with pytest.raises(ValueError, match="an Advice from another Tutor"):  # (no Q: it was
        t.feedback(u.advise(None), action=1)                               #  counted silently)
    assert t.report().meta["feedback"] == before  # nothing of the refused call was counted


def test_huge_weights_do_not_overflow_into_a_misvote() -> None:
    advice = knowfn.Tutor([returning([1e308, 1e308, 0, 0])]).advise(None)
    assert advice.votes["f"] == (0.5, 0.5, 0.0, 0.0) and advice.action in (0, 1)


def test_numpy_weights_and_bad_actions_arguments() -> None:
    g = knowfn.guide(actions=A, weight=np.float32(2.0), name="g")(kf_module.plain)
    assert g.weight == 2.0 and type(g.weight) is float
    with pytest.raises(ResolutionError, match="the string"):
        knowfn.Tutor([knowfn.guide(kf_module.plain)], actions="LEFT")
    t = knowfn.Tutor([returning("FIRE")])
    with pytest.raises(TypeError):
        t.feedback(t.advise(None), action=2.0, followed=True)  # type: ignore[arg-type]


def test_fallback_discards_the_forbidding_masks_for_blocked_counts() -> None:
    t = knowfn.Tutor([returning("FIRE"), returning(A, kind="constrain", name="all")])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", KnowfnWarning)
        advice = t.advise(None)
    assert advice.forbidden == {}
    t.feedback(advice, action=1, q_values=[0.0, 1.0, 0.0, 0.0])
    assert t.report().row("all")["blocked"] == 0


def test_loaded_state_keeps_the_current_prior() -> None:
    a = knowfn.Tutor([returning("FIRE", name="g")])
    for _ in range(30):
        a.feedback(a.advise(None), action=1, q_values=[0.0, 1.0, 0.0, 0.0])
    b = knowfn.Tutor([knowfn.guide(actions=A, name="g", weight=3.0)(lambda obs: "FIRE")])
    b.load_state_dict(a.state_dict())
    assert b.weights()["g"] == pytest.approx(3.0 * a.weights()["g"])


def test_vote_log_folds_chunks_and_counts_stay_exact() -> None:
    def make() -> knowfn.Tutor:
        g = knowfn.guide(actions=A, name="g")(lambda obs: "FIRE" if obs % 4 == 0 else "LEFT")
        return knowfn.Tutor([g, returning("LEFT", name="h")])

    t = make()
    t._log.chunk_rows = 7  # fold often
    for i in range(100):
        t.advise(i)
    row = t.report().row("g")
    assert row["coverage"] == 1.0 and row["overlaps"] == 1.0
    assert row["conflicts"] == 0.25 and t.report().meta["advised"] == 100
    b = make()
    b.load_state_dict(t.state_dict())
    assert b.report().to_records() == t.report().to_records()


def test_unpickled_tutor_keeps_registry_features_and_ruleset_actions() -> None:
    @knowfn.feature
    def knowfn_pickle_test_feature(obs):
        return obs

    knowfn.register(knowfn_pickle_test_feature)
    try:
        t = knowfn.Tutor([kf_module.uses_registry_feature])
    finally:
        knowfn.default_registry.remove("knowfn_pickle_test_feature")
    assert t._options["features"][0].name == "knowfn_pickle_test_feature"
    assert t._options["actions"] == ("a", "b")


def test_unrecorded_advice_leaves_report_and_tie_breaking_untouched() -> None:
    def make() -> knowfn.Tutor:
        return knowfn.Tutor([returning(["RIGHT", "LEFT"]), returning(None, name="quiet")], seed=4)

    a, b = make(), make()
    for _ in range(10):
        a.advise(None)
        b.advise(None, record=False)  # evaluation queries in between
        b.advise(None)
    assert a.report().to_records() == b.report().to_records()
    assert [a.advise(None).action for _ in range(20)] == [b.advise(None).action for _ in range(20)]


def test_state_saved_before_overruled_counts_existed_still_loads() -> None:
    t = knowfn.Tutor([returning("FIRE"), returning(["NOOP"], kind="constrain", name="c")])
    t.advise(None)
    state = t.state_dict()
    assert state["overruled"] == [0, 0]
    del state["overruled"]  # a checkpoint written before this column existed
    t2 = knowfn.Tutor(t.functions)
    t2.load_state_dict(state)
    assert t2.report().row("c")["overruled"] == 0
    state["overruled"] = [0]
    with pytest.raises(ValueError, match="overruled counts"):
        t2.load_state_dict(state)


def test_timing_samples_every_function_and_feature_and_never_enters_the_state() -> None:
    @knowfn.feature
    def half(obs: Any) -> float:
        return 0.5

    @knowfn.guide(actions=A)
    def reads_half(half: float) -> str:
        return "FIRE"

    t = knowfn.Tutor([reads_half, returning(["NOOP"], kind="constrain", name="c")],
                     features=[half])
    for _ in range(300):  # past the fully timed start: one state in 16 is timed after it
        t.advise(None)
    assert t._timed == 64 + (300 - 64 + 15) // 16
    rows = t.report(timing=True).to_records()
    assert [r["name"] for r in rows] == ["reads_half", "c", "half"]
    assert all(0 < r["us_per_call"] < 1e4 for r in rows)
    assert all(r["us_per_call"] is None for r in t.report().to_records())
    # timings are process-local: a checkpoint (and so a resumed run's report) never holds one
    assert set(t.state_dict()) == {"version", "functions", "tracker", "votes", "rng",
                                   "no_advice", "all_forbidden", "dropped_q", "overruled",
                                   "forbade", "eval_rng"}
