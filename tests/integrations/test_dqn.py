"""TutoredDQN: Listing 2 in SB3's DQN — tau, epsilon-greedy within the mask, masked target."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from stable_baselines3 import DQN
from stable_baselines3.common.monitor import Monitor

from knowfn.integrations import KEY, MaskedReplayBuffer, TauSchedule, TutoredDQN
from knowfn.integrations.dqn import _MaskedTarget

from .common import evaluate, masked_cartpole, tutor

SMALL = dict(learning_starts=1000, buffer_size=10_000, train_freq=4,
             target_update_interval=500, exploration_fraction=0.25, verbose=0)


def test_tau_schedule_is_linear_over_a_fraction_or_a_number_of_steps() -> None:
    s = TauSchedule(1.0, 0.0, 0.5)
    assert [s(p, 0) for p in (1.0, 0.75, 0.5, 0.1)] == [1.0, 0.5, 0.0, 0.0]
    steps = TauSchedule(1.0, 0.2, decay_steps=1000)
    assert steps(0.0, 500) == pytest.approx(0.6) and steps(1.0, 5000) == pytest.approx(0.2)
    with pytest.raises(ValueError, match="tau_start is a probability"):
        TauSchedule(1.5)


def test_replay_buffer_masks_match_the_sampled_rows() -> None:
    obs_space = gym.spaces.Box(-1e6, 1e6, (1,), np.float32)
    buf = MaskedReplayBuffer(64, obs_space, gym.spaces.Discrete(3), n_envs=2)
    for t in range(30):
        # next_obs encodes which mask the step's info carries: action (t + env) % 3 forbidden
        nxt = np.array([[t * 10 + 0], [t * 10 + 1]], np.float32)
        infos = [{KEY: {"mask": np.arange(3) != (t + e) % 3}} for e in range(2)]
        buf.add(nxt, nxt, np.zeros((2, 1)), np.zeros(2), np.zeros(2), infos)
    np.random.seed(0)
    batch = buf.sample(256)
    state = np.random.get_state()[1].copy()
    masks = buf.take_next_masks(256).numpy()
    code = batch.next_observations.numpy()[:, 0].astype(int)
    t, env = code // 10, code % 10
    expected = np.arange(3)[None, :] != ((t + env) % 3)[:, None]
    assert (masks == expected).all() and len(set(env)) == 2
    with pytest.raises(RuntimeError, match="one sample, then one target forward"):
        buf.take_next_masks(256)  # each sample's masks are handed out once
    np.random.seed(0)
    buf.sample(256)  # the RNG ends where SB3's own sampling leaves it
    assert (np.random.get_state()[1] == state).all()


def test_masked_target_takes_the_max_over_allowed_actions() -> None:
    class Buf:
        def take_next_masks(self, rows: int) -> th.Tensor:
            return th.tensor([[True, False, True], [False, False, False]])

    net = th.nn.Linear(1, 3, bias=False)
    target = _MaskedTarget(net, Buf)  # type: ignore[arg-type]  # (called per forward)
    with th.no_grad():
        net.weight.copy_(th.tensor([[1.0], [5.0], [2.0]]))
        best = target(th.ones(2, 1)).max(dim=1).values
    assert best.tolist() == [2.0, 5.0]  # an all-forbidden row counts as all-allowed


def test_a_short_run_never_takes_a_forbidden_action_and_fills_the_report() -> None:
    t = tutor()
    env, rec = masked_cartpole(t)
    model = TutoredDQN("MlpPolicy", Monitor(env), tutor=t, seed=1, tau_start=0.5,
                       **{**SMALL, "learning_starts": 300})
    model.learn(600)
    assert rec.steps == 600 and rec.binding > 40 and rec.violations == 0
    evaluate(model, env, 1, seed=100)
    assert rec.violations == 0
    rows = {r["name"]: r for r in t.report().to_records()}
    guide = rows["push_under_left"]
    assert guide["policy_agreement"] is not None and guide["weight"] is not None
    assert guide["followed"] > 0


@pytest.mark.slow
def test_tutored_dqn_triples_the_plain_dqn_over_the_first_4000_steps() -> None:
    """Seeds 0-3 measured (docs/integrations.md): the ratio was 10x or more; seed 0 here."""
    t = tutor()
    env, rec = masked_cartpole(t)
    tutored = Monitor(env)
    TutoredDQN("MlpPolicy", tutored, tutor=t, tau_decay_steps=10_000, seed=0,
               **SMALL).learn(4000)
    plain = Monitor(gym.make("CartPole-v1"))
    DQN("MlpPolicy", plain, seed=0, **SMALL).learn(4000)
    mean_t, mean_p = np.mean(tutored.get_episode_rewards()), np.mean(plain.get_episode_rewards())
    assert rec.violations == 0 and rec.binding > 100
    assert mean_t >= 3 * mean_p, (mean_t, mean_p)


def test_a_tutor_that_does_not_fit_the_env_is_refused_when_the_model_is_built() -> None:
    import knowfn
    from knowfn.integrations.ppo import TutoredMaskablePPO

    @knowfn.guide(actions=["a", "b", "c"])
    def three(obs: object) -> str:
        return "a"

    with pytest.raises(ValueError, match=r"TutoredDQN: the tutor knows 3 actions.*has 2"):
        TutoredDQN("MlpPolicy", gym.make("CartPole-v1"), tutor=knowfn.Tutor([three]), **SMALL)
    with pytest.raises(ValueError, match="TutoredMaskablePPO: the tutor knows 3 actions"):
        TutoredMaskablePPO("MlpPolicy", gym.make("CartPole-v1"), tutor=knowfn.Tutor([three]))
    rules = knowfn.load_rules("rules/cartpole.yaml")
    with pytest.raises(TypeError, match=r"got RuleSet.*knowfn.Tutor\(knowfn.load_rules"):
        TutoredDQN("MlpPolicy", gym.make("CartPole-v1"), tutor=rules, **SMALL)


def test_a_tutor_naming_the_envs_actions_in_another_order_is_refused() -> None:
    from stable_baselines3.common.vec_env import DummyVecEnv

    import knowfn

    class Named(gym.Wrapper):  # type: ignore[type-arg]
        def get_action_meanings(self) -> list[str]:
            return ["LEFT", "RIGHT"]

    @knowfn.guide(actions=["RIGHT", "LEFT"])
    def lean(obs: object) -> str:
        return "LEFT"

    venv = DummyVecEnv([lambda: Named(gym.make("CartPole-v1"))])
    with pytest.raises(ValueError, match=r"not the env's \['LEFT', 'RIGHT'\]"):
        TutoredDQN("MlpPolicy", venv, tutor=knowfn.Tutor([lean]), **SMALL)
