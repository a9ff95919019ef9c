"""make_env: the Gymnasium contract, actions and start-up delay, bounds, safety, seeding, and the
refusal of bad options and actions by name."""

from __future__ import annotations

import math
import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import knowfn.envs
from envs_autoscale import ACTIONS, EVAL, OBS_NAMES, SCENARIOS, TRAIN, Trace, make_env
from envs_autoscale.env import AutoscaleEnv
from envs_autoscale.traces import MixScenario, UnknownScenario

HOLD, UP1, UP2, DOWN1, DOWN2 = (ACTIONS.index(a) for a in ("hold", "up1", "up2", "down1",
                                                             "down2"))


def _const(rate: float, n: int = 50) -> Trace:
    return Trace(np.full(n, rate))


def test_check_env_passes() -> None:
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*render.*")
        check_env(make_env("train-bursty"), skip_render_check=True)


def test_spaces_and_info() -> None:
    env = make_env("train-diurnal", seed=0)
    obs, info = env.reset(seed=0)
    assert env.get_action_meanings() == ["down2", "down1", "hold", "up1", "up2"]
    assert obs.shape == (len(OBS_NAMES),) and obs.dtype == np.float32
    assert env.observation_space.contains(obs)
    assert info["replicas"] == round(obs[0] * env.max_replicas)
    for key in ("utilisation", "request_rate", "queue", "latency_p95", "latency_mean", "slo",
                "violation", "cost", "unsafe", "hour", "needed"):
        assert key in info


def test_scale_up_waits_for_startup_and_costs_at_once() -> None:
    env = AutoscaleEnv(_const(30.0), startup=3, initial=5)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(UP2)
    assert (info["replicas"], info["starting"], info["cost"]) == (5, 2, 7.0)
    assert reward == pytest.approx(-0.07) and not info["violation"]   # 0.01 × 7 replicas
    for _ in range(2):
        _, _, _, _, info = env.step(HOLD)
    assert (info["replicas"], info["starting"]) == (7, 0)   # ready after 3 intervals


def test_scale_down_cancels_starting_replicas_first() -> None:
    env = AutoscaleEnv(_const(30.0), startup=3, initial=5)
    env.reset(seed=0)
    env.step(UP2)
    _, _, _, _, info = env.step(DOWN1)
    assert (info["replicas"], info["starting"]) == (5, 1)
    _, _, _, _, info = env.step(DOWN2)
    assert (info["replicas"], info["starting"]) == (4, 0)


def test_bounds_clip_and_are_reported() -> None:
    env = AutoscaleEnv(_const(5.0), min_replicas=2, max_replicas=4, initial=3, startup=0)
    env.reset(seed=0)
    _, _, _, _, info = env.step(DOWN2)
    assert info["total"] == 2 and info["out_of_bounds"] and info["delta"] == -1
    _, _, _, _, info = env.step(UP2)
    _, _, _, _, info = env.step(UP2)
    assert info["total"] == 4 and info["out_of_bounds"]


def test_overload_violates_the_slo_and_is_penalised() -> None:
    env = AutoscaleEnv(_const(100.0), initial=5, startup=0, slo_penalty=20.0,
                       reward_scale=1.0)
    _, info = env.reset(seed=0)                    # reset shows the interval before:
    assert info["queue"] == pytest.approx(1500.0)  # 100 req/s on 5 × 10 req/s, 30 s
    _, reward, _, _, info = env.step(HOLD)
    assert info["violation"] and info["queue"] == pytest.approx(3000.0)
    assert info["utilisation"] == pytest.approx(1.0) and reward == -(5 + 20)


def test_unsafe_means_scaling_below_what_the_load_needs() -> None:
    env = AutoscaleEnv(_const(80.0), initial=10, startup=0, safe_utilisation=0.9)
    env.reset(seed=0)
    _, _, _, _, info = env.step(HOLD)
    assert info["needed"] == 9                      # ceil(80 / (10 × 0.9))
    _, _, _, _, info = env.step(DOWN1)
    assert not info["unsafe"]                       # 9 replicas still carry it
    _, _, _, _, info = env.step(DOWN1)
    assert info["unsafe"]


