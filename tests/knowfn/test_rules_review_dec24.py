"""Bad or unusual input to the knowledge layer found by the review of 2026-12-24: comments in
multi-line expressions, numpy arithmetic in rules, unordered action sets, and more."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pytest

import knowfn
from knowfn.rules import load_rules
from knowfn.rules.syntax import blank_comments


def tutor_of(text: str) -> knowfn.Tutor:
    return knowfn.Tutor(load_rules(text=text))


def votes(tutor: knowfn.Tutor, obs: object) -> dict[str, object]:
    return dict(tutor.advise(obs).votes)


# -- a '#' comment in a block scalar ends at its line -----------------------------------------

COMMENTED = """knowfn: 1
actions: [left, right]
features:
  define:
    falling: |
      obs[2]          # the angle
      + 0.5 * obs[3]  # and where it is going
rules:
  - name: push_right
    when: |
      obs[2] > 0        # the pole leans right
      and obs[0] < 2.0  # but not at the right edge
    prefer: right
  - name: falling_left
    when: falling < 0   # plain scalar: YAML drops this comment itself
    prefer: left
"""


def test_a_comment_in_a_multi_line_condition_ends_at_its_line() -> None:
    tutor = tutor_of(COMMENTED)
    # Before: everything after the first '#' was dropped (obs[0] < 2.0 never tested).
    assert "push_right" not in votes(tutor, np.array([2.4, 0.0, 0.1, 0.0], np.float32))
    assert "push_right" in votes(tutor, np.array([1.0, 0.0, 0.1, 0.0], np.float32))
    # the inline feature keeps its second line: 0.1 + 0.5 * -1 < 0
    assert "falling_left" in votes(tutor, np.array([0.0, 0.0, 0.1, -1.0], np.float32))


def test_comments_are_blanked_outside_strings_only_and_offsets_hold() -> None:
    text = "mode == '#x' and a > 1  # note\nor b"
    out = blank_comments(text)
    assert out == "mode == '#x' and a > 1        \nor b" and len(out) == len(text)
    assert blank_comments('m == "a\\"#" # c') == 'm == "a\\"#"    '
    assert blank_comments("no comment") == "no comment"
    with pytest.raises(knowfn.rules.RuleError, match=r"<rules>:11:\d+: rule 'push_right': "
                                                     r"invalid expression"):  # still positioned
        load_rules(text=COMMENTED.replace("and obs[0] < 2.0", "and obs[0] <"))


# -- rule arithmetic is Python's, whatever numpy type the values come in ----------------------

ATARI = """knowfn: 1
actions: [stay, go]
features:
  define:
    dx: obs[1] - obs[0]
rules:
  - name: wraps
    when: obs[1] - obs[0] > 0
    prefer: go
  - name: via_feature
    when: dx > 0
    prefer: go
  - name: int_overflow
    when: obs[2] * obs[2] * obs[2] == 0
    prefer: stay
"""


def test_uint8_observations_do_not_wrap_in_rule_arithmetic() -> None:
    tutor = tutor_of(ATARI)
    obs = np.array([50, 10, 7], np.uint8)  # 10 - 50 is 216 in uint8
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # and no numpy overflow warning either
        v = votes(tutor, obs)
    assert "wraps" not in v and "via_feature" not in v
    assert "wraps" in votes(tutor, np.array([10, 50, 7], np.uint8))
    big = np.array([0, 0, 2**30], np.int64)  # int64 would wrap (2**90) to 0
    assert "int_overflow" not in votes(tutor, big)


def test_float32_edge_cases_are_undefined_as_in_python() -> None:
    tutor = tutor_of("""knowfn: 1
actions: [a, b]
rules:
  - name: inverse
    when: obs[0] ** -1 > 100
    prefer: a
  - name: root
    when: not (obs[1] ** 0.5 > 0)
    prefer: b
