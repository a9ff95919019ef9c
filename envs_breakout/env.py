"""The paper's Breakout environment (and the standard 84×84 DQN preset), lean and seeded.

One small :class:`gymnasium.Env` drives ALE directly instead of stacking Gymnasium wrappers:
it needs the raw frame anyway (knowledge functions read it from ``info``), and one
``cvtColor`` + ``resize`` per step on top of the emulator is all the preprocessing costs.

Presets
  ``paper``    BreakoutDeterministic-v4 semantics: ALE frameskip 4 (the emulator repeats the
               action for 4 frames and shows the last), no sticky actions, no noop starts —
               the game is then fully deterministic. Greyscale 105×105, a stack of 4.
  ``standard`` the usual DQN preprocessing (Mnih et al. 2015; Machado et al. 2018): the action
               repeated for 4 single frames, max-pool of the last two (Atari sprites flicker),
               up to 30 noop frames after reset, greyscale 84×84 (INTER_AREA), a stack of 4.
               Sticky actions default to 0 here as well; pass ``sticky_actions=0.25`` for v5's.

Both: observations are uint8 ``(4, H, W)``, channel first, oldest frame first; an episode is
a whole game (no terminal on a lost life; ``info["lives"]`` lets an agent make one); rewards
are the game's points, unclipped; ``truncated`` after ``max_episode_steps`` agent steps
(27,000 = 108,000 frames, the ALE benchmark cap). ``info`` holds, on reset and on every step,
``rgb`` (the raw 210×160×3 frame the step ended on), ``prev_rgb`` (the previous step's, None
on reset), ``lives`` and ``episode_frame_number``. The frames are fresh arrays, never
overwritten later, so keeping them costs nothing.
"""

from __future__ import annotations

from typing import Any, Literal, cast

import cv2
import gymnasium as gym
import numpy as np
import numpy.typing as npt
from gymnasium import spaces

Preset = Literal["paper", "standard"]

PRESETS: dict[str, dict[str, Any]] = {
    "paper": dict(size=105, frameskip=4, pool=False, noop_max=0),
    "standard": dict(size=84, frameskip=4, pool=True, noop_max=30),
}
STACK = 4
MAX_EPISODE_STEPS = 27_000


def _whole(x: Any) -> bool:
    """An int (numpy's too), not a bool: 2.5 frames or True steps are refused, not rounded."""
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))


