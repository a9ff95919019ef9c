"""A review of the rule compiler (2026-12-24, evening): inputs that used to load silently or
point at the wrong place. Each case is the file that showed it and the message it now gets."""

from __future__ import annotations

import re

import pytest

import knowfn
from knowfn.rules import load_rules
from knowfn.rules.expr import check

HEAD = "knowfn: 1\nactions: [a, b]\n"


def refused(text: str, says: str, where: str = r"\d+:\d+") -> str:
    with pytest.raises(knowfn.rules.RuleError, match=rf"<rules>:{where}: .*{re.escape(says)}") \
            as info:
        load_rules(text=text)
    return str(info.value)


def rule(when: str) -> str:
    return HEAD + f"rules:\n  - name: r\n    when: {when}\n    prefer: a\n"


# -- a condition of nothing but a comment is empty, at the 'when' ------------------------------

@pytest.mark.parametrize("when", ['"# TODO"', "|\n      # TODO: the condition", '"  # x > 0"'])
def test_a_condition_holding_only_a_comment_is_an_empty_expression(when: str) -> None:
    refused(rule(when), "empty expression; write a condition", where=r"[56]:\d+")


# -- constant arithmetic that leaves the finite numbers ----------------------------------------

@pytest.mark.parametrize(("when", "why"), [
    ("obs[0] < 1e308 * 10", "(gives inf)"),
    ("obs[0] < 1e308 * 10 - 1e308 * 10", "(gives inf)"),
    ("obs[0] < 1e200 ** 2", "(overflows)"),
    ("1e300 ** 2 > 0", "(overflows)"),  # (reading no feature: it was refused at its first run)
    ("obs[0] < (-8) ** 0.5", "complex"),
])
def test_constant_arithmetic_that_is_not_a_finite_number_is_refused(when: str,
                                                                    why: str) -> None:
    message = refused(rule(when), "is a constant that is not a finite number", r"5:\d+")
    assert why in message


def test_an_inline_feature_folding_to_nan_is_refused_where_it_is_written() -> None:
    refused(HEAD + "features:\n  define:\n    y: 1e308 * 10 - 1e308 * 10\n"
                   "rules:\n  - name: r\n    when: obs[0] < y\n    prefer: a\n",
            "is a constant that is not a finite number", r"5:\d+")


@pytest.mark.parametrize("when", ["obs[0] < 1e308 * 1.5", "obs[0] < 1e300 * 10",
                                  "obs[0] < 2.0 ** 16 - 1"])
def test_large_finite_constants_still_load(when: str) -> None:
    load_rules(text=rule(when))


# -- a string as a condition --------------------------------------------------------------------

@pytest.mark.parametrize("when", ["\"'obs[0] > 0'\"", "\"'False'\"", "\"''\"",
                                  "\"obs[0] > 0 and 'yes'\"", "\"not 'x'\"",
                                  "\"1 if 'c' else 0\""])
def test_a_string_read_as_a_truth_value_is_refused(when: str) -> None:
    refused(rule(when), "a string is not a condition", r"5:\d+")


@pytest.mark.parametrize("when", ["\"mode == 'serve'\"", "\"'a' < 'b' or obs[0] > 0\""])
def test_strings_compared_still_load(when: str) -> None:
    text = HEAD + ("features:\n  define:\n    mode: \"'serve'\"\n" if "mode" in when else "") \
        + f"rules:\n  - name: r\n    when: {when}\n    prefer: a\n"
    load_rules(text=text)


def test_an_inline_feature_may_still_be_a_string() -> None:
    assert check("'serve'", ()).string_truth == 0  # noted, and only 'when' refuses it
    load_rules(text=HEAD + "features:\n  define:\n    mode: \"'serve'\"\n"
                           "rules:\n  - name: r\n    when: mode == 'serve'\n    prefer: a\n")


# -- YAML tags that contradict their value ------------------------------------------------------

@pytest.mark.parametrize(("text", "says", "where"), [
    ("knowfn: 1\nactions: !!str [a, b]\nrules:\n  - {name: r, prefer: a}\n",
     "YAML tag !!str says a single value but the value is a list", "2:10"),
    (HEAD + "rules: !!map\n  - {name: r, prefer: a}\n",
     "YAML tag !!map says a mapping but the value is a list", "3:8"),
    (HEAD + "rules:\n  - {name: r, prefer: !!int {a: 1}}\n",
     "YAML tag !!int says a single value but the value is a mapping", r"4:\d+"),
    (HEAD + "rules:\n  - {name: r, prefer: !!seq a}\n",
     "YAML tag !!seq says a list but the value is a single value", r"4:\d+"),
])
def test_a_tag_that_contradicts_its_value_is_refused(text: str, says: str, where: str) -> None:
    refused(text, says, where)


def test_tags_that_agree_with_their_values_still_load() -> None:
    load_rules(text="knowfn: 1\nactions: !!seq [a, b]\nrules: !!seq\n"
                    "  - !!map {name: !!str r, prefer: {a: !!float 1}}\n")


# -- the hint of an unknown feature: bounded, and the names it lists capped ---------------------

def test_an_unknown_feature_lists_a_dozen_of_the_known_names_and_how_many() -> None:
    define = "".join(f"    f{i:02d}: obs[0]\n" for i in range(30))
    message = refused(HEAD + "features:\n  define:\n" + define
                      + "rules:\n  - name: r\n    when: f1 > 0\n    prefer: a\n",
                      "unknown feature 'f1'")
    assert "(31 in all)" in message and "f29" not in message


def test_an_expression_checked_alone_still_gets_its_hint() -> None:
    with pytest.raises(knowfn.rules.expr.ExprError, match="did you mean 'ball_x'"):
        check("bal_x > 0", ("ball_x", "paddle"))
    with pytest.raises(knowfn.rules.expr.ExprError) as info:
        check("bal_x > 0", ("ball_x",), lambda name, choices: "")
    assert "did you mean" not in str(info.value)
