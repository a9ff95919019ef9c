"""Run folders: checkpoint → resume equals an uninterrupted run; damaged files; non-finite."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

import knowfn
from agents import DQN, CheckpointError, DQNConfig, NonFiniteError, checkpoint
from agents.run import RulesInfo, RunError, RunFolder, load_agent, train
from tests.agents.envs import RewardAt
from tests.agents.fakes import FakeTutor, good_cartpole

# Runs here stop part-way through CFG's 1,500 steps (resume tests) with its fixed decays on
# purpose; the library's warning about that is right and only noise here.
pytestmark = pytest.mark.filterwarnings("ignore::agents.overrides.RunLengthWarning")

CFG = DQNConfig(total_steps=1500, learning_starts=300, batch_size=32, train_freq=2,
                target_update_interval=200, mlp_hidden=(32, 32), tau_decay_steps=1200,
                epsilon_decay_steps=1200, checkpoint_interval=400, log_interval=250, seed=5)


@knowfn.guide(actions=["left", "right"])
def lean(obs: np.ndarray) -> str:
    return "right" if obs[2] + 0.5 * obs[3] > 0 else "left"


@knowfn.constrain(actions=["left", "right"])
def no_right_when_far_right(obs: np.ndarray) -> list[str] | None:
    return ["right"] if obs[0] > 0.5 else None


def make_tutor() -> knowfn.Tutor:
    return knowfn.Tutor([lean, no_right_when_far_right], seed=5)


def _train(out: Path, **kw: Any) -> DQN:
    agent, _ = train(out, gym.make("CartPole-v1"), CFG, tutor=make_tutor(),
                     env_name="CartPole-v1", progress=False, log=lambda m: None,
                     **kw)
    return agent


def test_checkpoint_then_resume_equals_an_uninterrupted_run(tmp_path: Path) -> None:
    full = _train(tmp_path / "full")
    # a run killed at step 1000 (its last checkpoint is at the first episode end >= 800)...
    _train(tmp_path / "cut", stop_after=1000)
    cut = RunFolder(tmp_path / "cut")
    # nobody trains it any more: "running" on disk reads as "interrupted"
    assert cut.info()["status"] == "interrupted" and 800 <= cut.info()["steps_done"] < 1000
    # ...then resumed from its folder
    resumed = _train(tmp_path / "cut")
    assert resumed.history.episode_returns == full.history.episode_returns
    assert resumed.history.episode_ends == full.history.episode_ends
    assert resumed.history.tutor_share == full.history.tutor_share
    for p, q in zip(resumed.q_net.parameters(), full.q_net.parameters(), strict=True):
        assert torch.equal(p, q)
    assert isinstance(resumed.tutor, knowfn.Tutor) and isinstance(full.tutor, knowfn.Tutor)
    assert resumed.tutor.weights() == full.tutor.weights()
    assert resumed.tutor.report().to_records() == full.tutor.report().to_records()
    # the metrics files agree too (lines written after the checkpoint were dropped)
    def episodes(d: str) -> list[dict[str, object]]:
        return RunFolder(tmp_path / d).metrics("episode")

    assert episodes("cut") == episodes("full")
    # train records too (the metrics window is in the checkpoint), byte for byte
    assert (tmp_path / "cut" / "metrics.jsonl").read_bytes() == \
        (tmp_path / "full" / "metrics.jsonl").read_bytes()
    assert RunFolder(tmp_path / "cut").info()["status"] == "finished"


def test_run_folder_layout(tmp_path: Path) -> None:
    rules = RulesInfo("cartpole.yaml", "knowfn: 1\n", "abc123")
    _agent, _ = train(tmp_path / "r", gym.make("CartPole-v1"), CFG.replace(total_steps=600),
                     tutor=make_tutor(), env_name="CartPole-v1", rules=rules, progress=False,
                     log=lambda m: None)
    folder = RunFolder(tmp_path / "r")
    names = {p.name for p in (tmp_path / "r").iterdir()}
    assert {"run.json", "config.json", "metrics.jsonl", "checkpoint.pt", "report.json",
            "report.md", "rules.yaml"} <= names
    info = folder.info()
    assert info["rules_sha256"] == "abc123" and info["status"] == "finished"
    assert folder.config() == CFG.replace(total_steps=600)
    train_lines = folder.metrics("train")
    assert train_lines and {"loss", "q_mean", "epsilon", "tau", "tutor_share",
                            "recent_return"} <= set(train_lines[-1])
    # wall-clock speed lives apart (metrics.jsonl holds deterministic values only)
    assert "sps" not in train_lines[-1]
    assert [r["step"] for r in folder.timing()] == [r["step"] for r in train_lines]
    assert all(r["sps"] > 0 for r in folder.timing())
    report = knowfn.AccuracyReport.load(folder.file("report.json"))
    assert [r["name"] for r in report.to_records()] == ["lean", "no_right_when_far_right"]
    # a finished run is not overwritten, a different run refused, --force starts over
    with pytest.raises(RunError, match="finished run"):
        train(tmp_path / "r", gym.make("CartPole-v1"), CFG.replace(total_steps=600),
              tutor=make_tutor(), env_name="CartPole-v1", rules=rules, progress=False)
    with pytest.raises(RunError, match=r"different run.*lr"):
        train(tmp_path / "r", gym.make("CartPole-v1"), CFG.replace(total_steps=600, lr=0.1),
              tutor=make_tutor(), env_name="CartPole-v1", rules=rules, progress=False)
    train(tmp_path / "r", gym.make("CartPole-v1"), CFG.replace(total_steps=300, lr=0.1),
          tutor=None, env_name="CartPole-v1", force=True, progress=False, log=lambda m: None)
    assert not folder.file("rules.yaml").exists() and folder.info()["tutor"] is False
    # evaluation agent from the folder
    ev = load_agent(tmp_path / "r", gym.make("CartPole-v1"), None)
    assert len(ev.evaluate(2, env=gym.make("CartPole-v1"))) == 2


@pytest.mark.parametrize("damage", ["truncate", "garbage", "empty", "not_ours"])
def test_corrupted_checkpoint_is_a_clear_error_naming_the_file(tmp_path: Path,
                                                               damage: str) -> None:
    agent = DQN(gym.make("CartPole-v1"), CFG, tutor=FakeTutor(good_cartpole))
    agent.learn(400)
    path = tmp_path / "checkpoint.pt"
    checkpoint.save(path, agent.state_dict())
    data = path.read_bytes()
    if damage == "truncate":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "garbage":
        path.write_bytes(data[:100] + b"\x00garbage" * 50 + data[600:])
    elif damage == "empty":
        path.write_bytes(b"")
    else:
        torch.save({"something": torch.zeros(2)}, path)
    with pytest.raises(CheckpointError) as info:
        checkpoint.load(path)
    assert str(path) in str(info.value)


def test_checkpoint_roundtrip_restores_everything(tmp_path: Path) -> None:
    tutor = FakeTutor(good_cartpole)
    a = DQN(gym.make("CartPole-v1"), CFG, tutor=tutor)
    a.learn(700)
    a.save(tmp_path / "c.pt")
    assert not (tmp_path / "c.pt.tmp").exists()
    b = DQN(gym.make("CartPole-v1"), CFG, tutor=FakeTutor(good_cartpole))
    b.restore(tmp_path / "c.pt")
    assert b.step == 700 and b.rng.bit_generator.state == a.rng.bit_generator.state
    assert b.tutor is not None and b.tutor.advised == tutor.advised  # type: ignore[attr-defined]
    n = len(a.replay)
    assert len(b.replay) == n
    assert np.array_equal(b.replay.obs[:n], a.replay.obs[:n])  # type: ignore[attr-defined]
    assert b.history.episode_returns == a.history.episode_returns
    small = DQN(gym.make("CartPole-v1"), CFG.replace(checkpoint_replay=False))
    small.learn(700)
    small.save(tmp_path / "small.pt")
    assert (tmp_path / "small.pt").stat().st_size < (tmp_path / "c.pt").stat().st_size
    resumed = DQN(gym.make("CartPole-v1"), CFG.replace(checkpoint_replay=False))
    resumed.restore(tmp_path / "small.pt")
    assert resumed.step == 700 and len(resumed.replay) == 0
    resumed.learn(100)
    with pytest.raises(CheckpointError, match=r"another config \(mlp_hidden: "):
        DQN(gym.make("CartPole-v1"), CFG.replace(mlp_hidden=(8,))).load_state_dict(
            checkpoint.load(tmp_path / "c.pt"))
    with pytest.raises(CheckpointError, match="does not fit"):  # (the networks only)
        DQN(gym.make("CartPole-v1"), CFG.replace(mlp_hidden=(8,))).load_state_dict(
            checkpoint.load(tmp_path / "c.pt"), weights_only=True)


def test_non_finite_loss_stops_the_run_and_never_reaches_a_checkpoint(tmp_path: Path) -> None:
    env = RewardAt(gym.make("CartPole-v1"), at=700, value=float("inf"))
    with pytest.raises(NonFiniteError) as info:
        train(tmp_path / "nan", env, CFG, tutor=None, env_name="CartPole-v1", progress=False,
              log=lambda m: None)
    assert info.value.step >= 699
    folder = RunFolder(tmp_path / "nan")
    run = folder.info()
    assert run["status"] == "failed" and "step" in run["error"]
    state = checkpoint.load(folder.checkpoint)  # the last good one, before the bad reward
    assert state["meta"]["step"] < 700
    assert all(torch.isfinite(t).all() for t in state["q_net"].values())
    lines = [json.loads(x) for x in folder.file("metrics.jsonl").read_text().splitlines()]
    assert all(rec.get("loss") is None or np.isfinite(rec["loss"]) for rec in lines)


class _InterruptAt(RewardAt):
    def step(self, action: Any) -> Any:
        if self.n + 1 == self.at:
            raise KeyboardInterrupt
        return super().step(action)


def test_ctrl_c_marks_the_run_interrupted_and_keeps_the_checkpoint(tmp_path: Path) -> None:
    env = _InterruptAt(gym.make("CartPole-v1"), at=900, value=0.0)
    with pytest.raises(KeyboardInterrupt):
        train(tmp_path / "r", env, CFG, tutor=None, env_name="CartPole-v1", progress=False,
              log=lambda m: None)
    folder = RunFolder(tmp_path / "r")
    assert folder.info()["status"] == "interrupted"
    assert checkpoint.load(folder.checkpoint)["meta"]["step"] == folder.info()["steps_done"]
    assert not folder.is_locked()  # the lock went with the call


def test_one_trainer_per_folder(tmp_path: Path) -> None:
    import os

    import filelock

    (tmp_path / "r").mkdir()
    held = filelock.FileLock(str(tmp_path / "r" / "train.lock"))
    held.acquire(timeout=0)  # another trainer (flock conflicts across descriptors too)
    try:
        with pytest.raises(RunError, match="another process"):
            _train(tmp_path / "r")
    finally:
        held.release()
    # a leftover lock file naming a live, unrelated process blocks nobody
    (tmp_path / "r" / "train.lock").write_text(str(os.getppid()))
    _train(tmp_path / "r", stop_after=10)


def test_a_folder_written_before_new_config_fields_still_resumes(tmp_path: Path) -> None:
    _train(tmp_path / "old", stop_after=1000)
    folder = RunFolder(tmp_path / "old")
    info = folder.info()
    for name in ("precision", "channels_last"):  # fields a newer knowfn added
        del info["settings"]["config"][name]
    folder.write_info(info)
    messages: list[str] = []
    agent, _ = train(tmp_path / "old", gym.make("CartPole-v1"), CFG, tutor=make_tutor(),
                     env_name="CartPole-v1", progress=False, log=messages.append)
    assert agent.step == CFG.total_steps
    assert any("predates config fields channels_last, precision" in m for m in messages)


# --- the resume rule (knowfn.runs.resume): speed and bookkeeping fields may change ---------
def test_a_resume_may_change_log_interval_and_learns_the_same(tmp_path: Path) -> None:
    full = _train(tmp_path / "full")
    _train(tmp_path / "cut", stop_after=1000)
    said: list[str] = []
    agent, _ = train(tmp_path / "cut", gym.make("CartPole-v1"), CFG.replace(log_interval=100),
                     tutor=make_tutor(), env_name="CartPole-v1", progress=False,
                     log=said.append)
    assert any("resuming with log_interval 250 -> 100" in m for m in said), said
    # bookkeeping only: the learning is the uninterrupted run's
    assert agent.history.episode_returns == full.history.episode_returns
    for p, q in zip(agent.q_net.parameters(), full.q_net.parameters(), strict=True):
        assert torch.equal(p, q)
    folder = RunFolder(tmp_path / "cut")
    info = folder.info()
    assert info["status"] == "finished" and folder.config().log_interval == 100
    [change] = info["resume_changes"]
    assert change["field"] == "log_interval" and change["from"] == 250 and change["to"] == 100
    steps = [r["step"] for r in folder.metrics("train")]
    resumed_at = change["step"]
    assert [s for s in steps if s <= resumed_at] == list(range(250, resumed_at + 1, 250))
    assert [s for s in steps if s > resumed_at] == list(
        range((resumed_at // 100 + 1) * 100, CFG.total_steps + 1, 100))


def test_a_resume_may_change_update_threads(tmp_path: Path) -> None:
    _train(tmp_path / "r", stop_after=1000)
    said: list[str] = []
    agent, _ = train(tmp_path / "r", gym.make("CartPole-v1"), CFG.replace(update_threads=1),
                     tutor=make_tutor(), env_name="CartPole-v1", progress=False,
                     log=said.append)
    assert agent.step == CFG.total_steps
    assert any("update_threads 0 -> 1" in m and "speed setting" in m for m in said), said
    assert RunFolder(tmp_path / "r").info()["status"] == "finished"


def test_a_resume_that_changes_lr_is_refused_naming_the_field(tmp_path: Path) -> None:
    _train(tmp_path / "r", stop_after=1000)
    before = (tmp_path / "r" / "metrics.jsonl").read_bytes()
    with pytest.raises(RunError, match=r"holds a different run \(lr: 0.001 there, 0.01 now\)"):
        train(tmp_path / "r", gym.make("CartPole-v1"), CFG.replace(lr=0.01, log_interval=100),
              tutor=make_tutor(), env_name="CartPole-v1", progress=False, log=lambda m: None)
    assert (tmp_path / "r" / "metrics.jsonl").read_bytes() == before  # nothing touched


def test_train_with_a_spec_is_train_with_keywords(tmp_path: Path) -> None:
    from agents.run import TrainSpec, train_with

    spec = TrainSpec(gym.make("CartPole-v1"), CFG.replace(total_steps=400), "CartPole-v1",
                     make_tutor(), label="spec", progress=False, log=lambda m: None)
    agent, _ = train_with(tmp_path / "r", spec)
    assert agent.step == 400 and RunFolder(tmp_path / "r").info()["label"] == "spec"
    with pytest.raises(TypeError):
        train(tmp_path / "x", gym.make("CartPole-v1"), CFG, tutor=None,
              env_name="CartPole-v1", no_such_option=True)


def test_ctrl_c_before_the_first_checkpoint_says_none_is_kept(tmp_path: Path) -> None:
    lines: list[str] = []
    env = _InterruptAt(gym.make("CartPole-v1"), at=200, value=0.0)
    with pytest.raises(KeyboardInterrupt):
        train(tmp_path / "r", env, CFG, tutor=None, env_name="CartPole-v1", progress=False,
              log=lines.append)
    assert not RunFolder(tmp_path / "r").has_checkpoint()
    assert any("before the first checkpoint (due at step 400" in m and "starts over" in m
               for m in lines), lines
    assert not any("is kept" in m for m in lines)


def test_a_run_whose_checkpoint_or_run_json_is_gone_is_not_silently_retrained(
        tmp_path: Path) -> None:
    short = DQNConfig(**{**CFG.to_dict(), "total_steps": 500})
    out = tmp_path / "r"
    train(out, gym.make("CartPole-v1"), short, tutor=None, env_name="CartPole-v1",
          progress=False, log=lambda m: None)
    metrics = (out / "metrics.jsonl").read_bytes()
    (out / "checkpoint.pt").unlink()
    with pytest.raises(RunError, match=r"records a finished run of 500 steps, but its "
                                       r"checkpoint.pt is missing.*--force"):
        train(out, gym.make("CartPole-v1"), short, tutor=None, env_name="CartPole-v1",
              progress=False, log=lambda m: None)
    assert (out / "metrics.jsonl").read_bytes() == metrics  # nothing was replaced
    (out / "run.json").unlink()
    with pytest.raises(RunError, match=r"holds config.json, metrics.jsonl.* but no run.json"):
        train(out, gym.make("CartPole-v1"), short, tutor=None, env_name="CartPole-v1",
              progress=False, log=lambda m: None)
    assert (out / "metrics.jsonl").read_bytes() == metrics
    mine = tmp_path / "mine"  # a folder of someone's own files that happen to share a name
    mine.mkdir()
    (mine / "report.md").write_text("# my notes\n")
    with pytest.raises(RunError, match=r"holds report.md but no run.json"):
        train(mine, gym.make("CartPole-v1"), short, tutor=None, env_name="CartPole-v1",
              progress=False, log=lambda m: None)
    assert (mine / "report.md").read_text() == "# my notes\n"
    train(mine, gym.make("CartPole-v1"), short, tutor=None, env_name="CartPole-v1",
          progress=False, log=lambda m: None, force=True)  # told to: overwritten
    assert RunFolder(mine).info()["status"] == "finished"


def test_loading_a_run_that_trains_now_without_a_checkpoint_says_so(tmp_path: Path) -> None:
    short = DQNConfig(**{**CFG.to_dict(), "total_steps": 300})
    train(tmp_path / "r", gym.make("CartPole-v1"), short, tutor=None, env_name="CartPole-v1",
          progress=False, log=lambda m: None)
    (tmp_path / "r" / "checkpoint.pt").unlink()
    folder = RunFolder(tmp_path / "r")
    folder.lock()  # (as the training process holds it)
    try:
        with pytest.raises(RunError, match="the run is training now and has not reached its "
                                           "first checkpoint"):
            load_agent(tmp_path / "r", gym.make("CartPole-v1"), None)
    finally:
        folder.unlock()
    with pytest.raises(RunError, match="stopped before its first checkpoint"):
        load_agent(tmp_path / "r", gym.make("CartPole-v1"), None)


def test_a_failed_restore_leaves_the_agent_as_it_was(tmp_path: Path) -> None:
    """The replay's capacity was checked last: a refused restore had already replaced the
    agent's weights, step and history."""
    a = DQN(gym.make("CartPole-v1"), CFG.replace(buffer_size=500))
    a.learn(400)
    a.save(tmp_path / "c.pt")
    b = DQN(gym.make("CartPole-v1"), CFG)
    b.learn(350)
    weights = [p.detach().clone() for p in b.q_net.parameters()]
    with pytest.raises(CheckpointError, match="another config \\(buffer_size: 500 there"):
        b.restore(tmp_path / "c.pt")
    assert b.step == 350 and all(torch.equal(w, p) for w, p in zip(
        weights, b.q_net.parameters(), strict=True))
    state = checkpoint.load(tmp_path / "c.pt")
    state["config"] = CFG.to_dict()  # the same config on paper, another buffer in fact
    with pytest.raises(CheckpointError, match="replay buffer is a VectorReplay of capacity 500"):
        b.load_state_dict(state)
    assert b.step == 350 and all(torch.equal(w, p) for w, p in zip(
        weights, b.q_net.parameters(), strict=True))
    c = DQN(gym.make("CartPole-v1"), CFG.replace(lr=0.05))  # the optimizer would keep 1e-3
    with pytest.raises(CheckpointError, match=r"lr: \S+ there, 0\.05 here"):
        c.restore(tmp_path / "c.pt")
    c.restore(tmp_path / "c.pt", weights_only=True)  # the networks alone: any config
    d = DQN(gym.make("CartPole-v1"), CFG.replace(log_interval=100, total_steps=2000,
                                                 buffer_size=500))
    d.restore(tmp_path / "c.pt")  # bookkeeping fields may differ, as on resume
    assert d.step == 400


