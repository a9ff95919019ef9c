"""The update's speed settings (precision, channels_last, fused Adam, update threads) compute
the same thing as the plain fp32 update. Speed itself is measured by bench/sps.py, not here."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
import torch.nn.functional as F  # noqa: N812

from agents import DQN, DQNConfig, speed
from agents.config import ConfigError
from agents.learner import clip_grad_norm, cpu_has_native_bf16, flush_denormal_is_on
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
        "fp32", "off", False, 2)
    assert DQNConfig(channels_last=True).channels_last == "on"  # older run folders
    with pytest.raises(ConfigError, match="channels_last"):
        DQNConfig(channels_last="maybe")


def test_auto_precision_is_bf16_for_cnns_only() -> None:
    assert not DQN(gym.make("CartPole-v1"), DQNConfig()).bf16  # an MLP gains nothing
    assert _agent().bf16 == cpu_has_native_bf16()
    assert _agent(precision="bf16").bf16 and not _agent(precision="fp32").bf16
    fp32 = _agent(precision="fp32", channels_last="on")
    assert fp32.q_net.features[0].weight.is_contiguous(memory_format=torch.channels_last)
    nchw = _agent(precision="fp32", channels_last="off")
    assert not nchw.q_net.features[0].weight.is_contiguous(memory_format=torch.channels_last)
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
    shadow_net = agent.learner.target_bf16
    assert shadow_net is not None
    agent.learn(200)
    assert agent.updates > 0 and np.isfinite(agent.pop_metrics()["loss"])
    for shadow, full in zip(shadow_net.parameters(), agent.target_net.parameters(),
                            strict=True):
        assert shadow.dtype == torch.bfloat16
        assert torch.equal(shadow, full.to(torch.bfloat16))


@pytest.mark.parametrize("settings", [
    dict(precision="bf16"), dict(precision="fp32", channels_last="on", fused_adam=True),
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


# --- detection and measured choices (agents.speed) ------------------------------------------

def _cpu(flags: str, model: str = "Test CPU") -> speed.CpuInfo:
    return speed.CpuInfo(model=model, flags=frozenset(flags.split()), cores=2)


XEON = "fpu sse2 avx avx2 fma avx512f avx512dq avx512bw avx512vl"  # no bf16, no AMX
EPYC = XEON + " avx512_bf16"


@pytest.mark.parametrize(("flags", "bf16"), [(XEON, False), (EPYC, True),
                                             (XEON + " amx_bf16 amx_tile", True)])
def test_auto_precision_follows_the_cpu_flags_not_torchs_bf16_query(
        monkeypatch: pytest.MonkeyPatch, flags: str, bf16: bool) -> None:
    # torch says "supported" on any AVX-512 core (oneDNN emulates bf16 there)
    monkeypatch.setattr(torch.ops.mkldnn, "_is_mkldnn_bf16_supported", lambda: True,
                        raising=False)
    monkeypatch.setattr(speed, "cpu_info", lambda: _cpu(flags))
    agent = _agent()
    assert agent.bf16 is bf16 and agent.speed.precision == ("bf16" if bf16 else "fp32")
    assert cpu_has_native_bf16() is bf16
    assert ("no avx512_bf16" in agent.speed.describe()) is not bf16


def test_the_default_knowfn_train_uses_fp32_without_native_bf16_and_says_why(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path,
        capsys: pytest.CaptureFixture[str]) -> None:
    from knowfn.cli import main

    for flags, expected in ((XEON, "speed on Test CPU: fp32 (the CPU has no avx512_bf16"),
                            (EPYC, "speed on Test CPU: bf16 (the CPU has native bf16)")):
        monkeypatch.setattr(speed, "cpu_info", lambda flags=flags: _cpu(flags))
        out = tmp_path / flags[-6:]
        assert main(["train", "--env", "breakout", "--preset", "cpu", "--steps", "40",
                     "--set", "learning_starts=20", "--set", "buffer_size=100", "--no-tutor",
                     "--out", str(out), "--no-progress"]) == 0
        lines = [x for x in capsys.readouterr().err.splitlines() if x.startswith("speed on")]
        assert len(lines) == 1 and lines[0].startswith(expected), lines


def test_without_readable_flags_a_cached_micro_benchmark_decides(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv(speed.CACHE_ENV, str(tmp_path))
    monkeypatch.setattr(speed, "cpu_info", lambda: _cpu(""))
    assert speed.native_bf16() is None
    calls: list[str] = []
    real = speed.update_probe

    def counting(*a: Any, **k: Any) -> Any:
        step = real(*a, **k)

        def run() -> None:
            calls.append("bf16" if k["bf16"] else "fp32")
            step()
        return run

    monkeypatch.setattr(speed, "update_probe", counting)
    first = _agent(channels_last="off")
    assert first.speed.precision in ("fp32", "bf16") and calls
    assert "measured on this machine:" in first.speed.precision_why
    calls.clear()
    second = _agent(channels_last="off")  # the cache answers: no second measurement
    assert not calls and second.bf16 == first.bf16
    assert "(cached)" in second.speed.precision_why


def test_measured_choice_keeps_the_faster_candidate_and_caches_it() -> None:
    import time as _time

    seen: list[str] = []

    def slow() -> None:  # busy, not asleep: the clock may be CPU time
        seen.append("slow")
        end = _time.perf_counter() + 0.01
        while _time.perf_counter() < end:
            pass

    def fast() -> None:
        seen.append("fast")

    key = "test-key-" + str(_time.time())
    assert speed.measured_choice(key, {"slow": slow, "fast": fast})[0] == "fast"
    seen.clear()
    choice, _, cached = speed.measured_choice(key, {"slow": slow, "fast": fast})
    assert (choice, cached, seen) == ("fast", True, [])


def test_free_cores_subtracts_what_other_processes_use(monkeypatch: pytest.MonkeyPatch
                                                        ) -> None:
    # /proc/stat's busy ticks grow by 1.5 cores' worth over the window, this process used
    # 0.2 core of it: 0.5 of the 2 cores stays free (the cgroup quota, when set, caps more)
    ticks = iter([(1000.0, 5000.0), (1000.0 + 1.5 * 100 * 0.3, 5060.0)])
    own = iter([10.0, 10.0 + 0.2 * 0.3])
    clock = iter([0.0, 0.3])
    monkeypatch.setattr(speed, "_busy_and_total", lambda: next(ticks))
    monkeypatch.setattr(speed, "_own_cpu_seconds", lambda: next(own))
    monkeypatch.setattr(speed.time, "perf_counter", lambda: next(clock))
    monkeypatch.setattr(speed.time, "sleep", lambda s: None)
    monkeypatch.setattr(speed, "available_cpus", lambda: {0, 1})
    monkeypatch.setattr(speed, "cgroup_cpu_limit", lambda: None)
    monkeypatch.setattr(speed.os, "sysconf", lambda name: 100)
    assert speed.free_cores(0.3) == pytest.approx(0.5 + 0.2, abs=1e-6)


def test_free_cores_sees_every_core_held_by_spinning_processes() -> None:
    import multiprocessing as mp

    n = len(speed.available_cpus())
    spinners = [mp.get_context("fork").Process(target=_spin, daemon=True) for _ in range(n)]
    for p in spinners:
        p.start()
    try:
        busy = speed.free_cores(0.3)
    finally:
        for p in spinners:
            p.terminate()
            p.join()
    assert 0.0 <= busy <= 0.5, busy  # whatever else runs, nothing is left for an update process


def _spin() -> None:
    while True:
        pass


def test_mlps_update_in_process_on_one_thread_whatever_torch_is_set_to() -> None:
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        agent = DQN(gym.make("CartPole-v1"), DQNConfig(total_steps=300, learning_starts=100))
        seen: list[int] = []
        agent.learn(300, on_episode=lambda *a: seen.append(torch.get_num_threads()))
        assert agent.speed.update == "in-process" and agent.speed.update_threads == 1
        assert seen and set(seen) == {1} and torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)


def _mlp_and_grads(seed: int) -> tuple[torch.nn.Module, list[torch.Tensor]]:
    torch.manual_seed(seed)
    net = torch.nn.Sequential(torch.nn.Linear(4, 32), torch.nn.ReLU(), torch.nn.Linear(32, 3))
    grads = [torch.randn_like(p) * 3.0 for p in net.parameters()]
    return net, grads


def test_the_direct_adam_step_equals_the_optimizers_step_through_a_state_reload() -> None:
    from agents.optim import AdamStep

    a, grads = _mlp_and_grads(0)
    b, _ = _mlp_and_grads(0)
    opt_a = torch.optim.Adam(a.parameters(), lr=1e-2, eps=1e-7, fused=True)
    opt_b = torch.optim.Adam(b.parameters(), lr=1e-2, eps=1e-7, fused=True)
    step = AdamStep(opt_b)
    assert step.direct
    for i in range(6):
        for pa, pb, g in zip(a.parameters(), b.parameters(), grads, strict=True):
            pa.grad, pb.grad = g * (i + 1), g * (i + 1)
        opt_a.step()
        step()
        if i == 2:  # a checkpoint round trip replaces the optimizer's state objects
            opt_b.load_state_dict(opt_b.state_dict())
    for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
        assert torch.equal(pa, pb)
    sa, sb = opt_a.state_dict()["state"], opt_b.state_dict()["state"]
    for k in sa:
        for name in sa[k]:
            assert torch.equal(sa[k][name], sb[k][name]), (k, name)
    plain = torch.optim.Adam(a.parameters(), fused=False)
    assert not AdamStep(plain).direct  # anything but the fused case takes optimizer.step()


def test_the_direct_backward_gives_loss_backwards_gradients() -> None:
    from agents import learner

    assert learner._ENGINE_BACKWARD is not None  # torch 2.13's entry point is there
    a, _ = _mlp_and_grads(2)
    b, _ = _mlp_and_grads(2)
    x = torch.randn(7, 4)
    for net, run in ((a, lambda loss: loss.backward()), (b, learner.backward)):
        for _ in range(2):  # twice: gradients accumulate the same way
            run(torch.nn.functional.smooth_l1_loss(net(x), torch.zeros(7, 3)))
    for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
        assert pa.grad is not None and pb.grad is not None
        assert torch.equal(pa.grad, pb.grad)
    with pytest.raises(RuntimeError, match="does not require grad"):  # torch's own error
        learner.backward(torch.zeros(()))
    vector = b(x)  # not a scalar: torch's backward and its message
    with pytest.raises(RuntimeError, match="grad can be implicitly created only for scalar"):
        learner.backward(vector)


@pytest.mark.parametrize("scale", [3.0, 1e-4])  # clipped, and not clipped
def test_gradient_clipping_equals_torchs_clip_grad_norm(scale: float) -> None:
    a, grads = _mlp_and_grads(1)
    b, _ = _mlp_and_grads(1)
    for pa, pb, g in zip(a.parameters(), b.parameters(), grads, strict=True):
        pa.grad, pb.grad = g * scale, g * scale
    torch.nn.utils.clip_grad_norm_(a.parameters(), 1.0)
    clip_grad_norm(list(b.parameters()), 1.0)
    for pa, pb in zip(a.parameters(), b.parameters(), strict=True):
        assert pa.grad is not None and pb.grad is not None
        assert torch.equal(pa.grad, pb.grad)


def test_the_mlps_direct_forward_equals_its_modules_forward() -> None:
    from agents.networks import MLP

    torch.manual_seed(0)
    for dueling in (False, True):
        net = MLP(6, 3, (16, 8), dueling=dueling)
        x = torch.randn(5, 6)
        torch.testing.assert_close(net(x), net.head(net.body(x)), rtol=0, atol=0)


def test_the_direct_huber_kernel_is_torchs_smooth_l1_loss() -> None:
    from torch.nn import _reduction

    from agents import learner

    assert _reduction.get_enum("mean") == learner._MEAN
    q, t = torch.randn(64, requires_grad=True), torch.randn(64)
    assert torch.equal(torch._C._nn.smooth_l1_loss(q, t, learner._MEAN, 1.0),  # type: ignore[arg-type]
                       F.smooth_l1_loss(q, t, beta=1.0))


def test_measured_choice_counts_cpu_time_not_time_spent_waiting_for_a_core(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    # "preempted" spends its round off the CPU (as when another process holds the core):
    # with one torch thread that time is not its cost, so it is not judged the slower one
    import time as _time

    monkeypatch.setattr(speed, "_torch_threads", lambda: 1)
    monkeypatch.setattr(speed, "cache_path", lambda: tmp_path / "speed-choices.json")

    # (the sleep is long against the busy loop's 3 ms of CPU, so that on a loaded machine,
    # where the loop's wall time stretches while other processes hold the cores, the wall
    # clock still finds the sleeper slower)
    def preempted() -> None:
        _time.sleep(0.08)

    def busy() -> None:
        end = _time.process_time() + 0.003
        while _time.process_time() < end:
            pass

    choice, seconds, cached = speed.measured_choice("k", {"busy": busy, "preempted": preempted},
                                                    repeats=3)
    assert (choice, cached) == ("preempted", False)
    assert seconds["preempted"] < 0.003 <= seconds["busy"]
    # with more threads the wall clock decides, and then waiting counts
    monkeypatch.setattr(speed, "_torch_threads", lambda: 2)
    choice, seconds, _ = speed.measured_choice("k2", {"preempted": preempted, "busy": busy},
                                               repeats=3)
    assert choice == "busy" and seconds["preempted"] >= 0.08
