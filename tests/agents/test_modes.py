"""Train and eval mode for a user's Q-network (``agents.networks.infer``): BatchNorm acts on
one state, the learned policy alone is deterministic, the update's forward trains, and the
default networks are never touched (their numbers cannot move)."""

from __future__ import annotations

import multiprocessing as mp
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch import nn

from agents import DQN, DQNConfig, speed
from agents import overlap as ov
from agents.networks import default_q_network, infer, is_modal
from tests.agents.envs import StackEnv


def _mlp(space: Any, n: int) -> nn.Module:
    return nn.Sequential(nn.Linear(space.shape[0], 32), nn.BatchNorm1d(32), nn.ReLU(),
                         nn.Dropout(0.5), nn.Linear(32, n))


class _Scale(nn.Module):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x.float() / 255.0


def _cnn(space: Any, n: int) -> nn.Module:
    return nn.Sequential(_Scale(), nn.Conv2d(4, 8, 8, stride=4), nn.BatchNorm2d(8), nn.ReLU(),
                         nn.Flatten(), nn.Linear(8 * 8 * 8, n))


def _dropout_cnn(space: Any, n: int) -> nn.Module:
    return nn.Sequential(_Scale(), nn.Conv2d(4, 8, 8, stride=4), nn.ReLU(), nn.Flatten(),
                         nn.Dropout(0.3), nn.Linear(8 * 8 * 8, n))


def _running_mean(net: nn.Module) -> torch.Tensor:
    bn = next(m for m in net.modules() if isinstance(m, nn.BatchNorm1d | nn.BatchNorm2d))
    assert bn.running_mean is not None
    return bn.running_mean.clone()


def test_batchnorm_and_dropout_train_and_act() -> None:
    env = gym.make("CartPole-v1")
    agent = DQN(env, DQNConfig(total_steps=400, learning_starts=100, batch_size=32,
                               train_freq=1, target_update_interval=50, seed=0),
                q_network=_mlp)
    # building the agent checks the network on a batch: that moves no statistics
    assert torch.count_nonzero(_running_mean(agent.q_net)) == 0
    agent.learn()  # acting is a batch of one: BatchNorm in train mode refuses it
    assert agent.updates == 300 and agent.q_net.training
    assert torch.count_nonzero(_running_mean(agent.q_net)) > 0  # the updates trained it
    obs, _ = env.reset(seed=1)
    first = agent.q_values(obs)
    for _ in range(5):  # the policy alone has no Dropout: the same Q-values every time
        assert (agent.q_values(obs) == first).all()
    assert agent.q_net.training
    assert len(agent.evaluate(episodes=1)) == 1


def test_infer_uses_eval_mode_and_restores_train_mode_even_on_errors() -> None:
    net = _mlp(gym.spaces.Box(-1, 1, (4,)), 2)
    x = torch.randn(1, 4)
    with torch.no_grad():
        # training's forwards: BatchNorm on its running statistics (a batch of one works),
        # Dropout (a NoisyNet's noise alike) as the network's mode says: on
        noisy = {tuple(infer(net, x).flatten().tolist()) for _ in range(20)}
        # the learned policy alone: the whole network in eval mode, deterministic
        alone = {tuple(infer(net, x, policy=True).flatten().tolist()) for _ in range(5)}
    assert len(noisy) > 1 and len(alone) == 1
    assert is_modal(net) and all(m.training for m in net.modules())

    class Boom(nn.Module):
        def forward(self, x: torch.Tensor) -> torch.Tensor:
            assert not self.training
            raise RuntimeError("boom")

    boom = nn.Sequential(Boom())
    with pytest.raises(RuntimeError, match="boom"):
        infer(boom, x, policy=True)
    assert all(m.training for m in boom.modules())  # put back


