"""The expression language: what it accepts, what it computes, what it refuses, and fuzzing."""

from __future__ import annotations

import contextlib
import math
import os
import time
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from knowfn.errors import Undefined
from knowfn.rules.expr import RUNTIME_ERRORS, ExprError, check
from knowfn.rules.program import Program

NAMES = ("a", "b", "c")
#: Raise for a long fuzzing session: KNOWFN_FUZZ_EXAMPLES=20000 pytest -k fuzz
FUZZ = int(os.environ.get("KNOWFN_FUZZ_EXAMPLES", "300"))


def feature(source: str, *values: Any, names: tuple[str, ...] = NAMES) -> Any:
    """Evaluate ``source`` as an inline feature over ``names`` (None where undefined)."""
    checked = check(source, set(names))
    params = checked.params
    env = dict(zip(names, values, strict=False))
    env["obs"] = env.get("obs", [1.0, [2.0, 3.0], -4.0])
    run = Program("feature", source, params, None, "t: ").run
    try:
        return run(*[env[p] for p in params])
    except RUNTIME_ERRORS:  # the tutor's reading of a feature that raised: None (a fault)
        return None


def test_a_feature_is_none_where_a_value_is_missing_and_raises_where_it_raises() -> None:
    prog = Program("feature", "a + 1", ("a",), None, "t: ")
    assert prog.run(None) is None and prog.run(1) == 2
    with pytest.raises(ZeroDivisionError):
        Program("feature", "a / b", ("a", "b"), None, "t: ").run(1, 0)


def rule(source: str, **env: Any) -> Any:
    checked = check(source, set(env) - {"obs"})
    prog = Program("guide", source, checked.params, "FIRE", "t: ")
    return prog.run(*[env[p] for p in checked.params])


@pytest.mark.parametrize(("source", "values", "expected"), [
    ("a + b * c", (1, 2, 3), 7),
    ("(a + b) / 2", (1, 2), 1.5),
    ("a // b", (7, 2), 3),
    ("a % b", (7, 4), 3),
    ("a ** 2", (3,), 9),
    ("a ** -1", (4,), 0.25),
    ("a ** 0.5", (9,), 3.0),
    ("-a + +b", (1, 5), 4),
    ("not a", (0,), True),
    ("0 < a <= 3 < b", (3, 4), True),
    ("a is None", (None,), True),
    ("a is not None and a > 1", (None,), False),
    ("a if b else c", (1, 0, 2), 2),
    ("abs(a) + min(a, b) + max(a, b, c)", (-1, 2, 3), 1 - 1 + 3),
    ("round(a, 1)", (1.26,), 1.3),
    ("round(a)", (1.6,), 2),
    ("sqrt(a)", (16,), 4.0),
    ("clip(a, 0, 10)", (12,), 10),
    ("clip(a, 0, 10)", (-2,), 0),
    ("obs[0] + obs[1][1] + obs[-1]", (), 1.0 + 3.0 - 4.0),
    ("a == 'serve'", ("serve",), True),
    ("a == True or b == None", (0, None), True),
    ("a * 100000", (2,), 200000),
    ("a * b", (3, 4), 12),
])
def test_values(source: str, values: tuple[Any, ...], expected: Any) -> None:
    got = feature(source, *values)
    assert got == expected and type(got) is type(expected)


@pytest.mark.parametrize(("source", "values"), [
    ("a + 1", (None,)), ("a < b", (None, 2)), ("a / b", (1, 0)), ("a // b", (1, 0)),
    ("a % b", (1, 0)), ("-a", (None,)), ("abs(a)", (None,)), ("sqrt(a)", (-1,)),
    ("obs[9] > 0", ()), ("obs[0][0] > 0", ()), ("a * b", ("x", 10**9)), ("a % b", ("%s", 1)),
    ("round(a)", (math.nan,)), ("a ** 16", (1e300,)), ("min(a, b)", (None, 1)),
])
def test_undefined(source: str, values: tuple[Any, ...]) -> None:
    assert feature(source, *values) is None  # a feature is None where undefined
    env = dict(zip(NAMES, values, strict=False))
    env["obs"] = [1.0, [2.0, 3.0], -4.0]
    with pytest.raises(Undefined, match=r"^t: "):
        rule(source, **env)


