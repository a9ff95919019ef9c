"""The agent on CartPole and tiny synthetic envs: Listing 2, masks, feedback, determinism."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch
from torch import nn

from agents import DQN, ConfigError, DQNConfig, EnvError, NonFiniteError, Schedule
from agents.replay import FrameReplay
from agents.schedules import AgentState, Constant
from tests.agents.envs import Recorder, RewardAt, StackEnv
from tests.agents.fakes import FakeTutor, good_cartpole

# The runs here are shorter than FAST's fixed 1,500-step decays on purpose (the tests read
# epsilon and tau part-way); the library's warning about that is right and only noise here.
pytestmark = pytest.mark.filterwarnings("ignore::agents.overrides.RunLengthWarning")

FAST = dict(learning_starts=300, batch_size=32, train_freq=2, target_update_interval=200,
            mlp_hidden=(64, 64), tau_decay_steps=1500, epsilon_decay_steps=1500)


def cfg(**kw: object) -> DQNConfig:
    return DQNConfig(**{**FAST, **kw})  # type: ignore[arg-type]


def test_learn_returns_episodes_and_global_steps() -> None:
    agent = DQN(gym.make("CartPole-v1"), cfg(total_steps=600))
    r = agent.learn()
    assert r.steps == 600 and agent.step == 600
    assert len(r.episode_returns) == len(r.episode_ends) == len(r.tutor_share) >= 5
    assert r.episode_ends == sorted(r.episode_ends) and r.episode_ends[-1] <= 600
    assert sum(r.episode_lengths) == r.episode_ends[-1]
    assert r.tutor_share == [0.0] * len(r.tutor_share)  # no tutor
    assert agent.updates == (600 - 300) // 2
    # learn() continues the episode in progress; history accumulates
    r2 = agent.learn(200)
    assert agent.step == 800 and r2.steps == 200
    assert agent.history.episode_returns == r.episode_returns + r2.episode_returns


def test_seeded_runs_are_reproducible() -> None:
    def run(seed: int) -> tuple[list[float], torch.Tensor]:
        tutor = FakeTutor(good_cartpole)
        a = DQN(gym.make("CartPole-v1"), cfg(total_steps=900, seed=seed), tutor=tutor)
        res = a.learn()
        return res.episode_returns, next(a.q_net.parameters()).detach().clone()

    r1, w1 = run(3)
    r2, w2 = run(3)
    r3, _ = run(4)
    assert r1 == r2 and torch.equal(w1, w2)
    assert r1 != r3


def test_listing2_tau_one_follows_tutor_tau_zero_never() -> None:
    tutor = FakeTutor(lambda obs: 1)
    env = Recorder(gym.make("CartPole-v1"))
    a = DQN(env, cfg(total_steps=200, tau_schedule="constant", tau_start=1.0), tutor=tutor)
    r = a.learn()
    assert all(act == 1 for _, act in env.log)
    assert all(s == 1.0 for s in r.tutor_share)
    assert all(c["followed"] for c in tutor.feedback_calls)
    assert a.replay.from_tutor[:200].all()  # type: ignore[attr-defined]
    assert a.replay.sample(16, np.random.default_rng(0)).from_tutor.all()

    tutor0 = FakeTutor(lambda obs: 1)
    a0 = DQN(gym.make("CartPole-v1"), cfg(total_steps=200, tau_schedule="constant",
                                          tau_start=0.0), tutor=tutor0)
    r0 = a0.learn()
    assert all(s == 0.0 for s in r0.tutor_share)
    assert not any(c["followed"] for c in tutor0.feedback_calls)
    assert not a0.replay.from_tutor[:200].any()  # type: ignore[attr-defined]


def test_tutor_without_an_action_falls_back_to_the_policy() -> None:
    tutor = FakeTutor(lambda obs: None)
    r = DQN(gym.make("CartPole-v1"), cfg(total_steps=300), tutor=tutor).learn()
    assert all(s == 0.0 for s in r.tutor_share)


def test_feedback_semantics() -> None:
    """Every step gets exactly one feedback call; q=None during warm-up, then Q-values and a
    one-step advantage estimate r + γ·V(s') − V(s)."""
    tutor = FakeTutor(good_cartpole)
    a = DQN(gym.make("CartPole-v1"), cfg(total_steps=700, learning_starts=400), tutor=tutor)
    a.learn()
    calls = tutor.feedback_calls
    assert len(calls) >= 699  # the last step's may still be pending (V(s') not known yet)
    assert all(c["q"] is None and c["adv"] is None for c in calls[:400])
    late = calls[400:]
    assert all(c["q"] is not None and c["q"].shape == (2,) for c in late)
    assert all(np.isfinite(c["adv"]) for c in late)
    # followed == the action is the tutor's, and counted as tutor share
    for c in calls:
        if c["followed"]:
            assert c["action"] == c["advice"].action
    # advantage check on one call: adv = r + γ V(s') − V(s) with r = 1 on CartPole
    c, nxt = late[10], late[11]
    v_s, v_next = float(c["q"].max()), float(nxt["q"].max())
    # weights moved between the two forwards only if an update happened in between; the
    # identity holds with the Q-values the agent had at each step
    assert c["adv"] == pytest.approx(1.0 + 0.99 * v_next - v_s, abs=1e-4)


@pytest.mark.slow
def test_good_tutor_gives_several_times_the_early_reward() -> None:
    """Tutor4RL's claim, on CartPole: the same seeds and settings (paper-like epsilon
    0.3 → 0.1, tau 1 → 0 over 4,000 steps), the first 2,000 steps: the tutored agent's mean
    episode return is several times the plain agent's (measured: ~125 vs ~16)."""
    tutored, plain = [], []
    for seed in (0, 1):
        c = cfg(total_steps=2000, seed=seed, tau_decay_steps=4000, epsilon_start=0.3,
                epsilon_end=0.1, epsilon_decay_steps=4000)
        tutored.append(np.mean(DQN(gym.make("CartPole-v1"), c, tutor=FakeTutor(good_cartpole)
                                   ).learn().episode_returns))
        plain.append(np.mean(DQN(gym.make("CartPole-v1"), c).learn().episode_returns))
    assert np.mean(tutored) > 4 * np.mean(plain), (tutored, plain)


def test_constrain_is_never_violated_including_random_actions() -> None:
    """Forbid 'right' whenever the cart is right of the centre or the pole leans left; with
    epsilon 1 → 0.3 and a tutor that asks for right whenever it can."""

    def forbid(obs: np.ndarray) -> list[int]:
        return [1] if (obs[0] > 0 or obs[2] < 0) else []

    tutor = FakeTutor(lambda obs: 1, forbid=forbid)
    env = Recorder(gym.make("CartPole-v1"))
    a = DQN(env, cfg(total_steps=3000, epsilon_start=1.0, epsilon_end=0.3, tau_start=0.5),
            tutor=tutor)
    a.learn()
    forbidden_states = [act for obs, act in env.log if forbid(obs)]
    assert len(forbidden_states) > 500
    assert all(act == 0 for act in forbidden_states)
    # the buffer stores the NEXT state's mask for the TD target
    rb: Any = a.replay
    n = len(rb)
    assert rb.store_masks and not rb.next_mask[:n].all()
    i = next(k for k in range(n) if not rb.dones[k])
    assert rb.next_mask[i].tolist() == [True, not forbid(rb.next_obs[i])]


def test_td_target_max_respects_next_mask() -> None:
    """With every next state forbidding the action of higher Q, the target must use the
    other one."""
    env = gym.make("CartPole-v1")
    a = DQN(env, cfg(total_steps=10, double_dqn=False, gamma=1.0, max_grad_norm=None),
            tutor=FakeTutor(None, forbid=lambda obs: [1]))

    class Fixed(nn.Module):
        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return torch.tensor([[1.0, 5.0]]).expand(x.shape[0], 2)

    a.learner.target_net = Fixed()
    rb: Any = a.replay
    obs = np.zeros(4, np.float32)
    for _ in range(40):
        rb.add(obs, 0, 0.0, obs, False, np.array([True, False]), False)
    b = rb.sample(8, np.random.default_rng(0))
    assert b.next_mask is not None and not b.next_mask[:, 1].any()
    seen: dict[str, torch.Tensor] = {}
    orig = torch._C._nn.smooth_l1_loss  # the Huber kernel the learner calls

    def spy(q: torch.Tensor, target: torch.Tensor, *rest: object) -> torch.Tensor:
        seen["target"] = target
        return orig(q, target, *rest)  # type: ignore[arg-type]

    torch._C._nn.smooth_l1_loss = spy
    try:
        a.learner.step(rb.sample(a.config.batch_size, a.replay_rng), 0.0, 0)
    finally:
        torch._C._nn.smooth_l1_loss = orig
    assert torch.allclose(seen["target"], torch.ones_like(seen["target"]))  # 0 + max allowed=1


def test_schedule_interface_sees_agent_state() -> None:
    class Gap(Schedule):
        """Follow the tutor where the agent's top two Q-values are close."""

        def __init__(self) -> None:
            self.seen: list[AgentState] = []
            self.calls = 0

        @property
        def needs_q_values(self) -> bool:
            return True

        def value(self, state: AgentState) -> float:
            self.calls += 1
            if state.q_values is None:
                return 1.0
            self.seen.append(state)
            gap = abs(float(state.q_values[0] - state.q_values[1]))
            return 1.0 if gap < 0.05 else 0.0

        def state_dict(self) -> dict[str, int]:
            return {"calls": self.calls}

    gap = Gap()
    a = DQN(gym.make("CartPole-v1"), cfg(total_steps=500), tutor=FakeTutor(good_cartpole),
            tau_schedule=gap)
    a.learn()
    assert gap.calls == 500 and gap.seen
    assert gap.seen[-1].step == 499 and gap.seen[-1].recent_returns
    assert a.state_dict()["meta"]["tau_schedule"] == {"calls": 500}


def test_evaluate_plays_policy_alone_and_leaves_training_untouched() -> None:
    tutor = FakeTutor(good_cartpole)
    a = DQN(gym.make("CartPole-v1"), cfg(total_steps=400), tutor=tutor)
    a.learn()
    n_feedback, rng_state = len(tutor.feedback_calls), a.rng.bit_generator.state
    returns = a.evaluate(3, epsilon=0.0, env=gym.make("CartPole-v1"))
    assert len(returns) == 3 and all(r > 0 for r in returns)
    assert len(tutor.feedback_calls) == n_feedback  # no feedback while evaluating
    assert a.rng.bit_generator.state == rng_state
    # masks still apply while evaluating unless turned off
    env = Recorder(gym.make("CartPole-v1"))
    a.tutor = FakeTutor(None, forbid=lambda obs: [0])
    a.evaluate(2, epsilon=0.5, env=env)
    assert {act for _, act in env.log} == {1}
    env2 = Recorder(gym.make("CartPole-v1"))
    a.evaluate(2, epsilon=1.0, env=env2, use_masks=False)
    assert {act for _, act in env2.log} == {0, 1}


def test_frame_stack_env_uses_cnn_frame_replay_and_life_loss() -> None:
    env = StackEnv(length=30, life_every=10)
    c = cfg(total_steps=120, learning_starts=40, batch_size=8, buffer_size=100,
            terminal_on_life_loss=True, clip_rewards=True, dueling=True)
    a = DQN(env, c)
    assert isinstance(a.replay, FrameReplay)
    r = a.learn()
    assert len(r.episode_returns) == 4 and a.updates > 0
    rb: Any = a.replay
    # lives drop at steps 10 and 20 of each 30-step game, and the game ends at 30
    assert int(rb.dones[:30].sum()) == 3
    b = rb.sample(8, np.random.default_rng(1))
    assert b.obs.shape == (8, 4, 36, 36) and b.obs.dtype == torch.uint8
    assert torch.equal(b.obs[:, 1:], b.next_obs[:, :-1])


def test_non_finite_loss_is_detected_with_step_and_cause() -> None:
    env = RewardAt(gym.make("CartPole-v1"), at=350, value=float("nan"))
    a = DQN(env, cfg(total_steps=2000))
    with pytest.raises(NonFiniteError) as info:
        a.learn()
    assert info.value.cause == "rewards" and 349 <= info.value.step < 400
    assert f"step {info.value.step}" in str(info.value) and "reward" in str(info.value)


def test_non_finite_q_values_are_detected() -> None:
    class Bad(nn.Module):
        def __init__(self, obs_space: object, n: int) -> None:
            super().__init__()
            self.lin = nn.Linear(4, n)

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            out: torch.Tensor = self.lin(x.float()) * float("inf")
            return out

    a = DQN(gym.make("CartPole-v1"), cfg(total_steps=50, epsilon_start=0.0, epsilon_end=0.0),
            q_network=Bad)
    with pytest.raises(NonFiniteError, match="non-finite Q-values"):
        a.learn()
    with pytest.raises(NonFiniteError, match="refusing to checkpoint"):
        with torch.no_grad():
            next(a.q_net.parameters()).fill_(float("nan"))
        a.state_dict()


def test_clear_errors_for_unfit_envs_and_networks() -> None:
    with pytest.raises(EnvError, match="discrete action space"):
        DQN(gym.make("Pendulum-v1"))
    with pytest.raises(EnvError, match="tutor knows 3 actions"):
        DQN(gym.make("CartPole-v1"), tutor=FakeTutor(actions=("a", "b", "c")))
    with pytest.raises(EnvError, match=r"must return \(batch, 2\)"):
        DQN(gym.make("CartPole-v1"), q_network=lambda space, n: nn.Linear(4, 3))


def test_advise_while_tau_stops_asking_after_tau_reaches_zero() -> None:
    tutor = FakeTutor(good_cartpole)
    a = DQN(gym.make("CartPole-v1"), cfg(total_steps=600, tau_decay_steps=200,
                                         advise="while_tau"), tutor=tutor)
    a.learn()
    assert 150 < tutor.advised < 260
    always = FakeTutor(good_cartpole)
    DQN(gym.make("CartPole-v1"), cfg(total_steps=600, tau_decay_steps=200), tutor=always).learn()
    assert always.advised >= 600
    assert isinstance(a.epsilon_schedule, Schedule) and not isinstance(a.tau_schedule, Constant)


def test_a_third_party_tutors_empty_mask_is_counted_warned_once_and_read_as_all_allowed(
) -> None:
    from tests.agents.fakes import FakeTutor

    every = FakeTutor(forbid=lambda obs: [0, 1] if obs[2] > 0 else [])  # some states: all
    agent = DQN(gym.make("CartPole-v1"), DQNConfig(total_steps=400, learning_starts=100),
                tutor=every)
    with pytest.warns(RuntimeWarning, match="forbids every action") as caught:
        agent.learn()
    assert len([w for w in caught if "forbids every action" in str(w.message)]) == 1
    assert agent.empty_masks > 0 and agent.step == 400
    assert agent.updates > 0 and np.isfinite(agent.pop_metrics()["loss"])  # no -inf targets


class _NamedActions(gym.Wrapper[Any, Any, Any, Any]):
    """CartPole with ALE-style action names, as Breakout's env has them."""

    def get_action_meanings(self) -> list[str]:
        return ["LEFT", "RIGHT"]


def test_a_tutor_that_does_not_fit_is_refused_at_construction() -> None:
    """Before any step: not a tutor at all (a rule set, a list: ``knowfn.Tutor(...)`` builds
    one), the config slot given a tutor, too few actions, or the env's action names in
    another order (each rule would move the paddle the other way)."""
    import knowfn

    env = gym.make("CartPole-v1")
    rules = knowfn.load_rules("rules/cartpole.yaml")
    for wrong in (rules, list(rules), "rules/cartpole.yaml"):
        with pytest.raises(EnvError, match=r"tutor= takes a tutor .*knowfn\.Tutor\("):
            DQN(env, cfg(total_steps=100), tutor=wrong)  # type: ignore[arg-type]
    with pytest.raises(EnvError, match="the tutor knows 3 actions"):
        DQN(env, cfg(total_steps=100), tutor=FakeTutor(actions=("a", "b", "c")))
    with pytest.raises(ValueError, match=r"config= takes an agents\.DQNConfig, got Tutor"):
        DQN(env, knowfn.Tutor(rules))  # type: ignore[arg-type]
    named = _NamedActions(gym.make("CartPole-v1"))
    with pytest.raises(EnvError, match=r"not the env's \['LEFT', 'RIGHT'\].*\[LEFT, RIGHT\]"):
        DQN(named, cfg(total_steps=100), tutor=FakeTutor(actions=("RIGHT", "LEFT")))
    agent = DQN(named, cfg(total_steps=100), tutor=FakeTutor(actions=("LEFT", "RIGHT")))
    assert agent.n_actions == 2


def test_a_network_or_replay_too_big_for_memory_names_its_field(
        monkeypatch: pytest.MonkeyPatch) -> None:
    import errno

    import agents.dqn
    from agents import ConfigError

    def no_memory(*args: Any, **kwargs: Any) -> Any:  # (what torch says; no 40 GB asked for)
        raise RuntimeError("[enforce fail at alloc_cpu.cpp:127] DefaultCPUAllocator: can't "
                           "allocate memory: you tried to allocate 40000000000 bytes")

    with monkeypatch.context() as m:
        m.setattr(agents.dqn, "default_q_network", no_memory)
        with pytest.raises(ConfigError, match=r"mlp_hidden=\(100000, 100000\): the Q-network "
                                              r"does not fit .*40000000000 bytes.*smaller layers"):
            DQN(gym.make("CartPole-v1"), DQNConfig(total_steps=300, mlp_hidden=(100_000,) * 2))

    def no_mapping(*args: Any, **kwargs: Any) -> Any:  # (what mmap says)
        raise OSError(errno.ENOMEM, "Cannot allocate memory")

    monkeypatch.setattr(agents.dqn, "make_replay", no_mapping)
    with pytest.raises(ConfigError, match=r"buffer_size=100000000000000: the replay buffer .*"
                                          r"more than total_steps=300 is never filled"):
        DQN(gym.make("CartPole-v1"), DQNConfig(total_steps=300, buffer_size=10**14))


def test_a_tutor_set_later_is_checked_and_not_left_without_its_masks() -> None:
    """``agent.tutor = t`` on an agent built without one: its constrain masks were silently
    never applied (the forbidden action taken 97 times in 200 steps), and nothing checked it."""
    from agents import ConfigError

    env = gym.make("CartPole-v1")
    agent = DQN(env, DQNConfig(total_steps=300, learning_starts=100))
    with pytest.raises(ConfigError, match="built without a tutor, so it has no place for a "
                                          "tutor's constrain masks"):
        agent.tutor = FakeTutor(good_cartpole)
    assert agent.tutor is None
    tutored = DQN(env, DQNConfig(total_steps=300, learning_starts=100),
                  tutor=FakeTutor(good_cartpole))
    other = FakeTutor(good_cartpole)
    tutored.tutor = other  # a tutor of the same actions replaces the first
    assert tutored.tutor is other and tutored.tutoring is not None
    with pytest.raises((EnvError, ConfigError), match="3"):
        tutored.tutor = FakeTutor(good_cartpole, actions=("a", "b", "c"))
    assert tutored.tutor is other
    plain = DQN(env, DQNConfig(total_steps=300, learning_starts=100, use_masks=False))
    plain.tutor = other  # advice only: allowed where the config asks for no masks


def test_a_network_or_its_class_for_q_network_says_to_pass_a_factory() -> None:
    from agents import ConfigError

    class Net(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.f = nn.Linear(4, 2)

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return self.f(x)

    for given, kind in ((Net(), "network"), (Net, "class")):
        with pytest.raises(ConfigError, match=rf"q_network= takes a factory .* got the {kind} "
                                              r"Net; wrap it: q_network=lambda space, n: Net"):
            DQN(gym.make("CartPole-v1"), DQNConfig(total_steps=300),
                q_network=given)  # type: ignore[arg-type]


def test_an_action_space_not_starting_at_zero_is_refused() -> None:
    from gymnasium import spaces

    env = gym.make("CartPole-v1")
    env.action_space = spaces.Discrete(2, start=-1)
    with pytest.raises(EnvError, match=r"starts at -1: wrap the env"):
        DQN(env, DQNConfig(total_steps=300))


class _Odd(FakeTutor):
    """A third-party tutor whose advise() returns ``make(real_advice)``."""

    def __init__(self, make: Any) -> None:
        super().__init__(good_cartpole)
        self.make = make

    def advise(self, obs: Any, info: Any = None, *, record: bool = True) -> Any:
        return self.make(super().advise(obs, info, record=record))


@pytest.mark.parametrize(("make", "says"), [
    (lambda a: 1, "returned int 1; a tutor returns a knowfn.protocol.Advice"),
    (lambda a: _with(a, mask=a.mask.tolist()), "Advice.mask must be a numpy bool array of "
                                               "shape (2,)"),
    (lambda a: _with(a, mask=np.ones(3, bool)), "bool shape (3,)"),
    (lambda a: _with(a, action=5), "Advice.action 5 is out of range 0..1"),
    (lambda a: _with(a, action=1.7), "must be an action index (int) or None, got float"),
    (lambda a: _with(a, action=1, mask=np.array([True, False])),
     "Advice.action 1 is forbidden by its own mask [True, False]"),
])
def test_a_third_party_tutors_bad_advice_is_one_clear_error(make: Any, says: str) -> None:
    """Each failed deep inside (AttributeError in the loop, a broadcast in the replay, the
    env's assert) or, for 1.7 and a forbidden action, was silently used."""
    agent = DQN(gym.make("CartPole-v1"), DQNConfig(total_steps=200, learning_starts=100),
                tutor=_Odd(make))
    with pytest.raises(EnvError, match=r"_Odd\.advise\(\)") as info:
        agent.learn(200)
    assert says in str(info.value), str(info.value)


def _with(advice: Any, **changes: Any) -> Any:
    import dataclasses

    return dataclasses.replace(advice, **changes)


def test_a_tutor_without_record_or_with_odd_actions_is_refused_up_front() -> None:
    """Without record= it trained, then evaluate() failed on advise(record=False)."""
    class NoRecord(FakeTutor):
        def advise(self, obs: Any, info: Any = None) -> Any:  # type: ignore[override]
            return super().advise(obs, info)

    class Letters(FakeTutor):
        @property
        def actions(self) -> Any:
            return "lr"

    for tutor, says in ((NoRecord(good_cartpole), "must also take the keyword record="),
                        (Letters(good_cartpole), "Letters.actions must be a list or tuple")):
        with pytest.raises(EnvError, match=says):
            DQN(gym.make("CartPole-v1"), DQNConfig(total_steps=200), tutor=tutor)


def test_an_observation_of_another_shape_is_one_clear_error() -> None:
    """numpy broadcast one feature into four (predict answered), or failed with "could not
    broadcast" deep inside; an (obs, info) pair from reset() was "setting an array element
    with a sequence"."""
    env = gym.make("CartPole-v1")
    agent = DQN(env, DQNConfig(total_steps=200, learning_starts=100))
    obs, _ = env.reset(seed=0)
    assert agent.predict(obs) in (0, 1) and agent.predict(obs.tolist()) in (0, 1)
    for given, says in (((obs, {}), r"an \(obs, info\) pair, as env\.reset\(\) returns"),
                        (obs[:1], r"has shape \(1,\), the agent's observation space has "
                                  r"shape \(4,\)"),
                        (np.stack([obs] * 5), r"shape \(5, 4\).*one state at a time")):
        with pytest.raises(EnvError, match=says):
            agent.predict(given)
    with pytest.raises(EnvError, match=r"an observation has shape \(2,\), the agent's"):
        agent.evaluate(1, env=gym.make("MountainCar-v0"))

    class Short(gym.ObservationWrapper):  # type: ignore[type-arg]
        def observation(self, observation: Any) -> Any:
            return observation[:1]

    with pytest.raises(EnvError, match=r"reset\(\)'s observation has shape \(1,\)"):
        DQN(Short(gym.make("CartPole-v1")), DQNConfig(total_steps=200)).learn(200)


def test_schedules_that_are_not_schedules_or_give_no_probability_are_refused() -> None:
    """A duck-typed gate failed on a missing needs_q_values; a value of 7, -3 or NaN was
    used as tau (NaN: the tutor never acted), None failed deep in the handover."""
    from agents import ConfigError

    class Gate:  # has value(), not a Schedule
        def value(self, state: Any) -> float:
            return 0.5

    env = gym.make("CartPole-v1")
    for given in (Gate(), lambda s: 0.5):
        with pytest.raises(ConfigError, match=r"tau_schedule= takes an agents\.Schedule"):
            DQN(env, DQNConfig(total_steps=200), FakeTutor(good_cartpole),
                tau_schedule=given)  # type: ignore[arg-type]

    class Odd(Schedule):
        def __init__(self, v: Any) -> None:
            self.v = v

        def value(self, state: Any) -> float:
            return self.v  # type: ignore[no-any-return]

    for v in (7.0, -3.0, float("nan"), None):
        agent = DQN(env, DQNConfig(total_steps=200, learning_starts=100),
                    FakeTutor(good_cartpole), tau_schedule=Odd(v))
        with pytest.raises(ConfigError, match=r"tau_schedule Odd\.value\(\) gave .* at step 0; "
                                              r"a schedule's value is a probability in 0\.\.1"):
            agent.learn(50)
    agent = DQN(env, DQNConfig(total_steps=200), epsilon_schedule=Odd(4.0))
    with pytest.raises(ConfigError, match=r"epsilon_schedule Odd\.value\(\) gave 4\.0"):
        agent.learn(50)


def test_an_env_of_the_old_gym_api_is_named_as_such() -> None:
    class OldReset(gym.Wrapper):  # type: ignore[type-arg]
        def reset(self, **kw: Any) -> Any:
            return self.env.reset(**kw)[0]

    class OldStep(gym.Wrapper):  # type: ignore[type-arg]
        def step(self, action: Any) -> Any:
            obs, r, term, trunc, info = self.env.step(action)
            return obs, r, term or trunc, info

    class NoReward(gym.Wrapper):  # type: ignore[type-arg]
        def step(self, action: Any) -> Any:
            obs, _r, term, trunc, info = self.env.step(action)
            return obs, None, term, trunc, info

    for env, says in ((OldReset(gym.make("CartPole-v1")), r"reset\(\) returned ndarray .*not "
                       r"\(obs, info\): the old gym API"),
                      (OldStep(gym.make("CartPole-v1")), r"step\(\) returned a 4-tuple, .*the "
                       r"old gym API"),
                      (NoReward(gym.make("CartPole-v1")), r"returned the reward None "
                       r"\(NoneType\); the reward must be a number")):
        with pytest.raises(EnvError, match=says):
            DQN(env, DQNConfig(total_steps=200, learning_starts=100)).learn(50)


def test_an_env_name_for_env_and_a_folder_for_save_are_named(tmp_path: Any) -> None:
    with pytest.raises(EnvError, match=r"got the string 'CartPole-v1': pass "
                                       r"gymnasium\.make\('CartPole-v1'\)"):
        DQN("CartPole-v1", DQNConfig(total_steps=200))
    from agents import CheckpointError

    agent = DQN(gym.make("CartPole-v1"), DQNConfig(total_steps=200))
    with pytest.raises(CheckpointError, match="that is a folder; give a file name"):
        agent.save(tmp_path)
    with pytest.raises(CheckpointError, match="does not exist; create it first"):
        agent.save(tmp_path / "no" / "agent.pt")
    assert list(tmp_path.iterdir()) == []


def test_q_network_factories_that_return_or_raise_the_wrong_thing_are_named() -> None:
    class Frozen(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.f = nn.Linear(4, 2)
            self.f.requires_grad_(False)

        def forward(self, x: torch.Tensor) -> torch.Tensor:
            return self.f(x)

    class Pair(nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.f = nn.Linear(4, 2)

        def forward(self, x: torch.Tensor) -> Any:
            return self.f(x), None

    def broken(space: Any, n: int) -> nn.Module:
        raise ValueError("hidden sizes?")

    for factory, says in ((lambda s, n: (lambda x: x), "must return a torch.nn.Module, it "
                           "returned function"),
                          (lambda s, n: Frozen(), "no trainable parameters"),
                          (lambda s, n: Pair(), "must return a tensor of .* it returned tuple"),
                          (broken, r"the q_network factory .*broken\(obs_space, n_actions\) "
                                   r"raised ValueError: hidden sizes\?")):
        with pytest.raises((EnvError, ConfigError), match=says):
            DQN(gym.make("CartPole-v1"), DQNConfig(total_steps=200), q_network=factory)