def test_a_finished_run_is_extended_from_python_with_more_total_steps(tmp_path: Path) -> None:
    """With the default fraction decays, the new total re-resolved them: "holds a different
    run (epsilon_decay_steps: 150 there, 300 now ...); --force to overwrite it"."""
    cfg = DQNConfig(total_steps=300, learning_starts=100, buffer_size=1000,
                    checkpoint_interval=100, log_interval=100, seed=3)
    assert cfg.epsilon_decay_steps is None  # the fraction form
    train(tmp_path / "r", gym.make("CartPole-v1"), cfg, tutor=None, env_name="CartPole-v1")
    agent, _ = train(tmp_path / "r", gym.make("CartPole-v1"), cfg.replace(total_steps=600),
                     tutor=None, env_name="CartPole-v1")
    assert agent.step == 600
    saved = json.loads((tmp_path / "r" / "config.json").read_text())
    assert saved["total_steps"] == 600 and saved["epsilon_decay_steps"] == cfg.resolved(
        ).epsilon_decay_steps  # the run's own schedule, not 0.x of 600


def test_a_train_spec_checks_its_config_and_env_name() -> None:
    """config={...} was an AttributeError deep in train_with; env_name 'Acrobot-v1' with a
    CartPole env was recorded, so eval would rebuild the wrong env."""
    from agents import ConfigError
    from agents.run import TrainSpec

    env = gym.make("CartPole-v1")
    with pytest.raises(ConfigError, match=r"TrainSpec\(config=\.\.\.\) takes an agents\."
                                          r"DQNConfig, got dict"):
        TrainSpec(env, {"total_steps": 100}, "CartPole-v1")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"names another Gymnasium env than the one given "
                                          r"\('CartPole-v1'\)"):
        TrainSpec(env, CFG, "Acrobot-v1")
    TrainSpec(env, CFG, "CartPole-v1")
    TrainSpec(env, CFG, "my-cartpole")  # a name of the user's own: recorded as given


def test_a_network_that_does_not_fit_is_refused_before_any_layer_is_copied(
        tmp_path: Path) -> None:
    """torch copied the layers that fit before it raised on one that did not."""
    a = DQN(gym.make("CartPole-v1"), CFG.replace(mlp_hidden=(32, 16)))
    a.save(tmp_path / "a.pt")
    b = DQN(gym.make("CartPole-v1"), CFG)  # (32, 32): the first layer fits, the next do not
    before = [p.detach().clone() for p in b.q_net.parameters()]
    with pytest.raises(CheckpointError, match="does not fit this agent"):
        b.restore(tmp_path / "a.pt", weights_only=True)
    assert all(torch.equal(x, p) for x, p in zip(before, b.q_net.parameters(), strict=True))
