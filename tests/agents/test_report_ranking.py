"""Issue 16's acceptance, bounded: on CartPole with the rules a user would build — good
rules, a wrong rule trusted more a priori, a useless rule that abstains almost always — the
report ranks good > useless > wrong by trust, with 90% intervals over 3 seeds that separate
them; and the agent's view (own agreement after the handover, polarity) is filled in."""

from __future__ import annotations

import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import knowfn
from agents import DQN, DQNConfig
from knowfn.accuracy import t95

RULES = Path(__file__).parents[1] / "knowfn" / "rules" / "cartpole_mixed.yaml"
# The agent must learn enough to judge the rules: 5,000 steps, half of its actions its own from
# the start (tau 0.5 -> 0 at step 3,000), no imitation term (an agent trained to imitate the
# tutor learns to agree with it, wrong rule included: docs/report.md). ~15 s of CPU a seed.
CFG = dict(total_steps=5000, learning_starts=500, batch_size=32, train_freq=1,
           target_update_interval=250, mlp_hidden=(64, 64), tau_start=0.5,
           tau_decay_steps=3000, epsilon_decay_steps=3000)


def _interval(xs: list[float]) -> tuple[float, float]:
    m, s = float(np.mean(xs)), float(np.std(xs, ddof=1))
    half = t95(len(xs) - 1) * s / math.sqrt(len(xs))
    return m - half, m + half


@pytest.mark.slow
def test_report_ranks_good_over_useless_over_wrong_over_three_seeds() -> None:
    trust: dict[str, list[float]] = {"good": [], "useless_edge": [], "wrong_push": []}
    for seed in range(3):
        tutor = knowfn.Tutor(knowfn.load_rules(RULES), seed=seed)
        DQN(gym.make("CartPole-v1"), DQNConfig(**CFG, seed=seed), tutor=tutor).learn()
        report = tutor.report()
        rows = {r["name"]: r for r in report.to_records()}
        trust["good"].append(min(rows["good_right"]["trust"], rows["good_left"]["trust"]))
        trust["useless_edge"].append(rows["useless_edge"]["trust"])
        trust["wrong_push"].append(rows["wrong_push"]["trust"])
        assert rows["useless_edge"]["coverage"] < 0.02
        assert rows["good_right"]["polarity"] == {"right": 1.0}
        # tau reached 0 at step 3000: the agent's own choices were counted from there
        assert report.meta["handover_feedback"] is not None
        assert rows["good_right"]["own_agreement"] > rows["wrong_push"]["own_agreement"]
        # the report puts the rules the agent trusts first (by weight: wrong_push's prior
        # of 3 can keep it above the others, so only the good rules' order is checked)
        names = [r["name"] for r in report.rows if r["kind"] == "guide"]
        assert names.index("useless_edge") > min(names.index("good_right"),
                                                 names.index("good_left"))
    good, useless, wrong = (_interval(trust[k]) for k in ("good", "useless_edge",
                                                           "wrong_push"))
    assert good[0] > useless[1] and useless[0] > wrong[1], trust
