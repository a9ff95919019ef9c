"""Learned weights: evidence from the agent's Q-values moves weights toward the right rules."""

from __future__ import annotations

import numpy as np

import knowfn

A = ["left", "right"]


def _pair(wrong_prior: float = 2.0) -> tuple[knowfn.KnowledgeFunction, knowfn.KnowledgeFunction]:
    @knowfn.guide(actions=A, weight=1.0)
    def right_rule(obs):
        return "right" if obs > 0 else "left"

    @knowfn.guide(actions=A, weight=wrong_prior)
    def wrong_rule(obs):
        return "left" if obs > 0 else "right"

    return right_rule, wrong_rule


def _agent_q(obs: float, rng: np.random.Generator, signal: float = 1.0) -> np.ndarray:
    """Q-values of an agent that has learned that the right action follows the sign of obs."""
    good = 1 if obs > 0 else 0
    q = rng.normal(0.0, 0.3, size=2)
    q[good] += signal
    return q


def test_wrong_guide_with_higher_prior_loses_weight_and_the_vote() -> None:
    rng = np.random.default_rng(0)
    t = knowfn.Tutor(list(_pair()), half_life=5_000)
    assert t.advise(1.0).action == 0  # at first the wrong rule's higher prior wins
    for _ in range(3000):
        obs = float(rng.normal())
        advice = t.advise(obs)
        t.feedback(advice, action=int(advice.action), q_values=_agent_q(obs, rng),
                   followed=True)
    w = t.weights()
    assert w["wrong_rule"] < w["right_rule"]
    assert w["wrong_rule"] < 0.5 * 2.0 and w["right_rule"] > 1.0
    assert t.advise(1.0).action == 1 and t.advise(-1.0).action == 0
    rows = {r["name"]: r for r in t.report().to_records()}
    assert rows["right_rule"]["policy_agreement"] > 0.9 > 0.1 > rows["wrong_rule"][
        "policy_agreement"]
    assert rows["right_rule"]["advantage"] > 0 > rows["wrong_rule"]["advantage"]


def test_without_q_values_weights_stay_at_the_prior() -> None:
    t = knowfn.Tutor(list(_pair()))
    for i in range(500):
        obs = (-1.0) ** i
        t.feedback(t.advise(obs), action=0, q_values=None, followed=True)
    assert t.weights() == {"right_rule": 1.0, "wrong_rule": 2.0}
    assert t.report().row("right_rule")["followed"] == 250  # it voted left half the time


def test_noise_q_values_leave_weights_near_the_prior() -> None:
    rng = np.random.default_rng(1)
    t = knowfn.Tutor(list(_pair(wrong_prior=1.0)), half_life=5_000)
    for _ in range(3000):
        obs = float(rng.normal())
        advice = t.advise(obs)
        t.feedback(advice, action=int(rng.integers(2)), q_values=rng.normal(size=2))
    for w in t.weights().values():
        assert 0.8 < w < 1.2


def test_old_evidence_fades_when_the_agent_changes_its_mind() -> None:
    rng = np.random.default_rng(2)
    right_rule, wrong_rule = _pair(wrong_prior=1.0)
    t = knowfn.Tutor([right_rule, wrong_rule], half_life=300)
    for phase_sign in (1.0, -1.0):
        for _ in range(3000):
            obs = float(rng.normal())
            t.feedback(t.advise(obs), action=0, q_values=_agent_q(phase_sign * obs, rng))
    w = t.weights()
    assert w["wrong_rule"] > w["right_rule"]  # the agent now believes the opposite


def test_td_advantage_is_folded_in_for_the_taken_action() -> None:
    right_rule, wrong_rule = _pair(wrong_prior=1.0)
    t = knowfn.Tutor([right_rule, wrong_rule], half_life=5_000)
    rng = np.random.default_rng(3)
    for _ in range(2000):
        obs = float(rng.normal())
        advice = t.advise(obs)
        taken = int(rng.integers(2))
        good = 1 if obs > 0 else 0
        # Q says nothing (equal spread both ways); only the TD advantage carries the signal.
        q = np.array([0.0, 1.0]) if rng.random() < 0.5 else np.array([1.0, 0.0])
        t.feedback(advice, action=taken, q_values=q, td_advantage=1.0 if taken == good else -1.0)
    assert t.weights()["right_rule"] > t.weights()["wrong_rule"]


def test_constrain_blocked_counts_the_policy_greedy_action() -> None:
    @knowfn.guide(actions=A)
    def g(obs):
        return "right"

    @knowfn.constrain(actions=A)
    def no_left(obs):
        return ["left"]

    t = knowfn.Tutor([g, no_left])
    for q in ([1.0, 0.0], [0.0, 1.0], [2.0, 1.0]):
        t.feedback(t.advise(0), action=1, q_values=q)
    # "left" was never taken: its Q is not informed, so these are untried, not blocked
    row = t.report().row("no_left")
    assert (row["blocked"], row["untried"]) == (0, 2)
    for _ in range(100):  # the agent takes "left" 100 times (unconstrained states, no Q)
        t.feedback(t.advise(0), action=0)
    for q in ([1.0, 0.0], [0.0, 1.0], [2.0, 1.0]):
        t.feedback(t.advise(0), action=1, q_values=q)
    row = t.report().row("no_left")
    assert (row["blocked"], row["untried"]) == (2, 2)
