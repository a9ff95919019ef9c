"""Fixes of 2026-12-25 carried over from earlier notes: an inline feature's expression error
names the feature, a tag listed twice is refused, a path that is no run folder says what it
is and what to give, and a Ctrl-C names the knowledge function it stopped."""

from __future__ import annotations

import textwrap
from pathlib import Path

import numpy as np
import pytest

import knowfn
import knowfn.tutor
from knowfn.cli import main
from knowfn.errors import DefinitionError
from knowfn.guard import STOPPED_INSIDE, stopped_where
from knowfn.rules import RuleError
from knowfn.runs import RunError, RunFolder

ACTIONS = ["left", "right"]


def _yaml(tmp_path: Path, body: str) -> Path:
    p = tmp_path / "r.yaml"
    p.write_text("knowfn: 1\nname: t\nactions: [left, right]\n" + textwrap.dedent(body))
    return p


def test_an_inline_features_expression_error_names_the_feature(tmp_path: Path) -> None:
    p = _yaml(tmp_path, """\
        features:
          define:
            x: obs[0] +* 2
            y: foo(obs[0])
        rules:
          - name: r
            when: x > 1
            prefer: left
        """)
    with pytest.raises(RuleError) as err:
        knowfn.load_rules(p)
    lines = [str(pr) for pr in err.value.problems]
    assert lines[0].startswith(f"{p}:6:") and "feature 'x': invalid expression" in lines[0]
    assert lines[1].startswith(f"{p}:7:") and "feature 'y': unknown function 'foo'" in lines[1]


def test_a_tag_listed_twice_is_refused_at_its_line_and_in_python(tmp_path: Path) -> None:
    p = _yaml(tmp_path, """\
        rules:
          - name: r
            prefer: left
            tags: [paper, wall, paper]
        """)
    with pytest.raises(RuleError) as err:
        knowfn.load_rules(p)
    (problem,) = err.value.problems
    assert (problem.line, problem.rule) == (7, "r")
    assert "tags: 'paper' is listed twice" in problem.message
    assert [f.tags for f in knowfn.load_rules(_yaml(tmp_path, """\
        rules:
          - name: r
            prefer: left
            tags: [paper, wall]
        """))] == [("paper", "wall")]

    with pytest.raises(DefinitionError, match=r"guide 'g': tags= lists 'x' twice"):
        @knowfn.guide(actions=ACTIONS, tags=["x", "y", "x"])
        def g(obs: object) -> None:
            return None
    kf = knowfn.guide(lambda obs: None, name="h", actions=ACTIONS, tags=["x", "y"])
    with pytest.raises(DefinitionError, match="tags= lists 'y' twice"):
        kf.__class__(**{**{f: getattr(kf, f) for f in kf.__dataclass_fields__},
                        "tags": ("y", "y")})


def test_a_path_that_is_no_run_folder_says_what_it_is(tmp_path: Path) -> None:
    a_file = tmp_path / "notes.txt"
    a_file.write_text("x")
    with pytest.raises(RunError) as err:
        RunFolder(a_file).info()
    assert "a file, not a run folder" in str(err.value)
    assert "--out" not in str(err.value).split(";")[0] and f"--out {a_file}" not in str(err.value)

    with pytest.raises(RunError, match="no such folder; train a run there"):
        RunFolder(tmp_path / "missing").info()

    runs = tmp_path / "runs"
    for name in ("b", "a"):
        (runs / name).mkdir(parents=True)
        (runs / name / "run.json").write_text("{}")
    (runs / "scratch").mkdir()
    with pytest.raises(RunError) as err:
        RunFolder(runs).info()
    msg = str(err.value)
    assert f"but it holds runs: {runs / 'a'}, {runs / 'b'}; give one of them" in msg
    with pytest.raises(RunError, match=r"not a run folder \(no run.json\); give the folder"):
        RunFolder(runs / "scratch").info()


