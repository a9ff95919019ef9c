"""Review of pre-training, 2026-12-25 (third): an interrupted pre-training goes on where it
stopped; a Ctrl-C while waiting for the update process loses neither the update nor Adam's
state; a resume without the replay says that pre-training will not see the warm-up; the
Q-filter's share counts only the updates that ran the filter."""

from __future__ import annotations

import faulthandler
import math
import multiprocessing as mp
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

import agents.overlap as ov
from agents import DQN, DQNConfig
from agents.errors import AgentError, TransferWarning
from agents.learner import UpdateStats
from agents.metrics import Metrics
from agents.replay import VectorReplay
from tests.agents.fakes import FakeTutor, good_cartpole

CFG = DQNConfig(total_steps=300, learning_starts=200, batch_size=16, train_freq=2,
                target_update_interval=100, mlp_hidden=(16,), tau_decay_steps=250,
                epsilon_decay_steps=250, seed=3, pretrain_updates=40, imitation=1.0,
                qfilter=0.0)

fork_only = pytest.mark.skipif(not ov.available(), reason="needs the fork start method")


def _agent(**kw: Any) -> DQN:
    return DQN(gym.make("CartPole-v1"), CFG.replace(**kw), tutor=FakeTutor(good_cartpole))


def _adam_steps(agent: DQN) -> set[float]:
    return {float(s["step"]) for s in agent.optimizer.state_dict()["state"].values()}


def _same_weights(a: DQN, b: DQN) -> bool:
    return all(torch.equal(p, q) for p, q in zip(a.q_net.state_dict().values(),
                                                 b.q_net.state_dict().values(), strict=True))


def _ctrl_c_at_pretraining_update_25(agent: DQN, monkeypatch: pytest.MonkeyPatch) -> None:
    """``agent.learn(300)``, interrupted at pre-training's 25th minibatch, before it is
    drawn (so 24 updates are done and the replay's random state is theirs)."""
    real, calls = VectorReplay.sample, [0]

    def sample(self: VectorReplay, *args: Any, **kw: Any) -> Any:
        calls[0] += 1
        if calls[0] == 25:
            raise KeyboardInterrupt
        return real(self, *args, **kw)

    with monkeypatch.context() as m:
        m.setattr(VectorReplay, "sample", sample)
        with pytest.raises(KeyboardInterrupt):
            agent.learn(300)


@pytest.mark.parametrize("mode", ["off", pytest.param("on", marks=fork_only)])
def test_an_interrupted_pretraining_goes_on_with_the_updates_it_had_left(
        mode: str, monkeypatch: pytest.MonkeyPatch) -> None:
    # a target copy every 10 pre-training updates, so the schedule is seen
    whole = _agent(overlap_update=mode, target_update_interval=20)
    whole.learn(300)
    cut = _agent(overlap_update=mode, target_update_interval=20)
    _ctrl_c_at_pretraining_update_25(cut, monkeypatch)
    assert cut.step == 200 and cut.pretrained == cut.updates == 24
    cut.learn(300 - cut.step)
    # not 40 more: the 16 it had left, and the target copies on the same updates
    assert cut.pretrained == whole.pretrained == 40
    assert cut.updates == whole.updates
    assert cut.history.episode_returns == whole.history.episode_returns
    assert _same_weights(cut, whole)


def test_the_pretraining_count_is_checkpointed(tmp_path: Path) -> None:
    agent = _agent(overlap_update="off")
    agent.learn(250)
    agent.abandon_episode()
    agent.save(tmp_path / "ck.pt")
    again = _agent(overlap_update="off")
    again.restore(tmp_path / "ck.pt")
    assert again.pretrained == agent.pretrained == 40


def _ctrl_c_before_reply(monkeypatch: pytest.MonkeyPatch, n: int) -> None:
    """A Ctrl-C while the parent waits for its ``n``-th reply, before it is read (the reply
    stays in the pipe)."""
    real, calls = ov.UpdateProcess._recv, [0]

    def recv(self: ov.UpdateProcess, *a: Any) -> Any:
        calls[0] += 1
        if calls[0] == n:
            raise KeyboardInterrupt
        return real(self, *a)

    monkeypatch.setattr(ov.UpdateProcess, "_recv", recv)


@fork_only
def test_ctrl_c_while_waiting_for_the_update_process_keeps_the_update_and_adam(
        monkeypatch: pytest.MonkeyPatch) -> None:
    agent = _agent(overlap_update="on", pretrain_updates=200)
    real = ov.UpdateProcess._recv
    _ctrl_c_before_reply(monkeypatch, 50)
    with pytest.raises(KeyboardInterrupt):
        agent.learn()
    # the update in flight was read (not taken for the optimizer's state), Adam came home
    assert 40 < agent.updates < 200
    assert _adam_steps(agent) == {float(agent.updates)}
    monkeypatch.setattr(ov.UpdateProcess, "_recv", real)
    agent.learn(300 - agent.step)  # and the agent goes on
    assert agent.pretrained == 200 and _adam_steps(agent) == {float(agent.updates)}


