"""The paper's Breakout: env factory, frame parsing, features, knowledge.

``make_env`` builds the environment (its ``info`` carries the raw frame for knowledge
functions), ``parse_frame`` finds the ball and the paddle in a raw frame,
:mod:`envs_breakout.features` turns that into named features and
:mod:`envs_breakout.knowledge` holds the paper's guide and constrain functions. The env
imports gymnasium and ale-py only when it is built, so importing the features stays cheap.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from envs_breakout.frame import Frame, parse_frame

if TYPE_CHECKING:
    from envs_breakout.env import BreakoutEnv


def make_env(preset: str = "paper", seed: int | None = None, **options: Any) -> BreakoutEnv:
    """Build Breakout (``paper`` or ``standard`` preset); see :func:`envs_breakout.env.make_env`."""
    from envs_breakout.env import make_env as _make

    return _make(preset, seed, **options)  # type: ignore[arg-type]


__all__ = ["Frame", "make_env", "parse_frame"]
