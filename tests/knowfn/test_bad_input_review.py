"""Bad input to the loading API, the tutor and rule files is a clear error, never silent
(review of the loading API: truthy strings as switches, paths where functions belong,
modules without Python source, empty rule sets, empty ``when:``, weights on constrains,
rules that could never be evaluated, NaN values)."""

from __future__ import annotations

import math
import pickle
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import knowfn
from knowfn.cli import main
from knowfn.errors import DefinitionError, KnowfnError, RegistryError, ResolutionError
from knowfn.protocol import UNDEFINED
from knowfn.rules import RuleError, load_rules
from knowfn.rules.expr import ExprError, check
from knowfn.sources import load_knowledge

ROOT = Path(__file__).resolve().parents[2]
CARTPOLE = ROOT / "rules" / "cartpole.yaml"


def write(folder: Path, text: str, name: str = "r.yaml") -> Path:
    p = folder / name
    p.write_text(text, encoding="utf-8")
    return p


def rules_text(*rules: str, head: str = "") -> str:
    return "knowfn: 1\nactions: [left, right]\n" + head + "rules:\n" + "".join(rules)


# -- 1. switches take real booleans ----------------------------------------------------------

@pytest.mark.parametrize("value", ["no", "false", 0, 1, None, np.bool_(False)])
def test_allow_imports_takes_a_bool(value: Any, tmp_path: Path) -> None:
    # "no" is truthy: it used to turn imports on, the opposite of what it says.
    (tmp_path / "kf_review_sideeffect.py").write_text("raise SystemExit('imported!')\n")
    p = write(tmp_path, rules_text("  - name: a\n    prefer: left\n",
                                   head="features:\n  import: [kf_review_sideeffect]\n"))
    for load in (load_rules, knowfn.load_rules):
        with pytest.raises(TypeError, match=r"allow_imports=\.\.\.\) takes True or False"):
            load(p, allow_imports=value)
        with pytest.raises(TypeError, match="allow_imports"):
            load(text=p.read_text(), allow_imports=value)
    with pytest.raises(TypeError, match=r"load_knowledge\(allow_imports=\.\.\.\)"):
        load_knowledge(str(p), allow_imports=value)
    with pytest.raises(TypeError, match=r"load_knowledge\(require_functions=\.\.\.\)"):
        load_knowledge(str(p), require_functions=value)
    assert "kf_review_sideeffect" not in sys.modules


def test_a_string_says_it_would_have_allowed_imports() -> None:
    with pytest.raises(TypeError, match="any non-empty string is true"):
        load_rules(CARTPOLE, allow_imports="no")
    assert len(load_rules(CARTPOLE, allow_imports=False)) == 3  # real booleans still work


@pytest.mark.parametrize(("options", "message"), [
    ({"strict": "no"}, r"Tutor\(strict=\.\.\.\) takes True or False, got str 'no'"),
    ({"strict": 1}, r"strict=\.\.\.\) takes True or False"),
    ({"seed": 1.5}, r"Tutor\(seed=\.\.\.\) takes an integer, got float"),
    ({"seed": "0"}, r"seed=\.\.\.\) takes an integer"),
    ({"seed": True}, r"seed=\.\.\.\) takes an integer, got bool"),
    ({"registry": "default"}, r"Tutor\(registry=\.\.\.\) takes a knowfn.Registry"),
])
def test_tutor_options_of_the_wrong_type(options: dict[str, Any], message: str) -> None:
    with pytest.raises(TypeError, match=message):
        knowfn.Tutor(load_rules(CARTPOLE), **options)


def test_tutor_seed_may_be_a_numpy_integer() -> None:
    a = knowfn.Tutor(load_rules(CARTPOLE), seed=np.int64(3))
    b = knowfn.Tutor(load_rules(CARTPOLE), seed=3)
    assert a._rng.getstate() == b._rng.getstate()


def test_advise_record_and_report_timing_take_a_bool() -> None:
    tutor = knowfn.Tutor(load_rules(CARTPOLE))
    with pytest.raises(TypeError, match=r"advise\(record=\.\.\.\) takes True or False"):
        tutor.advise([0.0] * 4, record="no")
    assert tutor.report().meta["advised"] == 0
    with pytest.raises(TypeError, match=r"report\(timing=\.\.\.\) takes True or False"):
        tutor.report(timing="no")


# -- 2. the wrong kind of argument -------------------------------------------------------------

