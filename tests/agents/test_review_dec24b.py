"""The agents review of 2026-12-24 (round 8): a passed replay buffer is used (it was silently
replaced), a target never copied within the run is warned about, the performance gate's
handover is marked when the budget is spent, pre-training runs with a short warm-up, presets
honour a decay fraction, bad step observations / infos are EnvErrors, schedule names get the
field and a suggestion, ``act`` keeps to its own RNG, ``evaluate``'s arguments are checked,
``DQN.load`` takes the q_network, and masks follow ``config.use_masks``."""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch import nn

import knowfn
from agents import DQN, DQNConfig
from agents.errors import ConfigError, EnvError
from agents.overrides import RunLengthWarning, run_length_problems
from agents.replay import VectorReplay
from tests.agents.fakes import CARTPOLE_RULES, FakeTutor, good_cartpole


def _cfg(**kw: Any) -> DQNConfig:
    base: dict[str, Any] = dict(total_steps=400, learning_starts=100, batch_size=16,
                                mlp_hidden=(16,), buffer_size=1000, target_update_interval=100,
                                log_interval=100, seed=3)
    base.update(kw)
    return DQNConfig(**base)


def _weights(agent: DQN) -> torch.Tensor:
    return torch.cat([p.detach().flatten() for p in agent.q_net.parameters()])


def test_a_passed_replay_buffer_is_the_one_used_and_must_fit() -> None:
    env = gym.make("CartPole-v1")
    mine = VectorReplay(1000, (4,), np.float32, 2, store_masks=False)
    agent = DQN(env, _cfg(), replay=mine)
    assert agent.replay is mine          # was: an empty buffer is falsy, and was replaced
    agent.learn(50)
    assert len(mine) == 50
    bad = [(VectorReplay(1000, (3,), np.float32, 2), r"obs_shape is \(3,\)"),
           (VectorReplay(1000, (4,), np.float32, 3), "n_actions is 3"),
           (VectorReplay(8, (4,), np.float32, 2), "capacity 8 is below batch_size=16")]
    for replay, match in bad:
        with pytest.raises(ConfigError, match=rf"replay= does not fit this agent: .*{match}"):
            DQN(env, _cfg(), replay=replay)
    no_masks = VectorReplay(1000, (4,), np.float32, 2, store_masks=False)
    with pytest.raises(ConfigError, match="does not store masks"):
        DQN(env, _cfg(), tutor=FakeTutor(good_cartpole), replay=no_masks)
    with pytest.raises(ConfigError, match=r"replay= takes an agents\.replay\.ReplayBuffer"):
        DQN(env, _cfg(), replay=[])  # type: ignore[arg-type]


def test_a_target_network_never_copied_within_the_run_is_warned_about() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RunLengthWarning)
        late = _cfg(total_steps=1500, learning_starts=250, target_update_interval=2000)
    problems = run_length_problems(late.resolved())
    assert any("target_update_interval=2,000: the first target copy would come at step "
               "2,000" in p for p in problems)
    assert not any("target_update_interval" in p for p in run_length_problems(_cfg()))
    with pytest.warns(RunLengthWarning, match="target_update_interval"):
        DQN(gym.make("CartPole-v1"), _cfg(target_update_interval=5000))


def test_the_performance_gate_marks_the_handover_only_when_its_budget_is_spent(
        tmp_path: Any) -> None:
    rules = tmp_path / "cp.yaml"
    rules.write_text(CARTPOLE_RULES)
    tutor = knowfn.Tutor(knowfn.load_rules(rules))
    agent = DQN(gym.make("CartPole-v1"), _cfg(total_steps=1200, learning_starts=200,
                                              tau_schedule="performance",
                                              tau_decay_steps=800), tutor=tutor)
    marked: list[int] = []
    real = tutor.mark_handover

    def spy() -> None:
        marked.append(agent.step)
        real()

    tutor.mark_handover = spy  # type: ignore[method-assign]
    agent.learn()
    # the gate's tau is 0 on agent-led episodes from the start; its budget (linear 1 → 0
    # over 800 steps) runs out at step 800: the mark comes then, not at the first such episode
    assert marked and marked[0] >= 800


def test_pre_training_runs_when_the_warm_up_is_shorter_than_a_minibatch() -> None:
    env = gym.make("CartPole-v1")
    for starts in (0, 10):
        agent = DQN(env, _cfg(learning_starts=starts, pretrain_updates=50),
                    tutor=FakeTutor(good_cartpole))
        agent.learn()
        plain = DQN(env, _cfg(learning_starts=starts), tutor=FakeTutor(good_cartpole))
        plain.learn()
        # (it was: no pre-training at all) less the plain agent's update at step 15, where
        # its replay reaches a minibatch: the pre-trained one makes none before step 16's
        # pre-training (tests/agents/test_transfer_review_dec25.py)
        before = sum(1 for t in range(starts, 16) if t % plain.config.train_freq == 0
                     and t + 1 >= plain.config.batch_size)
        assert before == 1
        assert agent.updates == plain.updates + 50 - before


