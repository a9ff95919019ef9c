"""sb3-contrib's MaskablePPO: constrains as its masks, tau with behaviour log-probabilities,
the feedback callback, and a SubprocVecEnv of two workers with a YAML tutor."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from sb3_contrib import MaskablePPO
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import SubprocVecEnv

import knowfn
from knowfn.integrations import ConstrainMask, TutoredMaskablePPO, TutorFeedback
from knowfn.integrations.ppo import TutoredMaskablePolicy

from .common import RULES, Recorder, evaluate, masked_cartpole, tutor

SMALL = dict(n_steps=128, batch_size=64, n_epochs=2, seed=0, verbose=0)


def test_maskable_ppo_never_takes_a_forbidden_action_in_training_or_evaluation() -> None:
    t = tutor()
    env, rec = masked_cartpole(t)
    feedback = TutorFeedback(t, feedback_starts=128)
    MaskablePPO("MlpPolicy", env, **SMALL).learn(512, callback=feedback)
    assert rec.steps == 512 and rec.binding > 40 and rec.violations == 0
    model = MaskablePPO("MlpPolicy", env, **SMALL)
    evaluate(model, env, 1, seed=7)  # an untrained policy, greedy: it would often push left
    assert rec.violations == 0
    rows = {r["name"]: r for r in t.report().to_records()}
    assert feedback.sent == 512
    assert rows["push_under_right"]["policy_agreement"] is not None
    assert rows["push_under_right"]["weight"] != 1.0  # learned from the policy's values
    assert rows["no_left_leaning_right"]["coverage"] > 0.05


def _policy(env: gym.Env, tau: float, tutor_action: int) -> TutoredMaskablePolicy:
    model = TutoredMaskablePPO("MlpPolicy", env, tutor=tutor(), **SMALL)
    policy = model.policy
    assert isinstance(policy, TutoredMaskablePolicy)
    policy.knowfn_guide = lambda: (tau, np.full(256, tutor_action))
    return policy


def test_tau_takes_the_tutors_action_with_the_mixture_log_probability() -> None:
    env, _ = masked_cartpole(tutor())
    obs = th.zeros(256, 4)
    policy = _policy(env, 1.0, 1)
    actions, _, logp = policy(obs)
    assert (actions == 1).all() and th.allclose(logp, th.zeros(256), atol=1e-6)  # mu = 1
    policy = _policy(env, 0.5, 1)
    th.manual_seed(0)
    np.random.seed(0)
    actions, _, logp = policy(obs)
    pi = policy.get_distribution(obs).distribution.probs.gather(1, actions.view(-1, 1))[:, 0]
    mu = 0.5 * pi + 0.5 * (actions == 1).float()
    assert th.allclose(logp, th.log(mu), atol=1e-5)
    assert policy.last_followed is not None and 60 < policy.last_followed.sum() < 196
    masks = np.tile([True, False], (256, 1))  # the tutor's pick forbidden: never taken
    actions, _, _ = policy(obs, action_masks=masks)
    assert (actions == 0).all() and not policy.last_followed.any()


def test_tutored_maskable_ppo_follows_the_tutor_early_and_reports() -> None:
    t = tutor()
    env, rec = masked_cartpole(t)
    model = TutoredMaskablePPO("MlpPolicy", env, tutor=t, tau_start=0.8, **SMALL)
    model.learn(384)
    assert rec.violations == 0
    rows = {r["name"]: r for r in t.report().to_records()}
    assert rows["push_under_right"]["followed"] + rows["push_under_left"]["followed"] > 100


@pytest.mark.slow
def test_subproc_vec_env_with_two_workers_and_a_yaml_tutor() -> None:
    t = knowfn.Tutor(knowfn.load_rules(RULES))
    venv = make_vec_env(lambda: ConstrainMask(Recorder(gym.make("CartPole-v1")), t), n_envs=2,
                        seed=0, vec_env_cls=SubprocVecEnv)
    try:
        model = TutoredMaskablePPO("MlpPolicy", venv, tutor=t, tau_start=0.5,
                                   **{**SMALL, "n_steps": 64})
        model.learn(256)
        violations = venv.get_attr("violations")
        steps = venv.get_attr("steps")
        masks = venv.env_method("action_masks")
    finally:
        venv.close()
    assert sum(steps) == 256 and violations == [0, 0]
    assert all(m.dtype == bool and m.shape == (2,) for m in masks)
    report = {r["name"]: r for r in t.report().to_records()}
    # this process's tutor advised every state itself (the workers hold copies)
    assert report["push_under_right"]["coverage"] > 0
    assert report["push_under_right"]["policy_agreement"] is not None
