"""Baselines: HPA against hand-computed cases of the Kubernetes formula, stabilisation, the
calibration objective, static and step scaling, evaluate_policy's table, and the refusal of
bad arguments by name."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from envs_autoscale import ACTIONS, Trace
from envs_autoscale.baselines import (
    HPA,
    Static,
    StepScaling,
    action_for,
    calibrate_hpa,
    evaluate_policy,
    hpa_desired,
    run_episode,
)
from envs_autoscale.env import AutoscaleEnv


@pytest.mark.parametrize(("ready", "starting", "util", "target", "want"), [
    (4, 0, 0.8, 0.4, 8),     # docs: 200m of 100m → double
    (4, 0, 0.2, 0.4, 2),     # docs: 50m of 100m → halve
    (5, 0, 0.65, 0.6, 5),    # ratio 1.083: inside the 10% tolerance → no change
    (5, 0, 0.55, 0.6, 5),    # ratio 0.917: inside the tolerance
    (5, 0, 0.67, 0.6, 6),    # ratio 1.117 → ceil(5.58) = 6
    (3, 0, 0.9, 0.5, 6),     # ratio 1.8 → ceil(5.4) = 6
    (10, 0, 0.21, 0.6, 4),   # ratio 0.35 → ceil(3.5) = 4
    (4, 2, 0.9, 0.6, 6),     # scale-up with 2 starting pods at 0%: new ratio 1.0 → no change
    (4, 1, 0.9, 0.5, 8),     # new ratio 0.9·4/5/0.5 = 1.44 → ceil(5 × 1.44) = 8
    (4, 4, 0.9, 0.6, 8),     # new ratio 0.75: reverses the direction → no change
    (6, 2, 0.2, 0.6, 2),     # scale-down ignores starting pods: ceil(6 × 0.333) = 2
])
def test_hpa_formula_hand_computed(ready: int, starting: int, util: float, target: float,
                                   want: int) -> None:
    assert hpa_desired(ready, starting, util, target) == want


def _info(ready: int, util: float, starting: int = 0, lo: int = 1, hi: int = 40) -> dict:
    return {"replicas": ready, "starting": starting, "total": ready + starting,
            "utilisation": util, "min_replicas": lo, "max_replicas": hi}


def test_scale_down_stabilisation_takes_the_max_over_the_window() -> None:
    hpa = HPA(target=0.5, window=3)
    assert hpa.recommend(_info(10, 0.5)) == 10           # raw 10
    assert hpa.recommend(_info(10, 0.3)) == 10           # raw 6, window max 10
    assert hpa.recommend(_info(10, 0.35)) == 10          # raw 7, window max 10
    assert hpa.recommend(_info(10, 0.3)) == 7            # window {6, 7, 6}: max 7
    assert hpa.recommend(_info(7, 0.3)) == 7             # raw ceil(4.2) = 5; {7, 6, 5}: 7
    assert hpa.recommend(_info(7, 0.3)) == 6             # {6, 5, 5}: 6
    hpa.reset()
    assert hpa.recommend(_info(10, 0.3)) == 6            # fresh history


def test_scale_up_is_immediate_and_bounded_and_clipped_to_two() -> None:
    hpa = HPA(target=0.5, window=10)
    hpa.recommend(_info(10, 0.1))
    assert hpa.recommend(_info(10, 1.0)) == 20           # a low window never holds scale-up
    assert HPA(target=0.5).recommend(_info(10, 1.0, hi=12)) == 12
    assert HPA(target=0.5).recommend(_info(3, 0.05, lo=2)) == 2
    assert ACTIONS[HPA(target=0.5)(None, _info(10, 1.0))] == "up2"
    assert ACTIONS[HPA(target=0.5, window=1)(None, _info(10, 0.2))] == "down2"
    assert [action_for(d) for d in (-5, -1, 0, 1, 9)] == [0, 1, 2, 3, 4]


def test_static_and_step_scaling() -> None:
    assert ACTIONS[Static(8)(None, _info(5, 0.5))] == "up2"
    assert ACTIONS[Static(8)(None, _info(8, 0.5))] == "hold"
    step = StepScaling(cooldown=2)
    assert ACTIONS[step(None, _info(5, 0.9))] == "up2"
    assert ACTIONS[step(None, _info(5, 0.1))] == "hold"      # cooling down
    assert ACTIONS[step(None, _info(5, 0.1))] == "hold"
    assert ACTIONS[step(None, _info(5, 0.1))] == "down2"
    assert ACTIONS[step(None, _info(5, 0.75))] == "up1"      # up ignores the cooldown


def test_run_episode_counts_what_happened() -> None:
    env = AutoscaleEnv(Trace(np.full(20, 50.0)), initial=10, startup=0)
    always_down: Any = lambda obs, info: 0                    # noqa: E731
    got = run_episode(env, always_down, seed=0)
    assert got["scaled"] == 5                                 # 10 → 1 in steps of 2 (the last 1)
    assert got["bad"] > 0 and got["violation_pct"] > 50       # below the need, then overloaded
    assert got["cost"] == pytest.approx(8 + 6 + 4 + 2 + 1 * 16)


def test_evaluate_policy_table_and_calibration_objective() -> None:
    kw: dict[str, Any] = {"max_replicas": 30}
    table = evaluate_policy(Static(30), ["train-steady", "train-ramp"], [0], **kw)
    assert [r.scenario for r in table.rows] == ["train-steady", "train-ramp"]
    assert table.row("train-steady").cost > 0 and "| static |" in table.to_markdown()
    assert table.to_records()[0]["policy"] == "static"
    hpa, tables = calibrate_hpa(["train-steady"], [0], targets=(0.3, 0.6, 0.9),
                                max_violation_pct=1.0, **kw)
    by = {t.policy: t.rows[0] for t in tables}
    ok = [t for t in (0.3, 0.6, 0.9) if by[f"hpa@{t:.2f}"].slo_violation_pct <= 1.0]
    cheapest = min(ok, key=lambda t: by[f"hpa@{t:.2f}"].cost)
    assert hpa.target == cheapest and by["hpa@0.90"].slo_violation_pct > 1.0
    assert by["hpa@0.30"].cost > by["hpa@0.60"].cost        # a lower target costs more


@pytest.mark.parametrize("target", [0, 0.0, -0.5, math.nan, math.inf, 1.5, True, "0.6"])
def test_hpa_targets_outside_zero_to_one_are_refused(target: Any) -> None:
    # 0 divided by zero, NaN failed deep inside, -0.5 silently scaled to the minimum
    with pytest.raises(ValueError, match=r"HPA: target is the CPU utilisation to hold, a "
                                         r"fraction in \(0, 1\] \(0.6 for 60%\), got "):
        HPA(target=target)
    assert HPA(target=0.9).target == 0.9 and HPA(target=np.float64(0.4)).target == 0.4


@pytest.mark.parametrize(("target", "tolerance"), [(1, 0.1), (0.91, 0.1), (0.95, 0.1),
                                                   (1.0, 0.0), (0.5, 1.0)])
def test_an_hpa_target_that_could_never_scale_up_is_refused(
        target: float, tolerance: float) -> None:
    # (utilisation is at most 1 here: utilisation/target <= 1/target stays in the tolerance)
    with pytest.raises(ValueError, match=r"can never scale up: the env's utilisation is at "
                                         r"most 1 .* use a target below 1/\(1 \+ tolerance\)"):
        HPA(target=target, tolerance=tolerance)
    assert HPA(target=0.99 / (1 + tolerance), tolerance=tolerance).recommend(
        {"replicas": 4, "starting": 0, "utilisation": 1.0, "max_replicas": 40,
         "min_replicas": 1, "total": 4}) > 4  # (just below the bound it scales up at 100%)


def test_hpa_tolerance_and_window_are_checked() -> None:
    with pytest.raises(ValueError, match=r"HPA: tolerance .* must be a finite number >= 0, "
                                         r"got nan"):
        HPA(tolerance=math.nan)
    with pytest.raises(ValueError, match=r"HPA: window .* must be a whole number >= 0, got 2\.5"):
        HPA(window=2.5)  # type: ignore[arg-type]
    assert HPA(window=0).window == 0 and HPA(tolerance=0).tolerance == 0.0


def test_empty_seeds_scenarios_or_targets_are_clear_errors() -> None:
    with pytest.raises(ValueError, match=r"evaluate_policy: seeds is empty; give at least one "
                                         r"\(e.g. seeds=range\(3\)\)"):
        evaluate_policy(HPA(), ["train-steady"], [])               # was an IndexError
    with pytest.raises(ValueError, match="evaluate_policy: scenarios is empty"):
        evaluate_policy(HPA(), iter(()), [0])                        # was an empty table
    with pytest.raises(ValueError, match=r"calibrate_hpa: targets is empty; give at least one "
                                         r"\(e.g. targets="):
        calibrate_hpa(["train-steady"], [0], targets=[])         # was an AssertionError
    with pytest.raises(ValueError, match="calibrate_hpa: seeds is empty"):
        calibrate_hpa(["train-steady"], [], targets=[0.5])
    with pytest.raises(ValueError, match="calibrate_hpa: scenarios is empty"):
        calibrate_hpa([], [0], targets=[0.5])
    with pytest.raises(ValueError, match="HPA: target"):
        calibrate_hpa(["train-steady"], [0], targets=[0.5, 0.0])


def test_hpa_sets_aside_pods_whose_start_up_ended_with_the_interval() -> None:
    # 6 ready now, but only 4 served the interval (2 finished starting at its end) at 90%:
    # the reading is the 4 pods' average, the other 2 count as not ready (0% on scale-up).
    # Kubernetes' formula: ratio 0.9/0.5 = 1.8 says up; over all 6 pods 0.9·4/6/0.5 = 1.2
    # → ceil(6 × 1.2) = 8. Reading 90% as all six pods' would ask for ceil(6 × 1.8) = 11.
    info = {**_info(6, 0.9), "served": 4}
    assert HPA(target=0.5).recommend(info) == 8
    assert HPA(target=0.5).recommend(_info(6, 0.9)) == 11     # no "served": all six served
    # a scale-down ignores the set-aside pods: 4 × 0.2/0.5 = 1.6 → 2
    assert HPA(target=0.5, window=1).recommend({**_info(6, 0.2), "served": 4}) == 2


def test_hpa_reads_the_served_replicas_the_env_reports() -> None:
    env = AutoscaleEnv(Trace(np.full(20, 30.0)), startup=2, initial=4)
    env.reset(seed=0)
    _, _, _, _, info = env.step(ACTIONS.index("up2"))   # 2 start; 4 serve
    assert (info["replicas"], info["starting"], info["served"]) == (4, 2, 4)
    _, _, _, _, info = env.step(ACTIONS.index("hold"))  # they finish starting at the end
    assert (info["replicas"], info["starting"], info["served"]) == (6, 0, 4)
    assert info["utilisation"] == pytest.approx(30.0 / 40.0)   # over the 4 that served
    _, _, _, _, info = env.step(ACTIONS.index("hold"))
    assert info["served"] == 6 and info["utilisation"] == pytest.approx(30.0 / 60.0)