def _interrupted(tutor: knowfn.Tutor) -> KeyboardInterrupt:
    with pytest.raises(KeyboardInterrupt) as err:
        tutor.advise(np.zeros(4, dtype=np.float32))
    return err.value


def test_a_ctrl_c_names_the_function_it_stopped_and_how_long_it_ran(
        monkeypatch: pytest.MonkeyPatch) -> None:
    @knowfn.guide(actions=ACTIONS)
    def waits(obs: object) -> str:
        raise KeyboardInterrupt  # (as a Ctrl-C arriving while it waits)

    @knowfn.guide(actions=ACTIONS)
    def fine(obs: object) -> str:
        return "left"

    exc = _interrupted(knowfn.Tutor([fine, waits]))
    where = stopped_where(exc)
    assert where is not None and where.startswith(f"guide 'waits' ({waits.source})")
    assert not where.endswith(" s")  # (a quick call is not said to have hung)
    assert exc.__notes__ == [STOPPED_INSIDE + where]

    @knowfn.feature
    def stuck(obs: object) -> float:
        raise KeyboardInterrupt

    @knowfn.constrain(actions=ACTIONS)
    def reads(stuck: float) -> None:
        return None

    # the clock reads 0 when the advice starts and 31 s when the interrupt is caught
    ticks = iter([0.0, 31.0])
    monkeypatch.setattr(knowfn.tutor.time, "monotonic", lambda: next(ticks))
    exc = _interrupted(knowfn.Tutor([reads], features=[stuck]))
    assert stopped_where(exc) == f"feature 'stuck' ({stuck.source}), running for 31 s"


