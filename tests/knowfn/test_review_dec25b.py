"""A review of 2026-12-25's changes: a lone '!' before a quoted or block value, reversed
operators, and C negations YAML reads as tags (a forbidden action's TD in a guide's trust:
test_report_stats_dec25.py)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from knowfn.cli import main


def _check_text(tmp_path: Path, text: str, capsys: Any) -> tuple[int, str]:
    """``knowfn check`` of a rule file holding ``text``: its exit code and stderr."""
    path = tmp_path / "r.yaml"
    path.write_text(text)
    code = main(["check", str(path)])
    return code, capsys.readouterr().err


def _check(tmp_path: Path, when: str, capsys: Any) -> tuple[int, str]:
    return _check_text(tmp_path, f"knowfn: 1\nactions: [a, b]\nrules:\n  - name: r\n"
                                 f"    {when}\n    prefer: a\n", capsys)


@pytest.mark.parametrize("when", ['when: ! "obs[0] > 0"', "when: ! 'obs[0] > 0'",
                                  "when: !\n      obs[0] > 0", "when: ! |\n      obs[0] > 0",
                                  "when: ! >-\n      obs[0]\n      > 0"])
def test_a_lone_bang_is_refused_whatever_the_value_style(
        tmp_path: Path, capsys: Any, when: str) -> None:
    code, err = _check(tmp_path, when, capsys)  # (YAML drops the tag: it read obs[0] > 0)
    assert code == 1
    assert ":5:11:" in err and "write 'not obs[0] > 0'" in err


@pytest.mark.parametrize(("when", "fix"), [
    ('when: "obs[0] =< 1"', "write '<=' / '>='"),
    ('when: "obs[0] => 1"', "write '<=' / '>='"),
    ('when: "obs[0] > 1 and obs[1] =! 2"', "write '!=': the '=' goes second"),
    ('when: "obs[0] = 1"', "to compare, write '=='"),
])
def test_reversed_operators_get_their_own_fix(
        tmp_path: Path, capsys: Any, when: str, fix: str) -> None:
    code, err = _check(tmp_path, when, capsys)
    assert code == 1 and fix in err
    assert "negation" not in err
    if "'=='" not in fix:  # (a reversed operator is not told to write '==')
        assert "'=='" not in err


def test_comparisons_written_right_still_pass(tmp_path: Path, capsys: Any) -> None:
    code, err = _check(tmp_path, 'when: "obs[0] != 1 and obs[0] >= 0 and obs[0] <= 2"', capsys)
    assert code == 0, err


def test_a_negated_parenthesis_gets_the_negation_hint(tmp_path: Path, capsys: Any) -> None:
    code, err = _check(tmp_path, "when: !(obs[0] > 0)", capsys)  # (a block scalar to YAML)
    assert code == 1
    assert "YAML syntax error" in err and "write the negation as 'not x'" in err


def test_every_negation_of_a_tagged_condition_is_rewritten(tmp_path: Path, capsys: Any) -> None:
    code, err = _check(tmp_path, "when: !done or !ready", capsys)
    assert code == 1 and "write 'not done or not ready'" in err


def test_negated_keeps_not_equal_and_rewrites_word_starts() -> None:
    from knowfn.rules.loader import negated

    assert negated("!a and b != c or !(d)") == "not a and b != c or not (d)"
    assert negated("x!") == "x!"


def test_a_doubled_equals_before_a_bang_is_a_negation_not_a_reversed_not_equal(
        tmp_path: Path, capsys: Any) -> None:
    code, err = _check(tmp_path, 'when: "obs[0] ==!obs[1]"', capsys)
    assert code == 1 and "write 'not x' for the negation" in err and "goes second" not in err


def test_a_standard_yaml_tag_gets_no_negation_hint(tmp_path: Path, capsys: Any) -> None:
    code, err = _check_text(tmp_path, "knowfn: 1\nactions: [a, b]\nrules:\n"
                                      "  - name: !!str r: x\n    when: obs[0] > 0\n"
                                      "    prefer: a\n", capsys)
    assert code == 1
    assert "YAML syntax error" in err and "negation" not in err


def test_a_lone_bang_before_a_quoted_name_is_only_a_string(tmp_path: Path, capsys: Any) -> None:
    # (a quoted name or action is not inverted by the dropped tag)
    code, err = _check_text(tmp_path, 'knowfn: 1\nactions: [! "a", b]\nrules:\n'
                                      '  - name: ! "r 1"\n    when: obs[0] > 0\n'
                                      "    prefer: a\n", capsys)
    assert code == 0, err
    code, err = _check_text(tmp_path, "knowfn: 1\nactions: [a, b]\nfeatures:\n  define:\n"
                                      '    up: ! "obs[0] > 0"\nrules:\n  - name: r\n'
                                      "    when: up\n    prefer: a\n", capsys)
    assert code == 1  # (a quoted feature expression would run inverted)
    assert "write 'not obs[0] > 0'" in err
