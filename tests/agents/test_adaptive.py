"""Adaptive tau schedules (agents.adaptive) and the DQfD large-margin loss (agents.margin)."""

from __future__ import annotations

import itertools
import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

import knowfn
from agents import DQN, DQNConfig, Schedule, VectorReplay
from agents.adaptive import PerformanceGate, UncertaintyGate
from agents.errors import ConfigError
from agents.margin import advice_weight, margin_loss
from agents.run import RunFolder, train
from agents.schedules import AgentState, Linear, make
from knowfn.cli import main
from knowfn.protocol import Advice
from tests.agents.fakes import FakeTutor, good_cartpole

FAST = dict(learning_starts=300, batch_size=32, train_freq=2, target_update_interval=200,
            mlp_hidden=(32, 32), tau_decay_steps=1200, epsilon_decay_steps=1200)


def cfg(**kw: Any) -> DQNConfig:
    return DQNConfig(**{**FAST, **kw})


@knowfn.guide(actions=["left", "right"])
def angle(obs: np.ndarray) -> str:
    """The imperfect tutor of the benchmark (scores about 40 alone)."""
    return "right" if obs[2] > 0 else "left"


class Recording(Schedule):
    """Wraps a schedule and records (step, q_values, budget, value) of every call."""

    def __init__(self, inner: Schedule) -> None:
        self.inner = inner
        self.log: list[tuple[int, np.ndarray | None, float, float]] = []

    @property
    def needs_q_values(self) -> bool:
        return self.inner.needs_q_values

    def budget(self, state: AgentState) -> float:
        return self.inner.budget(state)

    def value(self, state: AgentState) -> float:
        v = self.inner.value(state)
        b = self.inner.budget(state)
        q = None if state.q_values is None else state.q_values.copy()
        self.log.append((state.step, q, b, v))
        return v

    def state_dict(self) -> dict[str, Any]:
        return self.inner.state_dict()

    def load_state_dict(self, state: Any) -> None:
        self.inner.load_state_dict(state)


# --------------------------------------------------------------------- uncertainty gate
def test_uncertainty_gate_is_registered_and_documented_rule() -> None:
    g = make("uncertainty", 1.0, 0.0, 1000)
    assert isinstance(g, UncertaintyGate) and g.needs_q_values
    assert g.describe()["kind"] == "uncertainty"
    st = AgentState(step=250)
    budget = 0.75
    assert g(st) == pytest.approx(budget)  # warm-up: no Q-values, the budget
    st.q_values = np.array([10.0, 10.0], np.float32)
    assert g(st) == pytest.approx(budget)  # gap 0: the whole budget
    st.q_values = np.array([10.0, 10.3], np.float32)  # rho = 0.3 / 10.3
    rho = 0.3 / 10.3
    assert g(st) == pytest.approx(budget / (1 + (rho / 0.03) ** 2), rel=1e-5)
    st.step = 1000  # budget spent: never asks
    assert g(st) == 0.0


def test_uncertainty_gate_asks_less_as_gaps_grow_never_above_budget() -> None:
    g = UncertaintyGate(1.0, 0.0, 10_000)
    st = AgentState(step=2_000)
    values = []
    for gap in [0.0, 0.05, 0.1, 0.3, 1.0, 3.0, 10.0]:
        st.q_values = np.array([20.0, 20.0 + gap, -5.0], np.float32)
        values.append(g(st))
    assert values[0] == pytest.approx(0.8)
    assert all(a > b for a, b in itertools.pairwise(values))
    assert all(0.0 <= v <= 0.8 + 1e-12 for v in values)
    assert values[-1] < 0.05 * 0.8
    # a uniformly wider gap everywhere means fewer questions (no running statistic adapts it
    # away): the same sequence again gives the same values
    again = []
    for gap in [0.0, 0.05, 0.1, 0.3, 1.0, 3.0, 10.0]:
        st.q_values = np.array([20.0, 20.0 + gap, -5.0], np.float32)
        again.append(g(st))
    assert again == values