def test_episode_ends_with_the_trace_and_is_deterministic_under_a_seed() -> None:
    def run(seed: int) -> list[float]:
        env = make_env("train-flash", seed=seed)
        rng = np.random.default_rng(1)
        out, done = [], False
        env.reset(seed=seed)
        while not done:
            _, r, term, trunc, _ = env.step(int(rng.integers(0, 5)))
            out.append(r)
            done = term or trunc
        return out

    a, b, c = run(3), run(3), run(4)
    assert a == b and a != c and len(a) == SCENARIOS["train-flash"].steps


def test_episodes_after_a_seeded_reset_play_the_hashed_seeds() -> None:
    from envs_autoscale.env import episode_seed

    env = make_env("train-steady")
    env.reset(seed=7)
    assert np.array_equal(env._rates, SCENARIOS["train-steady"].trace(7).rates)
    env.reset()
    assert np.array_equal(env._rates, SCENARIOS["train-steady"].trace(episode_seed(7, 1)).rates)
    env.reset()
    assert np.array_equal(env._rates, SCENARIOS["train-steady"].trace(episode_seed(7, 2)).rates)


def test_train_and_eval_scenarios_are_disjoint() -> None:
    assert set(TRAIN).isdisjoint(EVAL) and len(TRAIN) == len(EVAL) == 5
    for tr, ev in zip(TRAIN, EVAL, strict=True):
        assert SCENARIOS[tr].pattern == SCENARIOS[ev].pattern
        assert not np.array_equal(SCENARIOS[tr].trace(0).rates[:50],
                                  SCENARIOS[ev].trace(0).rates[:50])


def test_cli_names_resolve() -> None:
    env = knowfn.envs.make("autoscale", seed=0)
    assert isinstance(env, AutoscaleEnv)
    assert knowfn.envs.action_names(env) == ACTIONS
    flash = knowfn.envs.make("autoscale:eval-flash", seed=0)
    assert np.array_equal(flash._rates, SCENARIOS["eval-flash"].trace(0).rates)
    with pytest.raises(UnknownScenario, match="eval-flash"):
        knowfn.envs.make("autoscale:nope")


def test_bad_action_is_a_clear_error() -> None:
    env = make_env("train-steady", seed=0)
    for bad in (5, -1, "x"):
        with pytest.raises(ValueError, match="down2, down1, hold, up1, up2"):
            env.step(bad)  # type: ignore[arg-type]


def test_make_env_takes_a_trace_or_a_scaled_scenario() -> None:
    env = make_env(_const(20.0, 10), seed=0, scale=2.0)
    _, _, _, _, info = env.step(HOLD)
    assert info["request_rate"] == pytest.approx(40.0)
    scaled = make_env("train-steady", seed=0, scale=0.5)
    assert np.allclose(scaled._rates, SCENARIOS["train-steady"].trace(0).rates * 0.5)
    for _ in range(9):
        *_, trunc, _ = env.step(HOLD)
    assert trunc                                    # the trace's end truncates the episode


def test_trend_and_previous_rate_show_a_rising_load() -> None:
    env = AutoscaleEnv(Trace(np.array([20.0, 20.0, 30.0, 30.0])), initial=5)
    obs, info = env.reset(seed=0)
    assert info["previous_rate"] == 20.0 and obs[OBS_NAMES.index("trend")] == 0.0
    env.step(HOLD)                                  # (the first step serves rates[0] again)
    env.step(HOLD)
    obs, _, _, _, info = env.step(HOLD)             # the interval served at 30 req/s
    assert (info["previous_rate"], info["request_rate"]) == (20.0, 30.0)
    assert obs[OBS_NAMES.index("trend")] == pytest.approx(0.5)


