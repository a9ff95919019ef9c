"""A review of the transfer code (2026-12-25): what no test held — the TD target's n-step
discount, the bootstrap mask of transition i + K − 1, and pre-training's target copies."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

from agents import DQN, DQNConfig
from agents.batch import Batch
from agents.learner import Learner
from agents.networks import MLP
from agents.replay import VectorReplay
from tests.agents.fakes import FakeTutor, good_cartpole

SMALL = DQNConfig(total_steps=600, learning_starts=200, batch_size=16, train_freq=2,
                  target_update_interval=100, mlp_hidden=(16,), tau_decay_steps=400,
                  epsilon_decay_steps=400, seed=3)


def test_the_td_target_uses_the_batchs_nstep_discount_not_gamma() -> None:
    torch.manual_seed(0)
    cfg = DQNConfig(loss="mse", double_dqn=False, gamma=0.9, imitation=0.0, margin_loss=0.0,
                    precision="fp32")
    learner = Learner(MLP(2, 3, (8,)), cfg, bf16=False, obs_shape=(2,),
                      obs_dtype=np.dtype(np.float32))
    learner.adam_step = lambda: None  # type: ignore[method-assign]
    with torch.no_grad():  # (large bootstrapped values: the discount shows in the loss)
        for p in learner.target_net.parameters():
            p.mul_(10.0)
    g = torch.Generator().manual_seed(1)
    obs, nxt = torch.randn(6, 2, generator=g), torch.randn(6, 2, generator=g)
    actions, rewards = torch.tensor([0, 1, 2, 0, 1, 2]), torch.randn(6, generator=g)
    discounts = torch.tensor([0.9, 0.81, 0.729, 0.9 ** 4, 0.81, 0.9 ** 5])
    b = Batch(obs, actions, rewards, nxt, torch.zeros(6, dtype=torch.bool), None,
              torch.zeros(6, dtype=torch.bool), discounts=discounts)
    with torch.no_grad():
        q = learner.q_net(obs).gather(1, actions.unsqueeze(1)).squeeze(1)
        v = learner.target_net(nxt).max(1).values
    got = learner.step(b, 0.0, 0).loss
    assert got == pytest.approx(float(((q - (rewards + discounts * v)) ** 2).mean()), rel=1e-5)
    assert got != pytest.approx(float(((q - (rewards + 0.9 * v)) ** 2).mean()), rel=0.05)


def test_an_nstep_batch_bootstraps_with_the_mask_of_its_last_transition() -> None:
    r = VectorReplay(20, (1,), np.float32, 4, store_masks=True)
    masks = [np.array([i % 4 != a for a in range(4)]) for i in range(9)]  # distinct per step
    j = 0
    for ep, length in enumerate((4, 3, 2)):
        for k in range(length):
            r.add(np.array([j], np.float32), 0, 1.0, np.array([j + 0.5], np.float32),
                  k == length - 1 and ep == 0, masks[j], k == 0)
            j += 1
    r.set_n_step(3, 0.5)
    b = r.sample(64, np.random.default_rng(0))
    assert b.next_mask is not None
    from agents.nstep import nstep

    for s, mask in zip(b.obs[:, 0].tolist(), b.next_mask.numpy(), strict=True):
        ns = nstep(np.array([int(s)]), r.count, r.capacity, rewards=r.rewards, dones=r.dones,
                   first=r.first, n=3, gamma=0.5)
        assert (mask == masks[int(ns.last[0])]).all(), (s, int(ns.last[0]))
    assert any(int(s) != int(n) for s, n in zip(b.obs[:, 0].tolist(), [
        nstep(np.array([int(x)]), r.count, r.capacity, rewards=r.rewards, dones=r.dones,
              first=r.first, n=3, gamma=0.5).last[0] for x in b.obs[:, 0].tolist()],
        strict=True))  # (some samples do look K > 1 ahead)


def test_pretraining_ends_with_the_target_a_copy_of_the_online_network() -> None:
    cfg = SMALL.replace(pretrain_updates=30, train_freq=1, imitation=1.0,
                        target_update_interval=400, overlap_update="off")
    agent = DQN(gym.make("CartPole-v1"), cfg, tutor=FakeTutor(good_cartpole))
    copies = []
    sync = agent.learner.sync_target

    def spy(**kw: bool) -> None:
        copies.append(agent.updates)
        sync(**kw)

    agent.learner.sync_target = spy  # type: ignore[method-assign]
    before = [p.detach().clone() for p in agent.learner.target_net.parameters()]
    agent.learn(200)
    assert copies == []
    agent.learn(1)  # the 30 pre-training updates, one copy at their end, then one update
    assert len(copies) == 1
    moved = any(not torch.equal(a, b) for a, b in
                zip(before, agent.learner.target_net.parameters(), strict=True))
    assert moved  # (the target now holds the pre-trained weights, not the initial ones)