@pytest.mark.parametrize(("functions", "message"), [
    ("rules.yaml", r"Tutor takes knowledge functions or a RuleSet, got the string 'rules.yaml'; "
                   r"to use a rule file: knowfn.Tutor\(knowfn.load_rules\('rules.yaml'\)\)"),
    (Path("rules/cartpole.yaml"), r"got the path 'rules/cartpole.yaml'; to use a rule file: "
                                  r"knowfn.Tutor\(knowfn.load_rules\("),
    ("envs_breakout.knowledge", r"load_knowledge\('envs_breakout.knowledge'\).tutor\(\)"),
    (3, r"Tutor takes knowledge functions or a RuleSet \(a list, knowfn.load_rules\(path\)\), "
        r"got int 3"),
    ({"a": 1}, "got dict"),
    (b"knowfn: 1", r"load_rules\(text=\.\.\., name=\.\.\.\)"),
    (knowfn, "got the module knowfn"),
])
def test_tutor_of_a_path_or_a_non_list(functions: Any, message: str) -> None:
    with pytest.raises(ResolutionError, match=message):
        knowfn.Tutor(functions)


@pytest.mark.parametrize(("path", "message"), [
    (123, r"load_rules takes the path of a rule file \(a str or pathlib.Path\), got int 123$"),
    (b"rules.yaml", r"got bytes b'rules.yaml'; for rules held in memory, decode them and pass "
                    r"load_rules\(text=\.\.\., name=\.\.\.\)"),
    (["rules.yaml"], "got list"),
])
def test_load_rules_names_what_it_takes(path: Any, message: str) -> None:
    for load in (load_rules, knowfn.load_rules):
        with pytest.raises(TypeError, match=message):
            load(path)


def test_load_knowledge_takes_a_str_or_a_path() -> None:
    with pytest.raises(TypeError, match="load_knowledge takes a source as a str"):
        load_knowledge(123)  # type: ignore[arg-type]
    assert load_knowledge(CARTPOLE).name == "cartpole.yaml"  # type: ignore[arg-type]


@pytest.fixture
def advised() -> tuple[knowfn.Tutor, knowfn.Advice]:
    tutor = knowfn.Tutor(load_rules(CARTPOLE))
    return tutor, tutor.advise(np.zeros(4, dtype=np.float32))


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"action": "left"}, r"feedback\(action=\.\.\.\) takes the index of the action the agent "
                         r"took, an int in 0\.\.1 \(left, right\), got str 'left'; for an action "
                         r"name, pass tutor.actions.index\('left'\)"),
    ({"action": 1.0}, "got float 1.0"),
    ({"action": True}, "got bool True"),
    ({"action": None}, "got NoneType"),
    ({"action": 0, "followed": "no"}, r"feedback\(followed=\.\.\.\) takes True or False"),
    ({"action": 0, "followed": 1}, "followed"),
    ({"action": 0, "q_values": "ab"}, r"feedback\(q_values=\.\.\.\) takes one number per "
                                      r"action"),
    ({"action": 0, "q_values": 3.0}, "q_values"),
    ({"action": 0, "td_advantage": "0.5"}, r"feedback\(td_advantage=\.\.\.\) takes a number"),
])
def test_feedback_arguments_of_the_wrong_type(advised: tuple[knowfn.Tutor, knowfn.Advice],
                                              kwargs: dict[str, Any], message: str) -> None:
    tutor, advice = advised
    with pytest.raises(TypeError, match=message):
        tutor.feedback(advice, **kwargs)
    assert tutor.report().meta["feedback"] == 0


def test_feedback_takes_an_advice(advised: tuple[knowfn.Tutor, knowfn.Advice]) -> None:
    tutor, _ = advised
    with pytest.raises(TypeError, match=r"feedback\(advice, \.\.\.\) takes the Advice that "
                                        r"tutor.advise\(\) returned for the state, got dict"):
        tutor.feedback({"votes": {}}, action=0)  # type: ignore[arg-type]


def test_feedback_still_takes_numpy_values(advised: tuple[knowfn.Tutor, knowfn.Advice]) -> None:
    tutor, advice = advised
    tutor.feedback(advice, action=np.int64(1), followed=np.bool_(True),
                   q_values=np.array([0.1, 0.2]), td_advantage=np.float32(0.5))
    tutor.feedback(advice, action=0, q_values=[0.3, 0.1], td_advantage=1)
    assert tutor.report().meta["feedback"] == 2


