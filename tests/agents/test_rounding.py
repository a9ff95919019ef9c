"""``precision="bf16-rounded"`` (agents/rounding.py): bf16's numbers on fp32 kernels, and its
shortcuts change no number."""

from __future__ import annotations

import contextlib
import copy
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
import pytest
import torch
import torch.nn.functional as F  # noqa: N812
from torch import nn
from torch.overrides import TorchFunctionMode

from agents import DQN, DQNConfig
from agents.config import ConfigError
from agents.networks import NatureCNN
from agents.rounding import ROUNDED, Bf16Rounding
from tests.agents.envs import StackEnv

SMALL = dict(total_steps=200, learning_starts=50, batch_size=16, buffer_size=200,
             target_update_interval=50, train_freq=2)


def round_bf16(x: Any) -> Any:
    """``x`` rounded to bf16 precision if it is a float32 tensor, else ``x`` unchanged."""
    if isinstance(x, torch.Tensor) and x.dtype == torch.float32:
        return x.to(torch.bfloat16).float()
    return x


class _RoundEverything(TorchFunctionMode):
    """The reference: every operand and result of a ROUNDED op rounded, no shortcut."""

    def __torch_function__(self, func: Callable[..., Any], types: Sequence[type],
                           args: Sequence[Any] = (), kwargs: Mapping[str, Any] | None = None
                           ) -> Any:
        kwargs = kwargs or {}
        if func not in ROUNDED:
            return func(*args, **kwargs)
        return round_bf16(func(*(round_bf16(a) for a in args),
                               **{k: round_bf16(v) for k, v in kwargs.items()}))


def _net_and_batch() -> tuple[nn.Module, torch.Tensor]:
    torch.manual_seed(0)
    net = NatureCNN((4, 36, 36), 3)
    x = torch.randint(0, 256, (8, 4, 36, 36), dtype=torch.uint8)
    return net, x


def _q_and_grads(net: nn.Module, x: torch.Tensor, region: Callable[[], Any]
                 ) -> tuple[torch.Tensor, torch.Tensor]:
    net = copy.deepcopy(net)
    with region():
        q = net(x).float()
        with torch.no_grad():  # a second, no-grad forward in the same region (Double DQN's)
            q_again = net(x).float()
    assert torch.equal(q.detach(), q_again)
    (q * torch.arange(1.0, 4.0)).sum().backward()
    return q.detach(), torch.cat([p.grad.flatten() for p in net.parameters()])


def test_rounded_q_values_are_bf16_autocasts_and_differ_from_fp32s_by_bf16s_rounding() -> None:
    net, x = _net_and_batch()
    with torch.no_grad():
        q32 = net(x)
        with torch.autocast("cpu", torch.bfloat16):
            q16 = net(x).float()
        with Bf16Rounding():
            qr = net(x)
    scale = float(q32.abs().max())
    off_fp32 = float((qr - q32).abs().max()) / scale
    off_bf16 = float((qr - q16).abs().max()) / scale
    assert qr.dtype == torch.float32
    assert off_fp32 > 1e-4  # it does round: fp32 alone would agree to ~1e-7
    assert off_bf16 <= max(0.25 * off_fp32, 1e-6)  # much nearer autocast than fp32
    assert off_fp32 < 0.02


def test_the_shortcuts_give_the_reference_roundings_numbers_forward_and_backward() -> None:
    net, x = _net_and_batch()
    q_ref, g_ref = _q_and_grads(net, x, _RoundEverything)
    q, g = _q_and_grads(net, x, Bf16Rounding)
    _, g32 = _q_and_grads(net, x, contextlib.nullcontext)
    assert torch.equal(q, q_ref) and torch.equal(g, g_ref)
    assert not torch.equal(g, g32)  # the gradients are rounded too


def _grads(fn: Callable[[], torch.Tensor], region: Callable[[], Any],
           params: list[torch.Tensor]) -> list[torch.Tensor]:
    for p in params:
        p.grad = None
    with region():
        out = fn()
    (out * torch.linspace(0.3, 1.7, out.shape[-1])).sum().backward()
    return [p.grad.clone() for p in params if p.grad is not None]


