"""The overlapped update (agents/updaters.py, agents/overlap.py): a forked child runs the
gradient step.

The central check: an overlapped run is bit-identical to an in-process model of the same
schedule (``Lagged`` below, an updater written against the public interface: finish the
previous update, then update now while acting keeps the weights of the last finished update).
So the child computes exactly the update the parent would, the shared weights, target copies
and bf16 shadow reach it, and the acting copy switches at the documented points. Plus: errors
and deaths of the child, Ctrl-C, no process left behind, resume, and what ``auto`` picks.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

import knowfn
from agents import DQN, AgentError, DQNConfig, NonFiniteError, speed, updaters
from agents import overlap as ov
from agents.learner import Learner, flush_denormal_is_on
from tests.agents.envs import StackEnv

pytestmark = pytest.mark.skipif(not ov.available(), reason="needs the fork start method")

CARTPOLE = DQNConfig(total_steps=900, learning_starts=200, batch_size=32, train_freq=2,
                     target_update_interval=100, mlp_hidden=(32, 32), tau_decay_steps=600,
                     epsilon_decay_steps=600, seed=3, overlap_update="on")
IMAGES = DQNConfig(total_steps=240, learning_starts=50, batch_size=16, buffer_size=300,
                   target_update_interval=40, train_freq=4, seed=1, overlap_update="on")


@knowfn.guide(actions=["left", "right"])
def lean(obs: np.ndarray) -> str:
    return "right" if obs[2] + 0.5 * obs[3] > 0 else "left"


class Lagged(updaters.Updater):
    """The overlapped schedule, computed in-process in its plainest form (the reference).
    The planner shares its networks' memory as for the real run (page-aligned: MKL's float
    results may depend on the alignment of the operands)."""

    def __init__(self, learner: Learner, acting_net: torch.nn.Module,
                 account: updaters.Account, *rest: Any) -> None:
        super().__init__(learner, acting_net, account)
        self._ahead = False

    def submit(self, step: int, batch: Any, coef: float, *, pretraining: bool = False) -> None:
        self.finish()
        self.account(self.learner.step(batch, coef, step, pretraining=pretraining))
        self._ahead = True  # q_net is one update ahead of the acting copy

    def finish(self, *, raise_errors: bool = True) -> None:
        if self._ahead:
            self.acting_net.load_state_dict(self.learner.q_net.state_dict())
            self._ahead = False


def _lagged(agent: DQN, monkeypatch: pytest.MonkeyPatch, *args: Any) -> None:
    """``agent.learn(*args)`` with the reference updater where the plan forks."""
    with monkeypatch.context() as m:
        m.setattr(updaters, "Forked", Lagged)
        agent.learn(*args)


def _cartpole(**kw: Any) -> DQN:
    return DQN(gym.make("CartPole-v1"), CARTPOLE.replace(**kw),
               tutor=knowfn.Tutor([lean], seed=3))


def _images(**kw: Any) -> DQN:
    return DQN(StackEnv(length=40), IMAGES.replace(**kw))


def _nets(a: DQN) -> dict[str, torch.nn.Module]:
    return {"q_net": a.q_net, "target_net": a.target_net, "acting": a.updater.acting_net}


def _same(a: DQN, b: DQN) -> None:
    assert a.history.episode_returns == b.history.episode_returns
    assert a.history.tutor_share == b.history.tutor_share
    assert a.updates == b.updates > 0
    for net in ("q_net", "target_net", "acting"):
        for p, q in zip(_nets(a)[net].state_dict().values(),
                        _nets(b)[net].state_dict().values(), strict=True):
            assert torch.equal(p, q), net
    sa, sb = a.optimizer.state_dict()["state"], b.optimizer.state_dict()["state"]
    assert sa.keys() == sb.keys() and sa
    for k in sa:
        for name in sa[k]:
            assert torch.equal(sa[k][name], sb[k][name]), (k, name)


def _pretrained(**kw: Any) -> DQN:
    """Imitation with Nair's strict Q-filter and pre-training (which runs without it)."""
    return _cartpole(imitation=1.0, qfilter=0.0, pretrain_updates=30, **kw)


@pytest.mark.parametrize("make", [_cartpole, _images, _pretrained],
                         ids=["mlp+tutor", "cnn+bf16", "mlp+pretraining"])
