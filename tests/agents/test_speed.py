"""The update's speed settings (precision, channels_last, fused Adam, update threads) compute
the same thing as the plain fp32 update. Speed itself is measured by bench/sps.py, not here."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
import torch.nn.functional as F  # noqa: N812

from agents import DQN, DQNConfig
from agents.config import ConfigError
from agents.dqn import cpu_has_native_bf16
from agents.networks import NatureCNN
from tests.agents.envs import StackEnv

SMALL = dict(total_steps=200, learning_starts=50, batch_size=16, buffer_size=200,
             target_update_interval=50, train_freq=2)


def _agent(**kw: object) -> DQN:
    return DQN(StackEnv(length=40), DQNConfig(**{**SMALL, **kw}))  # type: ignore[arg-type]


def test_speed_fields_are_validated() -> None:
    with pytest.raises(ConfigError, match="precision"):
        DQNConfig(precision="fp16")
    with pytest.raises(ConfigError, match="update_threads"):
        DQNConfig(update_threads=-1)
    o = DQNConfig().with_overrides(["precision=fp32", "channels_last=false",
                                    "fused_adam=false", "update_threads=2"])
    assert (o.precision, o.channels_last, o.fused_adam, o.update_threads) == (
        "fp32", False, False, 2)


def test_auto_precision_is_bf16_for_cnns_only() -> None:
    assert not DQN(gym.make("CartPole-v1"), DQNConfig()).bf16  # an MLP gains nothing
    assert _agent().bf16 == cpu_has_native_bf16()
    assert _agent(precision="bf16").bf16 and not _agent(precision="fp32").bf16
    fp32 = _agent(precision="fp32")
    assert fp32.q_net.features[0].weight.is_contiguous(memory_format=torch.channels_last)
    assert fp32.optimizer.defaults["fused"]


def test_nature_cnn_folded_scaling_equals_the_textbook_forward() -> None:
    torch.manual_seed(0)
    net = NatureCNN((4, 36, 36), 3)
    x = torch.randint(0, 256, (5, 4, 36, 36), dtype=torch.uint8)
    reference = net.head(net.features(x.float() / 255.0))
    torch.testing.assert_close(net(x), reference, rtol=1e-5, atol=1e-6)
    net_cl = NatureCNN((4, 36, 36), 3).to(memory_format=torch.channels_last)
    net_cl.load_state_dict(net.state_dict())
    torch.testing.assert_close(net_cl(x), reference, rtol=1e-5, atol=1e-6)


def _loss_and_grad(agent: DQN, bf16: bool) -> tuple[float, torch.Tensor, torch.Tensor]:
    b = agent.replay.sample(16, np.random.default_rng(3))
    agent.q_net.zero_grad(set_to_none=True)
    with torch.autocast("cpu", torch.bfloat16, enabled=bf16):
        q = agent.q_net(b.obs).float()
        with torch.no_grad():
            nxt = agent.target_net(b.next_obs).float()
    target = b.rewards + 0.99 * torch.where(b.dones, 0.0, nxt.max(1).values)
    loss = F.smooth_l1_loss(q.gather(1, b.actions.unsqueeze(1)).squeeze(1), target)
    loss.backward()
    grad = torch.cat([p.grad.flatten() for p in agent.q_net.parameters()
                      if p.grad is not None])
    return float(loss.detach()), q.detach(), grad


def test_bf16_update_is_finite_and_close_to_fp32_on_a_fixed_batch() -> None:
    agent = _agent(precision="fp32")
    agent.learn(120)  # some updates, so Q is not all init noise
    l32, q32, g32 = _loss_and_grad(agent, bf16=False)
    l16, q16, g16 = _loss_and_grad(agent, bf16=True)
    assert np.isfinite(l16) and abs(l16 - l32) <= 0.1 * abs(l32)
    assert float((q16 - q32).abs().max()) <= 0.02 * float(q32.abs().max()) + 1e-3
    assert float(F.cosine_similarity(g16, g32, dim=0)) > 0.995


def test_bf16_agent_trains_and_its_target_shadow_follows_the_target() -> None:
    agent = _agent(precision="bf16")
    assert agent._target_bf16 is not None
    agent.learn(200)
    assert agent.updates > 0 and np.isfinite(agent.pop_metrics()["loss"])
    for shadow, full in zip(agent._target_bf16.parameters(), agent.target_net.parameters(),
                            strict=True):
        assert shadow.dtype == torch.bfloat16
        assert torch.equal(shadow, full.to(torch.bfloat16))


@pytest.mark.parametrize("settings", [
    dict(precision="bf16"), dict(precision="fp32", channels_last=True, fused_adam=True),
    dict(precision="fp32", update_threads=1)])
def test_speed_modes_are_reproducible_and_resume_exactly(settings: dict, tmp_path) -> None:
    a = _agent(**settings)
    a.learn(120)
    a.save(tmp_path / "a.pt")
    a.learn(80)
    b = _agent(**settings)
    b.restore(tmp_path / "a.pt")
    b.learn(80)
    c = _agent(**settings)
    c.learn(200)
    for x, y, z in zip(a.q_net.parameters(), b.q_net.parameters(), c.q_net.parameters(),
                       strict=True):
        assert torch.equal(x, y) and torch.equal(x, z)
    assert a.updates == b.updates == c.updates


def test_update_threads_restores_the_callers_setting() -> None:
    before = torch.get_num_threads()
    agent = _agent(precision="fp32", update_threads=before + 1)
    agent.learn(80)
    assert agent.updates > 0 and torch.get_num_threads() == before


def test_learn_flushes_denormals_while_it_runs_and_restores_the_setting() -> None:
    from agents.dqn import flush_denormal_is_on

    seen: list[bool] = []

    def probe(a: DQN, *rest: object) -> None:
        seen.append(flush_denormal_is_on())

    assert not flush_denormal_is_on()
    _agent().learn(80, on_episode=probe)
    assert seen and all(seen) and not flush_denormal_is_on()
    seen.clear()
    _agent(flush_denormal=False).learn(80, on_episode=probe)
    assert seen and not any(seen)
    torch.set_flush_denormal(True)  # the caller's own choice survives
    try:
        _agent().learn(40)
        assert flush_denormal_is_on()
    finally:
        torch.set_flush_denormal(False)
