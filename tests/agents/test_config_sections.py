"""RL Zoo's hyperparams layout for ``knowfn train --config`` (a section per env id, ``atari``
for every Atari env) and ``knowfn config show``'s commented output (issue 17)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import pytest

from agents import DQNConfig
from knowfn.cli import build_parser, main
from knowfn.commands import _config_file as config_file
from knowfn.commands import config as config_cmd
from knowfn.commands.train import build_config
from knowfn.rules.problems import RuleError

ZOO = Path(__file__).with_name("rl_zoo_dqn.yml")


def _args(tmp_path: Path, env: str, *extra: str) -> argparse.Namespace:
    return build_parser().parse_args(["train", "--env", env, "--no-tutor", "--out",
                                      str(tmp_path / "r"), *extra])


def _at(text: str, section: str, key: str) -> str:
    """``LINE:COL`` of ``key`` inside ``section`` of a YAML text (two-space indents)."""
    lines = text.splitlines()
    start = lines.index(f"{section}:")
    for n, line in enumerate(lines[start + 1:], start + 2):
        if line.startswith(f"  {key}:"):
            return f"{n}:3"
        if line and not line.startswith((" ", "#")):
            break
    raise AssertionError(f"{key} not in {section}")


def test_the_cartpole_section_of_an_rl_zoo_file(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    c = build_config(_args(tmp_path, "CartPole-v1", "--config", str(ZOO)), None)
    assert (c.total_steps, c.lr, c.batch_size, c.buffer_size, c.learning_starts, c.gamma) == (
        50_000, 2.3e-3, 64, 100_000, 1_000, 0.99)
    assert (c.target_update_interval, c.epsilon_end, c.mlp_hidden) == (10, 0.04, (256, 256))
    assert c.train_freq == 2  # train_freq 256 with gradient_steps 128: one update per 2 steps
    assert c.epsilon_decay_steps == 8_000  # exploration_fraction 0.16 of n_timesteps 5e4
    assert c.imitation == DQNConfig.classic().imitation  # the preset under the file
    err = capsys.readouterr().err.splitlines()
    text = ZOO.read_text()
    assert err[0] == f"knowfn train: --config {ZOO}: section 'CartPole-v1' for --env CartPole-v1"
    assert err[1:] == [
        f"knowfn train: warning: {ZOO}:{_at(text, 'CartPole-v1', 'policy')}: policy: "
        f"'MlpPolicy' ignored: knowfn picks the network from the observation space (an MLP "
        f"for vectors, the Nature CNN for images)",
        f"knowfn train: warning: {ZOO}:{_at(text, 'CartPole-v1', 'gradient_steps')}: "
        f"gradient_steps: train_freq: 256, gradient_steps: 128 read as train_freq: 2: knowfn "
        f"makes one gradient update every train_freq env steps, so the updates per env step "
        f"are the same",
        f"knowfn train: warning: {ZOO}:{_at(text, 'CartPole-v1', 'policy_kwargs')}: "
        f"policy_kwargs: read as mlp_hidden: [256, 256]"]


def test_steps_and_set_still_win_over_the_section(tmp_path: Path) -> None:
    c = build_config(_args(tmp_path, "CartPole-v1", "--config", str(ZOO), "--steps", "4000",
                           "--set", "learning_rate=1e-3"), None)
    assert (c.total_steps, c.lr, c.epsilon_decay_steps) == (4_000, 1e-3, 640)


def test_other_sections_and_their_rl_zoo_keys() -> None:
    mc = config_file.read(ZOO, env="MountainCar-v0")
    assert (mc.section, mc.values["train_freq"], mc.values["total_steps"]) == (
        "MountainCar-v0", 2, 120_000)
    ll = config_file.read(ZOO, env="LunarLander-v2")  # gradient_steps -1: one per step
    assert ll.values["train_freq"] == 1 and ll.values["learning_starts"] == 0
    assert any("gradient_steps: -1 (one update per env step collected) read as train_freq: 1"
               in n for n in ll.notes)
    atari = config_file.read(ZOO, env="breakout")
    assert atari.section == "atari"
    assert (atari.values["total_steps"], atari.values["learning_starts"],
            atari.values["epsilon_end"], atari.values["train_freq"]) == (
        10_000_000, 100_000, 0.01, 4)
    said = "\n".join(atari.notes)
    assert "env_wrapper: AtariWrapper ignored: knowfn's breakout does the Atari preprocessing" \
           in said
    assert "frame_stack: ignored: breakout already stacks 4 frames" in said
    assert "optimize_memory_usage: ignored" in said and "'CnnPolicy' ignored" in said


def test_sections_are_looked_up_as_rl_zoo_does(tmp_path: Path) -> None:
    assert config_file.section_names("breakout") == [
        "breakout", "BreakoutNoFrameskip-v4", "ALE/Breakout-v5", "atari"]
    assert config_file.section_names("ALE/Pong-v5") == ["ALE/Pong-v5", "PongNoFrameskip-v4",
                                                       "atari"]
    assert config_file.section_names("autoscale:eval-flash") == ["autoscale:eval-flash",
                                                                "autoscale"]
    assert config_file.section_names("CartPole-v1") == ["CartPole-v1"]
    file = tmp_path / "hp.yml"
    file.write_text("atari:\n  batch_size: 8\nBreakoutNoFrameskip-v4:\n  batch_size: 16\n"
                    "Breakout:\n  batch_size: 24\nautoscale:\n  gamma: 0.9\n")
    assert config_file.read(file, env="breakout").values == {"batch_size": 24}
    assert config_file.read(file, env="ALE/Pong-v5").values == {"batch_size": 8}
    assert config_file.read(file, env="autoscale:eval-flash").values == {"gamma": 0.9}
    file.write_text("atari:\n  batch_size: 8\nBreakoutNoFrameskip-v4:\n  batch_size: 16\n")
    assert config_file.read(file, env="breakout").section == "BreakoutNoFrameskip-v4"


def test_no_section_for_the_env_names_the_sections_there_are(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(RuleError) as err:
        config_file.read(ZOO, env="Acrobot-v1")
    text = ZOO.read_text()
    first = text.splitlines().index("atari:") + 1
    cartpole = text.splitlines().index("CartPole-v1:") + 1
    assert str(err.value).startswith(
        f"{ZOO}:{first}:1: no section for --env Acrobot-v1 (looked for 'Acrobot-v1'); the file "
        f"has: atari (line {first}), CartPole-v1 (line {cartpole}), ")
    assert "Add the section Acrobot-v1: to the file" in str(err.value)
    with pytest.raises(RuleError, match=r"this file has a section per env .*--env ENV picks"):
        config_file.read(ZOO)
    # through the CLI: one error line, no run folder
    assert main(["train", "--env", "Acrobot-v1", "--no-tutor", "--config", str(ZOO),
                 "--out", str(tmp_path / "r")]) == 1
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"knowfn train: error: {ZOO}:{first}:1: ")
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize(("body", "env", "key", "words"), [
    ("  policy: MultiInputPolicy\n", "CartPole-v1", "policy", "knowfn has no such policy"),
    ("  policy_kwargs: \"dict(net_arch=[64], activation_fn=nn.ReLU)\"\n", "CartPole-v1",
     "policy_kwargs", "knowfn reads only net_arch (as mlp_hidden); activation_fn has no"),
    ("  policy_kwargs: \"dict(net_arch=dict(pi=[64], vf=[64]))\"\n", "CartPole-v1",
     "policy_kwargs", "one list of hidden sizes"),
    ("  train_freq: 4\n  gradient_steps: 3\n", "CartPole-v1", "gradient_steps",
     "write train_freq: 1 (about the same updates per env step) and drop gradient_steps"),
    ("  gradient_steps: 2\n", "CartPole-v1", "gradient_steps", "needs a train_freq"),
    ("  env_wrapper: sb3_contrib.common.wrappers.TimeFeatureWrapper\n", "CartPole-v1",
     "env_wrapper", "knowfn applies no env wrapper named in a config file"),
    ("  env_wrapper:\n    - stable_baselines3.common.atari_wrappers.AtariWrapper\n",
     "ALE/Pong-v5", "env_wrapper", "use --env breakout for Atari preprocessing"),
    ("  frame_stack: 2\n", "breakout", "frame_stack", "pass --env-arg stack=2"),
    ("  frame_stack: 4\n", "CartPole-v1", "frame_stack", "stacks frames only in its breakout"),
    ("  normalize: true\n", "CartPole-v1", "normalize", "does not normalise observations"),
    ("  env_kwargs:\n    sutton_barto_reward: true\n", "CartPole-v1", "env_kwargs",
     "--env-arg sutton_barto_reward=True"),
    ("  learning_rate: lin_7.3e-4\n", "CartPole-v1", "learning_rate",
     "knowfn's lr is constant: write learning_rate: 7.3e-4"),
    ("  tau: 0.005\n", "CartPole-v1", "tau", "soft target update"),
    ("  learning_rat: 0.001\n", "CartPole-v1", "learning_rat", "did you mean 'learning_rate'"),
])
def test_rl_zoo_keys_knowfn_cannot_honour_say_what_to_use(
        body: str, env: str, key: str, words: str, tmp_path: Path) -> None:
    section = "atari" if env in ("breakout", "ALE/Pong-v5") else env
    file = tmp_path / "hp.yml"
    text = f"# hyperparameters\n{section}:\n  batch_size: 32\n{body}"
    file.write_text(text)
    with pytest.raises(RuleError) as err:
        config_file.read(file, env=env)
    assert str(err.value).startswith(f"{file}:{_at(text, section, key)}: "), str(err.value)
    assert words in str(err.value), str(err.value)


def test_keys_read_as_rl_zoo_means_them(tmp_path: Path) -> None:
    file = tmp_path / "hp.yml"
    file.write_text("atari:\n  frame_stack: 2\n  n_envs: 8\n  tau: 1.0\n  normalize: false\n"
                    "  policy_kwargs:\n    net_arch: [32]\n  batch_size: !!float 16\n")
    read = config_file.read(file, env="breakout", env_kwargs={"stack": 2})
    assert read.values == {"mlp_hidden": (32,), "batch_size": 16}
    said = "\n".join(read.notes)
    assert "frame_stack: ignored: breakout already stacks 2 frames" in said
    assert "n_envs: 8 ignored: knowfn trains on one env" in said
    assert "policy_kwargs: read as mlp_hidden: [32]" in said


def test_a_key_outside_the_sections_is_an_error(tmp_path: Path) -> None:
    file = tmp_path / "hp.yml"
    file.write_text("CartPole-v1:\n  batch_size: 32\nlr: 0.001\n")
    with pytest.raises(RuleError) as err:
        config_file.read(file, env="CartPole-v1")
    assert str(err.value).startswith(f"{file}:3:1: 'lr' is not an env section")
    file.write_text("CartPole-v1:\n  batch_size: 32\n  gamma: 1.5\n")
    with pytest.raises(RuleError, match=r":3:10: gamma must be in 0\.\.1, got 1\.5"):
        config_file.read(file, env="CartPole-v1")


def test_flat_files_stay_knowfns_own(tmp_path: Path) -> None:
    """A flat file (no env sections) is read strictly, as --set is: RL Zoo's extra keys are
    errors there, and its values are not rewritten."""
    file = tmp_path / "flat.yml"
    file.write_text("policy: MlpPolicy\n")
    with pytest.raises(RuleError, match="knowfn picks the network"):
        config_file.read(file, env="CartPole-v1")
    file.write_text("n_timesteps: 3000\ntrain_freq: 4\n")
    assert config_file.read(file, env="CartPole-v1") == config_file.ConfigFile(
        {"total_steps": 3000, "train_freq": 4})


def test_training_with_an_rl_zoo_file(tmp_path: Path) -> None:
    out = tmp_path / "zoo"
    assert main(["train", "--env", "CartPole-v1", "--no-tutor", "--config", str(ZOO),
                 "--steps", "300", "--set", "learning_starts=100", "--set", "buffer_size=1000",
                 "--out", str(out), "--no-progress"]) == 0
    cfg = json.loads((out / "config.json").read_text())
    assert (cfg["lr"], cfg["train_freq"], cfg["mlp_hidden"], cfg["target_update_interval"]) == (
        2.3e-3, 2, [256, 256], 10)
    assert json.loads((out / "run.json").read_text())["steps_done"] == 300


# --- knowfn config show: a commented file ---------------------------------------------------
def test_every_field_has_its_docstring_read_from_the_source() -> None:
    docs = config_cmd.field_docs()
    assert set(docs) == set(DQNConfig.field_names())
    assert docs["gamma"] == "Discount factor."
    assert docs["lr"] == "Adam learning rate."
    sections = config_cmd.field_sections()
    assert sections["total_steps"] == "run length and seed"
    assert sections["learning_starts"] == "replay and updates"


@pytest.mark.parametrize("preset", ["classic", "cpu"])
def test_config_show_is_commented_and_round_trips_through_config(
        preset: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["config", "show", "--preset", preset, "--steps", "30000"]) == 0
    text = capsys.readouterr().out
    lines = text.splitlines()
    docs = config_cmd.field_docs()
    for name in DQNConfig.field_names():
        i = next(n for n, line in enumerate(lines) if line.startswith(f"{name}:"))
        comment = []
        for line in reversed(lines[:i]):
            if not line.startswith("# ") or line.startswith("# ==="):
                break
            comment.insert(0, line[2:])
        want = " ".join(docs[name].split()).replace("``", "`")
        assert " ".join(comment) == want, name  # the whole docstring, right above the field
        assert all(len(line) <= 96 for line in lines[i - len(comment):i])
    assert "# === replay and updates ===" in lines
    file = tmp_path / "edited.yaml"
    file.write_text(text.replace("\nbatch_size: ", "\nbatch_size: 48  # was "))
    c = build_config(_args(tmp_path, "CartPole-v1", "--config", str(file)), None)
    assert c == DQNConfig.preset_named(preset, total_steps=30_000).replace(
        batch_size=48).resolved()
