"""The SB3 route after the review of 2026-12-24: --set values typed as SB3's defaults, a
failed --force that puts the previous run back, one feedback per step whatever the callback
holds, n_steps refused, Discrete(start != 0) refused, load applying tau_* and checking the
tutor."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import pytest
from stable_baselines3.common.callbacks import BaseCallback, CallbackList

import knowfn
from knowfn.cli import main
from knowfn.integrations import ConstrainMask, TutorFeedback
from knowfn.integrations.dqn import TutoredDQN
from tests.integrations.common import tutor

CARTPOLE = ["train", "--env", "CartPole-v1", "--rules", "rules/cartpole.yaml", "--algo",
            "sb3-dqn"]


def test_set_values_are_read_as_sb3s_defaults_types(tmp_path: Path, capsys: Any) -> None:
    out = tmp_path / "r"
    assert main([*CARTPOLE, "--steps", "300", "--out", str(out), "--set", "learning_starts=1_0",
                 "--set", "gamma=.99", "--set", "batch_size=32.0"]) == 0
    config = json.loads((out / "config.json").read_text())
    assert (config["learning_starts"], config["gamma"], config["batch_size"]) == (10, 0.99, 32)
    capsys.readouterr()
    assert main([*CARTPOLE, "--steps", "300", "--out", str(tmp_path / "b"),
                 "--set", "gamma=none"]) == 1
    err = capsys.readouterr().err
    assert "--set gamma=none: gamma expects a float" in err and "Traceback" not in err


def test_a_failed_force_puts_the_previous_run_back(tmp_path: Path, capsys: Any) -> None:
    out = tmp_path / "keep"
    assert main([*CARTPOLE, "--steps", "400", "--out", str(out),
                 "--set", "learning_starts=100"]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()
              and p.name != "train.lock"}
    capsys.readouterr()
    assert main([*CARTPOLE, "--steps", "400", "--out", str(out), "--force",
                 "--set", "train_freq=0"]) == 1  # SB3 refuses it only once learning starts
    err = capsys.readouterr().err
    assert "holds the previous run again" in err and "training failed" in err
    after = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()
             and p.name != "train.lock"}
    assert after == before and not (out / ".knowfn-previous-run").exists()


class _Count(BaseCallback):
    def _on_step(self) -> bool:
        return True


def test_the_users_own_feedback_callback_inside_a_list_is_the_only_one() -> None:
    t = tutor()
    calls = 0
    real = t.feedback

    def counting(*a: Any, **k: Any) -> None:
        nonlocal calls
        calls += 1
        real(*a, **k)

    t.feedback = counting  # type: ignore[method-assign]
    env = ConstrainMask(gym.make("CartPole-v1"), t)
    model = TutoredDQN("MlpPolicy", env, tutor=t, learning_starts=50, seed=0, verbose=0)
    mine = TutorFeedback(t)
    model.learn(120, callback=[mine, _Count()])
    assert calls == 120
    model.learn(60, callback=CallbackList([_Count(), CallbackList([mine])]),
                reset_num_timesteps=False)
    assert calls == 180


def test_n_steps_and_an_action_space_not_starting_at_0_are_refused() -> None:
    t = tutor()
    with pytest.raises(ValueError, match=r"n_steps=3: TutoredDQN's masked replay buffer has "
                                         r"no n-step returns"):
        TutoredDQN("MlpPolicy", ConstrainMask(gym.make("CartPole-v1"), t), tutor=t, n_steps=3)

    class Shift(gym.ActionWrapper[Any, Any, Any]):
        def __init__(self, env: gym.Env[Any, Any]) -> None:
            super().__init__(env)
            self.action_space = gym.spaces.Discrete(2, start=1)

        def action(self, action: Any) -> Any:
            return int(action) - 1

    with pytest.raises(ValueError, match=r"starts at 1; the tutor's actions are indices "
                                         r"from 0"):
        ConstrainMask(Shift(gym.make("CartPole-v1")), t)


def test_load_applies_tau_keywords_and_checks_the_tutor(tmp_path: Path) -> None:
    t = tutor()
    env = ConstrainMask(gym.make("CartPole-v1"), t)
    TutoredDQN("MlpPolicy", env, tutor=t, seed=0, verbose=0).save(tmp_path / "m.zip")
    loaded = TutoredDQN.load(tmp_path / "m.zip", env=env, tutor=t, tau_start=0.0)
    assert loaded.tau_schedule.start == 0.0 and loaded.tutor_tau == 0.0
    three = knowfn.Tutor([knowfn.guide(name="g", actions=["a", "b", "c"])(lambda obs: "a")])
    with pytest.raises(ValueError, match=r"TutoredDQN.load: .*3 actions"):
        TutoredDQN.load(tmp_path / "m.zip", env=env, tutor=three)


def test_the_cli_route_says_one_line_for_an_env_the_tutor_does_not_fit(
        tmp_path: Path, capsys: Any) -> None:
    assert main(["train", "--env", "Acrobot-v1", "--rules", "rules/cartpole.yaml", "--algo",
                 "sb3-dqn", "--steps", "300", "--out", str(tmp_path / "a")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("knowfn train: error: sb3-dqn: the env could not be set up "
                          "(ConstrainMask: the tutor knows 2 actions") and "\n" not in err
    assert "--set" not in err  # (the keywords are not the cause)


class _Frames(gym.Env[Any, Any]):
    observation_space = gym.spaces.Box(0, 255, (4, 40, 40), dtype=__import__("numpy").uint8)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed: int | None = None, options: Any = None) -> Any:
        super().reset(seed=seed)
        return self.observation_space.sample(), {}

    def step(self, action: Any) -> Any:
        return self.observation_space.sample(), 0.0, False, False, {}


def test_image_observations_get_sb3s_cnn_policy() -> None:
    from stable_baselines3.common.vec_env import DummyVecEnv

    from knowfn.integrations.sb3 import make_model

    venv = DummyVecEnv([_Frames])
    model = make_model("sb3-dqn", venv, None, 0, {"buffer_size": 100})
    assert type(model.policy).__name__ == "CnnPolicy"
    mlp = make_model("sb3-dqn", venv, None, 0, {"buffer_size": 100, "policy": "MlpPolicy"})
    assert type(mlp.policy).__name__ == "DQNPolicy"


class _Big(gym.Env[Any, Any]):
    """Observations ≥ 1000 that VecNormalize maps to about N(0, 1); episodes cut at 6 steps
    (a time limit), so their last states arrive as ``info["terminal_observation"]``."""

    def __init__(self) -> None:
        import numpy as np

        self.observation_space = gym.spaces.Box(0.0, 1e6, (1,), dtype=np.float32)
        self.action_space = gym.spaces.Discrete(2)
        self.t = 0

    def _obs(self) -> Any:
        import numpy as np

        return np.array([1000.0 + 10.0 * self.t], dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: Any = None) -> tuple[Any, dict]:
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), {}

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict]:
        self.t += 1
        return self._obs(), float(action), False, self.t >= 6, {}


def test_under_vecnormalize_the_rules_read_the_cut_episodes_last_state_unnormalised() -> None:
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    seen: list[float] = []

    @knowfn.constrain(actions=["a", "b"])
    def records(obs: Any) -> list[str] | None:
        seen.append(float(obs[0]))
        return None

    venv = VecNormalize(DummyVecEnv([_Big]), norm_reward=False)
    model = TutoredDQN("MlpPolicy", venv, tutor=knowfn.Tutor([records]), seed=0,
                       learning_starts=10, buffer_size=200, tau_decay_steps=30)
    model.learn(40)
    # every state the rules saw is a raw one: the cut episodes' last states (t = 6: 1060)
    # included, which VecNormalize hands over normalised (about +1.5) in the infos
    assert seen and min(seen) >= 999.0, sorted(seen)[:5]
    assert 1060.0 in [round(v) for v in seen]