def test_hour_rate_is_the_median_of_the_last_hour_and_ignores_a_short_burst() -> None:
    rates = np.full(300, 40.0)
    rates[130:140] = 100.0                          # a 10-interval burst (5 minutes)
    rates[140:] = 30.0
    env = AutoscaleEnv(Trace(rates), initial=10)
    _, info = env.reset(seed=0)
    assert info["hour_rate"] == 40.0
    for _ in range(139):                            # served rates[0..138]
        _, _, _, _, info = env.step(HOLD)
    assert info["request_rate"] == 100.0 and info["hour_rate"] == 40.0  # the burst: ignored
    for _ in range(80):         # 79 intervals at 30 req/s: more than half the hour's window
        _, _, _, _, info = env.step(HOLD)
    window = np.concatenate([[40.0], rates[:219]])[-120:]   # (reset served rates[0] once)
    assert info["hour_rate"] == np.median(window) == 30.0    # a held level moves the median


def test_reward_scale_scales_the_reward_not_the_raw_cost() -> None:
    raw, scaled = (AutoscaleEnv(_const(100.0), initial=5, startup=0, slo_penalty=20.0,
                                reward_scale=s) for s in (1.0, 0.01))
    for env in (raw, scaled):
        env.reset(seed=0)
    (_, r1, _, _, i1), (_, r2, _, _, i2) = raw.step(HOLD), scaled.step(HOLD)
    assert (i1["cost"], i1["penalty"]) == (i2["cost"], i2["penalty"]) == (5.0, 20.0)
    assert r2 == pytest.approx(0.01 * r1) and r1 == -25.0
    _, r3, _, _, i3 = make_env(_const(100.0), initial=5, startup=0, seed=0).step(HOLD)
    assert i3["penalty"] == 1000.0 and r3 == pytest.approx(-(5 + 1000) / 100)  # the defaults
    with pytest.raises(ValueError, match="reward_scale"):
        AutoscaleEnv(_const(1.0), reward_scale=0.0)


def test_train_mix_cycles_the_training_scenarios() -> None:
    assert "train-mix" in SCENARIOS and "train-mix" not in TRAIN
    env = make_env("train-mix")
    for seed in range(2 * len(TRAIN)):
        env.reset(seed=seed)
        part = SCENARIOS[TRAIN[seed % len(TRAIN)]]
        assert np.array_equal(env._rates, part.trace(seed).rates)


def test_train_mix_crowds_plays_bursts_and_crowds_twice_as_often() -> None:
    mix = SCENARIOS["train-mix-crowds"]
    assert isinstance(mix, MixScenario) and "train-mix-crowds" not in TRAIN
    parts = [SCENARIOS[p].pattern for p in mix.parts]
    assert {p: parts.count(p) for p in parts} == {
        "steady": 1, "diurnal": 1, "bursty": 2, "flash": 2, "ramp": 1}
    env = make_env("train-mix-crowds")
    env.reset(seed=3)  # the fourth part: the second bursty
    assert np.array_equal(env._rates, SCENARIOS["train-bursty"].trace(3).rates)


@pytest.mark.parametrize(("option", "value", "says"), [
    ("replica_cost", -1, "replica_cost .* must be a finite number >= 0, got -1"),
    ("replica_cost", math.nan, "replica_cost .*got nan"),
    ("slo_penalty", -1000, "slo_penalty .* must be a finite number >= 0, got -1000"),
    ("slo_penalty", math.inf, "slo_penalty .*got inf"),
    ("slo", math.nan, r"slo \(the p95 latency objective, seconds\) must be a finite number > 0"),
    ("mu", math.inf, "mu .* must be a finite number > 0, got inf"),
    ("mu", math.nan, "mu .*got nan"),
    ("mu", 0, "mu .*got 0"),
    ("dt", math.nan, "dt .* must be a finite number > 0, got nan"),
    ("max_replicas", 4.7, "max_replicas .* must be a whole number >= 1, got 4.7; it is not "
                          "truncated"),
    ("startup", 2.7, "startup .* must be a whole number >= 0, got 2.7"),
    ("startup", -1, "startup .*got -1"),
    ("max_replicas", True, "max_replicas .*got True"),
    ("min_replicas", 0, "min_replicas .*got 0"),
    ("initial", -5, r"initial .* must be a whole number in \[1, 40\], got -5"),
    ("initial", 41, r"initial .*in \[1, 40\], got 41"),
    ("initial", 2.5, "initial .*got 2.5"),
    ("mu", "10", r"mu .*got '10' \(str\)"),
])
def test_bad_options_name_the_option(option: str, value: object, says: str) -> None:
    # each was accepted silently (a negative price, a truncated count, a clipped start) or
    # failed deep inside (NaN latencies, round(nan))
    with pytest.raises((ValueError, TypeError), match=says):
        AutoscaleEnv(_const(10.0), **{option: value})  # type: ignore[arg-type]