def test_default_networks_are_mode_free_and_left_alone() -> None:
    image = gym.spaces.Box(0, 255, (4, 84, 84), np.uint8)
    vector = gym.spaces.Box(-1, 1, (4,))
    for space, dueling in ((image, False), (image, True), (vector, False), (vector, True)):
        net = default_q_network(space, 4, dueling=dueling, mlp_hidden=(16,))
        assert not is_modal(net), (space, dueling)

    class Mine(nn.Module):  # a class of the user's own may read self.training
        def __init__(self) -> None:
            super().__init__()
            self.f = nn.Linear(4, 2)

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            out: torch.Tensor = self.f(x)
            return out

    assert is_modal(Mine())


_IMAGES = DQNConfig(total_steps=200, learning_starts=40, batch_size=16, buffer_size=300,
                    target_update_interval=40, train_freq=4, seed=1, overlap_update="on")


@pytest.mark.skipif(not ov.available(), reason="needs the fork start method")
def test_a_batchnorm_network_overlapped_equals_in_process(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The forked child's acting copies carry BatchNorm's statistics (state_dict buffers):
    the same numbers as the in-process (deferred) schedule."""
    forked = DQN(StackEnv(length=40), _IMAGES, q_network=_cnn)
    forked.learn()
    assert forked.speed.update == "forked" and not mp.active_children()
    monkeypatch.setattr(speed, "free_cores_cached", lambda: 1.0)
    busy = DQN(StackEnv(length=40), _IMAGES.replace(overlap_update="auto"), q_network=_cnn)
    busy.learn()
    assert busy.speed.update == "in-process"
    assert forked.history.episode_returns == busy.history.episode_returns
    assert forked.updates == busy.updates > 0
    for p, q in zip(forked.q_net.state_dict().values(), busy.q_net.state_dict().values(),
                    strict=True):
        assert torch.equal(p, q)


def test_auto_does_not_fork_a_network_that_draws_random_numbers(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Forked, Dropout would draw in two processes and a run would depend on the load; in
    one process a seeded run replays exactly."""
    monkeypatch.setattr(speed, "free_cores_cached", lambda: 2.0)  # a core free: auto forks
    runs = []
    for _ in range(2):
        agent = DQN(StackEnv(length=40), _IMAGES.replace(overlap_update="auto"),
                    q_network=_dropout_cnn)
        agent.learn()
        assert agent.learner.draws_random and agent.speed.update == "in-process"
        assert "draws random numbers" in agent.speed.update_why
        runs.append(agent)
    assert runs[0].history.episode_returns == runs[1].history.episode_returns
    for p, q in zip(runs[0].q_net.state_dict().values(), runs[1].q_net.state_dict().values(),
                    strict=True):
        assert torch.equal(p, q)
    plain = DQN(StackEnv(length=40), _IMAGES.replace(overlap_update="auto"))
    plain.learn(60)
    assert not plain.learner.draws_random and plain.speed.update == "forked"


def test_a_forward_that_draws_only_with_a_gradient_is_found() -> None:
    from agents.networks import draws_random

    class GradOnlyDropout(nn.Module):
        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return nn.functional.dropout(x, 0.5, self.training and torch.is_grad_enabled())

    space = gym.spaces.Box(-1, 1, (4,))
    net = nn.Sequential(nn.Linear(4, 8), GradOnlyDropout(), nn.Linear(8, 2))
    state = torch.random.get_rng_state()
    assert draws_random(net, (4,), np.dtype(np.float32))
    assert torch.equal(state, torch.random.get_rng_state())  # (left as it was)
    assert not draws_random(default_q_network(space, 2, dueling=False, mlp_hidden=(8,)),
                            (4,), np.dtype(np.float32))


def test_batchnorm_without_running_statistics_is_refused_when_the_agent_is_built() -> None:
    from agents import EnvError

    def factory(space: Any, n: int) -> nn.Module:
        return nn.Sequential(nn.Linear(4, 8), nn.BatchNorm1d(8, track_running_stats=False),
                             nn.Linear(8, n))

    with pytest.raises(EnvError, match=r"cannot take a batch of one observation.*"
                                       r"track_running_stats=True"):
        DQN(gym.make("CartPole-v1"), DQNConfig(total_steps=300, learning_starts=100,
                                               target_update_interval=50), q_network=factory)