def test_numpy_division_by_zero_is_undefined() -> None:
    np = pytest.importorskip("numpy")
    assert feature("a / b", np.float64(1.0), np.float64(0.0)) is None
    assert feature("obs[0] / 2", names=("obs",)) == 0.5


def test_guide_semantics() -> None:
    assert rule("a > 1", a=2) == "FIRE"
    assert rule("a > 1", a=0) is None
    with pytest.raises(Undefined):              # a None feature read as a value: undefined
        rule("a", a=None)
    assert rule("a is None or a < 1", a=None) == "FIRE"  # short-circuit
    assert Program("guide", None, (), "FIRE", "t").run() == "FIRE"
    assert Program("constrain", "a", ("a",), ["LEFT"], "t").run(1) == ["LEFT"]


def test_power_tower_rejected_fast() -> None:
    start = time.perf_counter()
    for source in ("9**9**9", "9**9**9**9**9", "((9**16)**16)**16", "a ** (9**9)", "2 ** 99999"):
        with pytest.raises(ExprError):
            check(source, {"a"})
    assert time.perf_counter() - start < 0.5


@pytest.mark.parametrize(("source", "offset", "text"), [
    ("a.b", 0, "attribute access"),
    ("open('x')", 0, "unknown function 'open'"),
    ("__import__('os')", 0, "unknown function"),
    ("a[0]", 0, "only obs can be indexed"),
    ("obs[a]", 4, "constant integers"),
    ("obs[0:2]", 4, "constant integers"),
    ("[a]", 0, "a list"),
    ("(a, b)", 0, "a tuple"),
    ("{a: 1}", 0, "a dict"),
    ("{a}", 0, "a set"),
    ("lambda: 1", 0, "lambda"),
    ("[x for x in obs]", 0, "comprehension"),
    ("f'{a}'", 0, "f-string"),
    ("(y := 1)", 1, "walrus"),
    ("max(*obs)", 4, "unpacking"),
    ("a in b", 0, "'in'"),
    ("a | b", 0, "'|'"),
    ("~a", 0, "'~'"),
    ("a is 1", 0, "only compare with None"),
    ("1 is not None", 0, "only compare with None"),
    ("'ab' * 3", 0, "strings"),
    ("'%s' % a", 0, "strings"),
    ("a ** b", 5, "must be a constant"),
    ("a ** 17", 5, "too large"),
    ("((a ** 16) ** 16) ** 2", 0, "nested powers"),
    ("a / 0", 4, "constant zero"),
    ("10 ** 2 * 1" + "0" * 20, 10, "digits"),
    ("1e999 > a", 0, "finite"),
    ("1j", 0, "complex"),
    ("b'x' == a", 0, "bytes"),
    ("...", 0, "ellipsis"),
    ("round(a, b)", 9, "constant integer"),
    ("min(a)", 0, "2 to 8 arguments"),
    ("abs(a, key=1)", 0, "positional"),
    ("abs", 0, "is a function"),
    ("info", 0, "'info'"),
    ("zz", 0, "unknown feature 'zz'"),
    ("a ==", 0, "invalid expression"),
    ("a && b", 3, "and"),
    ("", 0, "empty"),
    ("   ", 0, "empty"),
    ("x" * 501, 0, "limit is 500"),
    ("-" * 40 + "a", 32, "nested more than"),
    ("(" * 300 + "a" + ")" * 300, 0, ""),
    ("a<" * 200 + "a", 0, "more than 400 parts"),
    ("__kf_abs(a)", 0, "unknown function"),
])
def test_rejected(source: str, offset: int, text: str) -> None:
    with pytest.raises(ExprError) as info:
        check(source, set(NAMES))
    assert text in info.value.message
    if text:
        assert info.value.offset == offset, info.value.message


def test_offsets_count_characters_not_bytes() -> None:
    with pytest.raises(ExprError) as info:
        check("a == 'é' and zz", set(NAMES))
    assert info.value.offset == 13


