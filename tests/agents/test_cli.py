"""`knowfn train / report / eval / compare` on CartPole."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from knowfn.cli import main
from tests.agents.fakes import CARTPOLE_RULES as RULES


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("cli")
    rules = tmp / "cartpole.yaml"
    rules.write_text(RULES)
    out = tmp / "run"
    assert main(["train", "--env", "CartPole-v1", "--rules", str(rules), "--steps", "3000",
                 "--out", str(out), "--no-progress"]) == 0
    return rules, out


def test_train_report_eval(trained: tuple[Path, Path], capsys: pytest.CaptureFixture[str]
                           ) -> None:
    _rules, out = trained
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "finished" and info["steps_done"] == 3000
    assert (out / "rules.yaml").read_text() == RULES
    capsys.readouterr()
    assert main(["report", str(out)]) == 0
    table = capsys.readouterr().out
    assert "push_right" in table and "not_right_when_fast" in table
    for fmt, check in [("json", lambda s: json.loads(s)["rows"]), ("csv", lambda s: s.count(
            "\n") >= 4), ("markdown", lambda s: "|" in s)]:
        assert main(["report", str(out), "--format", fmt]) == 0
        assert check(capsys.readouterr().out)
    assert main(["eval", str(out), "--episodes", "3"]) == 0
    text = capsys.readouterr().out
    assert "learned policy alone" in text and "mean" in text
    ev = json.loads((out / "eval.json").read_text())
    assert len(ev["returns"]) == 3 and ev["epsilon"] == 0.05


def test_train_refuses_finished_or_different_runs(trained: tuple[Path, Path],
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    rules, out = trained
    assert main(["train", "--env", "CartPole-v1", "--rules", str(rules), "--steps", "3000",
                 "--out", str(out), "--no-progress"]) == 1
    assert "finished run" in capsys.readouterr().err
    assert main(["train", "--env", "CartPole-v1", "--rules", str(rules), "--steps", "3000",
                 "--out", str(out), "--set", "lr=0.01", "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert "different run" in err and "--force" in err
    assert main(["train", "--env", "CartPole-v1", "--steps", "100", "--out",
                 str(out.parent / "x"), "--no-progress"]) == 1
    assert "--no-tutor" in capsys.readouterr().err
    assert main(["train", "--env", "CartPole-v1", "--no-tutor", "--steps", "100", "--out",
                 str(out.parent / "x"), "--set", "lrr=1", "--no-progress"]) == 1
    assert "did you mean 'lr'" in capsys.readouterr().err


def test_resume_continues_a_longer_run(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                       ) -> None:
    out = tmp_path / "plain"
    base = ["train", "--env", "CartPole-v1", "--no-tutor", "--out", str(out), "--no-progress",
            "--set", "learning_starts=200", "--set", "train_freq=4", "--seed", "2"]
    assert main([*base, "--steps", "600", "--set", "lr=3e-4"]) == 0
    # the run's own config is the default when resuming: --set lr is not needed again;
    # a bookkeeping field may change on resume, the learning rate may not
    assert main([*base, "--steps", "900", "--set", "lr=1e-3"]) == 1
    assert "different run (lr: 0.0003 there, 0.001 now)" in capsys.readouterr().err
    assert main([*base, "--steps", "900", "--set", "log_interval=300"]) == 0
    err = capsys.readouterr().err
    assert "resuming" in err and "step 600" in err
    assert "resuming with log_interval 1000 -> 300" in err
    assert json.loads((out / "run.json").read_text())["steps_done"] == 900
    # no tutor, no report: a clear error
    assert main(["report", str(out)]) == 1
    assert "without a tutor" in capsys.readouterr().err


def test_compare_prints_a_table_and_plots(trained: tuple[Path, Path], tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    _, out = trained
    plain = []
    for seed in (0, 1):
        d = tmp_path / f"plain{seed}"
        assert main(["train", "--env", "CartPole-v1", "--no-tutor", "--steps", "800", "--out",
                     str(d), "--seed", str(seed), "--label", "plain", "--no-progress",
                     "--set", "train_freq=4"]) == 0
        plain.append(str(d))
    png = tmp_path / "curves.png"
    capsys.readouterr()
    assert main(["compare", str(out), *plain, "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    assert "plain" in text and "CartPole-v1 + cartpole" in text
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert main(["compare", str(tmp_path / "nope")]) == 1


def test_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["eval", str(tmp_path)]) == 1
    assert "not a run folder" in capsys.readouterr().err
    assert main(["train", "--env", "NoSuchEnv-v0", "--no-tutor", "--steps", "10", "--out",
                 str(tmp_path / "r"), "--no-progress"]) == 1
    assert "unknown environment" in capsys.readouterr().err


@pytest.mark.parametrize("argv", [["--help"], ["train", "--help"], ["eval", "--help"],
                                  ["report", "--help"], ["compare", "--help"]])
def test_help_renders(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 0 and "usage" in capsys.readouterr().out


# --- knowfn eval --tutor-alone / --sticky (issue 15's fair "beats its tutor" comparison) ---


def test_eval_tutor_alone_plays_the_tutor_and_leaves_eval_json(
        trained: tuple[Path, Path], capsys: pytest.CaptureFixture[str]) -> None:
    _, out = trained
    before = (out / "eval.json").read_bytes() if (out / "eval.json").exists() else None
    capsys.readouterr()
    assert main(["eval", str(out), "--episodes", "2", "--tutor-alone", "--json"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["policy"] == "tutor" and res["masks"] is True and res["sticky"] is None
    assert res["epsilon"] == 0.05 and len(res["returns"]) == 2
    assert res["mean"] > 150  # the angle + velocity rules balance the pole alone
    # eval.json stays the learned policy's: the tutor's score is printed, not written
    after = (out / "eval.json").read_bytes() if (out / "eval.json").exists() else None
    assert after == before
    # epsilon 1 is a random allowed action every step: same shape, far lower score
    assert main(["eval", str(out), "--episodes", "2", "--tutor-alone", "--epsilon", "1",
                 "--json"]) == 0
    rand = json.loads(capsys.readouterr().out)
    assert rand["mean"] < res["mean"]
    assert main(["eval", str(out), "--episodes", "1", "--tutor-alone"]) == 0
    assert "the tutor alone (epsilon = 0.05" in capsys.readouterr().out
    # the learned policy's JSON keeps its fields and says which policy played
    assert main(["eval", str(out), "--episodes", "1", "--json"]) == 0
    learned = json.loads(capsys.readouterr().out)
    assert learned["policy"] == "learned" and {"episodes", "returns", "mean", "std", "epsilon",
                                               "masks", "steps_trained"} <= set(learned)


def test_eval_tutor_alone_needs_a_tutor_and_its_masks(
        trained: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rules, out = trained
    assert main(["eval", str(out), "--tutor-alone", "--no-masks"]) == 1
    assert "drop --no-masks" in capsys.readouterr().err
    plain = tmp_path / "plain"
    assert main(["train", "--env", "CartPole-v1", "--no-tutor", "--steps", "200", "--out",
                 str(plain), "--no-progress"]) == 0
    capsys.readouterr()
    assert main(["eval", str(plain), "--tutor-alone", "--episodes", "1"]) == 1
    assert "without a tutor" in capsys.readouterr().err
    # a named rule file is the tutor then; no checkpoint is needed to play it
    assert main(["eval", str(plain), "--tutor-alone", "--episodes", "1", "--rules", str(rules),
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["policy"] == "tutor"


def test_eval_sticky_is_for_atari_envs_only(trained: tuple[Path, Path],
                                            capsys: pytest.CaptureFixture[str]) -> None:
    _, out = trained
    assert main(["eval", str(out), "--sticky", "0.25"]) == 1
    err = capsys.readouterr().err
    assert "--sticky 0.25" in err and "'CartPole-v1'" in err and "Atari envs only" in err
    assert main(["eval", str(out), "--sticky", "1"]) != 0
    assert "below 1" in capsys.readouterr().err


def test_eval_sticky_reaches_the_env_factory(trained: tuple[Path, Path], tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    """A run folder whose env is ``breakout``, built here as CartPole by a recording factory:
    --sticky arrives as the factory's ``sticky_actions``, for the tutor and the learned
    policy, and is reported in the JSON."""
    import shutil

    import gymnasium as gym

    import knowfn.envs
    from knowfn.commands._config_file import with_sticky

    assert with_sticky("breakout", {"preset": "paper"}, 0.25, "x") == {
        "preset": "paper", "sticky_actions": 0.25}
    assert with_sticky("ALE/Breakout-v5", {}, 0.1, "x") == {"repeat_action_probability": 0.1}
    assert with_sticky("CartPole-v1", {"a": 1}, None, "x") == {"a": 1}
    _, out = trained
    run = tmp_path / "run"
    shutil.copytree(out, run)
    info = json.loads((run / "run.json").read_text())
    (run / "run.json").write_text(json.dumps({**info, "env": "breakout"}))
    seen: list[dict[str, object]] = []

    def fake_make(name: str, *, seed: int | None = None, **kwargs: object) -> object:
        seen.append({"name": name, **kwargs})
        env = gym.make("CartPole-v1")
        env.reset(seed=seed)
        return env

    monkeypatch.setattr(knowfn.envs, "make", fake_make)
    capsys.readouterr()
    for extra in (["--tutor-alone"], []):
        assert main(["eval", str(run), "--episodes", "1", "--sticky", "0.25", "--json",
                     *extra]) == 0
        assert json.loads(capsys.readouterr().out)["sticky"] == 0.25
    assert seen == [{"name": "breakout", "sticky_actions": 0.25}] * 2


# --- paper cuts (issue 17) -------------------------------------------------------------------


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    from importlib.metadata import PackageNotFoundError, version

    import knowfn

    try:
        want = version("knowfn")
    except PackageNotFoundError:
        want = knowfn.__version__
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0 and capsys.readouterr().out.strip() == f"knowfn {want}"


def test_a_closed_pipe_ends_quietly(tmp_path: Path) -> None:
    """``knowfn list BIG.yaml | head -1``: the reader goes away; exit 141, no traceback."""
    import subprocess
    import sys

    rules = "".join(f"  - name: rule_{i}_{'x' * 80}\n    when: obs[0] > {i}\n    prefer: left\n"
                    for i in range(900))  # (~150 kB of output: more than a pipe holds)
    big = tmp_path / "big.yaml"
    big.write_text(f"knowfn: 1\nname: big\nactions: [left, right]\nrules:\n{rules}")
    proc = subprocess.Popen([sys.executable, "-m", "knowfn", "list", str(big)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            cwd=Path(__file__).resolve().parents[2])
    assert proc.stdout is not None and proc.stderr is not None
    first = proc.stdout.readline()
    proc.stdout.close()  # as head does after its line
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141, err
    assert b"big.yaml" in first and "Traceback" not in err and "Broken pipe" not in err


def test_python_rule_files_train_and_eval_reloads_their_copy(tmp_path: Path, monkeypatch,
                                                             capsys) -> None:
    """Issue 17: ``--rules my_rules.py`` is Python, the run folder keeps it under its own
    name, and ``eval`` says how to reload it instead of "--rules my_rules: no such file"."""
    import sys

    monkeypatch.chdir(tmp_path)
    (tmp_path / "kf_cli_rules.py").write_text(
        "import knowfn\n\n@knowfn.guide(actions=['left', 'right'])\ndef lean(obs):\n"
        "    return 'right' if obs[2] + 0.5 * obs[3] > 0 else 'left'\n")
    try:
        assert main(["train", "--env", "CartPole-v1", "--rules", "kf_cli_rules.py", "--steps",
                     "400", "--out", "r", "--no-progress", "--set", "learning_starts=100"]) == 0
        info = json.loads((tmp_path / "r" / "run.json").read_text())
        assert info["rules_copy"] == "kf_cli_rules.py" and info["rules_file"] == (
            "pyfile:kf_cli_rules.py")
        assert (tmp_path / "r" / "kf_cli_rules.py").read_text().startswith("import knowfn")
        assert not (tmp_path / "r" / "rules.yaml").exists()
        capsys.readouterr()
        assert main(["eval", "r", "--episodes", "1"]) == 1
        err = capsys.readouterr().err
        assert "--trust-run-rules" in err and "--rules kf_cli_rules.py" in err
        assert "no such file" not in err
        assert main(["eval", "r", "--episodes", "1", "--trust-run-rules"]) == 0
    finally:
        sys.modules.pop("kf_cli_rules", None)


def test_eval_writes_only_the_runs_own_evaluation_into_eval_json(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A what-if evaluation (--no-masks, another epsilon, another rule file's masks) used to
    replace eval.json silently, and compare then showed it as the run's own."""
    rules = tmp_path / "cartpole.yaml"
    rules.write_text(RULES)
    other = tmp_path / "other.yaml"
    other.write_text(RULES.replace("push_right", "push_right_too"))
    out = tmp_path / "run"
    assert main(["train", "--env", "CartPole-v1", "--rules", str(rules), "--steps", "300",
                 "--out", str(out), "--no-progress", "--set", "learning_starts=100"]) == 0
    assert main(["eval", str(out), "--episodes", "2"]) == 0
    own = (out / "eval.json").read_bytes()
    assert json.loads(own)["rules_sha256"] == json.loads((out / "run.json").read_text())[
        "rules_sha256"]
    capsys.readouterr()
    for extra, why in ((["--no-masks"], "without the constrain masks"),
                       (["--epsilon", "1"], "played at epsilon 1.0"),
                       (["--rules", str(other)], "masks of other rules")):
        assert main(["eval", str(out), "--episodes", "1", *extra]) == 0
        err = capsys.readouterr().err
        assert "eval.json not written" in err and why in err, err
        assert (out / "eval.json").read_bytes() == own
    assert main(["eval", str(out), "--episodes", "3", "--rules", str(rules)]) == 0
    assert json.loads((out / "eval.json").read_text())["episodes"] == 3  # its own rules