def test_overlapped_run_equals_the_in_process_model_of_its_schedule(
        make: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    real, model = make(), make()
    real.learn()
    _lagged(model, monkeypatch)
    assert real.speed.update == "forked"
    _same(real, model)
    assert not mp.active_children()  # the update process ends with learn()


def test_overlap_differs_from_the_sequential_loop_only_through_the_weights() -> None:
    # with the optimizer's step a no-op (the fork inherits the patch) the weights never
    # change, so the lag is invisible: same RNG use, same batches, same actions, same losses
    on, off = _cartpole(), _cartpole(overlap_update="off")
    for agent in (on, off):
        agent.learner.adam_step = lambda: None  # type: ignore[assignment,method-assign]
    on.learn()
    off.learn()
    assert on.history.episode_returns == off.history.episode_returns
    assert on.updates == off.updates
    assert on.replay_rng.bit_generator.state == off.replay_rng.bit_generator.state
    assert on.pop_metrics()["loss"] == off.pop_metrics()["loss"]
    # with learning, it is a different (still reproducible) run
    a, b, c = _cartpole(), _cartpole(), _cartpole(overlap_update="off")
    for x in (a, b, c):
        x.learn()
    _same(a, b)
    assert any(not torch.equal(p, q)
               for p, q in zip(a.q_net.parameters(), c.q_net.parameters(), strict=True))


def test_learn_in_pieces_and_resume_equal_one_call(tmp_path: Path) -> None:
    whole = _images()
    whole.learn(240)
    pieces = _images()
    for n in (70, 1, 3, 86):  # 160 steps: the end of the 4th 40-step episode
        pieces.learn(n)
    pieces.save(tmp_path / "a.pt")
    resumed = _images()
    resumed.restore(tmp_path / "a.pt")
    for agent in (pieces, resumed):
        agent.learn(80)
    assert pieces.step == resumed.step == whole.step == 240
    _same(pieces, whole)
    _same(resumed, whole)


def test_a_non_finite_loss_in_the_child_is_the_same_error_in_the_parent() -> None:
    agent = _cartpole()

    def boom(batch: Any, coef: float, step: int, *rest: Any, **kw: Any) -> tuple[float, float]:
        raise NonFiniteError(f"non-finite loss at step {step}", step=step, cause="loss")

    agent.learner.step = boom  # type: ignore[assignment,method-assign]  # inherited by the fork
    with pytest.raises(NonFiniteError, match="non-finite loss at step 200") as info:
        agent.learn()
    assert info.value.step == 200 and info.value.cause == "loss"
    assert not mp.active_children()


def test_other_errors_and_a_dead_child_name_the_update_process() -> None:
    agent = _cartpole()

    def fail(batch: Any, coef: float, step: int, *rest: Any, **kw: Any) -> tuple[float, float]:
        raise ValueError("bad shapes in a custom network")

    agent.learner.step = fail  # type: ignore[assignment,method-assign]
    with pytest.raises(AgentError, match="update process: ValueError: bad shapes"):
        agent.learn()
    dead = _cartpole()

    def die(batch: Any, coef: float, step: int, *rest: Any, **kw: Any) -> tuple[float, float]:
        os._exit(3)

    dead.learner.step = die  # type: ignore[assignment,method-assign]
    with pytest.raises(AgentError, match=r"update process died \(exit code 3.*overlap_update"):
        dead.learn()
    assert not mp.active_children()


def test_interrupting_learn_leaves_a_consistent_agent() -> None:
    agent = _cartpole()

    def stop(a: DQN, episode: int, ret: float, length: int, share: float) -> None:
        if a.updates > 50:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        agent.learn(on_episode=stop)
    assert not mp.active_children()
    # the optimizer state came back from the child: one Adam step per update
    steps = {float(s["step"]) for s in agent.optimizer.state_dict()["state"].values()}
    assert steps == {float(agent.updates)}
    for p, q in zip(agent.updater.acting_net.parameters(), agent.q_net.parameters(),
                    strict=True):
        assert torch.equal(p, q)  # acting has the last update's weights
    agent.learn(100)  # and it goes on
    assert not mp.active_children()


def test_auto_overlaps_convolutional_networks_only() -> None:
    assert _images(overlap_update="auto").overlap
    assert not _cartpole(overlap_update="auto").overlap
    assert not _images(overlap_update="off").overlap
    with pytest.raises(ValueError, match="overlap_update must be 'auto', 'on' or 'off'"):
        DQNConfig(overlap_update="yes")


def test_shared_tensors_keep_their_layout_and_stay_shared_through_loads() -> None:
    net = torch.nn.Conv2d(4, 8, 3).to(memory_format=torch.channels_last)  # type: ignore
    before = [t.clone() for t in net.parameters()]
    ov.share(net)
    w = net.weight
    assert w.is_contiguous(memory_format=torch.channels_last)
    assert all(torch.equal(a, b) for a, b in zip(before, net.parameters(), strict=True))
    ptr = w.data_ptr()
    net.load_state_dict({k: torch.zeros_like(v) for k, v in net.state_dict().items()})
    assert w.data_ptr() == ptr and not w.any()  # copied in place: still the shared memory


def _rss_mib(pid: int) -> float:
    with open(f"/proc/{pid}/status") as f:
        line = next(x for x in f if x.startswith("VmRSS:"))
    return int(line.split()[1]) / 1024


@pytest.mark.skipif(not os.path.exists("/proc/self/status"), reason="needs Linux /proc")
def test_the_child_does_not_keep_the_replay_memory() -> None:
    # the parent keeps rewriting the replay; a child still mapping it would turn every
    # rewritten page into a copy (a 1M-transition Atari buffer is 6.8 GiB)
    agent = DQN(StackEnv(length=40), IMAGES.replace(buffer_size=200_000))
    frames = agent.replay.frames  # type: ignore[attr-defined]
    frames[:] = 1  # make all 250 MiB of it resident
    seen: list[tuple[float, float]] = []

    def measure(a: DQN, *rest: Any) -> None:
        child = getattr(a.updater, "child", None)
        if child is not None and a.updates > 3 and not seen:  # the child is serving
            seen.append((_rss_mib(os.getpid()), _rss_mib(child.pid)))

    agent.learn(120, on_episode=measure)
    parent, child = seen[0]
    size = frames.nbytes / 2**20
    assert size > 240 and parent > size
    assert child < parent - 0.9 * size, (parent, child, size)


def test_the_update_process_flushes_denormals_too() -> None:
    for flush in (True, False):
        agent = _cartpole(flush_denormal=flush)
        agent.learner.step = (  # type: ignore[assignment,method-assign]
            lambda batch, coef, step, *rest, **kw: (float(flush_denormal_is_on()), 0.0))
        agent.learn(300)
        assert agent.pop_metrics()["loss"] == float(flush)


def test_where_the_update_process_cannot_start_learning_goes_on_in_process(
        monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*a: Any, **k: Any) -> None:
        raise AssertionError("daemonic processes are not allowed to have children")

    monkeypatch.setattr(ov, "UpdateProcess", refuse)
    agent = _cartpole()
    with pytest.warns(RuntimeWarning, match="cannot start the update process.*daemonic"):
        agent.learn()
    assert agent.overlap and agent.speed.update == "in-process"
    model = _cartpole()
    _lagged(model, monkeypatch)
    _same(agent, model)  # the overlapped schedule, in-process: the same numbers


def test_without_a_free_core_auto_updates_in_process_with_the_same_numbers(
        monkeypatch: pytest.MonkeyPatch) -> None:
    forked = _images(overlap_update="on")
    forked.learn()
    assert forked.speed.update == "forked"
    monkeypatch.setattr(speed, "free_cores_cached", lambda: 1.0)
    busy = _images(overlap_update="auto")
    busy.learn()
    assert busy.speed.update == "in-process" and "1.0 free cores" in busy.speed.update_why
    assert not mp.active_children()
    _same(forked, busy)
    # deferred: it acts with the online net itself, no copy of the weights per update
    assert isinstance(busy.updater, updaters.InProcess) and busy.updater.deferred
    assert busy.updater.acting_net is busy.learner.q_net
    # and a later learn() with a free core forks with a copy of its own, the same numbers
    monkeypatch.setattr(speed, "free_cores_cached", lambda: 2.0)
    forked.learn(200)
    busy.learn(200)
    assert busy.speed.update == "forked" and busy.updater.acting_net is not busy.learner.q_net
    _same(forked, busy)


def test_a_starved_update_process_hands_over_to_in_process_updates_mid_run(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(speed, "free_cores_cached", lambda: 2.0)
    # every verdict "starved" (CPU share below 200%), after 8 updates
    real = speed.StarvationWatch
    monkeypatch.setattr(speed, "StarvationWatch", lambda: real(8, 2.0))
    agent = _images(overlap_update="auto")
    with pytest.warns(RuntimeWarning, match="update process got .* of a core.*in-process"):
        agent.learn()
    assert agent.speed.update == "in-process" and not mp.active_children()
    assert agent.updates > 8
    reference = _images(overlap_update="on")
    reference.learn()
    _same(agent, reference)


def test_after_a_hand_over_the_updates_fork_again_once_a_core_is_free(
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(speed, "free_cores_cached", lambda: 2.0)
    real = speed.StarvationWatch
    verdicts = iter([True] + [False] * 10_000)  # starved once, then never again

    class OnceStarved(real):  # type: ignore[misc, valid-type]
        def add(self, cpu_s: float, wall_s: float) -> bool | None:
            starved = next(verdicts)
            self.ratios.append(0.3 if starved else 1.0)
            return starved

    monkeypatch.setattr(speed, "StarvationWatch", lambda: OnceStarved())
    monkeypatch.setattr(speed.CoreMonitor, "free", lambda self: 2.0)
    starts: list[int] = []
    real_start = updaters.Forked._start

    def counting(self: updaters.Forked, like: Any, like_target: Any) -> bool:
        starts.append(len(starts))
        return real_start(self, like, like_target)

    monkeypatch.setattr(updaters.Forked, "_start", counting)
    agent = _images(overlap_update="auto", total_steps=560)
    with pytest.warns(RuntimeWarning, match="until a core is free again"):
        agent.learn()
    assert len(starts) == 2  # forked, handed over, forked again
    assert agent.speed.update == "forked" and "free cores again" in agent.speed.update_why
    assert not mp.active_children()
    reference = _images(overlap_update="on", total_steps=560)
    reference.learn()
    _same(agent, reference)


_HANG = """
import sys, torch
import envs_breakout
from agents import DQN, DQNConfig
torch.set_num_threads(int(sys.argv[1]))
torch.nn.functional.conv2d(torch.rand(8, 4, 64, 64), torch.rand(16, 4, 5, 5))  # start OpenMP
cfg = DQNConfig.cpu(200, learning_starts=100, buffer_size=300, batch_size=8,
                    checkpoint_replay=False, overlap_update="on")
agent = DQN(envs_breakout.make_env(preset="standard", seed=0), cfg)
agent.learn()
assert agent.updates > 0 and agent.speed.update == "forked", agent.speed
print("ok", torch.get_num_threads())
"""


@pytest.mark.parametrize("threads", [1, 2])
def test_learn_completes_whatever_torchs_thread_count(threads: int) -> None:
    # Breakout, as in the report: a child forked after the parent's OpenMP pool started
    # used to deadlock at 2 threads.
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS",
                                                             "MKL_NUM_THREADS")}
    root = Path(__file__).resolve().parents[2]
    done = subprocess.run([sys.executable, "-c", _HANG, str(threads)], cwd=root, env=env,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split() == ["ok", str(threads)]  # and the caller's setting is back


def test_a_child_that_does_not_stop_is_killed_not_waited_for_forever(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The child ignores SIGTERM (the parent handles it), so close()'s fallback must be
    SIGKILL: a child stuck past the stop wait would otherwise hang close() for good."""
    import time

    from agents import overlap

    def stuck() -> None:
        time.sleep(600)

    made: list[overlap.UpdateProcess] = []
    real_init = overlap.UpdateProcess.__init__

    class Made(Exception):
        pass

    def init(self: overlap.UpdateProcess, *args: Any, **kw: Any) -> None:
        kw.pop("in_child", None)
        real_init(self, *args[:6], **kw, in_child=stuck)  # (learner ... flush_denormal)
        made.append(self)
        raise Made

    monkeypatch.setattr(overlap.UpdateProcess, "__init__", init)
    monkeypatch.setattr(overlap, "STOP_WAIT", 0.5)
    with pytest.raises(Made):
        _cartpole().learn()
    t0 = time.monotonic()
    made[0].close()
    assert time.monotonic() - t0 < 30 and not made[0]._proc.is_alive()

