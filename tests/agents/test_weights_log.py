"""Train records carry each guide's learned weight (and the HTML report of that real, tiny run
plots them); a failed train marks its folder "failed"."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import knowfn
from agents import DQNConfig, checkpoint
from agents.run import RunFolder, guide_weights, train
from knowfn.html_report import write_html
from tests.agents.fakes import FakeTutor

CFG = DQNConfig(total_steps=600, learning_starts=200, batch_size=32, train_freq=2,
                target_update_interval=100, mlp_hidden=(16, 16), tau_decay_steps=600,
                epsilon_decay_steps=600, checkpoint_interval=250, log_interval=100, seed=3)


@knowfn.guide(actions=["left", "right"])
def lean(obs: np.ndarray) -> str:
    return "right" if obs[2] + 0.5 * obs[3] > 0 else "left"


@knowfn.guide(actions=["left", "right"], weight=2.0)
def contrary(obs: np.ndarray) -> str:
    return "left" if obs[2] + 0.5 * obs[3] > 0 else "right"


class _NoWeights(FakeTutor):
    """A third-party tutor: the protocol, a report, and no ``weights()``."""

    def report(self) -> Any:
        return knowfn.AccuracyReport.from_records([])


def _train(out: Path, tutor: Any, env: Any = None) -> Any:
    agent, _ = train(out, env or gym.make("CartPole-v1"), CFG, tutor=tutor,
                     env_name="CartPole-v1", progress=False, log=lambda m: None)
    return agent


def test_each_train_record_holds_every_guides_weight(tmp_path: Path) -> None:
    tutor = knowfn.Tutor([lean, contrary], seed=3)
    _train(tmp_path / "r", tutor)
    train_recs = RunFolder(tmp_path / "r").metrics("train")
    assert [r["step"] for r in train_recs] == list(range(100, 601, 100))
    for r in train_recs:
        assert set(r["weights"]) == {"lean", "contrary"}
        assert all(isinstance(w, float) for w in r["weights"].values())
    # the last record is written at the last step: the tutor's final weights, exactly
    assert train_recs[-1]["weights"] == tutor.weights()
    # before any evidence the weights are the priors; learning then moves them
    assert train_recs[0]["weights"] == {"lean": 1.0, "contrary": 2.0}
    assert train_recs[-1]["weights"] != train_recs[0]["weights"]
    # the report that run wrote shows the same final weights
    rows = {r["name"]: r for r in json.loads((tmp_path / "r" / "report.json").read_text())
            ["rows"]}
    assert rows["lean"]["weight"] == pytest.approx(train_recs[-1]["weights"]["lean"])
    # and the run's HTML report plots them, one line per guide
    page = write_html(tmp_path / "r").read_text(encoding="utf-8")
    assert page.count('<polyline points="') >= 2 + 2  # two guides, return + rolling mean
    assert "<title>lean</title>" in page and "<title>contrary</title>" in page
    assert "CartPole-v1" in page


def test_plain_runs_and_tutors_without_weights_log_no_weights_key(tmp_path: Path) -> None:
    plain = RunFolder(tmp_path / "plain")
    _train(plain.path, None)
    fake = RunFolder(tmp_path / "fake")
    policy = _NoWeights(policy=lambda obs: int(obs[2] > 0))
    assert not hasattr(policy, "weights")
    _train(fake.path, policy)
    for folder in (plain, fake):
        recs = folder.metrics("train")
        assert recs and not any("weights" in r for r in recs)


def test_guide_weights_accepts_numpy_values_and_skips_what_has_none() -> None:
    class NumpyTutor:
        def weights(self) -> dict[str, Any]:
            return {"a": np.float64(1.5), "b": np.float32(0.25)}

    got = guide_weights(NumpyTutor())
    assert got == {"a": 1.5, "b": 0.25} and all(type(v) is float for v in got.values())
    assert guide_weights(None) is None
    assert guide_weights(FakeTutor()) is None


class _FailAt(gym.Wrapper[Any, Any, Any, Any]):
    """Raises ``error`` at env step ``at`` (a bug in an env or a rule's env code)."""

    def __init__(self, env: Any, at: int, error: Exception) -> None:
        super().__init__(env)
        self.at, self.error, self.n = at, error, 0

    def step(self, action: Any) -> Any:
        self.n += 1
        if self.n == self.at:
            raise self.error
        return self.env.step(action)


def test_a_failed_train_marks_the_folder_failed_with_the_error(tmp_path: Path) -> None:
    env = _FailAt(gym.make("CartPole-v1"), at=400, error=RuntimeError("sensor <b> offline"))
    with pytest.raises(RuntimeError, match="sensor <b> offline"):
        _train(tmp_path / "r", None, env)  # short episodes: a checkpoint before 400
    folder = RunFolder(tmp_path / "r")
    info = folder.info()
    assert info["status"] == "failed"
    assert info["error"] == "RuntimeError: sensor <b> offline"
    assert not folder.is_locked()
    # the last checkpoint before the failure is kept, and run.json says where it is
    assert checkpoint.load(folder.checkpoint)["meta"]["step"] == info["steps_done"] < 400


def test_a_failure_after_learning_marks_the_folder_failed(tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch
                                                          ) -> None:
    """The final checkpoint is part of training: a full disk there fails the run too."""
    real = checkpoint.save

    def save(path: Any, state: Any) -> None:
        if state["meta"]["step"] >= CFG.total_steps:
            raise OSError(28, "No space left on device")
        real(path, state)

    monkeypatch.setattr(checkpoint, "save", save)
    with pytest.raises(OSError, match="No space left"):
        _train(tmp_path / "r", None)
    info = RunFolder(tmp_path / "r").info()
    assert info["status"] == "failed" and "No space left on device" in info["error"]
