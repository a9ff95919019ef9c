"""Issue 13, items 8 and 9 (eval): every bad command line is one line and a non-zero exit.

Run in-process (``knowfn.cli.main``) with capsys: exit code != 0, exactly one line on stderr,
no traceback. These sessions run as root, who ignores permission bits, so unwritable places
are simulated in ways that fail for root too (a path under a regular file, ``/proc``, a
refusing ``tempfile.mkstemp``), and one case runs for real as the unprivileged ``nobody``.
"""

from __future__ import annotations

import hashlib
import json
import os
import pwd
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import pytest

from knowfn.cli import main

ROOT = Path(__file__).resolve().parents[2]

RULES = """\
knowfn: 1
name: cartpole-basics
actions: [left, right]
rules:
  - name: push_right
    when: obs[2] + 0.5*obs[3] > 0
    prefer: right
  - name: push_left
    when: obs[2] + 0.5*obs[3] <= 0
    prefer: left
"""

MARKER_MODULE = """\
from pathlib import Path
Path(__file__).with_name("IMPORTED").write_text("the module ran")
"""


def _fails_in_one_line(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    capsys.readouterr()
    code = main(argv)
    captured = capsys.readouterr()
    assert code != 0, argv
    assert "Traceback" not in captured.err + captured.out
    # warnings (a run shorter than the preset's warm-up) are their own lines; one error line
    lines = [line for line in captured.err.splitlines()
             if line.strip() and not line.startswith("knowfn train: warning:")]
    assert len(lines) == 1, lines
    return lines[0]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("cli")
    (tmp / "cartpole.yaml").write_text(RULES)
    out = tmp / "run"
    assert main(["train", "--env", "CartPole-v1", "--rules", str(tmp / "cartpole.yaml"),
                 "--steps", "300", "--out", str(out), "--no-progress", "--set",
                 "learning_starts=100", "--set", "mlp_hidden=16,16"]) == 0
    return out


def _copy(run_dir: Path, to: Path) -> Path:
    shutil.copytree(run_dir, to)
    return to


def _train(out: str, *extra: str) -> list[str]:
    return ["train", "--env", "CartPole-v1", "--no-tutor", "--steps", "50", "--out", out,
            "--no-progress", *extra]


# --- values -------------------------------------------------------------------------------
@pytest.mark.parametrize(("argv", "says"), [
    (["--steps", "inf"], "--steps"),
    (["--steps", "nan"], "--steps"),
    (["--steps", "1.5"], "whole number"),
    (["--seed", "-1"], "from 0 to 4294967295"),
    (["--seed", "99999999999999999999999"], "from 0 to 4294967295"),
    (["--threads", "0"], "--threads"),
])
def test_bad_train_values(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                          argv: list[str], says: str) -> None:
    base = ["train", "--env", "CartPole-v1", "--no-tutor", "--out", str(tmp_path / "r"),
            "--no-progress"]
    if "--steps" not in argv:
        base += ["--steps", "50"]
    line = _fails_in_one_line(capsys, [*base, *argv])
    assert says in line and "--help" in line
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize("value", ["2", "-1", "nan", "inf"])
def test_eval_epsilon_must_be_a_probability(run_dir: Path, tmp_path: Path, value: str,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    line = _fails_in_one_line(capsys, ["eval", str(run_dir), "--epsilon", value])
    assert "--epsilon" in line and "probability" in line


@pytest.mark.parametrize(("argv", "says"), [
    (["eval", "RUN", "--seed", "-1"], "--seed"),
    (["eval", "RUN", "--episodes", "0"], "--episodes"),
    (["compare", "RUN", "--window", "0"], "--window"),
    (["compare", "RUN", "--points", "0"], "--points"),
    (["compare", "RUN", "--points", "1"], "--points"),
    (["play", "--env", "CartPole-v1", "--rules", "x.yaml", "--seed", "-1"], "--seed"),
    (["eval", ""], "empty"),
    (["compare", "RUN", "--plot", ""], "empty"),
    (["schema", "-o", ""], "empty"),
])
def test_other_bad_values(run_dir: Path, capsys: pytest.CaptureFixture[str],
                          argv: list[str], says: str) -> None:
    argv = [str(run_dir) if a == "RUN" else a for a in argv]
    assert says in _fails_in_one_line(capsys, argv)


def test_out_empty_never_trains_into_the_current_folder(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(tmp_path)
    assert "empty" in _fails_in_one_line(capsys, _train(""))
    assert list(tmp_path.iterdir()) == []


def test_env_arg_the_env_does_not_take(tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    line = _fails_in_one_line(capsys, _train(str(tmp_path / "r"), "--env-arg", "foo=bar"))
    assert "--env-arg" in line and "foo='bar'" in line


# --- write paths --------------------------------------------------------------------------
def test_out_is_an_existing_file_or_dev_null(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    f = tmp_path / "notes.txt"
    f.write_text("mine")
    for out in (str(f), "/dev/null"):
        line = _fails_in_one_line(capsys, _train(out))
        assert out in line and "not a folder" in line
    assert f.read_text() == "mine"


@pytest.mark.parametrize("where", ["under_a_file", "proc"])
def test_train_into_an_unwritable_place(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                        where: str) -> None:
    (tmp_path / "file").write_text("x")
    out = str(tmp_path / "file" / "run") if where == "under_a_file" else "/proc/knowfn-run"
    line = _fails_in_one_line(capsys, _train(out))
    assert "run" in line and ("cannot" in line or "not a folder" in line)


def _refuse_writes_in(monkeypatch: pytest.MonkeyPatch, folder: Path) -> None:
    """Creating files in ``folder`` fails, for root too (as on a read-only mount)."""
    real = tempfile.mkstemp

    def mkstemp(*a: Any, **kw: Any) -> Any:
        if Path(str(kw.get("dir", ""))).resolve() == folder.resolve():
            raise PermissionError(13, "Permission denied")
        return real(*a, **kw)

    monkeypatch.setattr(tempfile, "mkstemp", mkstemp)


def test_train_into_a_read_only_run_folder(run_dir: Path, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str],
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    folder = _copy(run_dir, tmp_path / "run")
    before = {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}
    _refuse_writes_in(monkeypatch, folder)
    line = _fails_in_one_line(capsys, ["train", "--env", "CartPole-v1", "--out", str(folder),
                                       "--steps", "600", "--no-progress"])
    assert "cannot write into" in line and "nothing was changed" in line
    after = {p.name: p.read_bytes() for p in folder.iterdir() if p.is_file()}
    assert {k: v for k, v in after.items() if k != "train.lock"} == {
        k: v for k, v in before.items() if k != "train.lock"}


def test_eval_on_a_read_only_run_fails_before_playing(run_dir: Path, tmp_path: Path,
                                                     capsys: pytest.CaptureFixture[str],
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    from agents.dqn import DQN

    folder = _copy(run_dir, tmp_path / "run")
    played: list[int] = []
    monkeypatch.setattr(DQN, "evaluate", lambda self, n, **kw: played.append(n) or [0.0] * n)
    _refuse_writes_in(monkeypatch, folder)
    line = _fails_in_one_line(capsys, ["eval", str(folder), "--episodes", "2"])
    assert "eval.json" in line and "cannot write" in line
    assert played == []  # it stopped before the first episode


@pytest.mark.parametrize("target", ["under_a_file", "proc", "folder", "refused"])
def test_schema_o_and_compare_plot_in_unwritable_places(
        run_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch, target: str) -> None:
    (tmp_path / "file").write_text("x")
    (tmp_path / "dir").mkdir()
    path = {"under_a_file": tmp_path / "file" / "out", "proc": Path("/proc/knowfn-out"),
            "folder": tmp_path / "dir", "refused": tmp_path / "dir" / "out"}[target]
    if target == "refused":
        _refuse_writes_in(monkeypatch, tmp_path / "dir")
    assert str(path) in _fails_in_one_line(capsys, ["schema", "-o", str(path)])
    assert str(path) in _fails_in_one_line(capsys, ["compare", str(run_dir), "--plot",
                                                    str(path) + ".png"
                                                    if target != "folder" else str(path)])
    assert not Path(str(path) + ".png").exists()


def test_schema_o_to_dev_null_is_fine(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["schema", "-o", "/dev/null"]) == 0


def _unprivileged() -> list[str] | None:
    """A command prefix that runs as the unprivileged ``nobody`` (None: not possible here)."""
    if os.geteuid() != 0:
        return []  # already unprivileged
    try:
        pwd.getpwnam("nobody")
    except KeyError:
        return None
    setpriv = shutil.which("setpriv")
    if setpriv is None:
        return None
    return [setpriv, "--reuid=nobody", "--regid=nogroup", "--clear-groups"]


def test_as_an_unprivileged_user_read_only_folders_are_one_line(run_dir: Path) -> None:
    prefix = _unprivileged()
    if prefix is None:
        pytest.skip("no unprivileged user (nobody) or no setpriv on this machine")
    base = Path(tempfile.mkdtemp(prefix="knowfn-ro-"))
    try:
        base.chmod(0o755)
        ro = base / "ro"
        ro.mkdir()
        run = _copy(run_dir, base / "run")
        for p in (ro, run):
            p.chmod(0o555)
        for f in run.iterdir():
            f.chmod(0o444)
        env = {**os.environ, "PYTHONPATH": str(ROOT), "HOME": str(base),
               "MPLCONFIGDIR": str(base)}
        for argv in (["schema", "-o", str(ro / "schema.json")],
                     ["compare", str(run), "--plot", str(ro / "c.png")]):
            proc = subprocess.run([*prefix, sys.executable, "-m", "knowfn", *argv], cwd=base,
                                  env=env, capture_output=True, text=True, timeout=60)
            if "Permission denied" in proc.stderr and "knowfn" not in proc.stderr:
                pytest.skip(f"nobody cannot run this interpreter: {proc.stderr[:200]}")
            lines = [x for x in proc.stderr.splitlines() if x.strip()]
            assert proc.returncode == 1 and len(lines) == 1, proc.stderr
            assert "Traceback" not in proc.stderr and str(ro) in lines[0]
            assert "permission denied" in lines[0].lower()
        assert list(ro.iterdir()) == []
    finally:
        for p in (base / "ro", base / "run"):
            if p.exists():
                p.chmod(0o755)
        shutil.rmtree(base)


# --- control characters -------------------------------------------------------------------
def test_rule_names_with_ansi_escapes_are_printed_escaped(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rules = tmp_path / "ansi.yaml"
    rules.write_text('knowfn: 1\nname: x\nactions: [left, right]\nrules:\n'
                     '  - name: "evil\\e[2J\\e[31mred"\n    prefer: left\n')
    capsys.readouterr()
    main(["list", str(rules)])
    main(["play", "--env", "CartPole-v1", "--rules", str(rules), "--episodes", "1",
          "--max-steps", "5"])
    main(["list", str(tmp_path / "nope\x1b[2J.yaml")])
    out = capsys.readouterr()
    assert "\x1b" not in out.out + out.err
    # (since 2026-12-24 such a name is refused; the refusal shows it escaped)
    assert "\\x1b[2J" in out.err and "control characters" in out.err


# --- item 9: eval never imports a module named only by a run folder -----------------------
@pytest.fixture
def marker_module(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    folder = tmp_path / "mods"
    folder.mkdir()
    (folder / "knowfn_marker_mod.py").write_text(MARKER_MODULE)
    monkeypatch.syspath_prepend(str(folder))
    sys.modules.pop("knowfn_marker_mod", None)
    return folder / "IMPORTED"


def test_eval_refuses_a_python_module_named_by_run_json(
        run_dir: Path, tmp_path: Path, marker_module: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    folder = _copy(run_dir, tmp_path / "run")
    info = json.loads((folder / "run.json").read_text())
    info["rules_file"] = "python:knowfn_marker_mod"
    (folder / "run.json").write_text(json.dumps(info))
    line = _fails_in_one_line(capsys, ["eval", str(folder), "--episodes", "1"])
    assert "knowfn_marker_mod" in line and "--trust-run-rules" in line
    assert not marker_module.exists() and "knowfn_marker_mod" not in sys.modules
    # the user's own choices: evaluate without masks, or trust the folder
    assert main(["eval", str(folder), "--episodes", "1", "--no-masks"]) == 0
    assert not marker_module.exists()
    main(["eval", str(folder), "--episodes", "1", "--trust-run-rules"])
    assert marker_module.exists()  # imported because the user said so (it has no rules)
    sys.modules.pop("knowfn_marker_mod", None)


def test_eval_refuses_a_rules_copy_that_imports_python(
        run_dir: Path, tmp_path: Path, marker_module: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    folder = _copy(run_dir, tmp_path / "run")
    text = RULES.replace("rules:\n", "features:\n  import: [knowfn_marker_mod]\nrules:\n", 1)
    (folder / "rules.yaml").write_text(text)
    info = json.loads((folder / "run.json").read_text())
    info["rules_sha256"] = hashlib.sha256(text.encode()).hexdigest()
    (folder / "run.json").write_text(json.dumps(info))
    line = _fails_in_one_line(capsys, ["eval", str(folder), "--episodes", "1"])
    assert "knowfn_marker_mod" in line and "--trust-run-rules" in line
    assert not marker_module.exists()


def test_eval_refuses_an_edited_rules_copy(run_dir: Path, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    folder = _copy(run_dir, tmp_path / "run")
    (folder / "rules.yaml").write_text(RULES.replace("prefer: right", "prefer: left"))
    line = _fails_in_one_line(capsys, ["eval", str(folder), "--episodes", "1"])
    assert "rules.yaml" in line and "sha256" in line
    # naming the rules yourself works (with a note that they differ)
    assert main(["eval", str(folder), "--episodes", "1", "--rules",
                 str(run_dir.parent / "cartpole.yaml")]) == 0


def test_resuming_a_module_run_asks_for_the_module(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str],
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "knowfn_cp_rules.py").write_text(
        "import knowfn\n\n@knowfn.guide(actions=['left', 'right'])\n"
        "def lean(obs):\n    return 'right' if obs[2] > 0 else 'left'\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    out = str(tmp_path / "r")
    base = ["train", "--env", "CartPole-v1", "--out", out, "--no-progress", "--set",
            "learning_starts=50", "--set", "checkpoint_interval=50"]
    assert main([*base, "--rules", "knowfn_cp_rules", "--steps", "100"]) == 0
    line = _fails_in_one_line(capsys, [*base, "--steps", "150"])
    assert "--rules knowfn_cp_rules" in line and "run.json" in line
    assert main([*base, "--steps", "150", "--rules", "knowfn_cp_rules"]) == 0


# --- env names, action spaces and env options that fail deep down -------------------------
@pytest.mark.parametrize(("env", "says"), [
    ("breakout:standard", "breakout takes nothing after a colon"),
    ("autoscale:", "autoscale needs a scenario after the colon"),
    ("nosuchpkg:Thing-v0", "Gymnasium read 'nosuchpkg' as a module to import and found none"),
])
def test_env_names_with_a_colon_are_one_line(tmp_path: Path, env: str, says: str,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    # (gym.make reads "x:Y" as "import x, then make Y": its ModuleNotFoundError was a traceback)
    for argv in (["play", "--env", env, "--rules", "breakout", "--episodes", "1"],
                 ["train", "--env", env, "--no-tutor", "--steps", "50", "--out",
                  str(tmp_path / "r"), "--no-progress"]):
        line = _fails_in_one_line(capsys, argv)
        assert f"unknown environment {env!r}" in line and says in line, line
    assert not (tmp_path / "r").exists()


def test_play_on_continuous_actions_is_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    for extra in ([], ["--ablate", "--seeds", "1"]):
        line = _fails_in_one_line(capsys, ["play", "--env", "Pendulum-v1", "--rules", "cartpole",
                                           "--episodes", "1", *extra])
        assert "rules choose among discrete actions" in line and "Box(" in line
        assert "DiscretizeAction" in line


@pytest.mark.parametrize(("env", "arg", "says"), [
    ("autoscale", "safe_utilisation=0", "safe_utilisation"),   # was a ZeroDivisionError
    ("breakout", "size=0", "size is the side of the square frame"),  # was cv2.error
    # these trained silently: 1-step episodes, noop_max=-1 as 0; 2.5 failed in Gymnasium
    ("breakout", "max_episode_steps=0", "max_episode_steps is the longest episode"),
    ("breakout", "max_episode_steps=-1", "a whole number >= 1, or None for no limit"),
    ("breakout", "noop_max=-1", "noop_max is the most no-op steps"),
    ("breakout", "stack=2.5", "stack is the number of frames stacked, a whole number"),
    ("breakout", "render_mode=rgb", "render_mode must be None or 'rgb_array'"),
])
def test_env_arg_values_the_env_cannot_use(tmp_path: Path, env: str, arg: str, says: str,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    line = _fails_in_one_line(capsys, ["train", "--env", env, "--no-tutor", "--steps", "50",
                                       "--out", str(tmp_path / "r"), "--no-progress",
                                       "--env-arg", arg])
    assert line.startswith("knowfn train: error: --env-arg: the env") and says in line


def test_a_seed_out_of_range_from_set_is_one_line(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    # --seed was checked; the config field (--set, --config) reached Gymnasium's reset
    for value in ("-1", str(2**32)):
        line = _fails_in_one_line(capsys, _train(str(tmp_path / "r"), "--set", f"seed={value}"))
        assert "seed is an integer from 0 to 4294967295" in line and value in line
    assert not (tmp_path / "r").exists()


def test_ablate_save_to_a_name_ending_in_a_slash_is_a_folder(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["play", "--env", "CartPole-v1", "--rules", "cartpole", "--ablate", "--episodes", "1",
            "--seeds", "2", "--max-steps", "20", "--save"]
    line = _fails_in_one_line(capsys, [*argv, f"{tmp_path / 'new'}/"])
    assert "the folder" in line and "does not exist" in line
    assert not (tmp_path / "new").exists()  # (it was written as a file named 'new')
    (tmp_path / "new").mkdir()
    assert main([*argv, f"{tmp_path / 'new'}/"]) == 0
    assert json.loads((tmp_path / "new" / "ablation.json").read_text())["rules"]


def test_train_refuses_rules_whose_actions_are_the_envs_in_another_order(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # it trained before, each rule moving the paddle the way it did not name
    rules = tmp_path / "swapped.yaml"
    rules.write_text((ROOT / "rules" / "breakout.yaml").read_text().replace(
        "actions: [NOOP, FIRE, RIGHT, LEFT]", "actions: [NOOP, FIRE, LEFT, RIGHT]"))
    line = _fails_in_one_line(capsys, ["train", "--env", "breakout", "--rules", str(rules),
                                       "--steps", "50", "--out", str(tmp_path / "r"),
                                       "--no-progress"])
    assert "are not the env's ['NOOP', 'FIRE', 'RIGHT', 'LEFT']" in line
    assert "[NOOP, FIRE, RIGHT, LEFT]" in line
