"""A newcomer's mistakes, after the review of 2026-12-25: one regression test each."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

import knowfn
from knowfn.cli import main
from knowfn.errors import DefinitionError, KnowfnError, KnowfnWarning


def test_play_as_json_or_csv_prints_the_report_alone(capsys: Any) -> None:
    args = ["play", "--env", "CartPole-v1", "--rules", "cartpole", "--episodes", "1",
            "--max-steps", "20"]
    assert main([*args, "--format", "json"]) == 0
    out, err = capsys.readouterr()
    assert "rows" in json.loads(out)  # (was: the games' lines before the JSON)
    assert "game 1: score" in err and "mean score over 1 games" in err
    assert main([*args, "--format", "csv"]) == 0
    out, err = capsys.readouterr()
    assert out.startswith("name,") and "game 1" in err
    assert main(args) == 0
    assert "game 1: score" in capsys.readouterr().out  # the table keeps them on stdout


@pytest.mark.parametrize(("condition", "hint"), [
    ("obs[1] <= 0 && obs[0] < 0.4", "write 'and' / 'or'"),   # was: "write '=='" (from '<=')
    ("obs[1] != 0 ||", "write 'and' / 'or'"),
    ("obs[0] = 3", "to compare, write '=='"),
    ("obs[1] > 0 and !obs[0]", "write 'not x'"),
    ("!obs[0]", "a value that starts with '!' is a YAML tag: write the negation as 'not x'"),
    ("obs[0] <> 1", "write '!='"),
])
def test_a_condition_in_another_languages_spelling_gets_that_fix(
        tmp_path: Path, capsys: Any, condition: str, hint: str) -> None:
    path = tmp_path / "r.yaml"
    path.write_text(f"knowfn: 1\nactions: [left, none, right]\nrules:\n  - name: a\n"
                    f"    when: {condition}\n    prefer: left\n")
    assert main(["check", str(path)]) == 1
    err = capsys.readouterr().err
    assert f"{path}:5:" in err and hint in err


def test_a_condition_left_unfinished_gets_no_wrong_hint(tmp_path: Path, capsys: Any) -> None:
    path = tmp_path / "r.yaml"
    path.write_text("knowfn: 1\nactions: [left, right]\nrules:\n  - name: a\n"
                    "    when: obs[0] <=\n    prefer: left\n")
    assert main(["check", str(path)]) == 1
    err = capsys.readouterr().err
    assert "invalid syntax" in err and "write" not in err


def test_check_of_a_python_file_points_at_the_failing_line(tmp_path: Path,
                                                           capsys: Any) -> None:
    typo = tmp_path / "typo.py"
    typo.write_text('import knowfn\nA = ["left", "right"]\n@knowfn.guide(action=A)\n'
                    'def g(obs):\n    return "left"\n')
    assert main(["check", str(typo)]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"{typo}:3:1: running the file failed")  # (was: FILE:1:1)
    assert "unknown option action=" in err and "did you mean 'actions'?" in err
    colon = tmp_path / "colon.py"
    colon.write_text('import knowfn\n@knowfn.guide(actions=["a"])\ndef g(obs)\n'
                     '    return "a"\n')
    assert main(["check", str(colon)]) == 1
    assert capsys.readouterr().err.startswith(f"{colon}:3:11: running the file failed "
                                              f"(SyntaxError")


def test_a_decorator_option_misspelt_is_named_with_the_right_one() -> None:
    with pytest.raises(DefinitionError, match=r"@knowfn.constrain: unknown option wieght=2 "
                                              r"— did you mean 'weight'\?"):
        knowfn.constrain(wieght=2)  # type: ignore[call-overload]


def test_actions_given_as_one_string_get_its_names_as_the_fix() -> None:
    with pytest.raises(DefinitionError, match=r"write actions=\['left', 'right'\]"):
        @knowfn.guide(actions="left,right")
        def g(obs: Any) -> str:
            return "left"
    with pytest.raises(DefinitionError, match=r"write actions=\['left', \.\.\.\]"):
        @knowfn.guide(actions="left")
        def h(obs: Any) -> str:
            return "left"

    @knowfn.guide
    def f(obs: Any) -> str:
        return "left"

    with pytest.raises(KnowfnError, match=r"write actions=\['left', 'none', 'right'\]"):
        knowfn.Tutor([f], actions="left none right")  # type: ignore[arg-type]


@pytest.mark.parametrize("head", ["knowfn_sweep: 1\n", "knowfnsweep: 1\n", ""])
def test_a_sweep_file_with_its_version_line_misspelt_is_checked_as_a_sweep(
        tmp_path: Path, capsys: Any, head: str) -> None:
    path = tmp_path / "sw.yaml"
    path.write_text(f"{head}name: mine\nenv: MountainCar-v0\nsteps: 3000\nseeds: [0, 1]\n"
                    f"variants:\n  - name: plain\n    tutor: false\n")
    assert main(["check", str(path)]) == 1
    err = capsys.readouterr().err
    assert "missing 'knowfn-sweep: 1'" in err and "missing required field 'actions'" not in err
    if head:
        assert "did you mean 'knowfn-sweep'?" in err


def test_a_rule_file_is_still_a_rule_file(tmp_path: Path, capsys: Any) -> None:
    from knowfn.sweep import is_sweep_file

    assert not is_sweep_file("rules/breakout.yaml") and is_sweep_file("sweeps/breakout.yaml")
    path = tmp_path / "r.yaml"  # (a rule file may name a rule "variants": not a sweep)
    path.write_text("knowfn: 1\nactions: [a, b]\nrules:\n  - name: variants\n    when: obs[0] > 0"
                    "\n    prefer: a\nvariants: 1\n")
    assert not is_sweep_file(path)


def test_a_misspelt_env_version_after_a_module_keeps_the_module(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: Any) -> None:
    (tmp_path / "newcomer_env_dec25.py").write_text(
        "import gymnasium\nfrom gymnasium.envs.classic_control import CartPoleEnv\n"
        "if 'NewcomerThermo-v0' not in gymnasium.registry:\n"
        "    gymnasium.register('NewcomerThermo-v0', entry_point=CartPoleEnv, "
        "max_episode_steps=50)\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    args = ["play", "--rules", "cartpole", "--episodes", "1", "--max-steps", "5", "--env"]
    assert main([*args, "newcomer_env_dec25:NewcomerThermo-v1"]) == 1
    assert "did you mean 'newcomer_env_dec25:NewcomerThermo-v0'?" in capsys.readouterr().err
    assert main([*args, "newcomer_env_dec25:NewcomerThermo-v0"]) == 0  # the fix works
    capsys.readouterr()
    assert main([*args, "no_such_module_dec25:CartPol-v1"]) == 1
    err = capsys.readouterr().err
    assert "found none" in err and "did you mean" not in err  # (the module is the problem)


def test_an_ablation_is_not_saved_as_a_file_where_a_run_folder_was_meant(
        tmp_path: Path, capsys: Any) -> None:
    target = tmp_path / "new_run"
    assert main(["play", "--env", "MountainCar-v0", "--rules", "mountaincar", "--ablate",
                 "--episodes", "1", "--max-steps", "5", "--save", str(target)]) == 1
    err = capsys.readouterr().err
    assert "no such file or folder, and the name has no suffix" in err and "NAME.json" in err
    assert not target.exists()  # nothing was played or written


def test_a_guide_that_faults_everywhere_is_not_sent_to_its_condition(
        tmp_path: Path, capsys: Any) -> None:
    (tmp_path / "faulty_dec25.py").write_text(
        "import knowfn\nA = ['left', 'right']\n@knowfn.guide(actions=A)\n"
        "def wrongtype(obs):\n    return 0.5\n@knowfn.guide(actions=A)\n"
        "def fine(obs):\n    return 'left' if obs[2] < 0 else 'right'\n")
    with pytest.warns(KnowfnWarning, match="returned something malformed"):
        assert main(["play", "--env", "CartPole-v1", "--rules",
                     str(tmp_path / "faulty_dec25.py"), "--episodes", "1", "--max-steps",
                     "20"]) == 0
    out = re.sub(r"\s+", " ", capsys.readouterr().out)
    assert "`wrongtype` never voted in" in out and "(it faulted in every one): fix the fault" in out
    assert "`wrongtype` never voted in 20 advised states: check its condition" not in out


def test_the_error_with_a_files_line_survives_a_pickle() -> None:
    import pickle

    from knowfn.sources import SourceError

    copy = pickle.loads(pickle.dumps(SourceError("f.py:3: running the file failed", 3, 7)))
    assert (str(copy), copy.line, copy.col) == ("f.py:3: running the file failed", 3, 7)


def test_an_env_hint_never_repeats_the_input_nor_puts_a_module_before_knowfns_envs(
        capsys: Any) -> None:
    args = ["play", "--rules", "cartpole", "--episodes", "1", "--max-steps", "5", "--env"]
    for env in ("envs_breakout:breakout", "math:breakou"):  # (knowfn's envs take no module)
        assert main([*args, env]) == 1
        err = capsys.readouterr().err
        assert "did you mean 'breakout'?" in err and f"did you mean '{env}'" not in err


def test_a_rule_file_with_its_version_line_misspelt_stays_a_rule_file(
        tmp_path: Path, capsys: Any) -> None:
    path = tmp_path / "r.yaml"
    for head in ("knowfnn: 1", "knowfn-rules: 1", "knowfn1: 1"):
        path.write_text(f"{head}\nactions: [left, right]\nrules:\n  - name: a\n"
                        f"    when: obs[0] > 0\n    prefer: left\n")
        assert main(["check", str(path)]) == 1
        err = capsys.readouterr().err
        assert "missing 'knowfn: 1'" in err and "knowfn-sweep" not in err


def test_the_place_is_said_once_however_the_path_is_written(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: Any) -> None:
    (tmp_path / "typo.py").write_text('import knowfn\n@knowfn.guide(action=["a"])\n'
                                      'def g(obs):\n    return "a"\n')
    monkeypatch.chdir(tmp_path)
    for written in ("./typo.py", f"{tmp_path}//typo.py"):
        assert main(["check", written]) == 1
        err = capsys.readouterr().err
        assert err.startswith(f"{written}:2:1: running the file failed (DefinitionError")
        assert "knowfn check" not in err


@pytest.mark.parametrize(("condition", "unwanted"), [
    ("obs[0] > 0 and (obs[1] < 'hi!'", "not x"),      # the '!' is in a string
    ("obs[0] == 'a=b' and (", "'=='"),                 # so is the '='
])
def test_a_quoted_string_holds_no_foreign_spelling(tmp_path: Path, capsys: Any,
                                                  condition: str, unwanted: str) -> None:
    path = tmp_path / "r.yaml"
    path.write_text(f'knowfn: 1\nactions: [a, b]\nrules:\n  - name: r\n    when: "{condition}"\n'
                    f'    prefer: a\n')
    assert main(["check", str(path)]) == 1
    err = capsys.readouterr().err
    assert "was never closed" in err and unwanted not in err


def test_a_negation_written_as_a_yaml_tag_is_not_told_to_drop_the_bang(
        tmp_path: Path, capsys: Any) -> None:
    path = tmp_path / "r.yaml"
    path.write_text("knowfn: 1\nactions: [a, b]\nrules:\n  - name: r\n    when: !done\n"
                    "    prefer: a\n")
    assert main(["check", str(path)]) == 1
    err = capsys.readouterr().err
    assert "write 'not done'" in err and "removing it would invert the condition" in err
    path.write_text("knowfn: 1\nactions: [a, b]\nrules:\n  - name: r\n    when: obs[0] ! = 1\n"
                    "    prefer: a\n")
    assert main(["check", str(path)]) == 1
    assert "write '!=' without a space" in capsys.readouterr().err


def test_the_list_fix_reads_the_names_out_of_brackets_and_blanks() -> None:
    from knowfn.core import list_of

    assert [list_of(s) for s in ("[left, right]", "left,", "left ", "left")] == [
        "['left', 'right']", "['left', ...]", "['left', ...]", "['left', ...]"]


def test_a_bang_and_a_space_before_a_condition_is_refused_not_inverted(
        tmp_path: Path, capsys: Any) -> None:
    path = tmp_path / "r.yaml"  # (YAML drops a lone '!' tag: the rule read 'obs[0] > 0')
    path.write_text("knowfn: 1\nactions: [a, b]\nrules:\n  - name: r\n    when: ! obs[0] > 0\n"
                    "    prefer: a\n")
    assert main(["check", str(path)]) == 1
    err = capsys.readouterr().err
    assert f"{path}:5:11:" in err and "write 'not obs[0] > 0'" in err


def test_an_env_id_after_a_module_is_matched_as_an_id(capsys: Any) -> None:
    from knowfn.envs import make

    with pytest.raises(Exception, match=r"did you mean 'ale_py:ALE/Breakout-v5'\?"):
        make("ale_py:ALE/Breakout-v55")


def test_check_says_its_message_once_for_a_path_written_with_dot_slash(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: Any) -> None:
    (tmp_path / "empty.py").write_text("x = 1\n")
    monkeypatch.chdir(tmp_path)
    assert main(["check", "./empty.py"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("./empty.py:1:1: the module defines no knowledge functions")
