"""Knowledge transfer (issue 15): labels on every transition, the imitation term, n-step
returns, pre-training, the stretch handover, resume; and a bounded CartPole check that the
learned policy of a tutored agent outgrows an imperfect (angle-only) tutor."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

import knowfn
from agents import DQN, DQNConfig
from agents.config import CLASSIC_TRANSFER, CPU_TRANSFER
from agents.errors import ConfigError
from agents.imitation import imitation_term
from agents.nstep import nstep
from agents.replay import Batch, FrameReplay, VectorReplay
from agents.run import train
from agents.schedules import Constant
from knowfn.cli import main
from tests.agents.fakes import FakeTutor, good_cartpole

SMALL = DQNConfig(total_steps=600, learning_starts=200, batch_size=16, train_freq=2,
                  target_update_interval=100, mlp_hidden=(16,), tau_decay_steps=400,
                  epsilon_decay_steps=400, seed=3)


def angle_only(obs: Any) -> int:
    """An imperfect CartPole tutor: push the way the pole leans (ignores its velocity)."""
    return 1 if obs[2] > 0 else 0


# --------------------------------------------------------------------- n-step returns
def _episodes(replay: Any, rewards: list[list[float]], done_last: list[bool]) -> None:
    """Add episodes of 1-d observations: obs of transition j is [j], next obs [j + 0.5]."""
    j = 0
    for ep, rs in enumerate(rewards):
        for k, r in enumerate(rs):
            last = k == len(rs) - 1
            replay.add(np.array([j], np.float32), 0, r, np.array([j + 0.5], np.float32),
                       last and done_last[ep], None, k == 0)
            j += 1


def test_nstep_returns_match_a_hand_computation() -> None:
    # episode 1 terminates after 4 steps, episode 2 is cut (truncated) after 3, episode 3
    # holds the two newest transitions
    r = VectorReplay(20, (1,), np.float32, 2, store_masks=False)
    _episodes(r, [[1, 2, 3, 4], [5, 6, 7], [8, 9]], [True, False, False])
    ns = nstep(np.arange(9), r.count, r.capacity, rewards=r.rewards, dones=r.dones,
               first=r.first, n=3, gamma=0.5)
    expected = [  # (return, last transition, discount gamma^K, done)
        (1 + 0.5 * 2 + 0.25 * 3, 2, 0.125, False),
        (2 + 0.5 * 3 + 0.25 * 4, 3, 0.125, True),
        (3 + 0.5 * 4, 3, 0.25, True),
        (4, 3, 0.5, True),
        (5 + 0.5 * 6 + 0.25 * 7, 6, 0.125, False),
        (6 + 0.5 * 7, 6, 0.25, False),          # stops at the cut episode's end
        (7, 6, 0.5, False),
        (8 + 0.5 * 9, 8, 0.25, False),          # stops at the newest transition
        (9, 8, 0.5, False),
    ]
    for i, (ret, last, disc, done) in enumerate(expected):
        assert ns.returns[i] == pytest.approx(ret), i
        assert (ns.last[i], ns.discounts[i], bool(ns.dones[i])) == (last, disc, done), i


def test_nstep_wraps_around_the_circular_buffer() -> None:
    r = VectorReplay(5, (1,), np.float32, 2, store_masks=False)
    _episodes(r, [[1, 2, 3, 4, 5, 6, 7, 8]], [False])  # ids 3..7 remain, in slots 3,4,0,1,2
    ns = nstep(np.array([3, 6]), r.count, r.capacity, rewards=r.rewards, dones=r.dones,
               first=r.first, n=3, gamma=1.0)
    assert ns.returns.tolist() == [4 + 5 + 6, 7 + 8]
    assert ns.last.tolist() == [5 % 5, 7 % 5]


def test_a_sampled_batch_carries_nstep_targets_and_the_last_next_state() -> None:
    r = VectorReplay(20, (1,), np.float32, 2, store_masks=False)
    _episodes(r, [[1, 2, 3, 4], [5, 6, 7], [8, 9]], [True, False, False])
    r.set_n_step(3, 0.5)
    b = r.sample(64, np.random.default_rng(0))
    assert b.discounts is not None
    for s, ret, nxt, disc, done in zip(b.obs[:, 0].tolist(), b.rewards.tolist(),
                                       b.next_obs[:, 0].tolist(), b.discounts.tolist(),
                                       b.dones.tolist(), strict=True):
        ns = nstep(np.array([int(s)]), r.count, r.capacity, rewards=r.rewards,
                   dones=r.dones, first=r.first, n=3, gamma=0.5)
        assert ret == pytest.approx(float(ns.returns[0]))
        assert nxt == int(ns.last[0]) + 0.5 and disc == float(ns.discounts[0])
        assert done == bool(ns.dones[0])
    r.set_n_step(1, 0.5)
    assert r.sample(8, np.random.default_rng(0)).discounts is None


def test_frame_replay_gives_the_same_nstep_batches_as_vector_replay() -> None:
    rng = np.random.default_rng(1)
    frames = rng.integers(0, 255, size=(60, 3, 3), dtype=np.uint8)
    fr = FrameReplay(50, (4, 3, 3), 2, store_masks=False)
    vr = VectorReplay(50, (4, 3, 3), np.uint8, 2, store_masks=False)
    t, start = 0, 0
    for length in (7, 12, 9):
        for k in range(length):
            stack = frames[start + k: start + k + 4]
            nxt = frames[start + k + 1: start + k + 5]
            for rep in (fr, vr):
                rep.add(stack, k % 2, float(t % 3), nxt, k == length - 1 and length != 12,
                        None, k == 0)
            t += 1
        start += length + 4
    for rep in (fr, vr):
        rep.set_n_step(4, 0.9)
    a, b = (rep.sample(32, np.random.default_rng(7)) for rep in (fr, vr))
    for name in ("obs", "next_obs", "rewards", "dones", "discounts", "actions"):
        assert torch.equal(getattr(a, name), getattr(b, name)), name


# --------------------------------------------------------------------- the imitation term
def _batch(labels: list[int], weights: list[float]) -> Batch:
    n = len(labels)
    z = torch.zeros(n)
    return Batch(z, torch.zeros(n, dtype=torch.int64), z, z, torch.zeros(n, dtype=torch.bool),
                 None, torch.zeros(n, dtype=torch.bool), z, torch.tensor(labels),
                 torch.tensor(weights))


def test_the_imitation_term_is_the_documented_formula() -> None:
    q = torch.tensor([[1.0, 2.0, 0.0], [0.5, 0.1, 0.2], [3.0, 0.0, 0.0]], requires_grad=True)
    b = _batch([0, 0, -1], [1.0, 2.0, 0.0])
    # no Q-filter: (1/B) Σ w_i (max_a [Q + m·[a≠a_E]] − Q(a_E)); the unlabelled row adds 0
    term = imitation_term(q, b, 0.5, 0.8, None)
    assert term is not None
    assert float(term.loss.detach()) == pytest.approx(0.5 * (1.0 * 1.8 + 2.0 * 0.5) / 3)
    assert term.labelled == pytest.approx(2 / 3) and term.stepped_aside == 0.0
    term.loss.backward()
    assert q.grad is not None
    assert q.grad[0].tolist() == pytest.approx([-0.5 / 3, 0.5 / 3, 0.0])  # a_E up, rival down
    assert q.grad[2].tolist() == [0.0, 0.0, 0.0]
    # Nair's filter (δ = 0): row 0's own Q prefers action 1, so imitation steps aside there
    term = imitation_term(q.detach(), b, 0.5, 0.8, 0.0)
    assert term is not None
    assert float(term.loss) == pytest.approx(0.5 * (2.0 * 0.5) / 3)
    assert term.stepped_aside == pytest.approx(0.5)
    # a gap δ = 1.5 tolerates row 0's gap of 1
    term = imitation_term(q.detach(), b, 0.5, 0.8, 1.5)
    assert term is not None and term.stepped_aside == 0.0


def test_nothing_to_imitate_adds_nothing() -> None:
    q = torch.zeros(2, 3)
    assert imitation_term(q, _batch([-1, -1], [0.0, 0.0]), 1.0, 0.8, 0.0) is None
    assert imitation_term(q, _batch([1, 2], [0.0, 0.0]), 1.0, 0.8, 0.0) is None  # no trust
    assert imitation_term(q, _batch([1, 2], [1.0, 1.0]), 0.0, 0.8, 0.0) is None  # λ = 0


# --------------------------------------------------------------------- the loop
def test_the_tutor_labels_every_stored_transition_not_only_the_followed_ones() -> None:
    def sometimes(obs: Any) -> int | None:
        return None if abs(obs[0]) < 0.02 else good_cartpole(obs)

    agent = DQN(gym.make("CartPole-v1"), SMALL.replace(imitation=1.0),
                tutor=FakeTutor(sometimes), tau_schedule=Constant(0.3))
    agent.learn(500)
    r = agent.replay
    assert isinstance(r, VectorReplay)
    n = len(r)
    expected = [-1 if (a := sometimes(o)) is None else a for o in r.obs[:n]]
    assert r.labels[:n].tolist() == expected
    assert (r.label_weight[:n] == (r.labels[:n] >= 0)).all()  # FakeTutor's weight: 1
    followed = r.from_tutor[:n]
    assert 0 < followed.sum() < n and (r.labels[:n][~followed] >= 0).any()
    assert agent.pop_metrics()["labelled"] > 0.5


def test_label_weights_are_the_rules_trust_or_uniform() -> None:
    @knowfn.guide(actions=["left", "right"], weight=3.0)
    def heavy(obs: np.ndarray) -> str:
        return "right" if obs[2] > 0 else "left"

    for kind, expected in (("trust", 3.0), ("uniform", 1.0)):
        agent = DQN(gym.make("CartPole-v1"), SMALL.replace(imitation=1.0,
                                                           imitation_weights=kind),
                    tutor=knowfn.Tutor([heavy], seed=3))
        agent.learn(150)  # the warm-up: no evidence yet, the effective weight is the prior
        r = agent.replay
        assert isinstance(r, VectorReplay)
        assert r.label_weight[:len(r)].tolist() == [expected] * len(r), kind


def test_pretraining_runs_its_updates_once_at_the_end_of_the_warm_up() -> None:
    cfg = SMALL.replace(pretrain_updates=30, train_freq=1, imitation=1.0)
    agent = DQN(gym.make("CartPole-v1"), cfg, tutor=FakeTutor(good_cartpole))
    agent.learn(200)
    assert agent.updates == 0
    agent.learn(1)  # step 200 = learning_starts: 30 pre-training updates, then its own
    assert agent.updates == 31
    agent.learn(5)
    assert agent.updates == 36
    plain = DQN(gym.make("CartPole-v1"), cfg)  # no tutor: nothing to pre-train on
    plain.learn(201)
    assert plain.updates == 1


def test_pretraining_imitates_without_the_q_filter_and_later_updates_use_it(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # before the first update the Q-values are a random network's: a filter would step aside
    # on whichever states it happens to rank another action first
    import agents.learner as learner_module

    seen: list[float | None] = []

    def recording(q: Any, batch: Any, coef: float, margin: float, qfilter: float | None) -> Any:
        seen.append(qfilter)
        return imitation_term(q, batch, coef, margin, qfilter)

    monkeypatch.setattr(learner_module, "imitation_term", recording)
    cfg = SMALL.replace(pretrain_updates=30, train_freq=1, imitation=1.0, qfilter=0.0,
                        overlap_update="off")
    agent = DQN(gym.make("CartPole-v1"), cfg, tutor=FakeTutor(good_cartpole))
    agent.learn(206)
    assert seen == [None] * 30 + [0.0] * 6


def test_the_stretch_handover_gives_the_tutor_the_first_tau_share_of_each_episode() -> None:
    cfg = SMALL.replace(handover="stretch", epsilon_start=0.0, epsilon_end=0.0)
    agent = DQN(gym.make("CartPole-v1"), cfg, tutor=FakeTutor(good_cartpole),
                tau_schedule=Constant(0.5))
    agent.learn(600)
    h = agent.history
    assert h.tutor_share[0] == 1.0  # no finished episode yet: the tutor plays it all
    for i in range(1, len(h.episode_lengths)):
        horizon = 0.5 * float(np.mean(h.episode_lengths[max(0, i - 10):i]))
        tutor_steps = round(h.tutor_share[i] * h.episode_lengths[i])
        assert tutor_steps == min(math.ceil(horizon), h.episode_lengths[i]), i


def test_the_transfer_fields_are_checked_and_settable() -> None:
    cfg = DQNConfig().with_overrides(["imitation=0.5", "qfilter=none", "n_step=10",
                                      "pretrain_updates=100", "handover=stretch"])
    assert (cfg.imitation, cfg.qfilter, cfg.n_step, cfg.pretrain_updates, cfg.handover) == (
        0.5, None, 10, 100, "stretch")
    for bad in (["handover=relay"], ["n_step=0"], ["imitation=-1"], ["qfilter=-0.1"],
                ["imitation_weights=votes"]):
        with pytest.raises(ConfigError):
            DQNConfig().with_overrides(bad)
    assert DQNConfig().imitation == 0.0 and DQNConfig.paper().n_step == 1  # textbook, paper
    cpu = DQNConfig.cpu(50_000)
    assert {k: getattr(cpu, k) for k in CPU_TRANSFER} == CPU_TRANSFER
    classic = DQNConfig.classic()
    assert {k: getattr(classic, k) for k in CLASSIC_TRANSFER} == CLASSIC_TRANSFER


def test_resume_with_the_transfer_state_equals_an_uninterrupted_run(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    config = SMALL.replace(total_steps=1200, checkpoint_interval=300, log_interval=200,
                           imitation=1.0, n_step=4, pretrain_updates=20, handover="stretch")

    def go(out: Path, **kw: Any) -> DQN:
        tutor = knowfn.Tutor([_lean], seed=3)
        agent, _ = train(out, gym.make("CartPole-v1"), config, tutor=tutor,
                         env_name="CartPole-v1", progress=False, log=lambda m: None, **kw)
        return agent

    full = go(tmp_path / "full")
    go(tmp_path / "cut", stop_after=700)
    resumed = go(tmp_path / "cut")
    assert resumed.history.episode_returns == full.history.episode_returns
    assert resumed.history.tutor_share == full.history.tutor_share
    for p, q in zip(resumed.q_net.parameters(), full.q_net.parameters(), strict=True):
        assert torch.equal(p, q)
    assert resumed.updates == full.updates
    full_lines = (tmp_path / "full" / "metrics.jsonl").read_text().splitlines()
    cut_lines = (tmp_path / "cut" / "metrics.jsonl").read_text().splitlines()
    assert [_no_sps(x) for x in cut_lines] == [_no_sps(x) for x in full_lines]
    assert any('"imitation_share"' in line for line in full_lines)
    assert main(["report", str(tmp_path / "cut")]) == 0  # the report shows the transfer
    out = capsys.readouterr().out
    assert "knowledge transfer: imitation=1.0, qfilter=0.0, n_step=4" in out
    assert "loss from imitation" in out and "last 10%" in out


@knowfn.guide(actions=["left", "right"])
def _lean(obs: np.ndarray) -> str:
    return "right" if obs[2] > 0 else "left"


def _no_sps(line: str) -> str:
    import json

    record = json.loads(line)
    record.pop("sps", None)
    return json.dumps(record, sort_keys=True)


# --------------------------------------------------------------------- outgrowing the tutor
def _tutor_alone(policy: Any, episodes: int, epsilon: float, seed: int) -> float:
    env, rng, total = gym.make("CartPole-v1"), np.random.default_rng(seed), 0.0
    for i in range(episodes):
        obs, _ = env.reset(seed=seed * 100_003 + i)
        over = False
        while not over:
            a = int(rng.integers(2)) if rng.random() < epsilon else policy(obs)
            obs, r, term, trunc, _ = env.step(a)
            total += float(r)
            over = term or trunc
    return total / episodes


@pytest.mark.slow
def test_the_learned_policy_outgrows_an_angle_only_tutor_on_cartpole() -> None:
    """Bounded form of issue 15's "outgrow an imperfect tutor": the classic preset's transfer
    (imitation with the Q-filter, 5-step returns, pre-training), 6k steps, 2 seeds; the
    learned policy alone and the tutor alone both at epsilon 0.05."""
    learned, tutor = [], []
    for seed in (0, 1):
        cfg = DQNConfig.classic(total_steps=6000, learning_starts=1000, batch_size=64,
                                target_update_interval=250, tau_decay_steps=3000,
                                epsilon_decay_steps=3000, seed=seed)
        agent = DQN(gym.make("CartPole-v1"), cfg, tutor=FakeTutor(angle_only))
        agent.learn()
        learned.append(float(np.mean(agent.evaluate(10, env=gym.make("CartPole-v1")))))
        tutor.append(_tutor_alone(angle_only, 10, 0.05, seed + 1))
    assert np.mean(tutor) < 80, tutor  # the tutor really is imperfect
    assert np.mean(learned) > 2 * np.mean(tutor), (learned, tutor)