@fork_only
def test_ctrl_c_in_the_parents_share_of_an_update_keeps_adam(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # Double DQN's online forward of s' runs in the parent while the child computes
    agent = _agent(overlap_update="on", pretrain_updates=200)
    assert agent.config.double_dqn
    real, calls = agent.learner.next_online, [0]

    def next_online(*args: Any) -> Any:
        calls[0] += 1
        if calls[0] == 30:
            raise KeyboardInterrupt
        return real(*args)

    agent.learner.next_online = next_online  # type: ignore[assignment,method-assign]
    with pytest.raises(KeyboardInterrupt):  # not an AssertionError from the clean-up
        agent.learn()
    assert 0 < agent.updates < 200
    assert _adam_steps(agent) == {float(agent.updates)}


def test_a_resume_without_the_replay_says_pretraining_misses_the_warm_up(
        tmp_path: Path) -> None:
    agent = _agent(overlap_update="off", checkpoint_replay=False, pretrain_updates=30)
    agent.learn(150)
    agent.abandon_episode()
    agent.save(tmp_path / "ck.pt")
    again = _agent(overlap_update="off", checkpoint_replay=False, pretrain_updates=30)
    again.restore(tmp_path / "ck.pt")
    steps = 200 - again.step + 1  # through the pre-training step
    with pytest.warns(TransferWarning, match=r"pre-training at step 200: the replay holds "
                      r"\d+ transitions, not the warm-up's 200 .*checkpoint_replay=False"):
        again.learn(steps)
    with warnings.catch_warnings():
        warnings.simplefilter("error", TransferWarning)
        whole = _agent(overlap_update="off", pretrain_updates=30)
        whole.learn(201)  # the warm-up all there: no warning
    assert whole.pretrained == 30


def test_the_q_filter_share_counts_only_the_updates_that_ran_it() -> None:
    m = Metrics()
    m.add_update(UpdateStats(1.0, 0.0, imitation=0.2, labelled=0.5, stepped_aside=0.0,
                             pretraining=1.0))
    m.add_update(UpdateStats(1.0, 0.0, imitation=0.1, labelled=0.5, stepped_aside=0.4))
    out = m.pop(step=1, episodes=0, epsilon=0.0, tau=0.0, updates=2, recent=[], seconds=0.0)
    assert out["stepped_aside"] == pytest.approx(0.4)
    assert out["labelled"] == pytest.approx(0.5)  # (labels: over every update)
    m.add_update(UpdateStats(1.0, 0.0, imitation=0.2, labelled=0.5, pretraining=1.0))
    only_pre = m.pop(step=2, episodes=0, epsilon=0.0, tau=0.0, updates=3, recent=[],
                     seconds=0.0)
    assert math.isnan(only_pre["stepped_aside"])  # no update ran the filter: no share


# ------------------------------------------------- interrupts at the pipe's edges (a review)
class _Watchdog:
    """Fail (the whole worker, with every thread's traceback) rather than hang CI."""

    def __enter__(self) -> None:
        faulthandler.dump_traceback_later(120, exit=True)

    def __exit__(self, *exc: Any) -> None:
        faulthandler.cancel_dump_traceback_later()


def _interrupt_at_update_20(monkeypatch: pytest.MonkeyPatch, where: str, **kw: Any) -> DQN:
    """Ctrl-C at the 20th update, at ``where``: just after an update's message went out
    ("update_sent"), just after its reply came in ("reply_read"), or just before Double
    DQN's Q(s', ·) message ("online_unsent"). Returns the agent after ``learn()`` raised."""
    monkeypatch.setattr(ov, "STOP_WAIT", 1.0)
    agent = _agent(overlap_update="on", **kw)
    recv, send, n = ov.UpdateProcess._recv, ov.UpdateProcess._send, [0, 0]
    fired: list[bool] = []

    def patched_recv(self: ov.UpdateProcess, *a: Any) -> Any:
        msg = recv(self, *a)
        n[1] += 1
        if where == "reply_read" and n[1] == 20:
            raise KeyboardInterrupt
        return msg

    def patched_send(self: ov.UpdateProcess, msg: Any) -> None:
        n[0] += msg[0] == "update"
        if where == "online_unsent" and msg[0] == "online" and n[0] == 20 and not fired:
            fired.append(True)  # (once: the clean-up's own "online" goes out)
            raise KeyboardInterrupt
        send(self, msg)
        if where == "update_sent" and msg[0] == "update" and n[0] == 20:
            raise KeyboardInterrupt

    monkeypatch.setattr(ov.UpdateProcess, "_recv", patched_recv)
    monkeypatch.setattr(ov.UpdateProcess, "_send", patched_send)
    with _Watchdog(), pytest.raises(KeyboardInterrupt):
        agent.learn()
    monkeypatch.setattr(ov.UpdateProcess, "_recv", recv)
    monkeypatch.setattr(ov.UpdateProcess, "_send", send)
    assert not mp.active_children()  # the update process is gone, one way or another
    return agent


@fork_only
@pytest.mark.parametrize("double_dqn", [True, False])
def test_ctrl_c_right_after_an_update_is_sent_keeps_its_reply_and_adam(
        double_dqn: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)  # nothing lost: nothing to say
        agent = _interrupt_at_update_20(monkeypatch, "update_sent", double_dqn=double_dqn)
    # Double DQN: the child is told Q(s', ·) is not coming and drops that update
    done = 19 if double_dqn else 20
    assert agent.updates == done and _adam_steps(agent) == {float(done)}
    with _Watchdog():
        agent.learn(300 - agent.step)
    assert _adam_steps(agent) == {float(agent.updates)}


@fork_only
def test_ctrl_c_before_the_online_message_is_sent_drops_that_update_and_keeps_adam(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # the child waits for Double DQN's Q(s', ·): the clean-up tells it it is not coming
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        agent = _interrupt_at_update_20(monkeypatch, "online_unsent")
    assert agent.updates == 19 and _adam_steps(agent) == {19.0}


@fork_only
def test_ctrl_c_right_after_a_reply_is_read_keeps_adam(monkeypatch: pytest.MonkeyPatch) -> None:
    # that reply is lost with the interrupt: its update is in the weights and in Adam's
    # state, not in the count (the clean-up waits STOP_WAIT for it, then asks for Adam)
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        agent = _interrupt_at_update_20(monkeypatch, "reply_read")
    assert agent.updates == 19 and _adam_steps(agent) == {20.0}


@fork_only
def test_a_late_reply_is_accounted_when_adam_is_brought_home(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # the clean-up gave up waiting (a slow update): the reply that comes first when it asks
    # for Adam's state is that update's, and it is counted
    monkeypatch.setattr(ov, "STOP_WAIT", 1.0)
    agent = _agent(overlap_update="on")
    real_result, calls = ov.UpdateProcess.result, [0]

    def impatient(self: ov.UpdateProcess, timeout: float | None = None) -> Any:
        calls[0] += 1
        if calls[0] == 20:
            raise KeyboardInterrupt
        if timeout is not None:  # the clean-up's wait: pretend it ran out at once
            self._busy, self._late = False, True
            raise AgentError("the update process did not answer within 0 s")
        return real_result(self, timeout)

    monkeypatch.setattr(ov.UpdateProcess, "result", impatient)
    with _Watchdog(), pytest.raises(KeyboardInterrupt):
        agent.learn()
    assert agent.updates == 20 and _adam_steps(agent) == {20.0}


@fork_only
def test_adam_lost_in_the_clean_up_is_said_with_what_to_do(
        monkeypatch: pytest.MonkeyPatch) -> None:
    agent = _agent(overlap_update="on")

    def no_answer(self: ov.UpdateProcess, timeout: float | None = None) -> Any:
        raise AgentError("the update process did not answer within 10 s")

    _ctrl_c_before_reply(monkeypatch, 20)
    monkeypatch.setattr(ov.UpdateProcess, "optimizer_state", no_answer)
    with _Watchdog(), pytest.raises(KeyboardInterrupt), pytest.warns(
            RuntimeWarning, match=r"optimizer state could not be brought back .*did not "
                                  r"answer.*resume from the last checkpoint"):
        agent.learn()


def test_a_smaller_replay_of_the_users_own_is_not_taken_for_a_missing_warm_up() -> None:
    small = VectorReplay(100, (4,), np.float32, 2)
    cfg = CFG.replace(overlap_update="off", pretrain_updates=5)
    agent = DQN(gym.make("CartPole-v1"), cfg, tutor=FakeTutor(good_cartpole), replay=small)
    with warnings.catch_warnings():
        warnings.simplefilter("error", TransferWarning)
        agent.learn(201)
    assert agent.pretrained == 5


def test_a_resume_without_the_replay_in_the_middle_of_pretraining_says_so(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    agent = _agent(overlap_update="off", checkpoint_replay=False)
    _ctrl_c_at_pretraining_update_25(agent, monkeypatch)
    agent.save(tmp_path / "ck.pt")
    again = _agent(overlap_update="off", checkpoint_replay=False)
    again.restore(tmp_path / "ck.pt")
    assert again.pretrained == 24
    with pytest.warns(TransferWarning, match="pre-training at step 200: the replay holds 0"):
        again.learn(1)


@fork_only
def test_the_update_process_ends_when_its_parent_does() -> None:
    # the child closes its copy of the parent's end, so the parent's exit (here: its end
    # closed without a "stop") is an EOF for it
    agent = _agent(overlap_update="on")
    agent.learn(210)
    child = ov.UpdateProcess(agent.learner, agent.q_net, agent.replay.sample(16, agent.rng),
                             agent.learner.next_target(agent.replay.sample(16, agent.rng)))
    child._conn.close()
    child._proc.join(timeout=30)
    assert child._proc.exitcode == 0
