"""``DQN.load(run_dir_or_checkpoint, env=None, tutor=None)`` and ``agent.predict(obs, info,
deterministic)``, SB3's shape, on a tiny CartPole run (issue 17)."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from agents import DQN, DQNConfig
from agents.errors import CheckpointError, EnvError
from tests.agents.fakes import FakeTutor, train_cartpole_run


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return train_cartpole_run(tmp_path_factory.mktemp("model"), 400)


def _obs(seed: int = 0) -> np.ndarray:
    obs, _ = gym.make("CartPole-v1").reset(seed=seed)
    return np.asarray(obs)


def test_load_a_run_folder_builds_its_env_and_predicts_greedily(run_dir: Path) -> None:
    agent = DQN.load(run_dir)
    assert agent.env.spec.id == "CartPole-v1"
    assert agent.tutor is None  # a run folder's rules are never imported on load
    assert agent.config.total_steps == 400 and agent.config.mlp_hidden == (16,)
    for seed in range(5):
        obs = _obs(seed)
        action = agent.predict(obs)
        assert isinstance(action, int)
        assert action == int(np.argmax(agent.q_values(obs)))
    returns = agent.evaluate(2)
    assert len(returns) == 2


def test_load_a_checkpoint_file_gives_the_same_policy(run_dir: Path) -> None:
    a = DQN.load(run_dir)
    b = DQN.load(run_dir / "checkpoint.pt", env=gym.make("CartPole-v1"))
    obs = _obs(3)
    assert np.array_equal(a.q_values(obs), b.q_values(obs))


def test_load_explains_what_is_missing(run_dir: Path, tmp_path: Path) -> None:
    with pytest.raises(CheckpointError, match="no checkpoint there"):
        DQN.load(tmp_path)
    lone = tmp_path / "agent.pt"
    DQN.load(run_dir).save(lone)
    with pytest.raises(EnvError, match="names the env; pass env="):
        DQN.load(lone)
    assert DQN.load(lone, env=gym.make("CartPole-v1")).predict(_obs()) in (0, 1)


def test_predict_keeps_to_the_tutors_mask(run_dir: Path) -> None:
    never_right = FakeTutor(forbid=lambda obs: [1])
    agent = DQN.load(run_dir, tutor=never_right)
    for seed in range(5):
        assert agent.predict(_obs(seed)) == 0
        assert agent.predict(_obs(seed), deterministic=False) == 0


def test_stochastic_predict_explores_with_epsilon_end_without_touching_training() -> None:
    cfg = DQNConfig(total_steps=100, learning_starts=10, epsilon_end=1.0, mlp_hidden=(8,))
    agent = DQN(gym.make("CartPole-v1"), cfg)
    obs = _obs()
    greedy = {agent.predict(obs) for _ in range(20)}
    assert len(greedy) == 1
    before = agent.rng.bit_generator.state
    explored = [agent.predict(obs, deterministic=False) for _ in range(60)]
    assert set(explored) == {0, 1}
    assert agent.rng.bit_generator.state == before  # its own RNG: the run is unchanged
    calm = DQN(gym.make("CartPole-v1"), cfg.replace(epsilon_end=0.0))
    assert {calm.predict(obs, deterministic=False) for _ in range(20)} == {calm.predict(obs)}
