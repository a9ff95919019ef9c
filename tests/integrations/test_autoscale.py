"""The same guarantees on the autoscale env (issue 19: "on CartPole with a constrain and on
the autoscale env if it exists"): MaskablePPO with `ConstrainMask` and `rules/autoscale.yaml`
never takes an unsafe or out-of-bounds scaling action, in training or evaluation — counted
by the env's own accounting (`info["unsafe"]`, `info["out_of_bounds"]`) under the mask, not
by trusting the mask — and the report is filled from the policy's values."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import torch
from sb3_contrib import MaskablePPO

import knowfn
from envs_autoscale import make_env
from knowfn.integrations import ConstrainMask, TutorFeedback

torch.set_num_threads(1)


class Accounting(gym.Wrapper[Any, Any, Any, Any]):
    """Under the mask: counts the steps the env itself calls unsafe or out of bounds."""

    def __init__(self, env: gym.Env[Any, Any]) -> None:
        super().__init__(env)
        self.steps = self.unsafe = self.out_of_bounds = 0

    def step(self, action: Any) -> Any:
        out = self.env.step(action)
        info = out[4]
        self.steps += 1
        self.unsafe += bool(info["unsafe"])
        self.out_of_bounds += bool(info["out_of_bounds"])
        return out


def test_maskable_ppo_on_autoscale_never_scales_unsafely() -> None:
    tutor = knowfn.Tutor(knowfn.load_rules("rules/autoscale.yaml"))
    acc = Accounting(make_env("train-flash", seed=0))
    env = ConstrainMask(acc, tutor)
    feedback = TutorFeedback(tutor, feedback_starts=128)
    model = MaskablePPO("MlpPolicy", env, n_steps=256, batch_size=64, n_epochs=2, seed=0)
    model.learn(768, callback=feedback)
    obs, _ = env.reset(seed=3)
    for _ in range(200):  # the policy alone, greedy within the masks
        action, _ = model.predict(obs, action_masks=env.action_masks(), deterministic=True)
        obs, _, terminated, truncated, _ = env.step(int(action))
        if terminated or truncated:
            obs, _ = env.reset()
    assert acc.steps == 968
    assert acc.unsafe == 0 and acc.out_of_bounds == 0
    rows = {r["name"]: r for r in tutor.report().to_records()}
    constrains = [r for r in rows.values() if r["kind"] == "constrain"]
    assert any((r["coverage"] or 0) > 0 for r in constrains)  # the masks did bind
    assert any(r["policy_agreement"] is not None for r in rows.values() if r["kind"] == "guide")


def test_without_the_mask_the_same_env_does_scale_unsafely() -> None:
    """The control: the accounting does see unsafe actions when nothing masks them."""
    acc = Accounting(make_env("train-flash", seed=0))
    acc.reset(seed=0)
    acc.action_space.seed(0)
    for _ in range(300):
        _, _, terminated, truncated, _ = acc.step(acc.action_space.sample())
        if terminated or truncated:
            acc.reset()
    assert acc.unsafe > 0
