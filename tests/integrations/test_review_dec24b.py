"""The SB3-route review of 2026-12-24 (round 8): a loaded replay buffer feeds the masked
target, tau acts through every tutored MaskablePPO policy (and is refused where it cannot),
a second learn() starts tau from the beginning, predict() without masks warns and a bad mask
is named, the wrappers survive Gymnasium's vector envs through terminations, bad tau values
are named, and Breakout refuses -1 as an action."""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from sb3_contrib.common.maskable.policies import MaskableActorCriticPolicy

from knowfn.integrations import ConstrainMask, TauSchedule, TutoredDQN, TutoredMaskablePPO
from knowfn.integrations.ppo import TutoredMaskableCnnPolicy, TutoredMaskableMultiInputPolicy

from .common import masked_cartpole, tutor

DQN_SMALL = dict(learning_starts=100, buffer_size=5000, train_freq=4, seed=0, verbose=0)


def test_a_loaded_replay_buffer_feeds_the_masked_target(tmp_path: Path) -> None:
    t = tutor()
    env, _ = masked_cartpole(t)
    model = TutoredDQN("MlpPolicy", env, tutor=t, **DQN_SMALL)
    model.learn(300)
    model.save(tmp_path / "model")
    model.save_replay_buffer(tmp_path / "buffer")
    again = TutoredDQN.load(tmp_path / "model", env=env, tutor=t)
    again.load_replay_buffer(tmp_path / "buffer")
    again.learn(300, reset_num_timesteps=False)   # was: RuntimeError at the first update
    assert again.num_timesteps == 600


def test_tau_acts_through_every_tutored_maskable_policy_and_is_refused_elsewhere() -> None:
    aliases = TutoredMaskablePPO.policy_aliases
    assert aliases["CnnPolicy"] is TutoredMaskableCnnPolicy
    assert aliases["MultiInputPolicy"] is TutoredMaskableMultiInputPolicy
    t = tutor()
    env, _ = masked_cartpole(t)
    with pytest.raises(ValueError, match="is not a TutoredMaskablePolicy"):
        TutoredMaskablePPO(MaskableActorCriticPolicy, env, tutor=t, tau_start=1.0, n_steps=64)
    TutoredMaskablePPO(MaskableActorCriticPolicy, env, tutor=t, n_steps=64)  # tau 0: fine


def test_a_second_learn_starts_tau_from_its_start() -> None:
    t = tutor()
    env, _ = masked_cartpole(t)
    model = TutoredMaskablePPO("MlpPolicy", env, tutor=t, tau_start=1.0, tau_end=0.0,
                               n_steps=64, batch_size=64, n_epochs=1, seed=0, verbose=0)
    model.learn(128)
    assert model.tutor_tau == 0.0
    model._setup_learn(128, reset_num_timesteps=True)
    assert model.tutor_tau == 1.0        # was: the last run's progress, tau_end


def test_predict_without_masks_warns_once_and_a_bad_mask_is_named() -> None:
    t = tutor()
    env, _ = masked_cartpole(t)
    model = TutoredDQN("MlpPolicy", env, tutor=t, **DQN_SMALL)
    obs, _ = env.reset(seed=0)
    with pytest.warns(UserWarning, match="without action_masks ignores the tutor's constrains"):
        model.predict(obs, deterministic=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model.predict(obs, deterministic=True)    # (once)
    with pytest.raises(ValueError, match=r"expected 2 entries per observation"):
        model.predict(obs, action_masks=[True, True, True])
    action, _ = model.predict(obs, deterministic=True, action_masks=[False, False])
    assert int(action) in (0, 1)                  # all forbidden reads as all allowed


def test_the_wrappers_survive_a_gymnasium_vector_env_through_terminations() -> None:
    envs = gym.vector.SyncVectorEnv([lambda: ConstrainMask(gym.make("CartPole-v1"), tutor())
                                     for _ in range(2)])
    envs.reset(seed=0)
    ended = 0
    for _ in range(300):   # was: an AttributeError inside Gymnasium at the first termination
        masks = np.stack(envs.call("action_masks"))
        actions = np.array([int(np.flatnonzero(m)[-1]) for m in masks])
        _, _, term, _, _ = envs.step(actions)
        ended += int(term.sum())
    assert ended > 0
    envs.close()


@pytest.mark.parametrize(("kw", "match"), [({"start": "1"}, "tau_start must be a number"),
                                           ({"decay_steps": 2.5}, "tau_decay_steps must be")])
def test_bad_tau_values_are_named(kw: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        TauSchedule(**kw)


def test_breakout_refuses_minus_one_and_other_non_indices() -> None:
    import envs_breakout

    env = envs_breakout.make_env(seed=0)
    env.reset(seed=0)
    env.step(np.array(1))   # (SB3's predict gives a 0-d array)
    for bad in (-1, 2.7, "2", True, 4):
        with pytest.raises(ValueError, match=r"Breakout actions are 0\.\.3"):
            env.step(bad)  # type: ignore[arg-type]


def test_unsupported_setups_are_refused_up_front(tmp_path: Path) -> None:
    from knowfn.integrations import sb3

    t = tutor()
    with pytest.raises(ValueError, match="the env gives no action_masks"):
        TutoredMaskablePPO("MlpPolicy", gym.make("CartPole-v1"), tutor=t, n_steps=64)
    flat = gym.make("CartPole-v1")
    as_dict = gym.wrappers.TransformObservation(
        flat, lambda o: {"x": o}, gym.spaces.Dict({"x": flat.observation_space}))
    with pytest.raises(ValueError, match="Dict observations are not supported yet"):
        TutoredDQN("MultiInputPolicy", as_dict, tutor=t, **DQN_SMALL)
    for kw, match in (({"steps": -5}, "steps must be"), ({"log_interval": 0}, "log_interval")):
        with pytest.raises(ValueError, match=match):
            sb3.train(tmp_path / "run", "CartPole-v1", rules=None, **kw)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="algo 'maskable-ppo' needs rules"):
        sb3.train(tmp_path / "run", "CartPole-v1", algo="maskable-ppo", steps=10)
    assert not (tmp_path / "run").exists()   # nothing written


def test_sb3_train_takes_numpy_integers(tmp_path: Path) -> None:
    from knowfn.integrations import sb3

    sb3.train(tmp_path / "run", "CartPole-v1", steps=np.int64(60), log_interval=np.int64(30),
              algo_kwargs={"learning_starts": 20}, log=lambda m: None)
    assert json.loads((tmp_path / "run" / "config.json").read_text())["total_steps"] == 60
