"""The operator's rules alone vs the Kubernetes HPA (default and calibrated) and the other
baselines, on the held-out evaluation scenarios (docs/autoscale.md quotes its output).

    OMP_NUM_THREADS=1 .venv/bin/python bench/autoscale_baselines.py [--seeds 3]

HPA's target is calibrated on the training scenarios (:func:`calibrate_hpa`: the cheapest
target with at most 1% SLO-violating intervals), then every policy plays each ``eval-*``
scenario for seeds 0..N-1. Prints one markdown table per policy.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import knowfn
from envs_autoscale import EVAL, SCENARIOS, TRAIN
from envs_autoscale import baselines as b

RULES = Path(__file__).resolve().parents[1] / "rules" / "autoscale.yaml"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--train-seeds", type=int, default=2)
    args = parser.parse_args()
    seeds = range(args.seeds)
    hpa, grid = b.calibrate_hpa(TRAIN, range(args.train_seeds))
    print("calibration on", ", ".join(TRAIN), "(mean cost, mean SLO violation %):")
    for t in grid:
        print(f"  {t.policy}: {np.mean([r.cost for r in t.rows]):.0f}, "
              f"{np.mean([r.slo_violation_pct for r in t.rows]):.2f}%")
    peak = max(float(SCENARIOS[s].trace(0).rates.max()) for s in TRAIN)
    tutor = knowfn.Tutor(knowfn.load_rules(RULES))
    policies: list[tuple[b.Policy, str | None]] = [
        (hpa, None), (b.HPA(), "hpa-default@0.60"), (b.StepScaling(), None),
        (b.static_for(peak), None), (b.tutor_policy(tutor), "rules")]
    for policy, name in policies:
        print()
        print(b.evaluate_policy(policy, EVAL, seeds, name=name))


if __name__ == "__main__":
    main()