def test_presets_honour_a_decay_fraction_given_without_steps() -> None:
    assert DQNConfig.cpu(tau_decay_fraction=0.2).resolved().tau_decay_steps == 20_000
    assert DQNConfig.cpu().resolved().tau_decay_steps == 50_000
    assert DQNConfig.cpu(tau_decay_fraction=0.2, tau_decay_steps=7).resolved() \
        .tau_decay_steps == 7
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RunLengthWarning)
        paper = DQNConfig.paper(total_steps=100_000, epsilon_decay_fraction=0.5)
    assert paper.resolved().epsilon_decay_steps == 50_000
    assert DQNConfig.atari(tau_decay_fraction=0.5).resolved().tau_decay_steps == 5_000_000


class _Wrong(gym.Wrapper[Any, Any, Any, Any]):
    def __init__(self, env: Any, what: str) -> None:
        super().__init__(env)
        self.what = what

    def step(self, action: Any) -> Any:
        obs, r, term, trunc, info = self.env.step(action)
        return (obs[:3], r, term, trunc, info) if self.what == "obs" else \
            (obs, r, term, trunc, None)


def test_a_wrong_step_observation_or_info_is_an_env_error() -> None:
    with pytest.raises(EnvError, match=r"step\(\)'s observation"):
        DQN(_Wrong(gym.make("CartPole-v1"), "obs"), _cfg()).learn(20)
    with pytest.raises(EnvError, match=r"step\(\) returned info NoneType"):
        DQN(_Wrong(gym.make("CartPole-v1"), "info"), _cfg()).learn(20)


def test_schedule_names_are_checked_with_the_field_and_a_suggestion() -> None:
    env = gym.make("CartPole-v1")
    with pytest.raises(ConfigError, match=r"unknown epsilon_schedule 'cosin' — did you mean "
                                          r"'cosine'\?"):
        DQN(env, _cfg(epsilon_schedule="cosin"))
    with pytest.raises(ConfigError, match="unknown tau_schedule 'linera'"):
        DQN(env, _cfg(tau_schedule="linera"))
    with pytest.raises(ConfigError, match="epsilon_schedule='performance' is a tutoring gate"):
        DQN(env, _cfg(epsilon_schedule="performance"))


def test_act_between_learn_calls_does_not_change_the_run() -> None:
    def run(with_act: bool) -> torch.Tensor:
        agent = DQN(gym.make("CartPole-v1"), _cfg())
        agent.learn(200)
        if with_act:
            for _ in range(5):
                agent.act(np.zeros(4, np.float32), epsilon=0.5)
        agent.learn(200)
        return _weights(agent)

    assert torch.equal(run(True), run(False))


def test_evaluate_checks_seed_and_max_episode_steps() -> None:
    agent = DQN(gym.make("CartPole-v1"), _cfg())
    for kw, match in (({"seed": -1}, "seed"), ({"seed": 1.5}, "seed"),
                      ({"max_episode_steps": 0}, "max_episode_steps"),
                      ({"max_episode_steps": 2.5}, "max_episode_steps")):
        with pytest.raises(ConfigError, match=rf"evaluate\({match}=\.\.\.\) takes a whole"):
            agent.evaluate(1, **kw)
    assert len(agent.evaluate(1, seed=4, max_episode_steps=5)) == 1


def test_load_takes_the_q_network_an_agent_was_trained_with(tmp_path: Any) -> None:
    env = gym.make("CartPole-v1")

    def factory(space: Any, n: int) -> nn.Module:
        return nn.Sequential(nn.Linear(4, 8), nn.Tanh(), nn.Linear(8, n))

    agent = DQN(env, _cfg(), q_network=factory)
    agent.learn(150)
    agent.save(tmp_path / "custom.pt")
    with pytest.raises(Exception, match=r"DQN.load\(path, q_network=the same factory\)"):
        DQN.load(tmp_path / "custom.pt", env=env)
    loaded = DQN.load(tmp_path / "custom.pt", env=env, q_network=factory)
    assert torch.equal(_weights(loaded), _weights(agent))


def test_masks_in_act_and_evaluate_follow_the_config_by_default() -> None:
    env = gym.make("CartPole-v1")
    tutor = FakeTutor(good_cartpole, forbid=lambda obs: [0])  # forbids "left" everywhere
    masked = DQN(env, _cfg(), tutor=tutor)
    unmasked = DQN(env, _cfg(use_masks=False), tutor=tutor)
    obs = np.zeros(4, np.float32)
    assert all(masked.act(obs, epsilon=1.0) == 1 for _ in range(20))
    seen = {unmasked.act(obs, epsilon=1.0) for _ in range(40)}
    assert seen == {0, 1}                                 # trained without masks: none
    assert all(unmasked.act(obs, epsilon=1.0, use_masks=True) == 1 for _ in range(20))