def test_the_cli_says_which_function_a_ctrl_c_stopped(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    module = tmp_path / "hangs.py"
    module.write_text(textwrap.dedent("""\
        import knowfn

        @knowfn.guide(actions=["left", "right"])
        def waits_forever(obs):
            raise KeyboardInterrupt
        """))
    ticks = iter([0.0, 45.0])
    monkeypatch.setattr(knowfn.tutor.time, "monotonic", lambda: next(ticks, 50.0))
    assert main(["play", "--env", "CartPole-v1", "--rules", str(module),
                 "--episodes", "1"]) == 130
    err = capsys.readouterr().err
    assert "knowfn play: interrupted in guide 'waits_forever' (" in err
    assert "running for 45 s: a knowledge function that does not return stops training" in err


def test_each_kind_of_fault_is_warned_once_and_kept_for_the_report() -> None:
    @knowfn.guide(actions=ACTIONS)
    def sometimes_bad(obs: object) -> str:
        x = float(np.asarray(obs)[0])
        if x > 0:
            return "hgh"  # a typo
        if x < 0:
            raise RuntimeError("sensor glitch")
        return "left"

    @knowfn.feature
    def broken(obs: object) -> float:
        raise KeyError(0)

    @knowfn.constrain(actions=ACTIONS)
    def reads_broken(broken: float) -> None:
        return None

    tutor = knowfn.Tutor([sometimes_bad, reads_broken], features=[broken])
    with pytest.warns(knowfn.KnowfnWarning) as caught:
        for x in (1.0, -1.0, 2.0, -2.0, 0.0):
            tutor.advise(np.array([x, 0, 0, 0], dtype=np.float32))
    said = [str(w.message) for w in caught]
    assert len(said) == 3  # the typo, the crash, the feature: each once
    assert any("'hgh' is not an action" in m and "warned once for each kind" in m for m in said)
    assert any("RuntimeError('sensor glitch')" in m and "another kind of fault" in m
               for m in said)
    assert any(m.startswith(f"feature 'broken' ({broken.source}) raised KeyError")
               for m in said)
    report = tutor.report()
    kept = report.meta["fault_messages"]
    assert [m.split(":")[0] for m in kept["sometimes_bad"]] == [
        "returned something malformed", "raised RuntimeError('sensor glitch')"]
    assert kept["feature:broken"] == ["raised KeyError(0)"]
    from knowfn.report_text import findings

    lines = " ".join(findings(report))
    assert "faulted in 4 states (80.0% of advised states; first: returned something " \
           "malformed: 'hgh' is not an action" in lines and "sensor glitch" in lines
    assert "feature `broken` raised in 5 states (first: raised KeyError(0))" in lines
    # checkpointed with the tutor; an evaluation query keeps nothing
    again = knowfn.Tutor([sometimes_bad, reads_broken], features=[broken])
    again.load_state_dict(tutor.state_dict())
    assert again.report().meta["fault_messages"] == kept
    fresh = knowfn.Tutor([sometimes_bad, reads_broken], features=[broken])
    with pytest.warns(knowfn.KnowfnWarning):
        fresh.advise(np.array([1.0, 0, 0, 0], dtype=np.float32), record=False)
    assert "fault_messages" not in fresh.report().meta


def test_an_env_module_is_found_in_the_current_folder_or_named_with_the_fix(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    from knowfn import envs
    from knowfn.errors import KnowfnError

    (tmp_path / "knowfn_test_thermo.py").write_text(textwrap.dedent("""\
        import gymnasium as gym
        import numpy as np

        class Thermo(gym.Env):
            observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
            action_space = gym.spaces.Discrete(2)

            def reset(self, *, seed=None, options=None):
                super().reset(seed=seed)
                return np.zeros(1, np.float32), {}

            def step(self, action):
                return np.zeros(1, np.float32), 0.0, True, False, {}

        gym.register("KnowfnTestThermo-v0", entry_point=Thermo)
        """))
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    with pytest.raises(KnowfnError) as err:
        envs.make("knowfn_test_thermo:KnowfnTestThermo-v0")
    assert "found none: run from the folder that holds knowfn_test_thermo.py, or put that " \
           "folder on PYTHONPATH" in str(err.value)
    monkeypatch.chdir(tmp_path)
    env = envs.make("knowfn_test_thermo:KnowfnTestThermo-v0", seed=0)
    assert env.action_space.n == 2


def test_a_users_file_named_like_the_python_rules_copy_is_not_overwritten(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The copy of Python rules is named after them (``rules.py``); the folder's checks knew
    only the fixed names, so a user's own ``rules.py`` was replaced without --force, and a
    folder of that name failed after config.json was written (review of 2026-12-25)."""
    src = tmp_path / "src"
    src.mkdir()
    (src / "rules.py").write_text("import knowfn\n\n@knowfn.guide(actions=['left', 'right'])\n"
                                  "def lean(obs):\n    return 'left' if obs[2] < 0 else 'right'\n")
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "rules.py").write_text("# my own file\n")
    (tmp_path / "odd" / "rules.py").mkdir(parents=True)
    args = ["train", "--env", "CartPole-v1", "--rules", str(src / "rules.py"), "--steps", "300",
            "--set", "learning_starts=100", "--set", "pretrain_updates=0",
            "--set", "target_update_interval=50", "--no-progress", "--out"]
    assert main([*args, str(mine)]) == 1
    assert "holds rules.py but no run.json" in capsys.readouterr().err
    assert (mine / "rules.py").read_text() == "# my own file\n"
    assert main([*args, str(tmp_path / "odd")]) == 1
    assert "rules.py is not a regular file" in capsys.readouterr().err
    assert sorted(p.name for p in (tmp_path / "odd").iterdir()) == ["rules.py", "train.lock"]
    assert main([*args, str(mine), "--force"]) == 0  # (--force says: overwrite it)
    assert "lean" in (mine / "rules.py").read_text()


def test_a_damaged_timing_line_never_stops_a_resume_or_a_report(tmp_path: Path) -> None:
    folder = RunFolder(tmp_path)
    folder.write_text("timing.jsonl", '{"step": 100, "sps": 900.0}\n{"step": 2\n'
                                      '{"step": 300, "sps": 950.0}\n{"step": 400, "sps": 1.0}\n')
    with pytest.warns(knowfn.KnowfnWarning, match=r"timing.jsonl:2: damaged line"):
        assert [r["step"] for r in folder.timing()] == [100, 300, 400]
    with pytest.warns(knowfn.KnowfnWarning, match="left out"):
        folder.truncate_metrics(300)
    assert (tmp_path / "timing.jsonl").read_text() == \
        '{"step": 100, "sps": 900.0}\n{"step": 300, "sps": 950.0}\n'
    folder.write_text("metrics.jsonl", '{"step": 1, "type": "episode"}\n{"step": 2\n'
                                       '{"step": 3, "type": "episode"}\n')
    with pytest.raises(RunError, match=r"metrics.jsonl:2: damaged line"):  # (the record)
        folder.truncate_metrics(3)


def test_a_readers_lock_probe_does_not_refuse_a_trainer(tmp_path: Path) -> None:
    import fcntl
    import os
    import threading

    (tmp_path / "train.lock").write_text("")
    fd = os.open(tmp_path / "train.lock", os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)  # (as lock_held probes, a moment longer)
    threading.Timer(0.1, lambda: os.close(fd)).start()
    folder = RunFolder(tmp_path)
    folder.lock()  # waits the probe out instead of "being trained by another process"
    folder.unlock()


def test_resume_messages_name_a_live_run_and_edited_rules(tmp_path: Path) -> None:
    from knowfn.commands.report import _progress
    from knowfn.runs.resume import check_resumable

    folder = RunFolder(tmp_path)
    folder.write_info({"status": "running", "steps_done": 1000, "total_steps": 3000})
    with folder.file("train.lock").open("w"):
        pass
    folder.lock()  # (this process trains it: run.json's "running" is backed)
    try:
        done, note = _progress(folder)
    finally:
        folder.unlock()
    assert done == 1000 and note is not None and "it is still training" in note
    with pytest.raises(RunError, match="the rules are not those it was trained with: give "
                                       "the original file with --rules"):
        check_resumable("runs/a", {"rules_sha256": "aa", "config": {}},
                        {"rules_sha256": "bb", "config": {}})


def test_a_dict_key_on_obs_points_at_a_python_feature(tmp_path: Path) -> None:
    p = _yaml(tmp_path, """\
        rules:
          - name: r
            when: obs["temp"] > 1
            prefer: left
        """)
    with pytest.raises(RuleError, match=r"obs can only be indexed with constant integers: "
                                        r"obs\[0\], obs\[1\]\[2\] \(a Dict observation's keys: "
                                        r"a Python feature reads them\)"):
        knowfn.load_rules(p)


def test_an_interrupt_just_after_a_checkpoint_names_that_checkpoint(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    """A Ctrl-C between checkpoint.pt's rename and run.json's update said "the checkpoint at
    step 1,000 is kept" of a checkpoint at step 2,0xx, and left run.json at 1,000."""
    import json

    import agents.run

    real, calls = agents.run.save_report, []

    def second_interrupts(folder: object, tutor: object) -> None:
        calls.append(1)
        if len(calls) == 2:
            raise KeyboardInterrupt
        real(folder, tutor)

    monkeypatch.setattr(agents.run, "save_report", second_interrupts)
    out = tmp_path / "run"
    args = ["train", "--env", "CartPole-v1", "--rules", "cartpole", "--steps", "4000",
            "--set", "learning_starts=100", "--set", "checkpoint_interval=1000",
            "--set", "pretrain_updates=0", "--out", str(out), "--no-progress"]
    assert main(args) == 130
    err = capsys.readouterr().err
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "interrupted" and info["steps_done"] >= 2000
    assert f"the checkpoint at step {info['steps_done']:,} is kept" in err
    monkeypatch.setattr(agents.run, "save_report", real)
    assert main(args) == 0  # (and it resumes from there)
    assert f"from its checkpoint at step {info['steps_done']:,}" in capsys.readouterr().err
