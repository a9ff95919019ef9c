"""A review of the SB3 route (2026-12-25): a Ctrl-C under --force keeps the new run, SB3's
own logs when asked for, TutorFeedback checks its tutor, a plain MaskablePPO loaded with
tau refused, load keyword typos named, a spent tau on resume warned, short runs warned,
and a failing env not blamed on --set."""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import pytest
from sb3_contrib import MaskablePPO
from stable_baselines3 import PPO

import knowfn
from knowfn.integrations import ConstrainMask, TutoredMaskablePPO, TutorFeedback, sb3

from .common import RULES, tutor

SMALL_DQN = dict(learning_starts=200, buffer_size=5_000, train_freq=4,
                 target_update_interval=250, tau_start=0.5)


def _train(out: Path, steps: int = 600, **kw: Any) -> Any:
    kw.setdefault("log", lambda _: None)
    return sb3.train(out, "CartPole-v1", steps=steps, seed=0, log_interval=200,
                     algo="sb3-dqn", rules=RULES, algo_kwargs=SMALL_DQN, **kw)


def test_a_ctrl_c_under_force_keeps_the_run_that_got_further(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """It put the previous run back, as for a failure, and so lost the interrupted one's
    model though the log said it was kept; now the run that got further stays."""
    out = tmp_path / "run"
    _train(out)  # (600 steps, finished)
    said: list[str] = []

    def stop_at(n: int) -> Any:
        def on_step(self: Any) -> bool:
            if self.num_timesteps >= n:
                raise KeyboardInterrupt
            return True
        return on_step

    monkeypatch.setattr(sb3.RunRecords, "_on_step", stop_at(300))
    with pytest.raises(KeyboardInterrupt):
        _train(out, steps=2000, force=True, log=said.append)
    info = json.loads((out / "run.json").read_text())  # an early Ctrl-C: the old run is back
    assert info["status"] == "finished" and info["steps_done"] == 600
    assert any("before the previous run's 600: " in s for s in said)
    monkeypatch.setattr(sb3.RunRecords, "_on_step", stop_at(800))
    with pytest.raises(KeyboardInterrupt):
        _train(out, steps=2000, force=True, log=said.append)
    info = json.loads((out / "run.json").read_text())  # further than it: the new one stays
    assert info["status"] == "interrupted" and info["total_steps"] == 2000
    assert "sb3_model.zip" in info["kept"] and (out / "sb3_model.zip").is_file()
    assert not (out / sb3.PREVIOUS).exists()
    assert any("the previous run (600 steps) was discarded" in s for s in said)


def test_sb3s_own_logs_when_asked_for(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                      ) -> None:
    tb = tmp_path / "tb"
    sb3.train(tmp_path / "a", "CartPole-v1", steps=600, seed=0, log_interval=200,
              log=lambda _: None, algo="sb3-dqn", rules=RULES,
              algo_kwargs={**SMALL_DQN, "tensorboard_log": str(tb), "verbose": 1})
    assert any(tb.rglob("events.out.tfevents.*"))
    assert "total_timesteps" in capsys.readouterr().out


def test_tutor_feedback_checks_its_tutor_against_the_env() -> None:
    with pytest.raises(TypeError, match="TutorFeedback: tutor= takes a tutor"):
        TutorFeedback("rules.yaml")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="feedback_starts is the step feedback starts at"):
        TutorFeedback(tutor(), feedback_starts=-5)
    three = knowfn.Tutor([knowfn.guide(lambda obs: "a", name="g", actions=["a", "b", "c"])])
    model = PPO("MlpPolicy", "CartPole-v1", n_steps=64, batch_size=32, seed=0)
    with pytest.raises(ValueError, match=r"TutorFeedback: the tutor knows 3 actions"):
        model.learn(64, callback=TutorFeedback(three))