def test_uncertainty_gate_respects_the_mask() -> None:
    g = UncertaintyGate(1.0, 0.0, 10_000)
    st = AgentState(step=0, q_values=np.array([100.0, 1.0, 1.0], np.float32))
    assert g(st) < 0.01  # a huge gap between the best two
    st.mask = np.array([False, True, True])  # the best action is forbidden: a tie remains
    assert g(st) == pytest.approx(1.0)
    st.mask = np.array([False, True, False])  # a single allowed action: the budget
    assert g(st) == pytest.approx(1.0)
    with pytest.raises(ConfigError):
        UncertaintyGate(1, 0, 10, rho0=0.0)


def test_uncertainty_gate_on_cartpole_follows_less_where_gaps_are_wide() -> None:
    rec = Recording(UncertaintyGate(1.0, 0.0, 1200))
    agent = DQN(gym.make("CartPole-v1"), cfg(total_steps=1500, seed=1),
                tutor=knowfn.Tutor([angle]), tau_schedule=rec)
    result = agent.learn()
    assert all(v <= b + 1e-12 for _, _, b, v in rec.log)
    warm = [(b, v) for t, q, b, v in rec.log if q is None]
    assert warm and all(v == b for b, v in warm)
    late = [(q, v / b) for t, q, b, v in rec.log if q is not None and b > 0]
    gaps = np.array([abs(float(q[0] - q[1])) / max(abs(q).max(), 1.0) for q, _ in late])
    frac = np.array([f for _, f in late])
    narrow, wide = frac[gaps <= np.median(gaps)], frac[gaps > np.median(gaps)]
    assert narrow.mean() > wide.mean()
    # it tutors less than the linear budget alone would
    assert np.mean(result.tutor_share) < 0.6


# --------------------------------------------------------------------- performance gate
def _finish(st: AgentState, returns: Iterable[tuple[float, float]], g: PerformanceGate
            ) -> list[bool]:
    """Play episodes (return, tutor share) through the gate; the draws it made."""
    draws = []
    for ret, share in returns:
        g(st)  # the episode's first step: the draw
        draws.append(g.led)
        st.recent_returns.append(ret)
        st.recent_tutor_share.append(share)
        st.episode += 1
        st.step += 50
    return draws


def test_performance_gate_keeps_tutoring_while_the_tutor_is_better() -> None:
    g = make("performance", 1.0, 0.0, 1_000_000)
    assert isinstance(g, PerformanceGate) and not g.needs_q_values
    st = AgentState(seed=3)
    # tutor-led episodes score 40, the agent's 20: p stays at its ceiling
    eps = [(40.0, 1.0) if i % 2 == 0 else (20.0, 0.0) for i in range(200)]
    draws = _finish(st, eps, g)
    assert g.p == pytest.approx(0.9) and g.tutor_mean == 40.0 and g.agent_mean == 20.0
    assert 0.8 < np.mean(draws) < 0.97
    assert g(st) in (0.0, 1.0)


def test_performance_gate_hands_over_when_the_agent_passes_the_tutor() -> None:
    g = PerformanceGate(1.0, 0.0, 1_000_000)
    st = AgentState(seed=3)
    _finish(st, [(40.0, 1.0), (20.0, 0.0)] * 10, g)
    assert g.p == pytest.approx(0.9)
    # the agent's returns now beat the tutor's: p walks down to its floor, one step per episode
    ps = []
    for _ in range(40):
        _finish(st, [(60.0, 0.0)], g)
        ps.append(g.p)
    # (the agent's mean over its last 10 episodes passes 40 after 5 such episodes)
    assert ps[4] == pytest.approx(0.9) and ps[5] == pytest.approx(0.85)
    assert ps[-1] == pytest.approx(0.1)
    assert all(a >= b for a, b in itertools.pairwise(ps))
    draws = _finish(st, [(60.0, 0.0)] * 300, g)
    assert 0.04 < np.mean(draws) < 0.18
    # ...and back up when the agent falls behind again
    _finish(st, [(5.0, 0.0), (40.0, 1.0)] * 20, g)
    assert g.p > 0.5


