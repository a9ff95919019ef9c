"""Rule semantics at run time: bounded evaluation, None features, imported Python functions,
modules next to a rule file, and names Python reads differently (regressions from review)."""

from __future__ import annotations

import pickle
import sys
import time
from pathlib import Path
from typing import Any

import pytest

import knowfn
from knowfn.protocol import ABSTAIN, UNDEFINED
from knowfn.rules import RuleError, load_rules
from knowfn.rules.expr import RUNTIME_ERRORS, ExprError, check
from knowfn.rules.program import Program


def write(folder: Path, text: str, name: str = "r.yaml") -> Path:
    p = folder / name
    p.write_text(text, encoding="utf-8")
    return p


def feature_values(rules: Any, obs: Any) -> dict[str, Any]:
    """Every feature of a rule set in one state (features come dependencies first)."""
    env: dict[str, Any] = {"obs": obs}
    for f in rules.features:
        try:
            env[f.name] = f(*[env[p] for p in f.params])
        except RUNTIME_ERRORS:  # raised: the tutor counts a fault, and the feature is None
            env[f.name] = None
    return env


def timed_advice(path: Path, obs: Any) -> tuple[knowfn.Advice, float]:
    tutor = knowfn.Tutor(load_rules(path))
    start = time.perf_counter()
    advice = tutor.advise(obs)
    return advice, time.perf_counter() - start


# -- runtime bombs: chained features cannot grow without bound --------------------------------

def chain(name: str, first: str, step: str, levels: int, when: str) -> str:
    lines = [f"    {name}0: {first}"]
    lines += [f"    {name}{i}: {step.format(p=f'{name}{i - 1}')}" for i in range(1, levels + 1)]
    return ("knowfn: 1\nactions: [A, B]\nfeatures:\n  define:\n" + "\n".join(lines)
            + f"\nrules:\n  - name: r\n    when: {when}\n    prefer: A\n")


def test_power_chain_is_bounded(tmp_path: Path) -> None:
    # 9 ** 16 ** 16 ** ... over 7 features: ~10**(10**8) digits unbounded; now float, then None
    p = write(tmp_path, chain("f", '"9"', "{p} ** 16", 7, "f7 > 0"))
    with pytest.warns(knowfn.KnowfnWarning, match=r"feature 'f3' \(.*r\.yaml:8:9\) "
                                                   r"raised OverflowError"):
        advice, seconds = timed_advice(p, [0.0])
    assert seconds < 0.5
    assert advice.status == (UNDEFINED,)
    values = feature_values(load_rules(p), [0.0])
    assert values["f1"] == 9 ** 16 and type(values["f2"]) is float
    assert values["f3"] is None and values["f7"] is None  # past the float range: undefined


def test_product_chain_is_bounded(tmp_path: Path) -> None:
    # f{i} = f{i-1} * f{i-1} from 10 ** 16, 26 levels: 10 ** (16 * 2**26) unbounded
    p = write(tmp_path, chain("f", "10 ** 16", "{p} * {p}", 26, "f26 > 0"))
    advice, seconds = timed_advice(p, [0.0])
    assert seconds < 0.5
    values = feature_values(load_rules(p), [0.0])
    assert values["f0"] == 10 ** 16                 # folded at load, exact
    assert all(type(values[f"f{i}"]) is float for i in range(1, 27))  # > 64 bits: a float
    assert advice.status in ((0,), (UNDEFINED,))


def test_string_doubling_is_undefined(tmp_path: Path) -> None:
    # s{i} = s{i-1} + s{i-1}, 39 levels from 40 characters: 22 TB unbounded
    p = write(tmp_path, chain("s", "\"'" + "x" * 40 + "'\"", "{p} + {p}", 39, "s39 == 'a'"))
    with pytest.warns(knowfn.KnowfnWarning, match=r"feature 's1' \(.*\) raised "
                                                   r"TypeError\(\"'\+' on "
                                                  r"strings or sequences is not allowed"):
        advice, seconds = timed_advice(p, [0.0])
    assert seconds < 0.5
    assert advice.status == (UNDEFINED,)
    values = feature_values(load_rules(p), [0.0])
    assert values["s0"] == "x" * 40 and values["s1"] is None and values["s39"] is None


