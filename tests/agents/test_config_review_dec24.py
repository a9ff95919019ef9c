"""A review of DQNConfig and of what DQN(...) accepts (2026-12-24, evening): values and envs
that failed deep inside torch or numpy, or were accepted and changed nothing."""

from __future__ import annotations

import json
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces
from torch import nn

from agents import DQN, ConfigError, DQNConfig, EnvError, NonFiniteError
from agents.overrides import run_length_problems

SMALL = dict(total_steps=200, learning_starts=50, batch_size=16, mlp_hidden=(16,),
             target_update_interval=50, checkpoint_interval=1000)


class Tiny(gym.Env[Any, Any]):
    """Two actions, observations of ``obs_space``, a reward of ``reward``."""

    def __init__(self, obs_space: Any = None, action_space: Any = None,
                 reward: float = 1.0) -> None:
        self.observation_space = obs_space or spaces.Box(-1, 1, (3,), np.float32)
        self.action_space = action_space or spaces.Discrete(2)
        self.reward, self.t = reward, 0

    def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[Any, dict]:
        super().reset(seed=seed)
        self.t = 0
        return self.observation_space.sample(), {}

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        self.t += 1
        return self.observation_space.sample(), self.reward, self.t >= 20, False, {}


@pytest.mark.parametrize(("field", "value", "says"), [
    ("update_threads", 2**31, "update_threads must be from 0"),
    ("buffer_size", 10**30, r"buffer_size must be at most 10\*\*15"),
    ("channels_last", 1, "channels_last must be 'auto', 'on' or 'off'"),
    ("channels_last", [], "channels_last must be 'auto', 'on' or 'off'"),
])
def test_out_of_range_speed_and_memory_fields_are_named(field: str, value: object,
                                                        says: str) -> None:
    with pytest.raises(ConfigError, match=says):
        DQNConfig(**{field: value})


def test_channels_last_takes_booleans_and_their_text() -> None:
    assert DQNConfig(channels_last=True).channels_last == "on"
    assert DQNConfig().with_overrides(["channels_last=True"]).channels_last == "on"
    assert DQNConfig().with_overrides(["channels_last=off"]).channels_last == "off"


def test_numpy_scalars_become_python_numbers_and_config_json_takes_them() -> None:
    c = DQNConfig(seed=np.int64(3), total_steps=np.int64(500), lr=np.float32(1e-3),
                  mlp_hidden=(np.int64(8), 8))
    assert c.seed == 3 and type(c.seed) is int and type(c.lr) is float
    assert json.loads(c.to_json())["mlp_hidden"] == [8, 8]


@pytest.mark.parametrize(("steps", "says"), [
    (1500.7, "total_steps must be an integer, got 1500.7"),
    (1500.0, "write 1500"), ("abc", "must be an integer"), (None, "must be an integer"),
    (True, "must be an integer"),
])
def test_the_cpu_presets_total_steps_is_checked_as_the_field_is(steps: object,
                                                                says: str) -> None:
    with pytest.raises(ConfigError, match=says):
        DQNConfig.cpu(steps)  # type: ignore[arg-type]


def test_one_field_set_twice_by_its_name_and_an_alias_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"--set lr=\.\.\. and --set learning_rate=\.\.\. both "
                                          r"set lr, to 0\.001 and 0\.5; give it once"):
        DQNConfig().with_overrides(["lr=1e-3", "learning_rate=0.5"])
    assert DQNConfig().with_overrides(["lr=1e-3", "learning_rate=1e-3"]).lr == 1e-3
    with pytest.raises(ConfigError, match="overrides are 'name=value' strings"):
        DQNConfig().with_overrides([1])  # type: ignore[list-item]


@pytest.mark.parametrize(("changes", "says"), [
    ({"train_freq": 100_000}, "train_freq=100,000: an update comes every 100,000 steps"),
    ({"batch_size": 500, "buffer_size": 1000}, "batch_size=500: the replay holds one minibatch "
                                               "only at step 500"),
])
def test_a_run_that_could_make_no_update_is_warned_about(changes: dict[str, int],
                                                         says: str) -> None:
    c = DQNConfig(**{**SMALL, "total_steps": 300, **changes})
    problems = run_length_problems(c)
    assert any(says in p and "makes no gradient update" in p for p in problems), problems
    assert not run_length_problems(DQNConfig(**{**SMALL, "total_steps": 300}))


def test_a_nan_reward_is_not_clipped_to_one() -> None:
    agent = DQN(Tiny(reward=float("nan")), DQNConfig(**SMALL, clip_rewards=True))
    with pytest.raises(NonFiniteError, match="cause: rewards"):
        agent.learn(200)


@pytest.mark.parametrize(("env", "says"), [
    (Tiny(obs_space=spaces.Discrete(5, start=3)), "starts at 3"),
    (Tiny(action_space=spaces.MultiBinary(3)), "needs a discrete action space"),
    (Tiny(obs_space=spaces.Dict({"a": spaces.Box(0, 1, (2,))})), "FlattenObservation"),
    (Tiny(obs_space=spaces.Tuple((spaces.Discrete(2), spaces.Discrete(3)))),
     "FlattenObservation"),
])
def test_unsupported_spaces_are_refused_before_training(env: Any, says: str) -> None:
    with pytest.raises(EnvError, match=says):
        DQN(env, DQNConfig(**SMALL))


def test_an_env_without_an_observation_space_is_named() -> None:
    class NoObs:
        action_space = spaces.Discrete(2)

    with pytest.raises(EnvError, match="NoObs has no observation_space"):
        DQN(NoObs(), DQNConfig(**SMALL))


class _Detached(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.lin = nn.Linear(3, 2)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.lin(x.float()).detach()


class _Integer(_Detached):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.lin(x.float()).long()


@pytest.mark.parametrize(("net", "says"), [(_Detached, "carries no gradient"),
                                           (_Integer, "floating-point Q-values")])
def test_a_network_an_update_could_not_train_is_refused_up_front(net: type, says: str) -> None:
    with pytest.raises(EnvError, match=says):
        DQN(Tiny(), DQNConfig(**SMALL), q_network=lambda space, n: net())


def test_tutoring_settings_on_a_plain_run_are_warned_about(
        tmp_path: Any, capsys: pytest.CaptureFixture[str]) -> None:
    from knowfn.cli import main

    assert main(["train", "--env", "CartPole-v1", "--no-tutor", "--steps", "200", "--set",
                 "learning_starts=100", "--set", "imitation=2", "--out", str(tmp_path / "r"),
                 "--no-progress"]) == 0
    assert "warning: --set imitation: tutoring settings, with no effect on a run without a " \
        "tutor" in capsys.readouterr().err