def test_performance_gate_budget_caps_and_ends_tutoring() -> None:
    g = PerformanceGate(1.0, 0.0, 1000)
    st = AgentState(step=900, seed=0)  # budget 0.1
    draws = _finish(st, [(40.0, 1.0), (20.0, 0.0)] * 1, g)
    st.step = 900
    draws = []
    for _ in range(400):
        g(st)
        draws.append(g.led)
        st.episode += 1
    assert 0.05 < np.mean(draws) < 0.16
    st.step = 1000  # budget 0: never tutor-led again
    assert not any(_finish(st, [(5.0, 0.0), (40.0, 1.0)] * 50, g))


def test_performance_gate_state_dict_round_trip_continues_exactly() -> None:
    eps = [(40.0, 1.0), (20.0, 0.0), (30.0, 0.0)] * 30
    a = PerformanceGate(1.0, 0.0, 100_000)
    st_a = AgentState(seed=7)
    _finish(st_a, eps, a)
    saved = json.loads(json.dumps(a.state_dict()))  # JSON values only
    b = PerformanceGate(1.0, 0.0, 100_000)
    b.load_state_dict(saved)
    st_b = AgentState(seed=99, step=st_a.step, episode=st_a.episode)
    st_b.recent_returns.extend(st_a.recent_returns)
    st_b.recent_tutor_share.extend(st_a.recent_tutor_share)
    assert _finish(st_a, eps, a) == _finish(st_b, eps, b)
    assert a.state_dict() == b.state_dict()
    # different agent seeds draw differently
    c, d = PerformanceGate(1, 0, 10**6), PerformanceGate(1, 0, 10**6)
    assert _finish(AgentState(seed=1), eps, c) != _finish(AgentState(seed=2), eps, d)


def test_performance_gate_on_cartpole() -> None:
    # a tutor worse than a random agent (always left: ~9 steps) is handed over quickly...
    bad = DQN(gym.make("CartPole-v1"), cfg(total_steps=1500, tau_schedule="performance",
                                           tau_decay_steps=10**6), tutor=FakeTutor(lambda o: 0))
    bad.learn()
    gate = bad.tau_schedule
    assert isinstance(gate, PerformanceGate) and gate.p == pytest.approx(0.1)
    assert gate.agent_mean is not None and gate.tutor_mean is not None
    assert gate.agent_mean >= gate.tutor_mean
    shares = bad.history.tutor_share
    assert np.mean(shares[-40:]) < 0.3
    assert set(np.round(shares, 6)) <= {0.0, 1.0}  # whole episodes, one side each
    # ...a tutor far better than the agent keeps tutoring
    # (episodes cut at 50 steps, which the good tutor always reaches; no updates: the agent
    # stays untrained)
    good = DQN(gym.make("CartPole-v1", max_episode_steps=50),
               cfg(total_steps=4000, tau_schedule="performance", tau_decay_steps=10**6,
                   learning_starts=4000), tutor=FakeTutor(good_cartpole))
    good.learn()
    gate = good.tau_schedule
    assert isinstance(gate, PerformanceGate) and gate.p == pytest.approx(0.9)
    assert gate.tutor_mean is not None and gate.agent_mean is not None
    assert gate.tutor_mean == 50.0 and gate.agent_mean < 30.0
    assert np.mean(good.history.tutor_share) > 0.8


# --------------------------------------------------------------------- margin loss
def test_margin_loss_zero_when_tutor_action_is_best_by_the_margin() -> None:
    q = torch.tensor([[5.0, 4.0, 3.0], [1.0, 2.0, 0.0]])
    actions = torch.tensor([0, 1])
    tutor = torch.tensor([True, True])
    assert margin_loss(q, actions, tutor, None, 0.8).item() == 0.0
    # best, but by less than the margin: positive
    q2 = torch.tensor([[5.0, 4.5, 3.0]])
    got = margin_loss(q2, torch.tensor([0]), torch.tensor([True]), None, 0.8).item()
    assert got == pytest.approx(4.5 + 0.8 - 5.0)