""")
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # numpy's warnings: none
        warnings.simplefilter("ignore", knowfn.KnowfnWarning)  # the tutor's "cannot evaluate"
        advice = tutor.advise(np.array([0.0, -4.0], np.float32))
    assert not advice.votes  # 0 ** -1 and (-4) ** 0.5: undefined, not inf / NaN
    rows = {r["name"]: r for r in tutor.report().to_records()}
    assert rows["inverse"]["undefined"] == 1 and rows["root"]["undefined"] == 1


def test_a_python_feature_returning_a_numpy_scalar_is_read_as_a_number(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "kf_review_npfeat.py").write_text(
        "import numpy as np\nimport knowfn\n\n"
        "@knowfn.feature\ndef lives(obs):\n    return np.uint8(obs[0])\n\n"
        "@knowfn.feature\ndef before(obs):\n    return np.uint8(obs[1])\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    tutor = knowfn.Tutor(load_rules(text="""knowfn: 1
actions: [a, b]
features:
  import: [kf_review_npfeat]
rules:
  - name: lost
    when: lives - before < 0
    prefer: a
""", allow_imports=True))
    assert "lost" in votes(tutor, [2, 3])
    assert "lost" not in votes(tutor, [3, 2])


# -- an inline feature whose expression raises is a counted, warned fault ---------------------

def test_an_inline_feature_that_raises_is_warned_not_silently_none() -> None:
    tutor = knowfn.Tutor(load_rules(text="""knowfn: 1
actions: [a, b]
features:
  define:
    tip: obs[9]
    speed: obs[1] if obs[1] is not None else None
rules:
  - name: r
    when: tip > 0
    prefer: a
  - name: s
    when: speed > 0
    prefer: b
