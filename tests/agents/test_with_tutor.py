"""The agent with the real knowfn.Tutor: accuracy tracking and constrains end to end."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import knowfn
from agents import DQN, DQNConfig
from tests.agents.envs import Recorder

ACTIONS = ["left", "right"]


@knowfn.guide(actions=ACTIONS)
def right_guide(obs: np.ndarray) -> str:
    """Push the way the pole is falling."""
    return "right" if obs[2] + 0.5 * obs[3] > 0 else "left"


@knowfn.guide(actions=ACTIONS)
def wrong_guide(obs: np.ndarray) -> str:
    """The opposite: always wrong."""
    return "left" if obs[2] + 0.5 * obs[3] > 0 else "right"


@knowfn.constrain(actions=ACTIONS)
def no_faster_right(obs: np.ndarray) -> list[str] | None:
    return ["right"] if obs[1] > 0.3 else None


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1])
def test_a_wrong_guide_ends_with_a_lower_weight_than_the_right_one(seed: int) -> None:
    tutor = knowfn.Tutor([right_guide, wrong_guide], seed=seed)
    cfg = DQNConfig(total_steps=3000, learning_starts=500, batch_size=32, train_freq=2,
                    target_update_interval=200, mlp_hidden=(64, 64), tau_decay_steps=2500,
                    epsilon_decay_steps=2500, seed=seed)
    DQN(gym.make("CartPole-v1"), cfg, tutor=tutor).learn()
    w = tutor.weights()
    assert w["wrong_guide"] < w["right_guide"], w
    rows = {r["name"]: r for r in tutor.report().to_records()}
    assert rows["wrong_guide"]["advantage"] < rows["right_guide"]["advantage"]


def test_real_constrain_is_never_violated_and_counts_blocks() -> None:
    tutor = knowfn.Tutor([right_guide, no_faster_right], seed=0)
    env = Recorder(gym.make("CartPole-v1"))
    cfg = DQNConfig(total_steps=2500, learning_starts=300, batch_size=32, train_freq=4,
                    mlp_hidden=(32, 32), epsilon_start=1.0, epsilon_end=0.5,
                    epsilon_decay_steps=2500, tau_start=0.3, tau_end=0.3, tau_schedule="constant")
    DQN(env, cfg, tutor=tutor).learn()
    constrained = [a for obs, a in env.log if obs[1] > 0.3]
    assert len(constrained) > 100, len(constrained)
    assert set(constrained) == {0}
    assert {a for obs, a in env.log if obs[1] <= 0.3} == {0, 1}
    row = {r["name"]: r for r in tutor.report().to_records()}["no_faster_right"]
    assert row["coverage"] > 0


def test_evaluation_does_not_change_the_tutors_report() -> None:
    @knowfn.guide(actions=["left", "right"])
    def lean(obs):
        return "right" if obs[2] + 0.5 * obs[3] > 0 else "left"

    @knowfn.constrain(actions=["left", "right"])
    def edge(obs):
        return ["right"] if obs[0] > 1.0 else None

    tutor = knowfn.Tutor([lean, edge])
    agent = DQN(gym.make("CartPole-v1"), DQNConfig(total_steps=300, learning_starts=100),
                tutor=tutor)
    agent.learn()
    before = tutor.report().to_records()
    returns = agent.evaluate(2, env=gym.make("CartPole-v1"))
    assert len(returns) == 2
    assert tutor.report().to_records() == before