def test_code_is_generated_once_and_reads_parameters_in_order() -> None:
    c = check("b > a and obs[1] is None", set(NAMES))
    assert c.params == ("b", "a", "obs")
    # No helper call for a feature with a plain Python value: the inline type test calls out
    # only for None or a numpy scalar (runtime.feature_read).
    assert "obs[1]" in c.code
    assert "__kf_" not in c.code.replace("__kf_plain", "").replace("__kf_read", "").replace(
        "__kf_type", "")


# -- fuzzing ---------------------------------------------------------------------------------
_atoms = st.sampled_from(["a", "b", "c", "obs[0]", "obs[1][0]", "obs[5]", "0", "1", "-2",
                          "2.5", "None", "True", "'s'", "1e308", "10**16"])
_binary = st.sampled_from(["+", "-", "*", "/", "//", "%", "**", "<", "<=", "==", "!=", ">",
                           "and", "or", "is", "is not", "in", "&"])
_calls = st.sampled_from(["abs", "min", "max", "round", "sqrt", "clip", "len", "eval"])


def _exprs() -> st.SearchStrategy[str]:
    return st.recursive(
        _atoms,
        lambda inner: st.one_of(
            st.tuples(inner, _binary, inner).map(lambda t: f"({t[0]} {t[1]} {t[2]})"),
            st.tuples(st.sampled_from(["-", "not ", "+"]), inner).map("".join),
            st.tuples(inner, inner, inner).map(lambda t: f"({t[0]} if {t[1]} else {t[2]})"),
            st.tuples(_calls, st.lists(inner, min_size=1, max_size=3)).map(
                lambda t: f"{t[0]}({', '.join(t[1])})"),
            st.tuples(inner, st.sampled_from(["**", "*"]), st.sampled_from(
                ["2", "16", "-3", "0.5", "9**9", "17", "100000", "10**8"])).map(
                lambda t: f"({t[0]} {t[1]} {t[2]})"),
        ),
        max_leaves=12,
    )


_values = st.one_of(st.none(), st.integers(-10**6, 10**6), st.floats(allow_nan=True),
                    st.booleans(), st.sampled_from(["", "x", "%s"]),
                    st.lists(st.floats(-5, 5), max_size=3))
_obs = st.one_of(st.none(), st.lists(st.one_of(st.floats(), st.integers(-9, 9),
                                               st.lists(st.integers(), max_size=2)),
                                     max_size=3))


def _evaluate_safely(source: str, values: list[Any], obs: Any) -> None:
    try:
        checked = check(source, set(NAMES))
    except ExprError as exc:
        assert exc.message and exc.offset >= 0
        return
    env = {"a": values[0], "b": values[1], "c": values[2], "obs": obs}
    args = [env[p] for p in checked.params]
    start = time.perf_counter()
    with contextlib.suppress(*RUNTIME_ERRORS):  # (the tutor's feature fault); nothing else
        Program("feature", source, checked.params, None, "f: ").run(*args)
    with contextlib.suppress(Undefined):
        Program("guide", source, checked.params, "FIRE", "g: ").run(*args)
    assert time.perf_counter() - start < 1.0


@settings(max_examples=FUZZ, deadline=None, database=None,
          suppress_health_check=[HealthCheck.too_slow])
@given(_exprs(), st.lists(_values, min_size=3, max_size=3), _obs)
def test_fuzz_grammar(source: str, values: list[Any], obs: Any) -> None:
    _evaluate_safely(source, values, obs)


@settings(max_examples=FUZZ, deadline=None, database=None)
@given(st.text(alphabet=st.sampled_from(list("ab()[]+-*/%<>=!.,:'\"0123456789 _\n\\lambdaif"
                                             "orinsx{}~&|@^#;")), max_size=80),
       st.lists(_values, min_size=3, max_size=3))
def test_fuzz_text(source: str, values: list[Any]) -> None:
    _evaluate_safely(source, values, [1.0, [2, 3]])


@settings(max_examples=FUZZ // 2, deadline=None, database=None)
@given(st.text(max_size=200))
def test_fuzz_unicode(source: str) -> None:
    _evaluate_safely(source, [1, 2, 3], [0.0])
