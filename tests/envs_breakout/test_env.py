"""make_env: the paper's and the standard preset, info for knowledge functions, seeding."""

from __future__ import annotations

import numpy as np
import pytest

from envs_breakout import make_env
from envs_breakout.env import BreakoutEnv
from tests.envs_breakout.recording import FIRE, Record


def _actions(n: int, seed: int = 1) -> list[int]:
    rng = np.random.default_rng(seed)
    return [FIRE, *rng.integers(0, 4, n - 1).tolist()]


def test_paper_preset_shapes_and_info_on_reset_and_step() -> None:
    env = make_env("paper", seed=0)
    obs, info = env.reset(seed=0)
    assert obs.shape == (4, 105, 105) and obs.dtype == np.uint8
    assert env.observation_space.contains(obs)
    assert info["rgb"].shape == (210, 160, 3) and info["prev_rgb"] is None
    assert info["lives"] == 5
    first = info["rgb"]
    obs, reward, _, _, info = env.step(FIRE)
    assert obs.shape == (4, 105, 105) and isinstance(reward, float)
    assert info["prev_rgb"] is first and info["rgb"] is not first
    assert env.get_action_meanings() == ["NOOP", "FIRE", "RIGHT", "LEFT"]
    # The stack is oldest-first: the newest frame is the downscaled raw frame.
    grey = info["rgb"] @ np.array([0.299, 0.587, 0.114])
    assert np.abs(obs[-1].astype(float).mean() - grey.mean()) < 2.0
    env.close()


def test_paper_preset_is_ale_v5_with_frameskip_4_and_no_sticky_actions() -> None:
    """Same frames and rewards as ALE/Breakout-v5(frameskip=4, p=0): BreakoutDeterministic."""
    import ale_py
    import gymnasium as gym

    gym.register_envs(ale_py)
    ref = gym.make("ALE/Breakout-v5", frameskip=4, repeat_action_probability=0.0)
    ours = make_env("paper")
    rgb, _ = ref.reset(seed=3)
    _, info = ours.reset(seed=3)
    assert np.array_equal(rgb, info["rgb"])
    for a in _actions(300):
        rgb, r1, t1, _, i1 = ref.step(a)
        _, r2, t2, _, i2 = ours.step(a)
        assert np.array_equal(rgb, i2["rgb"]) and r1 == r2 and t1 == t2
        assert i1["lives"] == i2["lives"]
        if t2:  # (ours refuses a step after the game ended: ResetNeeded)
            break
    ref.close()
    ours.close()


def test_standard_preset() -> None:
    env = make_env("standard", seed=0)
    obs, info = env.reset(seed=0)
    assert obs.shape == (4, 84, 84) and info["rgb"].shape == (210, 160, 3)
    obs, *_ = env.step(FIRE)
    assert obs.shape == (4, 84, 84)
    # Noop starts: different seeds start from different frames.
    starts = {make_env("standard").reset(seed=s)[1]["episode_frame_number"] for s in range(6)}
    assert len(starts) > 1 and all(1 <= n <= 30 for n in starts)
    env.close()


def test_seeded_runs_repeat_exactly() -> None:
    def run(seed: int) -> list[float]:
        env = make_env("standard", seed=seed, sticky_actions=0.25)
        obs, _ = env.reset(seed=seed)
        out = [float(obs.sum())]
        for a in _actions(150):
            obs, r, term, *_ = env.step(a)
            out += [float(obs.sum()), r]
            if term:
                obs, _ = env.reset()
        return out

    assert run(5) == run(5)


def test_a_seeded_reset_is_the_same_game_whatever_came_before() -> None:
    """Without sticky actions a seeded reset skips the ROM reload (0.1 s an episode): the
    game it starts must be the one a fresh env starts, RAM for RAM, after any history and
    whatever seed the ALE got when the env loaded its ROM."""
    def ram_trace(env: BreakoutEnv, seed: int) -> list[bytes]:
        env.reset(seed=seed)
        out = [env.ale.getRAM().tobytes()]
        for a in _actions(200):
            if env.step(a)[2]:  # (the game ended: the same step in both envs)
                break
            out.append(env.ale.getRAM().tobytes())
        return out

    used = make_env("standard", seed=3)
    for a in _actions(700, seed=2):  # a history: part of a game, lives lost
        if used.step(a)[2]:
            used.reset()
    reloads = []
    used._atari.load_game = lambda: reloads.append(1)  # type: ignore[method-assign]
    for seed in (11, 12, 11):
        assert ram_trace(used, seed) == ram_trace(make_env("standard"), seed), seed
    assert reloads == []  # the used env never reloaded its ROM
    sticky = make_env("standard", seed=3, sticky_actions=0.25)  # its ALE RNG is seeded
    sticky._atari.load_game = lambda: reloads.append(1)  # type: ignore[method-assign]
    sticky.reset(seed=4)
    assert reloads == [1]


def test_whole_games_unclipped_points(game: list[Record]) -> None:
    """A lost life does not end the episode; bricks higher up are worth more than 1."""
    lives = [r.lives for r in game]
    assert lives[0] == 5 and lives[-1] == 0 and len(set(lives)) == 6
    assert {r.reward for r in game} >= {0.0, 1.0, 4.0, 7.0}


def test_max_episode_steps_truncates() -> None:
    env = make_env("paper", seed=0, max_episode_steps=5)
    env.reset(seed=0)
    flags = [env.step(0)[3] for _ in range(5)]
    assert flags == [False] * 4 + [True]


def test_errors_say_what_was_expected() -> None:
    with pytest.raises(ValueError, match="preset"):
        BreakoutEnv("deterministic")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"sticky_actions.*\[0, 1\)"):
        make_env("paper", sticky_actions=1.5)
    env = make_env("paper", seed=0)
    with pytest.raises(ValueError, match=r"0\.\.3 \(NOOP, FIRE, RIGHT, LEFT\)"):
        env.step(7)


def test_the_cli_name_breakout_builds_it() -> None:
    from knowfn import envs

    env = envs.make("breakout", seed=0, sticky_actions=0.25)
    assert isinstance(env, BreakoutEnv) and env.sticky_actions == 0.25
    assert envs.action_names(env) == ("NOOP", "FIRE", "RIGHT", "LEFT")


def test_steps_outside_an_episode_and_odd_seeds_or_sticky_values_are_refused() -> None:
    import gymnasium as gym

    env = make_env("paper")
    with pytest.raises(gym.error.ResetNeeded, match="no episode was started"):
        env.step(FIRE)
    env.reset(seed=1)
    for bad in (-1, True, 1.5):
        with pytest.raises(ValueError, match=r"reset\(seed=...\) takes a whole number"):
            env.reset(seed=bad)  # type: ignore[arg-type]
    env.reset(seed=5_000 * 100_003)  # (evaluation's derived seeds pass 32 bits)
    sticky = make_env("paper", sticky_actions=0.25)
    sticky.reset(seed=2**40)  # (the emulator's seed is derived from it)
    short = make_env("paper", seed=0, max_episode_steps=3)
    for _ in range(3):
        *_, truncated, _ = short.step(FIRE)
    assert truncated
    with pytest.raises(gym.error.ResetNeeded, match="the episode is over"):
        short.step(FIRE)
    short.reset()
    short.step(FIRE)
    for bad_sticky in ("0.25", False):
        with pytest.raises(ValueError, match="sticky_actions is the probability"):
            make_env("paper", sticky_actions=bad_sticky)  # type: ignore[arg-type]