def test_each_use_of_a_skipped_or_cached_tensor_still_rounds_its_gradient() -> None:
    """A rounded result read by two layers (a dueling head's features), overlapping pooling
    windows: what the shortcuts skip is the values' rounding, never the gradient's, so the
    numbers are the reference's."""
    torch.manual_seed(0)
    x, w0 = torch.randn(16, 32), nn.Parameter(torch.randn(24, 32) / 5)
    w1, w2 = nn.Parameter(torch.randn(8, 24) / 5), nn.Parameter(torch.randn(8, 24) / 5)

    def fan_out() -> torch.Tensor:
        h = torch.relu(F.linear(x, w0))
        return F.linear(h, w1) * 0.7 + F.linear(h, w2) * 1.3

    img, c0 = torch.randn(4, 3, 17, 17), nn.Parameter(torch.randn(6, 3, 3, 3) / 4)
    c1 = nn.Parameter(torch.randn(5, 6, 3, 3) / 4)

    def pool() -> torch.Tensor:
        h = F.max_pool2d(torch.relu(F.conv2d(img, c0)), 3, 2)
        return F.conv2d(h, c1).flatten(1)

    for fn, params in ((fan_out, [w0, w1, w2]), (pool, [c0, c1])):
        mine, ref = _grads(fn, Bf16Rounding, params), _grads(fn, _RoundEverything, params)
        assert len(mine) == len(params)
        assert all(torch.equal(a, b) for a, b in zip(mine, ref, strict=True)), fn.__name__


def test_a_parameter_read_twice_sums_its_gradient_as_autocast_does() -> None:
    """Autocast casts a weight once per region and sums the bf16 gradients of its uses before
    the cast back (one rounding of the sum); the cached rounded parameter does the same, so
    its gradient is autocast's (within the kernels' order of summation), nearer than fp32's
    and than rounding each use apart."""
    torch.manual_seed(0)
    ws, xs = nn.Parameter(torch.randn(12, 12) / 4), torch.randn(6, 12)

    def shared() -> torch.Tensor:
        return F.linear(torch.relu(F.linear(xs, ws)), ws)

    def off(region: Callable[[], Any]) -> float:
        (g,), (a,) = _grads(shared, region, [ws]), _grads(shared, autocast, [ws])
        return float((g - a).norm() / a.norm())

    def autocast() -> Any:
        return torch.autocast("cpu", torch.bfloat16)

    assert off(Bf16Rounding) <= 0.25 * min(off(contextlib.nullcontext), off(_RoundEverything))


def test_an_in_place_change_voids_a_tensors_exact_mark() -> None:
    # the result of a rounded op is marked exact; changed in place afterwards, it is rounded
    # again before the next op reads it
    w = torch.randn(5, 5)
    a = torch.randn(3, 5)
    with Bf16Rounding():
        h = torch.nn.functional.linear(a, w)
        h.add_(1e-3)  # no longer exact in bf16
        out = torch.nn.functional.linear(h, w)
    with _RoundEverything():
        h2 = torch.nn.functional.linear(a, w)
        h2.add_(1e-3)
        ref = torch.nn.functional.linear(h2, w)
    assert torch.equal(out, ref)


def test_a_parameter_changed_between_two_forwards_of_one_region_is_rounded_afresh() -> None:
    lin = nn.Linear(4, 2)
    x = torch.randn(3, 4)
    with Bf16Rounding():
        first = lin(x)
        with torch.no_grad():
            lin.weight.mul_(1.5)
        second = lin(x)
    with _RoundEverything():
        ref = lin(x)
    assert torch.equal(second, ref) and not torch.equal(first, second)


def test_other_dtypes_and_ops_pass_untouched() -> None:
    x = torch.randn(4, 4, dtype=torch.float64)
    y = torch.randn(7)
    plain64, plain_sum = x @ x, y + 1e-3
    with Bf16Rounding():
        assert torch.equal(x @ x, plain64)  # float64: not rounded
        assert torch.equal(y + 1e-3, plain_sum)  # an op outside ROUNDED: not rounded
    assert round_bf16(3) == 3


def _agent(**kw: object) -> DQN:
    return DQN(StackEnv(length=40), DQNConfig(**{**SMALL, **kw}))  # type: ignore[arg-type]


