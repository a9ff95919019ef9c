"""Config, schedules, networks and replay buffers on their own."""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from gymnasium import spaces

from agents import (
    MLP,
    ConfigError,
    Constant,
    DQNConfig,
    EnvError,
    Exponential,
    FrameReplay,
    Linear,
    NatureCNN,
    VectorReplay,
    default_q_network,
    make_replay,
)
from agents import schedules as sched
from agents.schedules import AgentState


# --- config ---------------------------------------------------------------------------------
def test_paper_preset_is_table_1() -> None:
    c = DQNConfig.paper()
    assert (c.epsilon_start, c.epsilon_end, c.epsilon_decay_steps) == (0.3, 0.1, 1_750_000)
    assert (c.tau_start, c.tau_end, c.tau_decay_steps) == (1.0, 0.0, 1_500_000)
    assert (c.gamma, c.learning_starts, c.lr) == (0.99, 50_000, 0.00025)
    assert c.epsilon_schedule == c.tau_schedule == "linear"
    assert c.total_steps == 1_750_000 and c.buffer_size == 1_000_000 and c.clip_rewards


def test_config_is_frozen_validated_and_documented() -> None:
    c = DQNConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        c.lr = 1.0  # type: ignore[misc]
    with pytest.raises(ConfigError, match="probability"):
        DQNConfig(tau_start=1.5)
    with pytest.raises(ConfigError, match="batch_size"):
        DQNConfig(batch_size=100, buffer_size=10)
    assert DQNConfig.from_dict(c.to_dict()) == c
    o = c.with_overrides(["lr=3e-4", "double_dqn=false", "max_grad_norm=none",
                          "mlp_hidden=32,32", "total_steps=1e5"])
    assert (o.lr, o.double_dqn, o.max_grad_norm, o.mlp_hidden, o.total_steps) == (
        3e-4, False, None, (32, 32), 100_000)
    with pytest.raises(ConfigError, match="did you mean 'gamma'"):
        c.with_overrides(["gama=0.9"])
    with pytest.raises(ConfigError, match=r"lr expects a float \(e\.g\. 1e-4\), got 'fast'"):
        c.with_overrides(["lr=fast"])
    # every field has a docstring in the source
    import inspect

    import agents.config as mod

    src = inspect.getsource(mod.DQNConfig)
    for f in dataclasses.fields(DQNConfig):
        after = src.split(f"    {f.name}:", 1)[1].splitlines()[1].strip()
        assert after.startswith('"""'), f"{f.name} has no docstring"


@pytest.mark.parametrize(("values", "says"), [
    ({"lr": "1e-3"}, "lr must be a finite number, got '1e-3' (str); pass the value itself"),
    ({"buffer_size": 5e3}, "buffer_size must be an integer, got 5000.0 (float); write 5000"),
    ({"batch_size": 32.0}, "batch_size must be an integer"),   # crashed at the first update
    ({"train_freq": 0.5}, "train_freq must be an integer"),    # updated every step
    ({"n_step": 2.5}, "n_step must be an integer"),            # became 2
    ({"max_grad_norm": float("nan")}, "max_grad_norm must be a finite number or None"),
    ({"margin_loss": float("inf")}, "margin_loss must be a finite number"),
    ({"huber_delta": -1.0}, "huber_delta and adam_eps must be > 0"),  # became an L1 loss
    ({"adam_eps": -1.0}, "huber_delta and adam_eps must be > 0"),
    ({"mlp_hidden": 128}, "mlp_hidden must be a tuple of integers"),
    ({"mlp_hidden": (64, 0)}, "mlp_hidden lists layer widths, each > 0"),
    ({"dueling": 1}, "dueling must be True or False"),
    ({"total_steps": True}, "total_steps must be an integer, got True (bool)"),
])
def test_config_values_of_the_wrong_type_are_refused_by_name(values: dict[str, object],
                                                              says: str) -> None:
    with pytest.raises(ConfigError) as err:
        DQNConfig(**values)  # type: ignore[arg-type]
    assert says in str(err.value)


def test_config_takes_a_list_for_a_tuple_and_ints_for_floats() -> None:
    c = DQNConfig(mlp_hidden=[64, 64], lr=1, gamma=1)  # type: ignore[arg-type]
    assert c.mlp_hidden == (64, 64) and c.lr == 1 and c == DQNConfig.from_dict(c.to_dict())


