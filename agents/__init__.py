"""A pluggable PyTorch DQN that learns with a tutor (Tutor4RL).

``agents.DQN(env, config=None, tutor=None, q_network=None)`` takes the tutor's action with
probability tau (schedules in :mod:`agents.schedules`), else acts epsilon-greedily on its
Q-values; the tutor's constrain masks apply to every action it takes and to the max in its TD
target, and it tells the tutor what it learns through ``tutor.feedback``. The agent knows
knowfn only through :mod:`knowfn.protocol`.

Its parts, one concern each: :mod:`agents.dqn` (the loop, acting, evaluation),
:mod:`agents.learner` (networks, optimizer, loss), :mod:`agents.updaters` (where updates run:
in-process or in a forked process, :mod:`agents.overlap`), :mod:`agents.tutoring` (Tutor4RL's
advice/feedback timing), :mod:`agents.replay`, :mod:`agents.schedules` /
:mod:`agents.adaptive`, :mod:`agents.speed`, :mod:`agents.agent_state` (the checkpoint).
"""

from agents import adaptive as _adaptive  # noqa: F401 - registers the adaptive tau schedules
from agents.config import DQNConfig
from agents.dqn import DQN, LearnResult
from agents.errors import AgentError, CheckpointError, ConfigError, EnvError, NonFiniteError
from agents.learner import Learner
from agents.networks import MLP, NatureCNN, default_q_network
from agents.overrides import RunLengthWarning
from agents.replay import Batch, FrameReplay, ReplayBuffer, VectorReplay, make_replay
from agents.schedules import AgentState, Constant, Exponential, Linear, Schedule

__all__ = [
    "DQN", "MLP", "AgentError", "AgentState", "Batch", "CheckpointError", "ConfigError",
    "Constant", "DQNConfig", "EnvError", "Exponential", "FrameReplay", "LearnResult", "Learner",
    "Linear", "NatureCNN", "NonFiniteError", "ReplayBuffer", "RunLengthWarning", "Schedule",
    "VectorReplay",
    "default_q_network", "make_replay",
]