""", name="r.yaml"))
    with pytest.warns(knowfn.KnowfnWarning, match=r"feature 'tip' \(r\.yaml:5:10\) raised "
                      r"IndexError\('index 9 "
                                                  r"is out of bounds.*warned once") as caught:
        for _ in range(3):
            assert not tutor.advise(np.zeros(4, np.float32)).votes
    assert sum("tip" in str(w.message) for w in caught) == 1
    rows = {r["name"]: r for r in tutor.report().to_records()}
    assert rows["r"]["undefined"] == 3  # the rule reading it abstains, as before
    # a missing value it reads is still a fact of the state, not a fault: no warning
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert "s" not in votes(tutor, np.array([0, np.nan, 0, 0, 0, 0, 0, 0, 0, 1.0]))
        assert "s" in votes(tutor, np.array([0, 1.0, 0, 0, 0, 0, 0, 0, 0, 1.0]))


# -- actions in a set have no order ------------------------------------------------------------

@pytest.mark.parametrize("actions", [{"left", "right"}, frozenset({"left", "right"}),
                                     {"left": 0, "right": 1}.keys()])
def test_actions_given_as_a_set_are_refused(actions: object) -> None:
    with pytest.raises(knowfn.errors.DefinitionError,
                       match=r"actions must be a list in the env's action order, got a"):
        knowfn.guide(name="g", actions=actions)(lambda obs: "left")
    g = knowfn.guide(name="g", actions=["left", "right"])(lambda obs: "left")
    with pytest.raises(knowfn.errors.ResolutionError,
                       match=r"Tutor\(actions=\.\.\.\) must be a list in the env's action "
                             r"order.*changes from run to run"):
        knowfn.Tutor([g], actions=actions)  # type: ignore[arg-type]
    assert knowfn.Tutor([g], actions=("left", "right")).actions == ("left", "right")


# -- knowfn schema -o does not replace a rule file ---------------------------------------------

def test_schema_output_refuses_to_replace_a_file_that_is_not_a_schema(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from knowfn.cli import main

    rules = tmp_path / "rules.yaml"
    rules.write_text("knowfn: 1\nactions: [a]\nrules: []\n", encoding="utf-8")
    assert main(["schema", "-o", str(rules)]) != 0
    assert "the file exists and is not a JSON Schema" in capsys.readouterr().err
    assert rules.read_text(encoding="utf-8").startswith("knowfn: 1")
    out = tmp_path / "s.json"
    assert main(["schema", "-o", str(out)]) == 0
    assert main(["schema", "-o", str(out)]) == 0  # an older schema is replaced
    assert '"$schema"' in out.read_text(encoding="utf-8")


# -- knowfn check resolves the Python functions a file imports, as play and train will --------

def test_check_refuses_an_imported_function_reading_a_feature_nothing_defines(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
        ) -> None:
    from knowfn.cli import main

    (tmp_path / "kf_review_nofeat.py").write_text(
        "import knowfn\n\n@knowfn.guide(actions=['left', 'right'])\n"
        "def follow(speed):\n    return 'right' if speed > 0 else 'left'\n")
    rules = tmp_path / "r.yaml"
    rules.write_text("knowfn: 1\nactions: [left, right]\nfunctions:\n"
                     "  import: [kf_review_nofeat]\nrules: []\n", encoding="utf-8")
    monkeypatch.chdir(tmp_path)
    assert main(["check", str(rules)]) == 1
    err = capsys.readouterr().err
    assert f"{rules}: functions.import: guide 'follow' (" in err and \
        "reads 'speed', which is not obs" in err


# -- features next to a function: by their name=, and never silently shadowed ---------------

def test_a_feature_named_with_name_is_found_next_to_the_function() -> None:
    scope: dict[str, object] = {"knowfn": knowfn}
    exec("@knowfn.feature(name='ball_x')\ndef compute_ball_x(obs):\n    return obs[0]\n\n"
         "@knowfn.guide(actions=['left', 'right'])\n"
         "def follow(ball_x):\n    return 'right' if ball_x > 0 else 'left'\n", scope)
    tutor = knowfn.Tutor([scope["follow"]])  # type: ignore[list-item]
    assert tutor.advise([1.0]).action == 1
    assert tutor.advise([-1.0]).action == 0


def test_a_registered_feature_does_not_silently_shadow_the_one_next_to_the_function() -> None:
    registry = knowfn.Registry()
    registry.register(knowfn.feature(name="speed")(lambda obs: 1.0))
    scope: dict[str, object] = {"knowfn": knowfn}
    exec("@knowfn.feature\ndef speed(obs):\n    return -1.0\n\n"
         "@knowfn.guide(actions=['slow', 'fast'])\n"
         "def g(speed):\n    return 'fast' if speed > 0 else 'slow'\n", scope)
    with pytest.raises(knowfn.errors.ResolutionError,
                       match=r"guide 'g' \(<string>:5\) reads 'speed', and two different "
                             r"features have that "
                             r"name: .*\(registered\) and .*\(next to the function\); rename one"):
        knowfn.Tutor([scope["g"]], registry=registry)  # type: ignore[list-item]
    # named explicitly, the choice is the user's
    tutor = knowfn.Tutor([scope["g"]], registry=registry,  # type: ignore[list-item]
                         features=[scope["speed"]])  # type: ignore[list-item]
    assert tutor.advise([0.0]).action == 0


# -- settings bound with functools.partial; defaults refused -----------------------------------

def test_partial_keywords_are_settings_and_defaults_are_refused() -> None:
    import functools

    def near(obs: list[float], margin: float) -> str:
        return "left" if obs[0] < margin else "right"

    g = knowfn.guide(name="near5", actions=["left", "right"])(functools.partial(near, margin=5))
    assert g.params == ("obs",)
    assert knowfn.Tutor([g]).advise([3.0]).action == 0
    with pytest.raises(knowfn.errors.DefinitionError,
                       match=r"give a functools.partial \(of 'near'\) a name="):
        knowfn.guide(actions=["left", "right"])(functools.partial(near, margin=5))

    def defaulted(obs: list[float], margin: float = 5) -> str:
        return "left"

    with pytest.raises(knowfn.errors.DefinitionError,
                       match=r"parameter 'margin' has a default \(5\).*functools.partial"):
        knowfn.guide(actions=["left", "right"])(defaulted)


# -- KnowledgeFunction(...) built directly checks its fields ----------------------------------

def test_a_knowledge_function_built_directly_checks_its_fields() -> None:
    from knowfn.core import Kind, KnowledgeFunction

    kf = KnowledgeFunction("g", "guide", lambda obs: "b",  # type: ignore[arg-type]
                           actions=("a", "b"), params=("obs",))
    assert kf.kind is Kind.GUIDE and kf.is_guide and "kind=guide" in repr(kf)
    assert knowfn.Tutor([kf]).advise([0]).action == 1
    base = {"name": "g", "kind": "guide", "fn": lambda obs: "b", "actions": ("a", "b"),
            "params": ("obs",)}
    for bad, says in ((dict(name=None), "name must be a non-empty string"),
                      (dict(fn=3), "fn must be callable"),
                      (dict(kind="guid"), "kind must be 'guide' or 'constrain'"),
                      (dict(actions="ab"), "actions must be a list of names, got the string"),
                      (dict(actions={"a", "b"}), "must be a list in the env's action order"),
                      (dict(params="obs"), "params must be a list of names, got the string"),
                      (dict(params=("o b",)), "params must be identifiers"),
                      (dict(features=[3]), "features must be knowfn.Feature objects")):
        with pytest.raises(knowfn.errors.DefinitionError, match=says):
            KnowledgeFunction(**{**base, **bad})  # type: ignore[arg-type]


# -- rules that could never be evaluated are refused at load ----------------------------------

@pytest.mark.parametrize(("when", "says"), [
    ("obs[0] > None", "None is not a number: '>' with None could never be evaluated"),
    ("abs(None) > 0", "None is not a number: abs() of None"),
    ("None + 1 > 0", "None is not a number: 'None + 1' (arithmetic on None)"),
    ("round(None) > 0", "None is not a number: round() of None"),
    ("-None > 0", "None is not a number: '-None'"),
    ("obs[0] / (1 - 1) > 0", "division by the constant zero"),
    ("clip(obs[0], 1, 0) > 0", "clip(x, 1, 0): the lower bound is above the upper one"),
])
def test_never_evaluable_conditions_are_refused_at_load(when: str, says: str) -> None:
    with pytest.raises(knowfn.rules.RuleError, match=r"<rules>:5:\d+: .*" + re.escape(says)):
        load_rules(text=f"knowfn: 1\nactions: [a]\nrules:\n  - name: r\n    when: {when}\n"
                        f"    prefer: a\n")


@pytest.mark.parametrize("when", ["obs[0] == None", "obs[0] is None", "obs[0] / (2 - 1) > 0",
                                  "clip(obs[0], 0, 1) > 0.5"])
def test_what_may_hold_still_loads(when: str) -> None:
    load_rules(text=f"knowfn: 1\nactions: [a]\nrules:\n  - name: r\n    when: {when}\n"
                    f"    prefer: a\n")


@pytest.mark.parametrize("value", [".nan", ".inf", "-.inf", "1e400"])
def test_an_inline_feature_that_is_not_a_finite_number_is_refused(value: str) -> None:
    with pytest.raises(knowfn.rules.RuleError,
                       match=r"<rules>:5:\d+: feature 'k': -?(nan|inf) is not a finite number"):
        load_rules(text=f"knowfn: 1\nactions: [a]\nfeatures:\n  define:\n    k: {value}\n"
                        f"rules:\n  - name: r\n    when: k > 0\n    prefer: a\n")


# -- smaller messages ---------------------------------------------------------------------------

def test_feedback_q_values_of_the_wrong_shape_or_type_are_named() -> None:
    g = knowfn.guide(name="g", actions=["a", "b"])(lambda obs: "a")
    tutor = knowfn.Tutor([g])
    advice = tutor.advise([0])
    for q, error, says in ((np.array([1, 2], dtype=object), TypeError, "takes real numbers"),
                           (np.array([1 + 1j, 2]), TypeError, "takes real numbers"),
                           (np.zeros((1, 2)), ValueError,
                            r"shape \(2,\), got shape \(1, 2\) \(a batch of one state: pass "
                            r"q_values\[0\]\)")):
        with pytest.raises(error, match=says):
            tutor.feedback(advice, action=0, followed=True, q_values=q)
    tutor.feedback(advice, action=0, followed=True, q_values=np.array([1.0, 2.0]))
    one = knowfn.Tutor([knowfn.guide(name="g", actions=["a"])(lambda obs: "a")])
    with pytest.raises(ValueError, match=r"got shape \(1, 1\)"):
        one.feedback(one.advise([0]), action=0, followed=True, q_values=np.zeros((1, 1)))


def test_small_messages_name_the_right_thing(tmp_path: Path) -> None:
    g = knowfn.guide(name="g", actions=["a", "b"])(lambda obs: "a")
    with pytest.raises(ValueError, match=r"^half_life must be > 0, got -1$"):
        knowfn.Tutor([g], half_life=-1)
    module = tmp_path / "mine.py"
    module.write_text("import knowfn\n")
    with pytest.raises(knowfn.rules.RuleError, match=r"mine\.py:1:1: a Python module of "
                                                     r"knowledge functions, not a YAML rule"):
        load_rules(module)
    with pytest.raises(knowfn.rules.RuleError, match=r"actions\[0\]: expected a valid string "
                                                     r"\(actions are named, in the env's order"):
        load_rules(text="knowfn: 1\nactions: [0, 1]\nrules:\n  - name: r\n    prefer: 0\n")


def test_a_wide_interval_shows_two_significant_digits() -> None:
    # (one digit, +20±30 and -300±200 until 2026-12-25, rounded a half-width of 122 to 100:
    # an interval narrower than the real one; the finding beside it said 350 ± 122)
    from knowfn.report_text import _pm

    assert (_pm(23, -9, 55), _pm(-344, -522, -166)) == ("+23±32", "-340±180")
    assert (_pm(12, 8, 16), _pm(0.012, 0.008, 0.016), _pm(95, 90, 100)) == (
        "+12±4", "+0.012±0.004", "+95±5")


def test_markdown_shows_the_runs_counts_as_the_table_does() -> None:
    g = knowfn.guide(name="g", actions=["L", "R", "N"])(lambda obs: "L")
    tutor = knowfn.Tutor([g])
    tutor.advise([0.0])
    report = tutor.report()
    last = report.to_markdown().strip().splitlines()[-1]
    assert "handover_feedback=None" not in last and "informed_min" not in last
    assert last.endswith("actions=L,R,N") and "actions=L,R,N" in report.to_table()


@pytest.mark.parametrize(("when", "says"), [
    ("None", "is always false, so this rule never fires; to switch a rule off write "
             "'enabled: false'"),
    ("false", "is always false"),
    ("1 > 2", "is always false"),
])
def test_a_condition_that_reads_nothing_and_never_fires_is_refused(when: str,
                                                                   says: str) -> None:
    text = f"knowfn: 1\nactions: [L, R]\nrules:\n  - name: r\n    when: {when}\n    prefer: L\n"
    with pytest.raises(knowfn.rules.RuleError, match=r"<rules>:5:11: rule 'r': 'when' reads "
                                                     r"no feature") as err:
        load_rules(text=text)
    assert says in str(err.value)
    for fine in ("true", "1 < 2", "obs[0] > 0"):  # always true, or reading obs: fine
        load_rules(text=text.replace(f"when: {when}", f"when: {fine}"))
    load_rules(text=text.replace(f"when: {when}", "when: false") + "    enabled: false\n")