def test_register_refuses_a_module_with_nothing_to_register() -> None:
    reg = knowfn.Registry("r")
    with pytest.raises(RegistryError, match=r"r: module 'envs_breakout' holds no knowledge "
                                            r"functions or features at module level .*it is "
                                            r"a package: register the module that defines "
                                            r"them, e.g\. .*envs_breakout\.knowledge"):
        reg.register("envs_breakout")
    with pytest.raises(RegistryError, match=r"'knowfn\.errors' holds no knowledge functions"):
        knowfn.register("knowfn.errors")
    assert len(reg) == 0
    import tests.knowfn.kf_module as mod
    assert {o.name for o in reg.register(mod)} >= {"push_under", "angle"}  # a module object


@pytest.mark.parametrize("item", [123, b"x", {"a": 1}])
def test_register_refuses_what_it_cannot_take(item: Any) -> None:
    with pytest.raises(RegistryError, match="register takes KnowledgeFunction and Feature "
                                            "objects"):
        knowfn.Registry("r").register(item)


# -- 3. modules without (UTF-8) Python source ------------------------------------------------

@pytest.mark.parametrize(("module", "kind"), [
    ("math", "is a (built-in or frozen|C-extension) module"),
    ("_json", "is a (built-in or frozen|C-extension) module"),
    ("sys", "is a built-in or frozen module"),
])
def test_a_module_without_python_source_is_one_line(module: str, kind: str,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    pattern = (rf"knowfn list {module}: {module} {kind} with no Python source; knowledge "
               rf"functions live in a \.py module")
    with pytest.raises(KnowfnError, match=pattern):
        load_knowledge(module, what="knowfn list", require_functions=False)
    assert main(["list", module]) != 0
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err and len(err.strip().splitlines()) == 1, err


LATIN = ('# -*- coding: latin-1 -*-\n"""R\xe8gles."""\nimport knowfn\n\n\n'
         '@knowfn.guide(actions=["left", "right"])\ndef caf\xe9(obs):\n'
         '    """Caf\xe9 au lait."""\n    return "left"\n')


def test_a_module_declaring_its_encoding_loads(tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "kf_latin_rules.py").write_bytes(LATIN.encode("latin-1"))
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])
    try:
        for source in ("kf_latin_rules.py", "kf_latin_rules"):
            k = load_knowledge(source)
            assert [f.name for f in k.functions] == ["caf\xe9"]
            assert "R\xe8gles" in k.text and "coding: latin-1" in k.text
    finally:
        sys.modules.pop("kf_latin_rules", None)


# -- 4. a rule set with nothing in it -------------------------------------------------------------

@pytest.mark.parametrize(("rules", "message"), [
    ("rules:\n  - name: a\n    prefer: left\n    enabled: false\n"
     "  - name: b\n    forbid: [left]\n    enabled: false\n",
     r"every rule is disabled \(enabled: false: a, b\), so a tutor has nothing to use; set "
     r"enabled: true on the rules to use"),
    ("rules: []\n", r"there are no rules \(its 'rules:' list is empty or missing\)"),
    ("", r"there are no rules"),
])
def test_an_empty_rule_set_names_its_file(tmp_path: Path, rules: str, message: str) -> None:
    p = write(tmp_path, "knowfn: 1\nactions: [left, right]\n" + rules)
    assert len(load_rules(p)) == 0  # valid (knowfn check says ok)...
    with pytest.raises(ResolutionError, match=rf"rule file {p}: {message}"):
        knowfn.Tutor(load_rules(p))  # ...but a tutor needs something, and says which file
    with pytest.raises(KnowfnError, match=rf"--rules {p}: {message}"):
        load_knowledge(str(p))  # knowfn play / train
    assert load_knowledge(str(p), require_functions=False).functions == ()  # knowfn list


def test_an_empty_plain_list_is_still_refused() -> None:
    with pytest.raises(ResolutionError, match="at least one guide or constrain function, got "
                                              "an empty list"):
        knowfn.Tutor([])


# -- 5. empty 'when:', weights on constrains -------------------------------------------------------

def test_an_empty_when_is_refused_and_an_absent_one_means_always(tmp_path: Path) -> None:
    p = write(tmp_path, rules_text("  - name: a\n    when:\n    prefer: left\n"))
    with pytest.raises(RuleError, match=rf"{p}:5:5: rule 'a': when: has no value .*remove the "
                                        r"'when:' line for a rule that always applies"):
        load_rules(p)
    always = load_rules(text=rules_text("  - name: a\n    prefer: left\n"))
    assert knowfn.Tutor(always).advise([0.0]).action == 0
    assert "null" not in str(knowfn.rules.rule_schema()["$defs"]["RuleSpec"]["properties"]
                             ["when"])