def test_a_plain_maskable_ppo_loaded_with_tau_is_refused(tmp_path: Path) -> None:
    t = tutor()
    env = ConstrainMask(gym.make("CartPole-v1"), t)
    MaskablePPO("MlpPolicy", env, n_steps=64, batch_size=32, seed=0).save(tmp_path / "plain")
    with pytest.raises(ValueError, match="MaskableActorCriticPolicy is not a "
                                         "TutoredMaskablePolicy"):
        TutoredMaskablePPO.load(tmp_path / "plain", env=env, tutor=t, tau_start=0.9)
    TutoredMaskablePPO.load(tmp_path / "plain", env=env, tutor=t)  # (tau 0: fine)
    with pytest.raises(TypeError, match=r"unknown keyword 'tau_strat' — did you mean "
                                        r"'tau_start'\?"):
        TutoredMaskablePPO.load(tmp_path / "plain", env=env, tutor=t, tau_strat=0.5)


def test_a_resume_whose_tau_is_spent_is_warned(tmp_path: Path) -> None:
    t = tutor()
    env = ConstrainMask(gym.make("CartPole-v1"), t)
    model = TutoredMaskablePPO("MlpPolicy", env, tutor=t, tau_start=0.9, n_steps=64,
                               batch_size=32, seed=0)
    model.learn(256)
    with pytest.warns(UserWarning, match=r"learn\(reset_num_timesteps=False\): the model has "
                                         r"256 timesteps .* already at tau_end=0"):
        model.learn(64, reset_num_timesteps=False)
    with warnings.catch_warnings():
        warnings.simplefilter("error", UserWarning)
        model.learn(64)  # (a new count restarts the schedule: nothing to say)


def test_short_runs_and_failing_envs_are_said_as_what_they_are(tmp_path: Path) -> None:
    said: list[str] = []
    sb3.train(tmp_path / "ppo", "CartPole-v1", steps=100, seed=0, log_interval=50,
              log=said.append, algo="maskable-ppo", rules=RULES, algo_kwargs={"n_steps": 128})
    assert any("less than one rollout (n_steps=128 per env)" in s for s in said)
    said.clear()
    sb3.train(tmp_path / "dqn", "CartPole-v1", steps=150, seed=0, log_interval=50,
              log=said.append, algo="sb3-dqn", rules=RULES, algo_kwargs=SMALL_DQN)
    assert any("is not more than learning_starts=200" in s for s in said)

    class Flaky(gym.Wrapper[Any, Any, Any, Any]):
        def step(self, action: Any) -> Any:
            raise RuntimeError("sensor offline")

    with pytest.raises(sb3.ModelError, match="sensor offline") as err:
        sb3.train(tmp_path / "flaky", lambda: Flaky(gym.make("CartPole-v1")), steps=300,
                  seed=0, log=lambda _: None, algo="sb3-dqn", rules=RULES)
    assert err.value.keywords is False  # (no --set was given: not blamed on it)


def test_sb3s_own_tau_is_no_misspelt_tutoring_keyword(tmp_path: Path) -> None:
    from knowfn.integrations import TutoredDQN

    t = tutor()
    env = ConstrainMask(gym.make("CartPole-v1"), t)
    TutoredDQN("MlpPolicy", env, tutor=t, learning_starts=10, buffer_size=100,
               seed=0).save(tmp_path / "dqn")
    assert TutoredDQN.load(tmp_path / "dqn", env=env, tutor=t, tau=0.5).tau == 0.5
    with pytest.raises(TypeError, match=r"unknown keyword 'tau_strat'"):
        TutoredDQN.load(tmp_path / "dqn", env=env, tutor=t, tau_strat=0.5)


def test_feedback_starts_is_checked_where_it_is_given() -> None:
    from knowfn.integrations import TutoredDQN

    t = tutor()
    env = ConstrainMask(gym.make("CartPole-v1"), t)
    for bad in ("abc", -5, 2.5, True):
        with pytest.raises(ValueError, match="TutoredDQN: feedback_starts is the step"):
            TutoredDQN("MlpPolicy", env, tutor=t, feedback_starts=bad)
        with pytest.raises(ValueError, match="TutoredMaskablePPO: feedback_starts is the"):
            TutoredMaskablePPO("MlpPolicy", env, tutor=t, feedback_starts=bad)
