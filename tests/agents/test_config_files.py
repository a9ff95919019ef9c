"""Schedules as fractions of the run, run-length warnings, SB3's names, ``--set`` messages,
``knowfn config show`` and ``knowfn train --config FILE`` (issue 17)."""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import pytest

from agents import DQNConfig
from agents.errors import ConfigError
from agents.overrides import RunLengthWarning, run_length_problems
from knowfn.cli import main
from knowfn.commands import _config_file as config_file
from knowfn.commands.train import build_config
from knowfn.rules.problems import RuleError


# --- schedules as fractions of the run ------------------------------------------------------
@pytest.mark.parametrize("steps", [1_200, 5_000, 20_000, 123_457])
def test_default_decays_are_half_of_any_run(steps: int) -> None:
    c = DQNConfig(total_steps=steps)
    assert c.epsilon_decay_steps is None and c.tau_decay_steps is None
    r = c.resolved()
    assert (r.epsilon_decay_steps, r.tau_decay_steps) == (steps // 2, steps // 2)
    assert r.resolved() is r
    assert DQNConfig.classic(total_steps=steps).resolved().tau_decay_steps == steps // 2


def test_explicit_step_counts_win_and_fractions_clear_them() -> None:
    c = DQNConfig(total_steps=8_000, epsilon_decay_steps=1_000, tau_decay_fraction=0.25)
    assert (c.decay_steps("epsilon"), c.decay_steps("tau")) == (1_000, 2_000)
    cpu = DQNConfig.cpu(30_000)
    assert cpu.epsilon_decay_steps == 30_000
    # a fraction set without its step count makes the schedule a fraction of the run
    changed = cpu.replace(epsilon_decay_fraction=0.1)
    assert changed.epsilon_decay_steps is None and changed.decay_steps("epsilon") == 3_000
    both = cpu.replace(epsilon_decay_fraction=0.1, epsilon_decay_steps=7)
    assert both.decay_steps("epsilon") == 7
    with pytest.raises(ConfigError, match="tau_decay_fraction is a share of total_steps"):
        DQNConfig(tau_decay_fraction=1.5)


def test_the_agent_runs_the_resolved_schedules() -> None:
    import gymnasium as gym

    from agents import DQN

    agent = DQN(gym.make("CartPole-v1"), DQNConfig(total_steps=3_000, mlp_hidden=(8,)))
    assert agent.config.epsilon_decay_steps == 1_500
    assert agent.epsilon_schedule.describe()["decay_steps"] == 1_500


def test_presets_keep_their_absolute_schedules() -> None:
    """The paper's Table 1 and the cpu preset at the experiment's step counts, as before."""
    p = DQNConfig.paper()
    assert (p.epsilon_decay_steps, p.tau_decay_steps, p.learning_starts) == (
        1_750_000, 1_500_000, 50_000)
    for t, want in {30_000: (30_000, 15_000, 1_500, 600), 100_000: (100_000, 50_000, 5_000,
                                                                     2_000)}.items():
        c = DQNConfig.cpu(t)
        assert (c.epsilon_decay_steps, c.tau_decay_steps, c.learning_starts,
                c.target_update_interval) == want
    a = DQNConfig.atari()
    assert (a.epsilon_decay_steps, a.tau_decay_steps) == (1_000_000, 1_000_000)
    d = DQNConfig().resolved()  # the default run length keeps its old 10,000-step decays
    assert (d.total_steps, d.epsilon_decay_steps, d.tau_decay_steps) == (20_000, 10_000, 10_000)


def test_a_warm_up_or_decay_longer_than_the_run_is_warned_about() -> None:
    with pytest.warns(RunLengthWarning) as caught:
        DQNConfig.paper(total_steps=20_000)
    assert {w.filename for w in caught} == {__file__}  # the user's line, not the preset's
    text = " ".join(str(w.message) for w in caught)
    assert "learning_starts=50,000" in text and "total_steps=20,000" in text
    assert "epsilon_decay_steps=1,750,000" in text and "tau_decay_steps=1,500,000" in text
    assert "--preset cpu" in text and "epsilon_decay_steps=none" in text
    with warnings.catch_warnings():
        warnings.simplefilter("error", RunLengthWarning)
        DQNConfig(total_steps=5_000)  # fractions always fit
        DQNConfig.cpu(30_000)
    assert run_length_problems(DQNConfig(total_steps=5_000, tau_schedule="constant",
                                         tau_decay_steps=9_000)) == []


def _train_args(tmp_path: Path, *extra: str) -> argparse.Namespace:
    from knowfn.cli import build_parser

    return build_parser().parse_args(["train", "--env", "CartPole-v1", "--no-tutor", "--out",
                                      str(tmp_path / "r"), *extra])


def test_the_cli_prints_run_length_warnings_once(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error", RunLengthWarning)  # said once, as a line, not a warning
        c = build_config(_train_args(tmp_path, "--preset", "paper", "--steps", "20000"), None)
    err = capsys.readouterr().err
    assert c.total_steps == 20_000 and c.learning_starts == 50_000
    assert err.count("knowfn train: warning: learning_starts=50,000") == 1
    assert err.count("warning:") == 3


# --- --set: SB3's names, messages -----------------------------------------------------------
def test_set_reads_sb3_names_and_says_what_a_field_expects() -> None:
    got = DQNConfig.parse_overrides(["learning_rate=1e-3", "exploration_final_eps=0.02",
                             "exploration_fraction=0.2", "gradient_steps=1"])
    assert got == {"lr": 1e-3, "epsilon_end": 0.02, "epsilon_decay_fraction": 0.2}
    c = DQNConfig.cpu(10_000).with_overrides(["exploration_fraction=0.2"])
    assert c.decay_steps("epsilon") == 2_000
    with pytest.raises(ConfigError) as bad:
        DQNConfig.parse_overrides(["lr=abc"])
    assert str(bad.value) == "lr expects a float (e.g. 1e-4), got 'abc'"
    with pytest.raises(ConfigError, match="total_steps expects an integer"):
        DQNConfig.parse_overrides(["total_steps=1.5"])
    with pytest.raises(ConfigError, match=r"'learning_rat' — did you mean 'learning_rate' "
                                          r"\(SB3's name for 'lr'\)"):
        DQNConfig.parse_overrides(["learning_rat=1e-3"])
    with pytest.raises(ConfigError, match="soft target update"):
        DQNConfig.parse_overrides(["tau=0.005"])
    with pytest.raises(ConfigError, match="one gradient update every train_freq"):
        DQNConfig.parse_overrides(["gradient_steps=4"])


# --- config files ---------------------------------------------------------------------------
@pytest.mark.parametrize("preset", ["classic", "paper", "cpu", "atari", "autoscale"])
def test_config_show_loads_back_unchanged(preset: str, tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["config", "show", "--preset", preset]) == 0
    file = tmp_path / f"{preset}.yaml"
    file.write_text(capsys.readouterr().out)
    values = config_file.read_file(file)
    assert DQNConfig.from_dict(values) == DQNConfig.preset_named(preset)


def test_train_config_precedence(tmp_path: Path) -> None:
    file = tmp_path / "hp.yaml"
    file.write_text("learning_rate: 0.0005\nbatch_size: 32\nexploration_fraction: 0.1\n"
                    "gamma: 0.95\n")
    c = build_config(_train_args(tmp_path, "--config", str(file), "--set", "gamma=0.9",
                                 "--steps", "4000"), None)
    assert (c.lr, c.batch_size, c.gamma, c.total_steps) == (5e-4, 32, 0.9, 4_000)
    assert (c.epsilon_decay_steps, c.tau_decay_steps) == (400, 2_000)  # resolved for the run
    assert c.imitation == DQNConfig.classic().imitation  # the preset under the file


def test_steps_or_seed_against_a_different_set_is_an_error(tmp_path: Path) -> None:
    from knowfn.errors import KnowfnError

    for flags, words in ((("--steps", "4000", "--set", "total_steps=9000"),
                          "--steps 4000 and --set total_steps=9000"),
                         (("--seed", "3", "--set", "seed=4"), "--seed 3 and --set seed=4")):
        with pytest.raises(KnowfnError, match="give one of them") as err:
            build_config(_train_args(tmp_path, *flags), None)
        assert words in str(err.value)
    # the same value twice is no conflict
    c = build_config(_train_args(tmp_path, "--steps", "4000", "--set", "total_steps=4000",
                                 "--seed", "3", "--set", "seed=3"), None)
    assert (c.total_steps, c.seed) == (4_000, 3)


def test_a_runs_config_json_is_accepted(tmp_path: Path) -> None:
    cfg = DQNConfig.cpu(30_000, seed=4)
    file = tmp_path / "config.json"
    file.write_text(cfg.to_json())
    c = build_config(_train_args(tmp_path, "--config", str(file)), None)
    assert c == cfg


@pytest.mark.parametrize(("text", "where", "words"), [
    ("lr: 1e-3\nlearning_rat: 3\n", ":2:1:", "did you mean 'learning_rate'"),
    ("batch_size: 32\nlr: fast\n", ":2:5:", "lr expects a float (e.g. 1e-4), got 'fast'"),
    ("gamma: 1.5\n", ":1:8:", "gamma must be in 0..1, got 1.5"),
    ("policy: MlpPolicy\n", ":1:1:", "knowfn picks the network"),
    ("lr: 1e-3\nlearning_rate: 1e-4\n", ":2:1:", "same field"),
    ("- lr\n", ":1:1:", "a config file must be a mapping of DQNConfig fields"),
    ("\n", ":1:1:", "empty config file"),
    ("mlp_hidden: [64, x]\n", ":1:13:", "mlp_hidden expects integers"),
])
def test_config_file_errors_name_the_line(text: str, where: str, words: str,
                                          tmp_path: Path) -> None:
    file = tmp_path / "bad.yaml"
    file.write_text(text)
    with pytest.raises(RuleError) as err:
        config_file.read_file(file)
    assert f"{file}{where}" in str(err.value) and words in str(err.value), str(err.value)


def test_train_with_a_bad_config_file_is_one_error_line(tmp_path: Path,
                                                        capsys: pytest.CaptureFixture[str]
                                                        ) -> None:
    file = tmp_path / "hp.yaml"
    file.write_text("lr: abc\n")
    assert main(["train", "--env", "CartPole-v1", "--no-tutor", "--config", str(file),
                 "--out", str(tmp_path / "r")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"knowfn train: error: {file}:1:5: lr expects a float (e.g. 1e-4), got "
                   f"'abc' (str)"]
    assert not (tmp_path / "r" / "config.json").exists()
    json.dumps(err)


def test_the_autoscale_preset_is_issue_18s_experiment_and_autoscale_envs_default_to_it(
        tmp_path: Path) -> None:
    from knowfn.cli import build_parser

    root = Path(__file__).resolve().parents[2]
    recorded = json.loads((root / "docs" / "autoscale" / "results.json").read_text())["config"]
    preset = DQNConfig.autoscale(total_steps=recorded["total_steps"]).to_dict()
    for key in ("mlp_hidden", "dueling", "gamma", "lr", "batch_size", "train_freq",
                "learning_starts", "target_update_interval", "epsilon_decay_fraction",
                "tau_decay_fraction", "eval_epsilon", "imitation", "n_step",
                "pretrain_updates"):
        assert preset[key] == recorded[key], key  # the published numbers came from it
    assert preset["preset"] == "autoscale" and DQNConfig.preset_named("autoscale").preset \
        == "autoscale"
    for env, want in (("autoscale", "autoscale"), ("autoscale:train-flash", "autoscale"),
                      ("CartPole-v1", "classic"), ("breakout", "paper")):
        args = build_parser().parse_args(["train", "--env", env, "--no-tutor", "--out",
                                          str(tmp_path / "r")])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RunLengthWarning)
            assert build_config(args, None).preset == want, env


def test_a_config_file_that_is_not_utf8_is_one_line(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bin.yaml"
    bad.write_bytes(b"\xff\xfe")
    assert main(["train", "--env", "CartPole-v1", "--no-tutor", "--config", str(bad), "--out",
                 str(tmp_path / "r")]) == 1
    err = capsys.readouterr().err
    assert f"{bad}:1:1: file is not UTF-8 text" in err and "Traceback" not in err


def test_the_constructor_and_presets_name_an_unknown_field_like_replace() -> None:
    """DQNConfig(learning_rate=...) was Python's bare "unexpected keyword argument"."""
    with pytest.raises(ConfigError, match=r"'learning_rate' — that is SB3's name; knowfn's "
                                          r"field is 'lr'"):
        DQNConfig(learning_rate=1e-3)
    with pytest.raises(ConfigError, match=r"unknown config field 'lrr' — did you mean 'lr'\?"):
        DQNConfig.classic(lrr=1e-3)
    assert DQNConfig(lr=1e-3).lr == 1e-3 and DQNConfig.cpu(10_000).lr > 0


def test_learn_and_evaluate_refuse_counts_that_are_not_counts() -> None:
    import gymnasium as gym

    from agents import DQN

    agent = DQN(gym.make("CartPole-v1"), DQNConfig(total_steps=200, learning_starts=100))
    for steps in (-100, 2.5, "200", True):
        with pytest.raises(ConfigError, match=r"learn\(steps\) takes a whole number"):
            agent.learn(steps)  # type: ignore[arg-type]
    for kw, says in (({"episodes": -3}, "evaluate\\(episodes\\) takes a whole number >= 1"),
                     ({"episodes": 1, "epsilon": 3.0}, "probability of a random action")):
        with pytest.raises(ConfigError, match=says):
            agent.evaluate(**kw)
    assert agent.learn(0).steps == 0


def test_an_sb3_name_and_knowfns_in_one_file_are_refused_in_either_order(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for text, line in (("learning_rate: 1e-3\nlr: 1e-4\n", 2),
                       ("lr: 1e-4\nlearning_rate: 1e-3\n", 2),
                       ("CartPole-v1:\n  policy_kwargs: \"dict(net_arch=[256, 256])\"\n"
                        "  mlp_hidden: [64, 64]\n", 3)):
        cfg = tmp_path / "c.yaml"
        cfg.write_text(text)
        assert main(["train", "--env", "CartPole-v1", "--no-tutor", "--config", str(cfg),
                     "--steps", "100", "--out", str(tmp_path / "r")]) == 1
        err = capsys.readouterr().err
        assert f"c.yaml:{line}:" in err and "are the same field" in err, err
    assert not (tmp_path / "r").exists()


def test_preset_names_are_checked_and_set_preset_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"preset must be one of .*got 'papr' \(did you mean "
                                          r"'paper'\?\)"):
        DQNConfig.from_dict({"preset": "papr"})
    with pytest.raises(ConfigError, match=r"--set preset=paper: a preset is chosen with "
                                          r"--preset NAME"):
        DQNConfig().with_overrides(["preset=paper"])
    for bad in ("256,256", 256, None, [256.7, 64], [True, 2], ["64", "64"]):
        with pytest.raises(ConfigError, match="mlp_hidden must be a tuple of integers"):
            DQNConfig.from_dict({"mlp_hidden": bad})
    assert DQNConfig.from_dict({"mlp_hidden": [64, 64]}).mlp_hidden == (64, 64)
    with pytest.raises(ConfigError, match=r"^learning_rate and lr are the same field "
                                          r"\(learning_rate is SB3's name for lr\)"):
        DQNConfig.from_dict({"learning_rate": 1e-3, "lr": 1e-3})


def test_overrides_as_one_string_and_a_huge_total_steps_are_refused() -> None:
    with pytest.raises(ConfigError, match=r"overrides are a list of 'name=value' strings, got "
                                          r"the string 'lr=1e-3'"):
        DQNConfig().with_overrides("lr=1e-3")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"total_steps must be at most 10\*\*12"):
        DQNConfig().with_overrides(["total_steps=1e30"])