# --- schedules ------------------------------------------------------------------------------
def test_schedules() -> None:
    st = AgentState()
    lin = Linear(1.0, 0.0, 100)
    exp = Exponential(1.0, 0.1, 100)
    values = []
    for step in (0, 50, 100, 1000):
        st.step = step
        values.append((lin(st), exp(st), Constant(0.3)(st)))
    assert values[0] == (1.0, 1.0, 0.3)
    assert values[1][0] == 0.5 and 0.1 < values[1][1] < 0.5
    assert values[2] == (0.0, 0.1, 0.3) and values[3] == (0.0, 0.1, 0.3)
    assert sched.make("linear", 1, 0, 10).describe()["kind"] == "linear"
    with pytest.raises(ConfigError, match=r"unknown schedule 'cosin' — did you mean "
                                          r"'cosine'\?; expected one of"):
        sched.make("cosin", 1, 0, 10)

    @sched.register("half")
    def _half(start: float, end: float, steps: int) -> sched.Schedule:
        return Constant(start / 2)

    assert "half" in sched.names() and sched.make("half", 1, 0, 0)(st) == 0.5
    DQNConfig(tau_schedule="half")  # usable by name in configs


def test_the_cosine_schedule_spends_linears_budget_and_arrives_flat() -> None:
    st = AgentState()
    cos, lin = sched.make("cosine", 1.0, 0.0, 1000), Linear(1.0, 0.0, 1000)

    def at(step: int, s: sched.Schedule) -> float:
        st.step = step
        return s(st)

    assert (at(0, cos), at(500, cos), at(1000, cos), at(5000, cos)) == (1.0, 0.5, 0.0, 0.0)
    assert at(250, cos) == pytest.approx((1 + math.cos(math.pi / 4)) / 2)
    assert 0.0 < at(999, cos) < 1e-5  # flat at the end: linear is still at 0.001 there
    mean = {s: sum(at(i, s) for i in range(1000)) / 1000 for s in (cos, lin)}
    assert mean[cos] == pytest.approx(mean[lin], abs=1e-3)  # the same budget over the decay
    tail = {s: sum(at(i, s) for i in range(800, 1000)) / 200 for s in (cos, lin)}
    assert tail[cos] == pytest.approx(0.032, abs=0.001)
    assert tail[lin] == pytest.approx(0.1, abs=0.001)
    assert sched.make("cosine", 0.9, 0.1, 10).describe() == {
        "kind": "cosine", "start": 0.9, "end": 0.1, "decay_steps": 10}
    assert at(7, sched.make("cosine", 0.5, 0.5, 10)) == 0.5
    assert DQNConfig(tau_schedule="cosine").tau_schedule == "cosine"


# --- networks -------------------------------------------------------------------------------
def test_networks() -> None:
    vec = spaces.Box(-1, 1, (4,), np.float32)
    img = spaces.Box(0, 255, (4, 84, 84), np.uint8)
    assert isinstance(default_q_network(vec, 2), MLP)
    cnn = default_q_network(img, 4, dueling=True)
    assert isinstance(cnn, NatureCNN)
    assert cnn(torch.zeros(3, 4, 84, 84, dtype=torch.uint8)).shape == (3, 4)
    assert default_q_network(spaces.Box(0, 255, (4, 105, 105), np.uint8), 4)(
        torch.zeros(1, 4, 105, 105, dtype=torch.uint8)).shape == (1, 4)
    assert MLP(4, 3, dueling=True)(torch.zeros(5, 4)).shape == (5, 3)
    with pytest.raises(EnvError, match="channels-first"):
        default_q_network(spaces.Box(0, 255, (84, 84, 4), np.uint8), 4)
    with pytest.raises(EnvError, match="Box observation"):
        default_q_network(spaces.Dict({"a": spaces.Discrete(5)}), 2)
    assert default_q_network(spaces.Discrete(16), 4)(torch.tensor([3, 15])).shape == (2, 4)