def test_margin_loss_positive_otherwise_and_gradient_raises_tutor_action() -> None:
    q = torch.tensor([[1.0, 3.0, 2.0]], requires_grad=True)
    loss = margin_loss(q, torch.tensor([0]), torch.tensor([True]), None, 0.8)
    assert loss.item() == pytest.approx(3.0 + 0.8 - 1.0)
    loss.backward()
    assert q.grad is not None
    g = q.grad[0]
    assert g[0] < 0 and g[1] > 0 and g[2] == 0  # descent raises Q(s, a_E), lowers the rival
    # a few gradient steps make the tutor's action best by the margin
    q3 = torch.tensor([[1.0, 3.0, 2.0]], requires_grad=True)
    opt = torch.optim.SGD([q3], lr=0.5)
    for _ in range(20):
        opt.zero_grad()
        margin_loss(q3, torch.tensor([0]), torch.tensor([True]), None, 0.8).backward()
        opt.step()
    assert int(q3.argmax()) == 0


def test_margin_loss_weighted_per_transition_and_only_on_tutor_transitions() -> None:
    q = torch.tensor([[1.0, 3.0], [1.0, 3.0], [1.0, 3.0], [1.0, 3.0]])
    a = torch.zeros(4, dtype=torch.int64)
    j = 3.0 + 0.8 - 1.0
    tutor = torch.tensor([True, True, False, False])
    w = torch.tensor([1.0, 0.5, 2.0, 2.0])
    assert margin_loss(q, a, tutor, None, 0.8).item() == pytest.approx(2 * j / 4)
    assert margin_loss(q, a, tutor, w, 0.8).item() == pytest.approx(1.5 * j / 4)
    assert margin_loss(q, a, torch.zeros(4, dtype=torch.bool), w, 0.8).item() == 0.0
    assert margin_loss(q, a, tutor, torch.zeros(4), 0.8).item() == 0.0


def test_advice_weight_is_the_mean_effective_weight_of_the_voters() -> None:
    # two guides voted for action 1 with effective weights 1.5 and 0.5, one for action 0
    votes = {"g1": (0.0, 1.0), "g2": (0.0, 1.0), "g3": (1.0, 0.0)}
    weights = np.array([0.7, 1.5 + 0.5])
    adv = Advice(1, weights, np.ones(2, bool), votes, {}, ())
    assert advice_weight(adv, 1) == pytest.approx(1.0)
    assert advice_weight(adv, 0) == pytest.approx(0.7)
    split = Advice(1, np.array([0.3, 0.9]), np.ones(2, bool), {"g": (0.25, 0.75)}, {}, ())
    assert advice_weight(split, 1) == pytest.approx(1.2)  # the guide's weight, 0.9 / 0.75
    assert advice_weight(Advice(None, np.zeros(2), np.ones(2, bool), {}, {}, ()), 0) == 0.0
    # from a real tutor: with prior 1 and no evidence, weight 1
    tutor = knowfn.Tutor([angle])
    a = tutor.advise(np.array([0.0, 0.0, 0.1, 0.0]))
    assert a.action == 1 and advice_weight(a, 1) == pytest.approx(tutor.weights()["angle"])


def test_margin_loss_off_changes_nothing_on_changes_learning(monkeypatch: pytest.MonkeyPatch
                                                             ) -> None:
    def run(**kw: Any) -> DQN:
        agent = DQN(gym.make("CartPole-v1"), cfg(total_steps=800, seed=2, **kw),
                    tutor=knowfn.Tutor([angle]))
        agent.learn()
        return agent

    import agents.learner

    def boom(*a: Any) -> None:
        raise AssertionError("margin term computed while off")

    with monkeypatch.context() as m:
        m.setattr(agents.learner, "margin_term", boom)
        off = run()
    assert isinstance(off.replay, VectorReplay)
    assert not off.replay.tutor_weight.any()  # nothing stored while off
    on = run(margin_loss=1.0)
    assert isinstance(on.replay, VectorReplay)
    n = on.replay.count
    stored = on.replay.tutor_weight[:n]
    followed = on.replay.from_tutor[:n]
    assert (stored[followed] > 0).all() and (stored[~followed] == 0).all()
    differs = any(not torch.equal(p, q) for p, q in zip(off.q_net.parameters(),
                                                          on.q_net.parameters(), strict=True))
    assert differs
    # the coefficient decays with tau: 0 once the budget is spent
    late = run(margin_loss=1.0, tau_decay_steps=300)
    assert late.tau_schedule.budget(late.state) == 0.0
    with monkeypatch.context() as m:
        calls: list[Any] = []

        def spy(*a: Any) -> None:
            calls.append(a)

        m.setattr(agents.learner, "margin_term", spy)
        late.learn(50)
    assert calls  # asked, and the term itself returns None at coefficient 0
    from agents.margin import coefficient, term
    coef = coefficient(late.config.margin_loss, late.tau_schedule, late.state)
    assert coef == 0.0
    assert term(coef, torch.zeros(2, 2),
                late.replay.sample(2, np.random.default_rng(0)), late.config.margin) is None


