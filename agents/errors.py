"""Errors of the agent package. Each says what was expected, what came, and the likely fix.

They do not derive from knowfn's errors (``agents`` knows knowfn only through
``knowfn.protocol``); the CLI commands translate them into one-line messages.
"""

from __future__ import annotations


class AgentError(Exception):
    """Base class of every error the agent raises on purpose."""


class ConfigError(AgentError, ValueError):
    """A configuration value is out of range, unknown or of the wrong type."""


class EnvError(AgentError, TypeError):
    """The env does not fit the agent (action space, observation space)."""


class CheckpointError(AgentError):
    """A checkpoint or run folder cannot be read (corrupted, truncated, other version)."""


class NonFiniteError(AgentError, FloatingPointError):
    """A loss, target or Q-value became NaN or infinite; names the step and the cause.

    Raised before anything is written, so no checkpoint ever holds non-finite weights.
    """

    def __init__(self, message: str, *, step: int, cause: str) -> None:
        super().__init__(message)
        self.step = step
        self.cause = cause


class TransferWarning(UserWarning):
    """A tutored run's knowledge-transfer settings that have nothing to work on (e.g.
    imitation of a tutor that never advised an action): training goes on, said once."""
