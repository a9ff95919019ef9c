"""CLI commands around rule files: one clear line and exit 1, never a traceback."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from knowfn.cli import main

REPO = Path(__file__).resolve().parents[2]


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return rc, out, err


@pytest.mark.parametrize(("run_json", "report_json", "text"), [
    ("[1]", None, "run.json: damaged (expected a JSON object, got list)"),
    ('"tutor"', None, "run.json: damaged (expected a JSON object, got str)"),
    ("{not json", None, "run.json: damaged"),
    ('{"tutor": true}', "[1, 2]", "report.json: not a knowfn report"),
    ('{"tutor": true}', "{broken", "report.json: not a knowfn report"),
])
def test_report_of_a_damaged_run_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                        run_json: str, report_json: str | None,
                                        text: str) -> None:
    (tmp_path / "run.json").write_text(run_json)
    if report_json is not None:
        (tmp_path / "report.json").write_text(report_json)
    rc, out, err = run(capsys, "report", str(tmp_path))
    assert rc == 1 and out == ""
    assert len(err.splitlines()) == 1 and text in err


def test_report_of_a_good_run_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "run.json").write_text(json.dumps({"tutor": True}))
    (tmp_path / "report.json").write_text(json.dumps({"rows": [], "meta": {}}))
    rc, _, err = run(capsys, "report", str(tmp_path))
    assert rc == 0 and err == ""


def test_list_a_package_folder_as_a_module(monkeypatch: pytest.MonkeyPatch,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.chdir(REPO)  # envs_breakout/ is a folder here, and a package
    rc, out, err = run(capsys, "list", "envs_breakout.knowledge", "envs_breakout")
    assert rc == 0 and err == ""
    assert "envs_breakout (module)" in out and "is a folder" not in out + err


def test_list_a_plain_folder_or_a_failing_module(tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "kf_cli_boom.py").write_text("raise RuntimeError('boom')\n")
    (tmp_path / "kf_cli_exit.py").write_text("raise SystemExit(3)\n")
    (tmp_path / "plain").mkdir()
    monkeypatch.syspath_prepend(str(tmp_path))
    rc, out, err = run(capsys, "list", str(tmp_path / "plain"), "kf_cli_boom", "kf_cli_exit")
    assert rc == 1 and out == ""
    lines = err.splitlines()
    assert len(lines) == 3
    assert "plain: a folder, not a rule file, not an importable module" in lines[0]
    assert lines[1] == ("knowfn list kf_cli_boom: importing the module failed "
                        "(RuntimeError: boom)")
    assert lines[2].startswith("knowfn list kf_cli_exit: importing the module failed (SystemExit")


def test_check_warns_of_a_file_whose_rules_are_all_disabled_and_list_shows_no_constrain_weight(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    off = tmp_path / "off.yaml"
    off.write_text("knowfn: 1\nname: off\nactions: [left, right]\nrules:\n  - name: a\n"
                   "    enabled: false\n    when: obs[0] > 0\n    prefer: left\n")
    assert main(["check", str(off)]) == 0  # (valid: only play and train refuse it)
    out, err = capsys.readouterr()
    assert "ok (0 rules, 1 disabled" in out
    assert "warning:" in err and "every rule is disabled (enabled: false: a)" in err
    assert main(["list", "rules/cartpole.yaml"]) == 0
    rows = {line.split()[0]: line.split() for line in capsys.readouterr().out.splitlines()
            if line.startswith("  ") and len(line.split()) > 3}
    assert rows["push_under"][2] == "1" and rows["edge_right"][2] == "-"


def test_check_takes_a_shipped_name_and_checks_python_files(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """`knowfn check autoscale` said "no such file" though --rules takes that name, and a .py
    module got a YAML syntax error; then it was sent to `knowfn list`, which checked nothing
    (2026-12-25): now it is imported and resolved, every problem at its function's line."""
    assert main(["check", "breakout"]) == 0
    assert "breakout.yaml: ok (" in capsys.readouterr().out
    py = tmp_path / "good.py"
    py.write_text("import knowfn\n\n@knowfn.guide(actions=['a', 'b'])\ndef g(obs):\n"
                  "    return 'a'\n")
    assert main(["check", str(py)]) == 0
    assert f"{py}: ok (1 guide, 0 constrains, 2 actions;" in capsys.readouterr().out
    bad = tmp_path / "bad.py"
    bad.write_text("import knowfn\n\n@knowfn.feature\ndef temp(obs):\n    return obs[0]\n\n"
                   "@knowfn.guide(actions=['off', 'low'])\ndef g1(tmp):\n    return 'low'\n\n"
                   "@knowfn.guide(actions=['off', 'lo'])\ndef g2(temp):\n    return 'lo'\n")
    assert main(["check", str(bad)]) == 1
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 2  # (each problem once: the mismatch is not said again by the Tutor)
    assert err[0].startswith(f"{bad}:7: guide 'g1' reads 'tmp'") and \
        "did you mean 'temp'?" in err[0]
    assert err[1].startswith(f"{bad}:11: guide 'g2' declares actions ['off', 'lo'], guide "
                             f"'g1' ({bad}:7) ['off', 'low']")
    assert main(["check", "--no-imports", str(bad)]) == 1
    assert "--no-imports checks YAML rule files only" in capsys.readouterr().err
    broken = tmp_path / "broken.py"
    broken.write_text("import knowfn\nraise RuntimeError('no sensor')\n")
    assert main(["check", str(broken)]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"{broken}:2:1: ") and "no sensor" in err and "Traceback" not in err
    assert main(["check", "no-such-rules"]) == 1
    assert "no-such-rules:1:1: no such file" in capsys.readouterr().err


def test_knowfn_warnings_print_as_one_line_of_the_command() -> None:
    """They printed as Python's ``knowfn/playing.py:100: KnowfnWarning: ...`` plus a line of
    knowfn's own source, though they name the user's file and function themselves."""
    import warnings

    from knowfn.cli import _warning_format
    from knowfn.errors import KnowfnWarning

    fmt = _warning_format("play")
    line = fmt(KnowfnWarning("guide 'g' (r.py:2): raised"), KnowfnWarning, "knowfn/x.py", 100,
               "advice = tutor.advise(obs)")
    assert line == "knowfn play: warning: guide 'g' (r.py:2): raised\n"
    other = fmt(UserWarning("u"), UserWarning, "lib.py", 3, "x = 1")
    assert other == warnings.formatwarning(UserWarning("u"), UserWarning, "lib.py", 3, "x = 1")
    before = warnings.formatwarning
    assert main(["check", "breakout"]) == 0
    assert warnings.formatwarning is before  # put back after the command