def test_a_bf16_rounded_agent_trains_in_fp32_with_bf16s_rounding_and_says_so() -> None:
    agent = _agent(precision="bf16-rounded")
    assert agent.learner.rounded and not agent.bf16
    shadow = agent.learner.target_bf16  # the bf16 copy's numbers, in float32
    assert shadow is not None
    for s, t in zip(shadow.parameters(), agent.target_net.parameters(), strict=True):
        assert s.dtype == torch.float32 and torch.equal(s, t.to(torch.bfloat16).float())
    assert agent.speed.precision == "bf16-rounded"
    assert "precision=bf16-rounded" in agent.speed.precision_why
    agent.learn(200)
    assert agent.updates > 0 and np.isfinite(agent.pop_metrics()["loss"])
    assert all(p.dtype == torch.float32 for p in agent.q_net.parameters())
    fp32 = _agent(precision="fp32")
    fp32.learn(200)
    assert not all(torch.equal(a, b) for a, b in zip(agent.q_net.parameters(),
                                                     fp32.q_net.parameters(), strict=True))
    for s, t in zip(shadow.parameters(), agent.target_net.parameters(), strict=True):
        assert torch.equal(s, t.to(torch.bfloat16).float())  # refreshed at each target copy


def test_one_update_is_bf16s_update_far_closer_than_fp32s() -> None:
    """The point of the mode: one Learner.step under bf16-rounded computes bf16's loss,
    TD target and gradients (up to the kernels' order of summation), where fp32 is ~10-100x
    further off; the target included (its bf16 copy's weights, not the fp32 weights)."""
    from agents.batch import Batch
    from agents.learner import Learner

    torch.manual_seed(0)
    g = torch.Generator().manual_seed(0)
    shape, n = (4, 36, 36), 16
    batch = Batch(obs=torch.randint(0, 256, (n, *shape), dtype=torch.uint8, generator=g),
                  actions=torch.randint(0, 3, (n,), generator=g),
                  rewards=torch.rand(n, generator=g),
                  next_obs=torch.randint(0, 256, (n, *shape), dtype=torch.uint8, generator=g),
                  dones=torch.zeros(n, dtype=torch.bool), next_mask=None,
                  from_tutor=torch.zeros(n, dtype=torch.bool))
    net0 = NatureCNN(shape, 3)
    with torch.no_grad():
        target = {k: v * (1 + 0.05 * torch.randn_like(v)) for k, v in net0.state_dict().items()}
    out = {}
    for precision in ("fp32", "bf16", "bf16-rounded"):
        learner = Learner(copy.deepcopy(net0), DQNConfig(precision=precision),
                          bf16=precision == "bf16", obs_shape=shape, obs_dtype=np.dtype(np.uint8),
                          rounded=precision == "bf16-rounded")
        learner.target_net.load_state_dict(target)
        learner.sync_target(copy_online=False)
        learner.adam_step = lambda: None  # type: ignore[method-assign]
        learner.step(batch, 0.0, 0)
        out[precision] = (learner.next_target(batch),
                          torch.cat([p.grad.flatten() for p in learner.q_net.parameters()]))

    def off(a: torch.Tensor, b: torch.Tensor) -> float:
        return float((a - b).norm() / b.norm())

    for i in (0, 1):  # the TD target's Q(s', .), the gradient
        assert off(out["bf16-rounded"][i], out["bf16"][i]) <= 0.25 * off(out["fp32"][i],
                                                                         out["bf16"][i])


def test_a_bf16_rounded_run_resumes_exactly(tmp_path) -> None:
    a = _agent(precision="bf16-rounded")
    a.learn(120)
    a.save(tmp_path / "a.pt")
    a.learn(80)
    b = _agent(precision="bf16-rounded")
    b.restore(tmp_path / "a.pt")
    b.learn(80)
    for x, y in zip(a.q_net.parameters(), b.q_net.parameters(), strict=True):
        assert torch.equal(x, y)


def test_an_unknown_precision_lists_the_four() -> None:
    with pytest.raises(ConfigError, match=r"'bf16-rounded'.*got 'bf16_rounded'"):
        DQNConfig(precision="bf16_rounded")
