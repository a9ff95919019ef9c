"""The autoscale domain after the review of 2026-12-24: env options checked by name, reset
options refused, unseeded envs random, dt and the CSV suffix, the play fallback, run folders
of a CSV trace evaluated from anywhere."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from envs_autoscale import Trace, make_env
from envs_autoscale.scorecard import baseline


def _csv(path: Path, rows: int = 40, step: int = 30) -> Path:
    path.write_text("timestamp,requests\n" + "".join(f"{step * i},{900 + 30 * i}\n"
                                                     for i in range(rows)))
    return path


@pytest.mark.parametrize(("options", "error", "says"), [
    ({"scale": -1}, ValueError, "scale (the factor every request rate is multiplied by) must"),
    ({"scale": math.nan}, ValueError, "scale (the factor"),
    ({"scale": "2"}, TypeError, "scale (the factor"),
    ({"safe_utilisation": "0.5"}, TypeError, "safe_utilisation (the utilisation"),
    ({"reward_scale": "1"}, TypeError, "reward_scale (the factor from cost to reward)"),
    ({"replica_cost": 1e308}, ValueError, "reward as low as"),
    ({"dt": 60}, ValueError, "the named scenarios are made of 30 s intervals"),
])
def test_env_options_are_checked_by_name(options: dict[str, object], error: type,
                                         says: str) -> None:
    with pytest.raises(error, match=re.escape(says)):
        make_env("train-steady", **options)


def test_reset_options_are_refused_and_an_unseeded_env_is_random() -> None:
    env = make_env("train-steady")
    with pytest.raises(ValueError, match=r"reset\(options=\{'initial': 30\}\): this env takes "
                                         r"no reset options"):
        env.reset(options={"initial": 30})
    env.reset(options={})  # (empty: nothing ignored)
    firsts = {float(make_env("train-steady").reset()[1]["request_rate"]) for _ in range(4)}
    assert len(firsts) > 1  # was the same trace (seed 0) for every unseeded env
    a, b = make_env("train-steady"), make_env("train-steady")
    assert a.reset(seed=3)[1]["request_rate"] == b.reset(seed=3)[1]["request_rate"]


def test_a_trace_checks_its_rates_and_start_hour() -> None:
    assert Trace([10.0, 20.0]).rates.dtype == np.float64  # a list of numbers is fine
    with pytest.raises(ValueError, match="start_hour must be a finite hour"):
        Trace(np.array([10.0]), float("nan"))
    with pytest.raises(ValueError, match="rates must be numbers"):
        Trace(["a", "b"])  # type: ignore[arg-type]


def test_a_csv_trace_takes_dt_and_any_case_of_its_suffix(tmp_path: Path) -> None:
    upper = _csv(tmp_path / "Trace.CSV", rows=120)
    assert len(make_env(str(upper)).reset(seed=0)[0]) == 10
    env = make_env(str(upper), dt=60)
    assert len(env._trace(0)) == 60  # 120 rows of 30 s on 60 s intervals
    last = {}
    env.reset(seed=0)
    for _ in range(60):
        _, _, _, trunc, last = env.step(2)
    assert trunc and last["hour"] == pytest.approx(1.0, abs=0.02)  # an hour, not two


def test_play_falls_back_on_hold_not_on_action_0(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    from knowfn.cli import main

    rules = tmp_path / "breach.yaml"
    rules.write_text("knowfn: 1\nactions: [down2, down1, hold, up1, up2]\nfeatures:\n"
                     "  import: [envs_autoscale.features]\nrules:\n  - name: breach\n"
                     "    when: p95_ratio > 1\n    prefer: up2\n")
    assert main(["play", "--env", "autoscale:eval-steady", "--rules", str(rules),
                 "--episodes", "1"]) == 0
    out = capsys.readouterr().out
    assert "game 1: score -86.4" in out  # the scorecard's rules alone (hold); down2: -3716


def test_the_calibration_note_says_when_no_target_met_the_bound() -> None:
    entry = baseline("hpa-calibrated", env_options={"max_replicas": 8})
    assert "no target met <= 1% SLO-violating intervals there; the one with the fewest" in \
        entry.description


def test_a_run_on_a_relative_csv_trace_records_its_absolute_path(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from knowfn.cli import main

    (tmp_path / "csv").mkdir()
    _csv(tmp_path / "csv" / "day.csv", rows=60)
    monkeypatch.chdir(tmp_path)
    run = tmp_path / "run"
    assert main(["train", "--env", "autoscale:csv/day.csv", "--no-tutor", "--steps", "200",
                 "--set", "learning_starts=100", "--threads", "1", "--no-progress",
                 "--out", str(run)]) == 0
    env = json.loads((run / "run.json").read_text())["env"]
    assert env == f"autoscale:{tmp_path / 'csv' / 'day.csv'}"
    monkeypatch.chdir("/")
    assert main(["eval", str(run), "--episodes", "1"]) == 0
