"""A YAML rule set and the same knowledge written in Python give identical advice.

``rules/good/breakout_like.yaml`` and ``rules/pyknowledge.py`` state the same guides and
constrains; both go through a real :class:`knowfn.Tutor` on thousands of random states
(including states where features are None, so rules are undefined) and every field of the
advice must agree: action, combined weights, mask, votes, forbidden actions and the per-function
status codes (abstain / undefined / top action).
"""

from __future__ import annotations

import random
from pathlib import Path
from typing import Any

import numpy as np

import knowfn
from knowfn.errors import Undefined
from knowfn.rules import load_rules
from tests.knowfn.rules import pyknowledge as py

GOOD = Path(__file__).parent / "rules" / "good" / "breakout_like.yaml"
PY_FUNCTIONS = [py.serve, py.chase_left, py.chase_right, py.centred, py.wall_left,
                py.wall_right]


def random_states(n: int, seed: int = 0) -> list[list[Any]]:
    rng = random.Random(seed)
    out = []
    for _ in range(n):
        ball = -1.0 if rng.random() < 0.2 else rng.choice([rng.uniform(0, 160),
                                                          float(rng.randint(0, 160))])
        left = rng.choice([0.0, -2.0, rng.uniform(0, 150), float(rng.randint(0, 150))])
        right = left + rng.choice([16.0, rng.uniform(0, 40)])
        if rng.random() < 0.1:
            right = 150.0
        out.append([ball, left, right])
    return out


def test_same_advice_through_the_tutor() -> None:
    yaml_tutor = knowfn.Tutor(load_rules(GOOD), seed=3)
    py_tutor = knowfn.Tutor(PY_FUNCTIONS, seed=3)
    assert yaml_tutor.actions == py_tutor.actions
    statuses: set[int] = set()
    for obs in random_states(5000):
        a, b = yaml_tutor.advise(obs), py_tutor.advise(obs)
        assert a.action == b.action, obs
        assert np.array_equal(a.weights, b.weights), obs
        assert np.array_equal(a.mask, b.mask), obs
        assert dict(a.votes) == dict(b.votes), obs
        assert dict(a.forbidden) == dict(b.forbidden), obs
        assert a.status == b.status, obs
        statuses.update(a.status)
    assert {-1, -2} <= statuses  # abstentions and undefined states both occurred


def test_same_outputs_function_by_function() -> None:
    rules = {f.name: f for f in load_rules(GOOD)}
    feats = {"ball_x": py.ball_x, "paddle_left": py.paddle_left,
             "paddle_right": py.paddle_right, "paddle_width": py.paddle_width,
             "paddle_center": py.paddle_center}
    for obs in random_states(3000, seed=1):
        env: dict[str, Any] = {"obs": obs}
        for name, f in feats.items():
            env[name] = f(*[env[p] for p in f.params])
        for pf in PY_FUNCTIONS:
            yf = rules[pf.name]
            outs = []
            for fn in (pf, yf):
                try:
                    outs.append(fn(*[env[p] for p in fn.params]))
                except Undefined:
                    outs.append("undefined")
            py_out, yaml_out = outs
            if isinstance(py_out, dict):
                py_out = {k: float(v) for k, v in py_out.items()}
            assert yaml_out == py_out, (pf.name, obs)