def test_a_python_rules_copy_keeps_the_encoding_its_source_declares(tmp_path: Path,
                                                                    monkeypatch, capsys) -> None:
    """A ``latin-1`` module's copy was written as UTF-8 under its latin-1 coding line: it
    imported as other text, and eval --trust-run-rules refused the genuine copy as edited."""
    import sys

    source = ('# -*- coding: latin-1 -*-\n"""R\xe8gles du p\xf4le."""\nimport knowfn\n\n'
              '@knowfn.guide(actions=["left", "right"], name="pousse_\xe0_droite")\n'
              'def push(obs):\n    return "right" if obs[2] > 0 else "left"\n').encode("latin-1")
    monkeypatch.chdir(tmp_path)
    (tmp_path / "kf_latin_cli.py").write_bytes(source)
    try:
        assert main(["train", "--env", "CartPole-v1", "--rules", "kf_latin_cli.py", "--steps",
                     "300", "--out", "r", "--no-progress", "--set", "learning_starts=100"]) == 0
        assert (tmp_path / "r" / "kf_latin_cli.py").read_bytes() == source
        capsys.readouterr()
        assert main(["eval", "r", "--episodes", "1", "--trust-run-rules"]) == 0, \
            capsys.readouterr().err
    finally:
        sys.modules.pop("kf_latin_cli", None)


