"""The autoscale domain after the second review of 2026-12-24: no step before reset, a CSV
trace's partly covered last interval, one forbidden action counted once, the utilisation a
scale-down leaves measured on the replicas that served, and a scorecard of runs trained with
another dt refused up front."""

from __future__ import annotations

import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from envs_autoscale import AutoscaleEnv, Trace, read_csv
from envs_autoscale.baselines import run_episode
from envs_autoscale.features import _after
from envs_autoscale.traces import TraceError
from knowfn.errors import KnowfnError


def _flat(rate: float, n: int = 12) -> Trace:
    return Trace(np.full(n, rate), 0.0, "flat")


def test_step_before_any_reset_is_refused() -> None:
    env = AutoscaleEnv(_flat(20.0))
    with pytest.raises(gym.error.ResetNeeded, match=r"call reset\(\) before step\(\)"):
        env.step(2)
    env.reset(seed=0)
    assert env.step(2)[0].shape == env.observation_space.shape


def test_a_partly_covered_last_interval_keeps_the_rate(tmp_path: Path) -> None:
    f = tmp_path / "t.csv"  # 45 requests per 45 s: 1 req/s throughout, 135 s in all
    f.write_text("timestamp,requests\n0,45\n45,45\n90,45\n")
    trace = read_csv(f, dt=30)
    assert len(trace.rates) == 5  # the last interval covers 15 of its 30 s
    assert np.allclose(trace.rates, 1.0), trace.rates  # (it read 0.5 there)


def test_an_iso_timestamp_out_of_range_gets_no_milliseconds_hint(tmp_path: Path) -> None:
    f = tmp_path / "t.csv"
    f.write_text("timestamp,requests\n0001-01-01T00:30:00+01:00,5\n")
    with pytest.raises(TraceError, match="out of range") as err:
        read_csv(f)
    assert "milliseconds" not in str(err.value)


def test_a_clipped_unsafe_scale_down_counts_as_one_constrain_violation() -> None:
    # 27 req/s needs 3 replicas at 90%: down2 from 1 replica is both below the floor
    # (clipped: nothing changes) and unsafe; one forbidden action, counted once
    env = AutoscaleEnv(_flat(27.0), initial=1, min_replicas=1)
    out = run_episode(env, lambda obs, info: 0, seed=0)
    assert out["bad"] == 12.0


def test_utilisation_after_a_scale_down_is_on_the_replicas_that_served() -> None:
    # two replicas served at 90%; two more finished starting with the interval
    info = {"replicas": 4, "served": 2}
    assert _after(0.9, info, 1) == pytest.approx(0.6)
    assert _after(0.9, info, 2) == pytest.approx(0.9)
    assert _after(0.9, {"replicas": 4}, 1) == pytest.approx(1.2)  # (no served: all ready)
    assert _after(0.9, info, 4) is None
    env = AutoscaleEnv(_flat(18.0), initial=2, startup=1)
    env.reset(seed=0)
    _, _, _, _, info = env.step(4)  # up2: both serve from the next interval on
    assert (info["replicas"], info["served"]) == (4, 2)
    assert info["utilisation"] == pytest.approx(0.9, abs=0.01)
    got = _after(info["utilisation"], info, 1)
    assert got is not None
    _, _, _, _, after = env.step(1)  # down1: three replicas carry the load
    assert after["utilisation"] == pytest.approx(got, abs=0.02)


def test_a_scorecard_of_runs_with_another_dt_is_refused_up_front() -> None:
    from knowfn.commands.scorecard import _check_dt

    _check_dt({}, ["eval-flash"], ["hpa-calibrated"])  # dt 30: fine
    _check_dt({"dt": 60}, ["my.csv"], ["hpa", "static"])  # a CSV trace: fine
    for scenarios, baselines, names in ((["eval-flash"], ["hpa"], "scenario 'eval-flash'"),
                                        (["a.csv"], ["hpa-calibrated"],
                                         "baseline 'hpa-calibrated'")):
        with pytest.raises(KnowfnError, match=re.escape(names)) as err:
            _check_dt({"dt": 60}, scenarios, baselines)
        assert "--scenarios FILE.csv" in str(err.value)


def test_none_among_other_baselines_is_refused_saying_why() -> None:
    from envs_autoscale.scorecard import baseline_names

    assert baseline_names("none") == ()
    with pytest.raises(KnowfnError, match="'none' means no baseline and stands alone"):
        baseline_names("none,hpa")


def test_milliseconds_counted_from_zero_are_warned_about(tmp_path: Path) -> None:
    from knowfn.errors import KnowfnWarning

    ms = tmp_path / "ms.csv"  # an hour of per-second counts, in milliseconds
    ms.write_text("timestamp,requests\n" + "".join(f"{1000 * i},50\n" for i in range(3600)))
    with pytest.warns(KnowfnWarning, match=r"ms.csv: every row is a whole multiple of 1000 s "
                                           r".*divide them by 1000"):
        read_csv(ms)
    ok = tmp_path / "ok.csv"  # per minute, in seconds: no warning
    ok.write_text("timestamp,requests\n" + "".join(f"{60 * i},50\n" for i in range(60)))
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_csv(ok)