@pytest.mark.parametrize("source", [
    "('ab' + 'cd') * 10000 * 10000 * 100 == 'x'", "'a' + 'b' == 'ab'", "-'a' == 1",
    "a + 'b' == 'ab'", "3 * 'ab' == a",
])
def test_string_arithmetic_is_refused_at_load(source: str) -> None:
    with pytest.raises(ExprError, match="arithmetic on strings is not allowed"):
        check(source, {"a"})


@pytest.mark.parametrize(("source", "values", "expected"), [
    ("a + b", ("x", "y"), None),              # strings from Python features: no arithmetic
    ("a * 3", ("ab",), None),
    ("a * b", ([1], 3), None),
    ("a % 2", ("%s",), None),
    ("a ** 2", (2 ** 70,), float(2 ** 140)),  # big ints become floats
    ("a * b", (2 ** 40, 2 ** 40), float(2 ** 80)),
    ("a + b", (2 ** 64 - 1, 1), float(2 ** 64)),
    ("a + b", (2 ** 62, 2 ** 62), 2 ** 63),   # exact while it fits 64 bits
    ("a ** 16", (1e300,), None),              # float overflow: undefined
    ("a ** 0.5", (-4,), None),                # complex: undefined
    ("a * b", (1.5, 2.0), 3.0),
    ("2 ** 10 + 3 * 4 - 1", (), 1035),        # constants fold at load
])
def test_arithmetic_helpers(source: str, values: tuple[Any, ...], expected: Any) -> None:
    names = ("a", "b")[: len(values)]
    checked = check(source, set(names))
    try:
        got = Program("feature", source, checked.params, None, "t: ").run(*values)
    except RUNTIME_ERRORS:  # undefined: the tutor reads the feature as None (and warns)
        got = None
    assert got == expected and type(got) is type(expected)


def test_constants_are_folded_at_load() -> None:
    assert check("2 ** 10 + 3 * 4", set()).code == "(1036)"
    assert "__kf_" not in check("-2.5 * 4 + 1", set()).code
    assert "__kf_mul" in check("a * 4", {"a"}).code


# -- None features: abstain and count as undefined -------------------------------------------

NONE_RULES = """\
knowfn: 1
actions: [A, B]
features:
  define:
    ball_x: "obs[0] if obs[0] >= 0 else None"
rules:
  - name: ne
    when: ball_x != 50
    prefer: A
  - name: eq
    when: ball_x == 50
    prefer: B
  - name: truthy
    when: not ball_x
    prefer: B
  - name: bare
    when: ball_x
    prefer: B
  - name: lt
    when: ball_x < 50
    prefer: A
  - name: guarded
    when: ball_x is not None and ball_x != 50
    prefer: A
  - name: none_test
    when: ball_x is None
    prefer: B
  - name: eq_none
    when: ball_x == None
    prefer: B
  - name: choice
    when: (ball_x if ball_x is not None else 7) == 7
    prefer: B
"""


def test_a_none_feature_makes_the_rule_undefined(tmp_path: Path) -> None:
    rules = load_rules(write(tmp_path, NONE_RULES))
    tutor = knowfn.Tutor(rules)
    names = [f.name for f in rules]
    status = dict(zip(names, tutor.advise([-1.0]).status, strict=True))
    for name in ("ne", "eq", "truthy", "bare", "lt"):
        assert status[name] == UNDEFINED, name
    assert status["guarded"] == ABSTAIN  # short-circuit: the guard never runs
    assert status["none_test"] >= 0 and status["eq_none"] >= 0 and status["choice"] >= 0
    status = dict(zip(names, tutor.advise([50.0]).status, strict=True))
    assert status["ne"] == ABSTAIN and status["eq"] >= 0 and status["none_test"] == ABSTAIN
    report = {r["name"]: r for r in tutor.report().to_records()}
    assert report["ne"]["undefined"] == 1 and report["guarded"]["undefined"] == 0


def test_an_inline_feature_reading_a_none_feature_is_none(tmp_path: Path) -> None:
    text = NONE_RULES.replace("rules:\n", "    same: ball_x == ball_x\n    not_x: not ball_x\n"
                              "rules:\n", 1)
    values = feature_values(load_rules(write(tmp_path, text)), [-1.0])
    assert values["ball_x"] is None and values["same"] is None and values["not_x"] is None