def test_integral_floats_and_numpy_numbers_are_the_counts_they_are() -> None:
    env = AutoscaleEnv(_const(10.0), max_replicas=4.0, min_replicas=np.int64(2),  # type: ignore[arg-type]
                       startup=3.0, initial=np.float64(3.0), mu=np.float32(10.0))  # type: ignore[arg-type]
    assert (env.max_replicas, env.min_replicas, env.startup, env.initial) == (4, 2, 3, 3)
    assert all(type(v) is int for v in (env.max_replicas, env.min_replicas, env.startup,
                                         env.initial))
    env.reset(seed=0)
    assert env.step(HOLD)[4]["total"] == 3
    with pytest.raises(ValueError, match=r"initial .*in \[2, 4\], got 5"):
        AutoscaleEnv(_const(10.0), min_replicas=2, max_replicas=4, initial=5)
    clipped = AutoscaleEnv(_const(1000.0), max_replicas=4)   # the default start: clipped
    assert clipped.reset(seed=0)[1]["replicas"] == 4


@pytest.mark.parametrize("bad", [2.7, np.float32(1.9), 3.0, "3", "hold", True,
                                 np.array([2]), np.int64(-1), 5, -1])
def test_an_action_must_be_what_the_discrete_space_contains(bad: object) -> None:
    env = make_env("train-steady", seed=0)
    with pytest.raises(ValueError, match=r"actions are Discrete\(5\): an int or numpy integer "
                                         r"0..4 \(down2, down1, hold, up1, up2\), got "):
        env.step(bad)  # type: ignore[arg-type]
    assert env._t == 0                                # (nothing happened)
    for good in (HOLD, np.int64(UP1), np.int32(DOWN1), np.array(HOLD)):
        assert env.action_space.contains(good)
        env.step(good)  # type: ignore[arg-type]
    env.step(np.uint64(HOLD))  # (any numpy integer in range, as the agents' argmax gives)


def test_a_step_after_the_episode_ended_says_reset() -> None:
    env = AutoscaleEnv(_const(10.0, n=2), initial=2)
    env.reset(seed=0)
    assert not env.step(HOLD)[3] and env.step(HOLD)[3]
    with pytest.raises(gym.error.ResetNeeded, match=r"the episode is over: the trace's 2 "
                                                    r"intervals .*call reset\(\)"):
        env.step(HOLD)
    env.reset(seed=0)
    assert not env.step(HOLD)[3]                     # reset starts the next episode


def _first_rates(env: Any, n: int = 5) -> tuple[float, ...]:
    return tuple(float(env.step(2)[4]["request_rate"]) for _ in range(n))


def test_copies_seeded_s_and_s_plus_1_never_replay_each_others_traces() -> None:
    """A vector env seeds its copies s, s + 1, ...; with episode k playing seed s + k, copy 0's
    second episode was copy 1's first. Now the first episode is the seed's own trace and the
    unseeded ones after it a hash of (seed, k): reproducible, and distinct."""
    from envs_autoscale.env import episode_seed

    a, b = make_env("train-steady"), make_env("train-steady")
    a.reset(seed=5)
    b.reset(seed=6)
    b_first = _first_rates(b)
    a.reset()                                  # copy 0's second episode
    assert _first_rates(a) != b_first
    assert episode_seed(5, 0) == 5 and episode_seed(5, 1) not in (5, 6)
    c = make_env("train-steady")
    c.reset(seed=5)
    c.reset()                                  # the same two resets: the same trace
    a.reset(seed=5)
    a.reset()
    assert _first_rates(c) == _first_rates(a)
    seeds = {episode_seed(s, k) for s in range(20) for k in range(20)}
    assert len(seeds) == 400 and all(0 <= x < 2**31 for x in seeds)