@pytest.mark.parametrize("kind", ["forbid: [left]", "allow: [right]"])
def test_a_weight_on_a_constrain_is_refused(tmp_path: Path, kind: str) -> None:
    p = write(tmp_path, rules_text(f"  - name: wall\n    {kind}\n    weight: 1.0\n"))
    with pytest.raises(RuleError, match=rf"{p}:6:5: rule 'wall': weight: a constrain has no "
                                        r"weight"):
        load_rules(p)
    assert load_rules(text=rules_text(f"  - name: wall\n    {kind}\n"))[0].kind == "constrain"


def test_a_python_constrain_with_a_weight_is_refused() -> None:
    def no_left(obs: Any) -> Any:
        return None

    with pytest.raises(DefinitionError, match=r"constrain 'no_left': weight=3 has no effect on "
                                              r"a constrain .*constrains have no weight"):
        knowfn.constrain(actions=["left", "right"], weight=3)(no_left)
    assert knowfn.constrain(actions=["left", "right"], weight=1.0)(no_left).weight == 1.0


# -- 6, 7a. expressions that could never be evaluated --------------------------------------------

@pytest.mark.parametrize(("source", "offset", "text"), [
    ('info["x"] > 0', 0, "'info' cannot be read in rule expressions: they read obs (obs[0], "
                         "obs[1][2]) and the features (a, b)"),
    ("info['x'][0]", 0, "'info' cannot be read"),
    ("obs", 0, "the whole observation 'obs' cannot be used as a value"),
    ("obs > 0", 0, "the whole observation"),
    ("not obs", 4, "the whole observation"),
    ("abs(obs) < 1", 4, "the whole observation"),
    ("obs[0] < 'a'", 9, "'<' compares the string 'a' with a number (obs[0]): that is an error "
                        "in every state"),
    ("'a' >= obs[0] + 1", 0, "compares the string 'a' with a number (obs[0] + 1)"),
    ("a < 1 < 'z'", 8, "compares the string 'z' with a number (1)"),
    ("obs[0] == 'a'", 10, "that is always False"),
    ("obs[0] != 'a'", 10, "that is always True"),
    ("sqrt(-1) > 0", 5, "sqrt() of the negative constant -1 is not a real number"),
    ("sqrt(2 - 3) > a", 5, "negative constant -1"),
    ("abs('a') > 0", 4, "abs() is given the string 'a': it takes numbers"),
    ("min(1, 'a') > 0", 7, "min() is given the string 'a'"),
])
def test_never_evaluable_is_refused_at_load(source: str, offset: int, text: str) -> None:
    with pytest.raises(ExprError) as info:
        check(source, {"a", "b"})
    assert text in info.value.message
    assert info.value.offset == offset, info.value.message


@pytest.mark.parametrize("source", [
    "obs is None", "obs is not None and obs[0] > 0", "a == 'serve'", "'b' < a", "min(a, 'b')",
    "clip(a, 'a', 'c') == 'b'", "sqrt(4) > a", "sqrt(a) > 0", "obs[0] == obs[1]",
])
def test_what_may_hold_text_or_be_fine_still_loads(source: str) -> None:
    check(source, {"a"})


# -- 7b. a condition that raises is counted apart, with its first message ----------------------

RAISING = rules_text(
    "  - name: off_the_end\n    when: obs[9] > 0\n    prefer: left\n"
    "  - name: needs_speed\n    when: speed > 0\n    prefer: right\n",
    head="features:\n  import: [tests.knowfn.kf_review_features]\n")


