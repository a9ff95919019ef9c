"""A review of the knowledge-transfer parts (2026-12-25): the Q-filter compared the tutor's
action with forbidden ones, a replay saved without episode starts ran n-step returns across
them, a regular update could precede the pre-training, a tutor-led episode after an agent-led
one started without advice, a restored agent never marked the handover again, and the train
record's labelled share left out minibatches without labels."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import knowfn
from agents import DQN, DQNConfig
from agents.batch import Batch
from agents.imitation import imitation_term
from agents.learner import UpdateStats
from agents.metrics import Metrics
from agents.replay import FrameReplay, VectorReplay
from agents.tutoring import greedy
from tests.agents.fakes import FakeTutor, good_cartpole


def _labelled_batch(q: torch.Tensor, label: int, mask: torch.Tensor | None) -> Batch:
    n = q.shape[0]
    z = torch.zeros(n)
    no = torch.zeros(n, dtype=torch.bool)
    return Batch(z, torch.zeros(n, dtype=torch.int64), z, z, no, None, no, z,
                 torch.full((n,), label), torch.ones(n), None, mask)


def test_the_q_filter_compares_the_label_with_allowed_actions_only() -> None:
    # action 0 is forbidden (the wall) and has the largest Q, which TD never corrects (it is
    # never taken); the agent's masked choice, action 2, beats the label 1 by 0.5 < δ = 0.8
    mask = torch.tensor([[False, True, True]])
    q = torch.tensor([[3.0, 1.0, 1.5]], requires_grad=True)
    term = imitation_term(q, _labelled_batch(q, 1, mask), 1.0, 0.8, 0.8)
    assert term is not None and term.stepped_aside == 0.0
    # the hinge runs over every action
    assert float(term.loss.detach()) == pytest.approx(3.0 + 0.8 - 1.0)
    # without the mask (an episode's first state) the forbidden action counts, as before
    unmasked = imitation_term(q, _labelled_batch(q, 1, None), 1.0, 0.8, 0.8)
    assert unmasked is not None and unmasked.stepped_aside == 1.0
    # imitating on that state brings the agent's masked choice to the label
    opt = torch.optim.SGD([q], lr=0.1)
    for _ in range(100):
        opt.zero_grad()
        t = imitation_term(q, _labelled_batch(q, 1, mask), 1.0, 0.8, 0.8)
        assert t is not None
        t.loss.backward()
        opt.step()
    assert greedy(q.detach()[0].numpy(), mask[0].numpy()) == 1


def test_a_sampled_state_carries_its_own_mask() -> None:
    r = VectorReplay(8, (1,), np.float32, 3)
    masks = [np.array(m) for m in ([True, False, True], [False, True, True],
                                   [True, True, False], [False, False, True])]
    # episode A: states 0, 1, 2 (cut after 2); episode B: states 10, 11
    steps = [(0.0, 1.0, masks[0], True), (1.0, 2.0, masks[1], False), (2.0, 3.0, masks[2], False),
             (10.0, 11.0, masks[3], True), (11.0, 12.0, masks[0], False)]
    for obs, nxt, next_mask, new in steps:
        r.add(np.array([obs], np.float32), 0, 0.0, np.array([nxt], np.float32), False,
              next_mask, new)
    b = r.sample(64, np.random.default_rng(0))
    assert b.mask is not None
    want = {0.0: [True] * 3, 1.0: masks[0], 2.0: masks[1], 10.0: [True] * 3, 11.0: masks[3]}
    for row in range(64):
        assert b.mask[row].tolist() == list(want[float(b.obs[row, 0])])
    # the oldest state kept has no predecessor: all allowed
    for i in range(5):
        r.add(np.array([20.0 + i], np.float32), 0, 0.0, np.array([21.0 + i], np.float32),
              False, masks[1], i == 0)
    oldest = float(r.obs[r.oldest % r.capacity, 0])
    b = r.sample(256, np.random.default_rng(1))
    assert b.mask is not None
    rows = np.flatnonzero(b.obs[:, 0].numpy() == oldest)
    assert len(rows) and all(b.mask[i].all() for i in rows)


def _frames(start: int, k: int = 2) -> np.ndarray:
    return np.stack([np.full((2, 2), start + j, np.uint8) for j in range(k)])


def test_a_replay_saved_without_episode_starts_gets_them_back() -> None:
    # checkpoints from before n-step returns hold no "first": every transition would
    # continue its predecessor, and a 3-step return would run into the next episode
    r = VectorReplay(20, (1,), np.float32, 2, store_masks=False)
    for ep, start in enumerate((0.0, 100.0)):  # two episodes, the first one cut
        for k in range(3):
            s = start + k
            r.add(np.array([s], np.float32), 0, 1.0 + 9.0 * ep, np.array([s + 1], np.float32),
                  False, None, k == 0)
    old = {k: v for k, v in r.state_dict().items() if k != "first"}
    restored = VectorReplay(20, (1,), np.float32, 2, store_masks=False)
    restored.load_state_dict(old)
    assert restored.first[:6].tolist() == r.first[:6].tolist() == [True, False, False] * 2
    for rep in (r, restored):
        rep.set_n_step(3, 1.0)
        b = rep.sample(64, np.random.default_rng(0))
        row = int(np.flatnonzero(b.obs[:, 0].numpy() == 1.0)[0])
        assert float(b.rewards[row]) == 2.0 and float(b.next_obs[row, 0]) == 3.0

    f = FrameReplay(20, (2, 2, 2), 2, store_masks=False)
    for start in (0, 50):
        for k in range(3):
            f.add(_frames(start + k), 0, 1.0, _frames(start + k + 1), False, None, k == 0)
    old = {k: v for k, v in f.state_dict().items() if k != "first"}
    back = FrameReplay(20, (2, 2, 2), 2, store_masks=False)
    back.load_state_dict(old)
    assert back.first[:6].tolist() == f.first[:6].tolist() == [True, False, False] * 2


def test_no_regular_update_comes_before_the_pre_training() -> None:
    cfg = DQNConfig(total_steps=200, learning_starts=0, batch_size=16, train_freq=1,
                    target_update_interval=100, mlp_hidden=(8,), seed=0, pretrain_updates=30,
                    imitation=1.0)
    agent = DQN(gym.make("CartPole-v1"), cfg, tutor=FakeTutor(good_cartpole))
    agent.learn(16)  # steps 0..15: the replay reaches a minibatch at step 15's add
    assert agent.updates == 0
    agent.learn(1)  # step 16: the pre-training, then the step's own update
    assert agent.updates == 31


def test_a_tutor_led_episode_after_an_agent_led_one_starts_with_advice() -> None:
    cfg = DQNConfig(total_steps=2500, learning_starts=200, batch_size=16, mlp_hidden=(8,),
                    seed=0, tau_schedule="performance", advise="while_tau", imitation=1.0,
                    tau_decay_steps=2500, buffer_size=2500)
    agent = DQN(gym.make("CartPole-v1"), cfg, tutor=FakeTutor(good_cartpole))
    agent.learn(2500)
    r = agent.replay
    starts = [*np.flatnonzero(r.first[:len(r)]).tolist(), len(r)]
    checked = 0
    for e in range(1, len(starts) - 1):
        s, end, before = starts[e], starts[e + 1], starts[e - 1]
        tutor_led = end - s > 2 and r.from_tutor[s + 1:end].mean() > 0.9
        after_agent = r.from_tutor[before:s].mean() < 0.5
        if tutor_led and after_agent:
            checked += 1
            assert r.labels[s] >= 0 and r.from_tutor[s], f"episode {e} starts without advice"
    assert checked >= 1  # (the gate handed some episode back to the tutor)


def test_a_restored_agent_marks_the_handover_again() -> None:
    @knowfn.guide(actions=["left", "right"])
    def lean(obs: np.ndarray) -> str:
        return "right" if obs[2] > 0 else "left"

    cfg = DQNConfig(total_steps=1500, learning_starts=200, batch_size=16, mlp_hidden=(8,),
                    seed=0, tau_decay_steps=600)
    agent = DQN(gym.make("CartPole-v1"), cfg, tutor=knowfn.Tutor([lean], seed=0))
    agent.learn(300)
    early = agent.state_dict()  # tau > 0: not handed over yet
    agent.learn(500)
    assert agent.tutor._tracker.handover_at is not None
    agent.load_state_dict(early)  # the tutor's state forgets the handover...
    assert agent.tutor._tracker.handover_at is None
    agent.learn(500)  # ...and passing tau = 0 again marks it again, as in a fresh agent
    fresh = DQN(gym.make("CartPole-v1"), cfg, tutor=knowfn.Tutor([lean], seed=0))
    fresh.load_state_dict(early)
    fresh.learn(500)
    assert fresh.tutor._tracker.handover_at is not None
    assert agent.tutor._tracker.handover_at == fresh.tutor._tracker.handover_at


def test_the_labelled_share_counts_minibatches_without_labels() -> None:
    m = Metrics()
    m.add_update(UpdateStats(1.0, 0.0, imitation=0.2, labelled=0.5, stepped_aside=0.5))
    m.add_update(UpdateStats(1.0, 0.0, imitation=0.1, labelled=0.25, stepped_aside=0.0))
    m.add_update(UpdateStats(1.0, 0.0))  # no label in this minibatch
    out = m.pop(step=3, episodes=0, epsilon=0.0, tau=0.0, updates=3, recent=[], seconds=1.0)
    assert out["labelled"] == pytest.approx(0.75 / 3)
    # stepped aside: of the labelled states, 0.25 of 0.75 (not the mean of 0.5 and 0)
    assert out["stepped_aside"] == pytest.approx(0.25 / 0.75)
    assert out["imitation"] == pytest.approx(0.3 / 3)


def test_a_metrics_window_of_an_older_checkpoint_keeps_its_stepped_aside_share() -> None:
    m = Metrics()  # before 2026-12-25: "aside" summed each update's share
    m.load_state_dict({"loss": 2.0, "q": 0.0, "imitation": 0.2, "labelled": 1.0, "aside": 0.5,
                       "n": 2, "n_imit": 2, "tutor": 0, "steps": 10})
    out = m.pop(step=10, episodes=0, epsilon=0.0, tau=0.0, updates=2, recent=[], seconds=1.0)
    assert out["stepped_aside"] == pytest.approx(0.25)