def test_the_budget_of_linear_is_tau_and_of_a_gate_its_linear_ceiling() -> None:
    lin = Linear(1.0, 0.0, 100)
    st = AgentState(step=40)
    assert lin.budget(st) == pytest.approx(0.6) == lin(st)
    assert PerformanceGate(1.0, 0.0, 100).budget(st) == pytest.approx(0.6)
    st.q_values = np.array([10.0, 20.0], np.float32)  # a wide gap: the gate asks rarely
    gate = UncertaintyGate(1.0, 0.0, 100)
    assert gate.budget(st) == pytest.approx(0.6) and gate(st) < 0.1


# --------------------------------------------------------------------- runs and CLI
CFG = DQNConfig(total_steps=1500, learning_starts=300, batch_size=32, train_freq=2,
                target_update_interval=200, mlp_hidden=(32, 32), tau_decay_steps=1200,
                epsilon_decay_steps=1200, checkpoint_interval=400, log_interval=250, seed=5,
                tau_schedule="performance", margin_loss=1.0)


@pytest.mark.parametrize("schedule", ["performance", "uncertainty"])
def test_resume_equals_uninterrupted_with_adaptive_schedule_and_margin(
        tmp_path: Path, schedule: str) -> None:
    config = CFG.replace(tau_schedule=schedule)

    def go(out: Path, **kw: Any) -> DQN:
        agent, _ = train(out, gym.make("CartPole-v1"), config,
                         tutor=knowfn.Tutor([angle], seed=5), env_name="CartPole-v1",
                         progress=False, log=lambda m: None, **kw)
        return agent

    full = go(tmp_path / "full")
    go(tmp_path / "cut", stop_after=1000)
    resumed = go(tmp_path / "cut")
    assert resumed.history.episode_returns == full.history.episode_returns
    assert resumed.history.tutor_share == full.history.tutor_share
    for p, q in zip(resumed.q_net.parameters(), full.q_net.parameters(), strict=True):
        assert torch.equal(p, q)
    assert resumed.tau_schedule.state_dict() == full.tau_schedule.state_dict()
    assert isinstance(resumed.tutor, knowfn.Tutor) and isinstance(full.tutor, knowfn.Tutor)
    assert resumed.tutor.weights() == full.tutor.weights()
    info = RunFolder(tmp_path / "cut").info()
    assert info["schedules"]["tau"]["kind"] == schedule
    assert info["margin_loss"] == {"coefficient": 1.0, "margin": 0.8}


def test_cli_selects_schedule_and_margin_and_records_them(tmp_path: Path) -> None:
    rules = tmp_path / "angle.yaml"
    rules.write_text("knowfn: 1\nname: angle\nactions: [left, right]\nrules:\n"
                     "  - name: right\n    when: obs[2] > 0\n    prefer: right\n"
                     "  - name: left\n    when: obs[2] <= 0\n    prefer: left\n")
    out = tmp_path / "run"
    assert main(["train", "--env", "CartPole-v1", "--rules", str(rules), "--steps", "600",
                 "--out", str(out), "--no-progress", "--set", "tau_schedule=uncertainty",
                 "--set", "margin_loss=0.5", "--set", "learning_starts=200"]) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["tau_schedule"] == "uncertainty" and config["margin_loss"] == 0.5
    info = json.loads((out / "run.json").read_text())
    assert info["schedules"]["tau"] == {"kind": "uncertainty", "budget": {
        "kind": "linear", "start": 1.0, "end": 0.0, "decay_steps": 300}, "rho0": 0.03,
        "q_floor": 1.0}
    assert main(["train", "--env", "CartPole-v1", "--rules", str(rules), "--steps", "600",
                 "--out", str(tmp_path / "bad"), "--no-progress", "--set",
                 "tau_schedule=uncertanity"]) != 0
