"""A tutored run whose tutor never advises an action (a tutor of constrains only) under
settings that imitate it: said once, when learning starts, naming the settings to turn off;
runs with something to imitate, and plain runs, are not warned."""

from __future__ import annotations

import warnings
from pathlib import Path

import gymnasium as gym
import pytest

from agents import DQN, DQNConfig
from agents.errors import TransferWarning
from agents.overrides import RunLengthWarning
from tests.agents.fakes import FakeTutor, good_cartpole


def _learn(tutor: FakeTutor | None, **overrides: object) -> list[str]:
    fields: dict[str, object] = {"total_steps": 400, "learning_starts": 100, "batch_size": 32,
                                 "target_update_interval": 50, "pretrain_updates": 20}
    cfg = DQNConfig.classic(**{**fields, **overrides})
    agent = DQN(gym.make("CartPole-v1"), cfg, tutor=tutor)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        agent.learn(300)
    return [str(w.message) for w in caught if issubclass(w.category, TransferWarning)]


def test_a_tutor_that_never_advises_is_said_once_with_what_to_turn_off() -> None:
    constrains_only = FakeTutor(policy=lambda obs: None,
                                forbid=lambda obs: [0] if obs[0] < -2 else [])
    (message,) = _learn(constrains_only)
    assert "the tutor advised no action in any of the 100 warm-up states" in message
    assert "imitation=1 has nothing to imitate" in message
    assert "the 20 pre-training updates are TD only" in message
    assert "(--set imitation=0 --set pretrain_updates=0)" in message
    (message,) = _learn(constrains_only, pretrain_updates=0, margin_loss=1.0)
    assert "imitation=1 and margin_loss=1 has nothing" in message and "pre-training" not in \
        message
    assert "(--set imitation=0 --set margin_loss=0)" in message


@pytest.mark.parametrize("tutor, overrides", [
    (FakeTutor(policy=good_cartpole), {}),  # something to imitate
    (FakeTutor(policy=lambda obs: None), {"imitation": 0.0}),  # nothing asked of it
    (None, {}),  # a plain run under the same preset
])
def test_no_warning_where_there_is_advice_or_no_imitation(
        tutor: FakeTutor | None, overrides: dict[str, object]) -> None:
    assert _learn(tutor, **overrides) == []


def test_a_decay_that_ends_within_the_warm_up_is_warned_about() -> None:
    from agents.overrides import run_length_problems

    with pytest.warns(RunLengthWarning):  # (said when made, as every run-length problem)
        short = DQNConfig.classic(total_steps=1500)  # (decays over 750 steps, warm-up 1,000)
    said = run_length_problems(short, tutored=True)
    assert any(m.startswith("epsilon_decay_steps=750 (0.5 of the run) is not longer than the "
                            "warm-up (learning_starts=1,000): epsilon is at 0.05 before the "
                            "first gradient update") and "more --steps (at least 2,002)" in m
               for m in said)
    assert any(m.startswith("tau_decay_steps=750 (0.5 of the run)") for m in said)
    assert not any(m.startswith("tau_") for m in run_length_problems(short))  # (plain)
    resolved = short.resolved()
    assert any("--set tau_decay_steps=N above 1,000, or --set learning_starts=N below 750" in m
               for m in run_length_problems(resolved, tutored=True))
    assert run_length_problems(DQNConfig.classic(total_steps=2002), tutored=True) == []
    with pytest.warns(RunLengthWarning):
        gated = DQNConfig.classic(total_steps=1500, tau_schedule="performance")
    assert not any(m.startswith("tau_") for m in run_length_problems(gated, tutored=True))
    # a tutored agent says tau's itself (the config could not know it would be tutored)
    with pytest.warns(RunLengthWarning, match=r"tau_decay_steps=750 is not longer than the "
                                              r"warm-up"):
        DQN(gym.make("CartPole-v1"), short, tutor=FakeTutor(policy=good_cartpole))


def test_the_cli_warns_of_tau_only_for_a_tutored_run(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from knowfn.cli import main

    args = ["train", "--env", "CartPole-v1", "--steps", "1500", "--no-progress",
            "--set", "target_update_interval=100"]
    assert main([*args, "--no-tutor", "--out", str(tmp_path / "plain")]) == 0
    err = capsys.readouterr().err
    assert "epsilon_decay_steps=750 (0.5 of the run) is not longer than the warm-up" in err
    assert "more --steps (at least 2,002)" in err and "tau_decay_steps" not in err
    assert main([*args, "--rules", "cartpole", "--out", str(tmp_path / "tutored")]) == 0
    assert "tau_decay_steps=750 (0.5 of the run) is not longer than the warm-up" in \
        capsys.readouterr().err
