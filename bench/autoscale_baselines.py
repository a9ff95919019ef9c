"""The operator's rules alone vs the Kubernetes HPA (default and calibrated) and the other
baselines, on the held-out evaluation scenarios (docs/autoscale.md quotes its output).

    OMP_NUM_THREADS=1 .venv/bin/python bench/autoscale_baselines.py [--seeds 3]

HPA's target is calibrated on the training scenarios (:func:`calibrate_hpa`: the cheapest
target with at most 1% SLO-violating intervals), then every policy plays each ``eval-*``
scenario for seeds 0..N-1. Prints one markdown table per policy.

    OMP_NUM_THREADS=1 .venv/bin/python bench/autoscale_baselines.py --targets 0.35,0.4,0.5

prints instead HPA at each target on the steady and flash scenarios, training (seeds
100-101, as ``autoscale_experiment.py --tune``) and held out (seeds 0..N-1): what "10%
cheaper on steady load" and "no more violations in a flash crowd" ask of one policy.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import knowfn
from envs_autoscale import EVAL, SCENARIOS, TRAIN
from envs_autoscale import baselines as b

RULES = Path(__file__).resolve().parents[1] / "rules" / "autoscale.yaml"


def _targets(text: str) -> list[float]:
    try:
        targets = [float(t) for t in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected utilisation targets like 0.35,0.4,0.5; "
                                         f"got {text!r}") from None
    if not all(0.0 < t <= 1.0 for t in targets):
        raise argparse.ArgumentTypeError(f"HPA targets are utilisations in (0, 1]; got {text!r}")
    return targets


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--train-seeds", type=int, default=2)
    parser.add_argument("--targets", default=None, metavar="T1,T2,...", type=_targets,
                        help="HPA at these targets on steady and flash: training seeds "
                             "100-101 (as autoscale_experiment.py --tune), eval seeds 0..N-1")
    args = parser.parse_args()
    if args.targets:
        frontier(args.targets, range(args.seeds))
        return
    seeds = range(args.seeds)
    hpa, grid = b.calibrate_hpa(TRAIN, range(args.train_seeds))
    print("calibration on", ", ".join(TRAIN), "(mean cost, mean SLO violation %):")
    for t in grid:
        print(f"  {t.policy}: {np.mean([r.cost for r in t.rows]):.0f}, "
              f"{np.mean([r.slo_violation_pct for r in t.rows]):.2f}%")
    peak = max(float(SCENARIOS[s].trace(0).rates.max()) for s in TRAIN)
    tutor = knowfn.Tutor(knowfn.load_rules(RULES))
    policies: list[tuple[b.Policy, str | None]] = [
        (hpa, None), (b.HPA(target=0.6, name="hpa@0.60"), None),
        (b.HPA(), "hpa-default@0.80"), (b.StepScaling(), None),
        (b.static_for(peak), None), (b.tutor_policy(tutor), "rules")]
    for policy, name in policies:
        print()
        print(b.evaluate_policy(policy, EVAL, seeds, name=name))


def frontier(targets: list[float], seeds: range) -> None:
    """One markdown row per HPA target: cost / violation % on steady and flash."""
    plays = ((("train-steady", "train-flash"), range(100, 102)), (("eval-steady", "eval-flash"),
                                                                  seeds))
    print("| HPA target | train-steady | train-flash | eval-steady | eval-flash |")
    print("|---|---|---|---|---|")
    for target in targets:
        cells = []
        for names, on in plays:
            table = b.evaluate_policy(b.HPA(target), names, on)
            cells += [f"{table.row(n).cost:,.0f} / {table.row(n).slo_violation_pct:.2f}"
                      for n in names]
        print(f"| {target:.2f} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