def test_a_raising_condition_is_undefined_counted_apart_and_warned_once() -> None:
    tutor = knowfn.Tutor(load_rules(text=RAISING, name="cp.yaml"))
    with pytest.warns(knowfn.KnowfnWarning, match=r"rule 'off_the_end' \(cp.yaml:6:5\): cannot "
                                                  r"evaluate 'when': IndexError: index 9 is out "
                                                  r"of bounds .*warned once") as caught:
        for x in (-1.0, 1.0, -1.0, 2.0):
            advice = tutor.advise(np.array([x, 0, 0, 0], dtype=np.float32))
            assert advice.status[0] == UNDEFINED
        tutor.advise(np.zeros(4), record=False)  # an evaluation query: not counted
    assert sum("off_the_end" in str(w.message) for w in caught) == 1
    assert not any("needs_speed" in str(w.message) for w in caught)  # None: a fact, no warning
    report = tutor.report()
    rows = {r["name"]: r for r in report.to_records()}
    assert rows["off_the_end"]["undefined"] == 4 and rows["needs_speed"]["undefined"] == 2
    errors = report.meta["condition_errors"]
    assert list(errors) == ["off_the_end"] and errors["off_the_end"]["states"] == 4
    assert errors["off_the_end"]["first"].startswith(
        "rule 'off_the_end' (cp.yaml:6:5): cannot evaluate 'when': IndexError: index 9")
    assert knowfn.AccuracyReport.from_json(report.to_json()).meta["condition_errors"] == errors
    # Kept across a checkpoint and a pickle (a resumed run's report equals the whole run's).
    again = knowfn.Tutor(load_rules(text=RAISING, name="cp.yaml"))
    again.load_state_dict(tutor.state_dict())
    assert again.report().meta["condition_errors"] == errors
    assert pickle.loads(pickle.dumps(tutor)).report().meta["condition_errors"] == errors


def test_valid_rules_report_and_save_as_before() -> None:
    tutor = knowfn.Tutor(load_rules(CARTPOLE))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for x in np.linspace(-1, 1, 50):
            tutor.advise(np.array([x, -x, x / 10, 0], dtype=np.float32))
    assert "condition_errors" not in tutor.report().meta
    assert "condition_errors" not in tutor.state_dict()


def test_a_state_saved_without_condition_errors_loads() -> None:
    tutor = knowfn.Tutor(load_rules(text=RAISING.replace(
        "features:\n  import: [tests.knowfn.kf_review_features]\n", "").replace(
        "  - name: needs_speed\n    when: speed > 0\n    prefer: right\n", "")))
    state = tutor.state_dict()
    with pytest.warns(knowfn.KnowfnWarning):
        tutor.advise([0.0])
    tutor.load_state_dict(state)
    assert "condition_errors" not in tutor.report().meta


# -- 8. NaN is undefined, like None ------------------------------------------------------------

NAN_RULES = rules_text(
    "  - name: not_positive\n    when: not (obs[0] > 0)\n    prefer: left\n"
    "  - name: v_not_positive\n    when: not (v > 0)\n    prefer: right\n"
    "  - name: missing\n    when: obs[0] is None\n    prefer: right\n",
    head="features:\n  define:\n    v: obs[1] * 2\n")


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_a_nan_in_obs_or_a_feature_is_undefined(dtype: Any) -> None:
    tutor = knowfn.Tutor(load_rules(text=NAN_RULES))
    nan = tutor.advise(np.array([math.nan, math.nan], dtype=dtype))
    assert nan.status[:2] == (UNDEFINED, UNDEFINED) and nan.action is None  # 'not' held before
    assert nan.status[2] == -1  # 'obs[0] is None' reads obs[0] as it is: False, abstains
    fine = tutor.advise(np.array([-1.0, -1.0], dtype=dtype))
    assert fine.status[:2] == (0, 1)
    rows = {r["name"]: r for r in tutor.report().to_records()}
    assert rows["v"]["undefined"] == 1  # the NaN feature counts as undefined, like None
    assert "condition_errors" not in tutor.report().meta  # a missing value, not a mistake


def test_python_functions_get_none_for_a_nan_feature() -> None:
    seen: list[Any] = []

    @knowfn.feature
    def ratio(obs: Any) -> Any:
        return obs[0] / obs[1]

    @knowfn.guide(actions=["left", "right"])
    def look(ratio: Any) -> Any:
        seen.append(ratio)
        return None

    tutor = knowfn.Tutor([look], features=[ratio])
    with np.errstate(all="ignore"):
        tutor.advise(np.array([0.0, 0.0]))         # 0/0: NaN
        tutor.advise(np.array([1.0, 2.0]))
        tutor.advise(np.array([np.inf, 1.0]))      # inf is a value, not missing
    assert seen[0] is None and seen[1] == 0.5 and seen[2] == np.inf
    arrays: list[Any] = []

    @knowfn.feature
    def whole(obs: Any) -> Any:
        return obs

    @knowfn.guide(actions=["left", "right"])
    def keep(whole: Any) -> Any:
        arrays.append(whole)
        return None

    knowfn.Tutor([keep], features=[whole]).advise(np.array([math.nan, 1.0]))
    assert isinstance(arrays[0], np.ndarray)  # arrays pass as they are, NaN or not
