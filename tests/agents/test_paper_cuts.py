"""Issue 17's paper cuts on the agent's side, one regression test each."""

from __future__ import annotations

import gymnasium as gym
import pytest

from agents import DQN, DQNConfig
from agents.errors import EnvError
from agents.metrics import postfix


def test_a_vector_env_is_named_as_such() -> None:
    envs = gym.make_vec("CartPole-v1", num_envs=2)
    try:
        with pytest.raises(EnvError, match=r"one env, not a vector of 2.*gym\.make"):
            DQN(envs, DQNConfig(total_steps=100))
    finally:
        envs.close()


def test_the_progress_bar_leaves_the_speed_to_tqdm() -> None:
    line = postfix([1.0, 3.0], 0.5, 0.1)
    assert line == "return=2.0 tau=0.50 eps=0.10" and "sps" not in line
