"""A platform engineer's review of the autoscale route (2026-12-25): Kubernetes' own default
HPA target (80%, not 60%), the stabilisation window in seconds for any dt, an SLO no replica
can meet, an option's typo, a gap in a CSV export, and env options for play and scorecard."""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import pytest

from envs_autoscale import baselines as b
from envs_autoscale import make_env, read_csv
from envs_autoscale import scorecard as sc
from knowfn.cli import main
from knowfn.errors import KnowfnWarning


def test_hpa_defaults_to_kubernetes_target_and_a_window_of_300_seconds() -> None:
    assert b.HPA().target == 0.8  # DefaultCPUUtilization = 80 (pkg/apis/autoscaling)
    assert (b.window_for(30), b.window_for(60), b.window_for(15), b.window_for(600)) == \
        (10, 5, 20, 1)
    entry = sc.baseline("hpa", env_options={"dt": 60})
    assert entry.policy.window == 5 and "default target 0.80" in entry.description
    assert "5-interval scale-down stabilisation" in entry.description


def test_an_slo_below_a_replicas_own_service_time_is_refused() -> None:
    floor = math.log(20) / 10
    with pytest.raises(ValueError, match=r"slo=0.2 s can never be met: a request's service "
                                         r"time alone has a p95 of ln\(20\)/mu = 0.2996 s"):
        make_env("train-steady", slo=0.2)
    make_env("train-steady", slo=floor + 1e-3)  # (meetable: an idle replica is just under)
    make_env("train-steady", slo=0.1, mu=40.0)  # (faster replicas: 0.075 s)


def test_an_unknown_option_names_the_closest_and_the_list() -> None:
    with pytest.raises(TypeError, match=r"unknown autoscale env option 'max_replica' — did "
                                        r"you mean 'max_replicas'\?; the options are scale, "
                                        r"mu, slo, startup"):
        make_env("train-steady", max_replica=10)


def test_a_gap_in_an_export_is_warned_about_at_its_line(tmp_path: Path) -> None:
    rows = [f"{60 * i},{600}" for i in range(30)] + [f"{60 * i},{600}" for i in range(50, 80)]
    p = tmp_path / "gap.csv"
    p.write_text("timestamp,requests\n" + "\n".join(rows) + "\n")
    with pytest.warns(KnowfnWarning, match=r"gap.csv:31: the next row comes 21 min later, "
                                           r"where rows are usually 60 s apart: this row's "
                                           r"600 requests are spread over the whole gap"):
        trace = read_csv(p)
    assert trace.rates[60] == pytest.approx(600 / 1260)  # (read as documented, and said)
    quiet = tmp_path / "quiet.csv"  # the same stretch written as rows of 0: no warning
    quiet.write_text("timestamp,requests\n" + "\n".join(
        f"{60 * i},{600 if i < 30 or i >= 50 else 0}" for i in range(80)) + "\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error", KnowfnWarning)
        read_csv(quiet)


def test_play_and_scorecard_take_env_options(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["play", "--env", "autoscale:eval-steady", "--rules", "autoscale",
                 "--episodes", "1", "--env-arg", "max_replicas=12"]) == 0
    capsys.readouterr()
    assert main(["play", "--env", "autoscale", "--rules", "autoscale", "--episodes", "1",
                 "--env-arg", "max_replica=12"]) == 1
    assert "did you mean 'max_replicas'?" in capsys.readouterr().err
    assert main(["scorecard", "--baselines", "hpa", "--scenarios", "eval-steady",
                 "--seeds", "1", "--env-arg", "max_replicas=12", "--format", "json"]) == 0
    out = capsys.readouterr().out
    assert '"max_replicas": 12' in out
    assert main(["scorecard", "--baselines", "hpa", "--seeds", "1",
                 "--env-arg", "scenario=eval-flash"]) == 1
    assert "the scenarios are --scenarios'" in capsys.readouterr().err


def test_a_gap_within_two_intervals_is_not_warned_about(tmp_path: Path) -> None:
    """A 1 s log's 5 s hole changes no 30 s interval: nothing to say (review of the gap
    warning, same day)."""
    rows = [f"{t},{2}" for t in range(0, 600) if not 300 <= t < 305]
    p = tmp_path / "secs.csv"
    p.write_text("timestamp,requests\n" + "\n".join(rows) + "\n")
    with warnings.catch_warnings():
        warnings.simplefilter("error", KnowfnWarning)
        read_csv(p)
    assert b.window_for(120) == 3  # (halves up: 2.5 intervals of 120 s are 3)


def test_a_start_hour_outside_the_day_is_refused_and_a_scenario_typo_gets_a_hint(
        tmp_path: Path) -> None:
    import numpy as np

    from envs_autoscale.traces import Trace, TraceError, UnknownScenario, scenario

    with pytest.raises(ValueError, match=r"start_hour must be a finite hour of the day \(0..24\)"):
        Trace(np.ones(3), start_hour=25)
    assert Trace(np.ones(3), start_hour=24).start_hour == 24.0
    p = tmp_path / "load.csv"
    p.write_text("t,rps\n0,1\n30,2\n", encoding="utf-8")
    with pytest.raises(TraceError, match="start_hour must be an hour of the day"):
        read_csv(p, start_hour=-1)
    with pytest.raises(UnknownScenario, match="did you mean 'eval-flash'"):
        scenario("eval-flsh")
