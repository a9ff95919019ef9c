"""rules/autoscale.yaml: it checks, `knowfn play --env autoscale` runs it, its constrains hold
in the states they are written for, and the rules alone never break a bound or scale unsafely."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

import knowfn
from envs_autoscale import ACTIONS
from envs_autoscale.baselines import evaluate_policy, tutor_policy
from knowfn.cli import main

RULES = str(Path(__file__).resolve().parents[2] / "rules" / "autoscale.yaml")


def _info(ready: int = 10, starting: int = 0, util: float = 0.4, p95: float = 0.2,
          breach_age: int = 100, lo: int = 1, hi: int = 40, growth: float = 0.0
          ) -> dict[str, Any]:
    rate = util * ready * 10
    return {"replicas": ready, "starting": starting, "utilisation": util, "latency_p95": p95,
            "slo": 0.5, "breach_age": breach_age, "min_replicas": lo, "max_replicas": hi,
            "request_rate": rate, "previous_rate": rate / (1 + growth), "mu": 10.0,
            "queue": 0.0}


@pytest.fixture(scope="module")
def tutor() -> knowfn.Tutor:
    return knowfn.Tutor(knowfn.load_rules(RULES))


def _advice(tutor: knowfn.Tutor, **state: Any) -> tuple[str | None, set[str]]:
    a = tutor.advise(np.zeros(10, np.float32), _info(**state), record=False)
    allowed = {ACTIONS[i] for i in np.flatnonzero(a.mask)}
    return (None if a.action is None else ACTIONS[a.action]), allowed


def test_check_passes(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["check", RULES]) == 0
    assert "ok" in capsys.readouterr().out


def test_guides_track_the_band_and_breaches(tutor: knowfn.Tutor) -> None:
    assert _advice(tutor, util=0.4)[0] == "hold"
    assert _advice(tutor, util=0.6)[0] == "up1"
    assert _advice(tutor, util=0.8)[0] == "up2"
    assert _advice(tutor, util=0.4, p95=0.9, breach_age=0)[0] == "up2"
    assert _advice(tutor, util=0.2)[0] == "down1"


def test_surges_scale_up_and_starting_capacity_counts(tutor: knowfn.Tutor) -> None:
    assert _advice(tutor, util=0.4, growth=0.2)[0] == "up2"      # the rate rose 20%
    assert _advice(tutor, util=0.4, growth=0.05)[0] == "hold"    # noise
    # 0.6 utilisation of 10 ready replicas is 60 req/s: with 4 more starting, 43% of 14
    assert _advice(tutor, util=0.6, starting=4)[0] == "hold"


def test_constrains(tutor: knowfn.Tutor) -> None:
    downs = {"down1", "down2"}
    assert not downs & _advice(tutor, util=0.3, starting=1)[1]          # starting replicas
    assert not downs & _advice(tutor, util=0.3, breach_age=7)[1]         # right after a breach
    assert downs <= _advice(tutor, util=0.3, breach_age=8)[1]
    assert not downs & _advice(tutor, ready=4, util=0.7)[1]              # 0.7·4/3 > 0.85
    _, allowed = _advice(tutor, ready=10, util=0.7)                       # 0.78 ok, 0.875 not
    assert "down1" in allowed and "down2" not in allowed
    assert not downs & _advice(tutor, ready=1, util=0.1)[1]              # at min
    assert "down2" not in _advice(tutor, ready=2, util=0.1)[1]
    assert not {"up1", "up2"} & _advice(tutor, ready=40, util=0.95)[1]   # at max
    assert "up2" not in _advice(tutor, ready=39, util=0.95)[1]


def test_rules_alone_never_break_a_bound_or_scale_unsafely(tutor: knowfn.Tutor) -> None:
    table = evaluate_policy(tutor_policy(tutor), ["train-flash", "train-bursty"], [0],
                            name="rules")
    assert all(r.constrain_violations == 0 for r in table.rows)
    assert all(r.scaling_actions > 0 for r in table.rows)


def test_play_runs_the_rules_alone(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["play", "--env", "autoscale:train-steady", "--rules", RULES,
                 "--episodes", "1", "--max-steps", "200"]) == 0
    out = capsys.readouterr().out
    assert "game 1: score -" in out and "breach_scale_up" in out and "cover%" in out