class BreakoutEnv(gym.Env[npt.NDArray[np.uint8], int]):
    """Breakout with the paper's or the standard preprocessing (see the module doc)."""

    metadata = {"render_modes": ["rgb_array"]}  # noqa: RUF012 - Gymnasium declares it so

    def __init__(self, preset: Preset = "paper", *, sticky_actions: float | None = None,
                 size: int | None = None, stack: int = STACK, noop_max: int | None = None,
                 max_episode_steps: int | None = MAX_EPISODE_STEPS,
                 render_mode: str | None = None) -> None:
        import ale_py

        if preset not in PRESETS:
            raise ValueError(f"unknown Breakout preset {preset!r}: expected one of "
                             f"{sorted(PRESETS)} ('paper' = the paper's 105×105 "
                             f"deterministic env, 'standard' = 84×84 DQN preprocessing)")
        p = PRESETS[preset]
        if sticky_actions is not None and (isinstance(sticky_actions, bool) or not isinstance(
                sticky_actions, int | float | np.integer | np.floating)):
            raise ValueError(f"sticky_actions is the probability of repeating the previous "
                             f"action, a number in [0, 1); got {type(sticky_actions).__name__} "
                             f"{sticky_actions!r} (v5 uses 0.25)")
        sticky = 0.0 if sticky_actions is None else float(sticky_actions)
        if not 0.0 <= sticky < 1.0:
            raise ValueError(f"sticky_actions is the probability of repeating the previous "
                             f"action, in [0, 1); got {sticky_actions!r} (v5 uses 0.25)")
        if not _whole(stack) or stack < 1:
            raise ValueError(f"stack is the number of frames stacked, a whole number >= 1 (4: "
                             f"DQN's and the paper's); got {stack!r}")
        if size is not None and (not _whole(size) or size < 1):
            raise ValueError(f"size is the side of the square frame in pixels, a whole number "
                             f">= 1 (84: DQN's, 105: the paper's); got {size!r}")
        if noop_max is not None and (not _whole(noop_max) or noop_max < 0):
            raise ValueError(f"noop_max is the most no-op steps at an episode's start, a whole "
                             f"number >= 0 (0: none, 30: DQN's); got {noop_max!r}")
        if max_episode_steps is not None and (not _whole(max_episode_steps)
                                              or max_episode_steps < 1):
            raise ValueError(f"max_episode_steps is the longest episode in agent steps, a whole "
                             f"number >= 1, or None for no limit; got {max_episode_steps!r}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or 'rgb_array' (frames for a video), "
                             f"got {render_mode!r}")
        self.preset = preset
        self.sticky_actions = sticky
        self.size = int(size if size is not None else p["size"])
        self.stack = stack
        self.noop_max = int(p["noop_max"] if noop_max is None else noop_max)
        self.max_episode_steps = max_episode_steps
        self.render_mode = render_mode
        self._repeat = int(p["frameskip"])
        self._pool = bool(p["pool"])
        # The emulator repeats the action itself in the paper preset (one ale.act call per
        # frame either way, so sticky actions apply per frame as in ALE v5).
        self._atari = ale_py.AtariEnv(game="breakout", obs_type="rgb", frameskip=1,
                                      repeat_action_probability=sticky,
                                      full_action_space=False)
        self.ale = self._atari.ale
        self._actions = self._atari._action_set
        self.action_space = spaces.Discrete(len(self._actions))  # type: ignore[assignment]
        self.observation_space = spaces.Box(0, 255, (stack, self.size, self.size), np.uint8)
        self._frames = np.zeros((stack, self.size, self.size), np.uint8)
        self._grey = np.zeros((2, 210, 160), np.uint8)
        self._rgb: npt.NDArray[np.uint8] | None = None
        self._rng = np.random.default_rng()
        self._steps = 0
        self._playing = False  # an episode is open: reset() opens it, its end closes it

    # -- Gymnasium API ------------------------------------------------------------------
    def get_action_meanings(self) -> list[str]:
        return list(self._atari.get_action_meanings())

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[npt.NDArray[np.uint8], dict[str, Any]]:
        if seed is not None and (not _whole(seed) or seed < 0):
            raise ValueError(f"reset(seed=...) takes a whole number >= 0 (or None), got "
                             f"{type(seed).__name__} {seed!r}")
        super().reset(seed=seed)
        if seed is not None:
            self._rng = np.random.default_rng(seed)
            self.action_space.seed(seed)
        if seed is not None and self.sticky_actions > 0.0:
            self._atari.reset(seed=int(seed))  # seeds the ALE's RNG: it reloads the ROM
        else:
            # Without sticky actions the ALE draws no random numbers: the game after
            # reset_game is the same whatever the seed and the history (RAM compared frame by
            # frame in tests/envs_breakout), so a seeded reset need not reload the ROM, which
            # takes ~0.1 s: the agent seeds every episode (exact resume), and the reloads were
            # 7% of a plain Breakout run's loop (docs/speed.md).
            self._atari.reset()
        noops = int(self._rng.integers(1, self.noop_max + 1)) if self.noop_max > 0 else 0
        for _ in range(noops):
            self.ale.act(self._actions[0])
            if self.ale.game_over():
                self._atari.reset()
        self._steps = 0
        self._playing = True
        self._rgb = None
        rgb = self.ale.getScreenRGB()
        self._frames[:] = self._downscale(rgb, None)
        return self._frames.copy(), self._info(rgb)

    def step(self, action: int) -> tuple[npt.NDArray[np.uint8], float, bool, bool, dict[str, Any]]:
        # an index: an int (numpy's too, or the 0-d array SB3's predict gives), 0..3 — not -1
        # (LEFT by list indexing; the SB3 route uses -1 for "no tutor action"), 2.7 or "2"
        if isinstance(action, np.ndarray) and action.ndim == 0 \
                and np.issubdtype(action.dtype, np.integer):
            action = action.item()
        if not _whole(action) or not 0 <= action < len(self._actions):
            raise ValueError(f"Breakout actions are 0..{len(self._actions) - 1} "
                             f"({', '.join(self.get_action_meanings())}), got "
                             f"{type(action).__name__} {action!r}")
        if not self._playing:
            raise gym.error.ResetNeeded(
                "call reset() before step(): the episode is over (the last step returned "
                "terminated or truncated), or none was started (make_env(..., seed=s) resets)"
                if self._steps else "call reset() before step(): no episode was started "
                "(make_env(..., seed=s) resets for you)")
        ale_action = self._actions[int(action)]
        reward = 0.0
        ale = self.ale
        for i in range(self._repeat):
            reward += ale.act(ale_action)
            if self._pool and i == self._repeat - 2:
                ale.getScreenGrayscale(self._grey[0])
            if ale.game_over():
                break
        rgb = ale.getScreenRGB()
        pooled = None
        if self._pool:
            ale.getScreenGrayscale(self._grey[1])
            pooled = np.maximum(self._grey[0], self._grey[1])
        self._frames[:-1] = self._frames[1:]
        self._frames[-1] = self._downscale(rgb, pooled)
        self._steps += 1
        terminated = bool(ale.game_over())
        truncated = (not terminated and self.max_episode_steps is not None
                     and self._steps >= self.max_episode_steps)
        self._playing = not (terminated or truncated)
        return self._frames.copy(), reward, terminated, truncated, self._info(rgb)

    def render(self) -> npt.NDArray[np.uint8] | None:
        return self.ale.getScreenRGB() if self.render_mode == "rgb_array" else None

    def close(self) -> None:
        self._atari.close()

    # -- helpers ------------------------------------------------------------------------
    def _downscale(self, rgb: npt.NDArray[np.uint8],
                   grey: npt.NDArray[np.uint8] | None) -> npt.NDArray[np.uint8]:
        src = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY) if grey is None else grey
        out = cv2.resize(src, (self.size, self.size), interpolation=cv2.INTER_AREA)
        return cast("npt.NDArray[np.uint8]", out)

    def _info(self, rgb: npt.NDArray[np.uint8]) -> dict[str, Any]:
        prev, self._rgb = self._rgb, rgb
        return {"rgb": rgb, "prev_rgb": prev, "lives": int(self.ale.lives()),
                "episode_frame_number": int(self.ale.getEpisodeFrameNumber())}


def make_env(preset: Preset = "paper", seed: int | None = None, *,
             sticky_actions: float | None = None, **options: Any) -> BreakoutEnv:
    """Build Breakout with the ``paper`` (default) or ``standard`` preset.

    ``seed`` seeds the emulator, the noop starts and the action space on the first
    ``reset()`` (call ``env.reset()`` without a seed afterwards to continue the sequence).
    ``sticky_actions`` is ALE's repeat-action probability (0 unless given). ``options`` go
    to :class:`BreakoutEnv` (``size``, ``stack``, ``noop_max``, ``max_episode_steps``).
    """
    if seed is not None and not (_whole(seed) and 0 <= seed < 2**32):
        raise ValueError(f"seed must be an integer from 0 to 2**32 - 1 (or None), got "
                         f"{seed!r} ({type(seed).__name__})")
    env = BreakoutEnv(preset, sticky_actions=sticky_actions, **options)
    if seed is not None:
        env.reset(seed=int(seed))
    return env