# -- Python functions joining a rule file read the file's features ----------------------------

def test_imported_functions_carry_the_files_features(tmp_path: Path) -> None:
    write(tmp_path, "import knowfn\n\n@knowfn.feature\ndef ball_x(obs):\n    return obs[0]\n",
          "kf_rt_featmod.py")
    write(tmp_path, "import knowfn\n\n@knowfn.guide(actions=['A', 'B'])\n"
                    "def py_guide(ball_x, centre):\n    return 'A' if ball_x < centre else 'B'\n",
          "kf_rt_fnmod.py")
    p = write(tmp_path, """\
knowfn: 1
actions: [A, B]
features:
  import: [kf_rt_featmod]
  define:
    centre: "0.5"
functions:
  import: [kf_rt_fnmod]
rules:
  - name: r
    when: ball_x > centre
    prefer: A
""")
    rules = load_rules(p)
    tutor = knowfn.Tutor(rules)
    assert dict(tutor.advise([0.2]).votes) == {"py_guide": (1.0, 0.0)}
    assert dict(tutor.advise([0.9]).votes) == {"py_guide": (0.0, 1.0), "r": (1.0, 0.0)}
    py_guide = rules.get("py_guide")
    assert py_guide is not None and [f.name for f in py_guide.features] == ["ball_x", "centre"]
    # the module's own object is untouched, and the replaced one still pickles (by reference
    # to the module's function, with the file's features applied)
    assert sys.modules["kf_rt_fnmod"].py_guide.features == ()
    again = pickle.loads(pickle.dumps(rules))
    assert [f.name for f in again.get("py_guide").features] == ["ball_x", "centre"]
    assert again.get("py_guide").fn is py_guide.fn
    assert dict(knowfn.Tutor(again).advise([0.9]).votes) == dict(tutor.advise([0.9]).votes)
    copy = pickle.loads(pickle.dumps(tutor))
    assert dict(copy.advise([0.2]).votes) == {"py_guide": (1.0, 0.0)}


# -- modules next to a rule file are that folder's ------------------------------------------

def test_same_named_modules_in_two_rule_folders(tmp_path: Path) -> None:
    paths = []
    for value in (1, 2):
        folder = tmp_path / f"d{value}"
        folder.mkdir()
        write(folder, f"import knowfn\n\n@knowfn.feature\ndef vel(obs):\n    return {value}\n",
              "kf_rt_localfeats.py")
        paths.append(write(folder, "knowfn: 1\nactions: [A, B]\nfeatures:\n"
                                   "  import: [kf_rt_localfeats]\nrules:\n  - name: r\n"
                                   "    when: vel == 2\n    prefer: A\n", "rules.yaml"))
    for _ in range(2):
        for value, p in zip((1, 2), paths, strict=True):
            rules = load_rules(p)
            assert feature_values(rules, [0])["vel"] == value
            tutor = knowfn.Tutor(rules)
            assert tutor.advise([0]).action == (0 if value == 2 else None)
            again = pickle.loads(pickle.dumps(tutor))  # in-process: by (unique) module name
            assert again.advise([0]).action == tutor.advise([0]).action


# -- names ----------------------------------------------------------------------------------

def test_nfkc_names_are_usable(tmp_path: Path) -> None:
    p = write(tmp_path, "knowfn: 1\nactions: [A, B]\nfeatures:\n  define:\n    \ufb01: obs[0]\n"
                        "rules:\n  - name: r\n    when: \ufb01 > 0\n    prefer: A\n")
    rules = load_rules(p)
    assert [f.name for f in rules.features] == ["fi"]
    assert knowfn.Tutor(rules).advise([1.0]).action == 0


def test_names_python_refuses_are_load_errors(tmp_path: Path) -> None:
    p = write(tmp_path, "knowfn: 1\nactions: [A, B]\nfeatures:\n  define:\n    __debug__: '1'\n")
    with pytest.raises(RuleError, match=r"r\.yaml:5:5: '__debug__'"):
        load_rules(p)
    with pytest.raises(ExprError, match="cannot compile"):  # never a raw SyntaxError
        Program("feature", "1", ("__debug__",), None, "t: ")