@pytest.mark.parametrize("dueling", [False, True])
def test_the_mlp_forward_is_the_layers_and_follows_its_own_parameters(dueling: bool) -> None:
    """MLP.forward runs a plan made once (speed): the result must be the layers' own, and a
    copy, a loaded state or weights moved to shared memory must be what it reads."""
    import copy

    from agents import overlap

    torch.manual_seed(0)
    net, x = MLP(4, 2, (16, 16), dueling=dueling), torch.randn(8, 4)
    h = x
    for m in net.body:
        h = m(h)
    assert torch.equal(net(x), net.head(h))  # nn.Sequential's own forward
    y = net(x)
    twin = copy.deepcopy(net)
    with torch.no_grad():
        twin.body[1].weight.add_(1.0)
    assert not torch.equal(twin(x), y) and torch.equal(net(x), y)
    other = MLP(4, 2, (16, 16), dueling=dueling)
    other.load_state_dict(net.state_dict())
    overlap.share(other)
    assert torch.equal(other(x), y)
    with torch.no_grad():
        other.body[1].weight.zero_()
    assert not torch.equal(other(x), y)
    fresh = MLP(4, 2, (16, 16), dueling=dueling)
    fresh.load_state_dict(net.state_dict(), assign=True)  # new Parameter objects: planned again
    assert torch.equal(fresh(x), y)
    import pickle

    assert torch.equal(pickle.loads(pickle.dumps(net))(x), y)  # torch.save(model) pickles it


def test_discrete_observations_train() -> None:
    from agents import DQN

    env = gym.make("FrozenLake-v1")
    r = DQN(env, DQNConfig(total_steps=300, learning_starts=100, batch_size=16)).learn()
    assert r.steps == 300 and r.episode_returns


# --- replay ---------------------------------------------------------------------------------
def _episode(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    frames = [rng.integers(0, 255, (8, 8), dtype=np.uint8) for _ in range(n + 4)]
    return [np.stack(frames[i:i + 4]) for i in range(n + 1)]


def test_frame_replay_stores_frames_once_and_rebuilds_stacks() -> None:
    rng = np.random.default_rng(0)
    rb = FrameReplay(50, (4, 8, 8), n_actions=3)
    stored: dict[int, tuple[np.ndarray, np.ndarray, bool]] = {}
    t = 0
    for length in (7, 3, 12, 20, 9, 15):  # 66 transitions into a 50-slot buffer: wraps
        stacks = _episode(rng, length)
        for i in range(length):
            done = i == length - 1
            mask = np.array([True, bool(i % 2), True])
            rb.add(stacks[i], i % 3, float(i), stacks[i + 1], done, mask, i == 0)
            stored[t] = (stacks[i], stacks[i + 1], done)
            t += 1
    assert 40 <= len(rb) <= 50 and rb.count == 66
    b = rb.sample(64, np.random.default_rng(1))
    # the transitions sampled: the replay draws their ids uniformly from the valid range
    ids = np.random.default_rng(1).integers(rb.oldest, rb.count, size=64, dtype=np.int64)
    for j, tid in enumerate(ids.tolist()):
        obs, nxt, done = stored[tid]
        assert np.array_equal(b.obs[j].numpy(), obs) and np.array_equal(b.next_obs[j].numpy(), nxt)
        assert bool(b.dones[j]) == done
    assert b.next_mask is not None and b.next_mask.shape == (64, 3)
    # state round trip
    rb2 = FrameReplay(50, (4, 8, 8), n_actions=3)
    rb2.load_state_dict(rb.state_dict())
    b2 = rb2.sample(64, np.random.default_rng(1))
    assert torch.equal(b.obs, b2.obs) and torch.equal(b.next_mask, b2.next_mask)  # type: ignore[arg-type]


def test_frame_replay_rejects_stacks_that_do_not_shift() -> None:
    rb = FrameReplay(10, (4, 8, 8), n_actions=2)
    a = np.zeros((4, 8, 8), np.uint8)
    with pytest.raises(ConfigError, match="VectorReplay"):
        rb.add(a, 0, 0.0, np.ones((4, 8, 8), np.uint8), False, None, True)


def test_one_million_atari_transitions_fit_in_about_7_gib() -> None:
    rb = make_replay(spaces.Box(0, 255, (4, 84, 84), np.uint8), 4, 1_000_000, store_masks=True)
    assert isinstance(rb, FrameReplay)
    gib = rb.nbytes() / 2**30
    assert 6.5 < gib < 7.2, gib  # lazily allocated: nothing is touched here


def test_vector_replay() -> None:
    env = gym.make("CartPole-v1")
    rb = make_replay(env.observation_space, 2, 8, store_masks=False)
    assert isinstance(rb, VectorReplay) and rb.obs.dtype == np.float32
    for i in range(12):
        rb.add(np.full(4, i, np.float32), i % 2, 1.0, np.full(4, i + 1, np.float32), False,
               None, False)
    assert len(rb) == 8
    b = rb.sample(16, np.random.default_rng(0))
    assert b.next_mask is None
    assert torch.all(b.next_obs - b.obs == 1) and torch.all(b.obs[:, 0] >= 4)