def test_train_ablate_records_rule_effects_the_report_shows(tmp_path: Path, capsys) -> None:
    """Issue 16: ``knowfn train --ablate N`` measures each rule's effect before training and
    keeps it in the run folder, and ``knowfn report`` shows it (a column and findings)."""
    rules = Path(__file__).resolve().parents[1] / "knowfn" / "rules" / "mountaincar_start_left.yaml"
    out = tmp_path / "r"
    assert main(["train", "--env", "MountainCar-v0", "--rules", str(rules), "--steps", "400",
                 "--out", str(out), "--no-progress", "--set", "learning_starts=100",
                 "--ablate", "3"]) == 0
    data = json.loads((out / "ablation.json").read_text())
    assert data["kind"] == "knowfn-ablation" and data["episodes"] == 3
    effects = {r["name"]: r for r in data["rules"]}
    assert effects["start_left"]["hi"] < 0 < effects["push_right"]["lo"]
    capsys.readouterr()
    assert main(["report", str(out)]) == 0
    text = capsys.readouterr().out
    assert "effect" in text.splitlines()[0]
    assert "`start_left` lowers the tutor's return by" in text
    assert main(["train", "--env", "CartPole-v1", "--no-tutor", "--steps", "200", "--out",
                 str(tmp_path / "p"), "--no-progress", "--ablate", "2"]) == 1
    assert "give --rules" in capsys.readouterr().err


def test_env_arg_words_mean_what_was_typed_and_seed_goes_through_seed(tmp_path: Path) -> None:
    """--env-arg flag=False was the string "False" (truthy): CartPole's sutton_barto_reward
    was on. --env-arg seed=3 failed deep inside with "got multiple values for keyword"."""
    from knowfn.commands.train import parse_kv
    from knowfn.errors import KnowfnError

    assert parse_kv(["a=False", "b=TRUE", "c=no", "d=None", "e=null", "f=3", "g=standard",
                     "h=0.5", 'i="False"'], "--env-arg") == {
        "a": False, "b": True, "c": False, "d": None, "e": None, "f": 3, "g": "standard",
        "h": 0.5, "i": "False"}
    with pytest.raises(KnowfnError, match=r"--env-arg seed=3: the seed is set with --seed"):
        parse_kv(["seed=3"], "--env-arg")
    out = tmp_path / "r"
    assert main(["train", "--env", "CartPole-v1", "--no-tutor", "--steps", "200", "--out",
                 str(out), "--no-progress", "--set", "learning_starts=100", "--env-arg",
                 "sutton_barto_reward=False"]) == 0
    first = json.loads((out / "metrics.jsonl").read_text().splitlines()[0])
    assert first["return"] > 0  # the usual +1 per step, not Sutton and Barto's 0 / -1


def test_resume_and_force_together_are_refused_before_anything_is_discarded(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from agents import DQNConfig
    from agents.run import RunError, TrainSpec, train_with

    out = tmp_path / "r"
    args = ["train", "--env", "CartPole-v1", "--no-tutor", "--steps", "200", "--out", str(out),
            "--no-progress", "--set", "learning_starts=100"]
    assert main(args) == 0
    kept = (out / "run.json").read_bytes(), (out / "checkpoint.pt").read_bytes()
    capsys.readouterr()
    assert main([*args, "--resume", "--force"]) == 1
    assert "--resume (continue the run in RUN_DIR) and --force" in capsys.readouterr().err
    import gymnasium as gym

    spec = TrainSpec(gym.make("CartPole-v1"), DQNConfig(total_steps=200, learning_starts=100),
                     "CartPole-v1", resume=True, force=True)
    with pytest.raises(RunError, match="contradict each other"):
        train_with(out, spec)
    assert ((out / "run.json").read_bytes(), (out / "checkpoint.pt").read_bytes()) == kept
