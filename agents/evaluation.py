"""The learned policy alone: Q-values, actions and evaluation games of a :class:`~agents.DQN`.

Evaluation never changes the training run: it has its own RNG, sends the tutor no feedback
and asks it with ``record=False`` (its report keeps describing training states only), and
finishes any update in flight first so it plays the newest weights.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from agents.acting import QReader
from agents.config import DQNConfig
from agents.learner import Learner
from agents.metrics import play
from agents.tutoring import Tutoring, greedy, random_action
from agents.updaters import Updater


class Agent(Protocol):
    """What evaluation reads of the agent (``agents.DQN`` has all of it)."""

    config: DQNConfig
    learner: Learner
    updater: Updater
    tutoring: Tutoring | None
    read_q: QReader
    rng: np.random.Generator
    n_actions: int
    step: int
    env: Any

    def abandon_episode(self) -> None: ...


def q_values(agent: Agent, obs: Any) -> npt.NDArray[np.float32]:
    """Q(obs, ·) from the online network (after the update in flight)."""
    agent.updater.finish()
    return agent.read_q(obs, agent.learner.q_net, agent.step, policy=True)


def own_rng(agent: Any, attr: str, tag: int) -> np.random.Generator:
    """The agent's generator ``attr`` (made on first use from its seed and ``tag``): draws
    for acting or predicting outside ``learn()``, never from the training loop's stream."""
    rng: np.random.Generator | None = getattr(agent, attr, None)
    if rng is None:
        rng = np.random.default_rng([agent.config.seed, tag])
        setattr(agent, attr, rng)  # (not a field of the loop's, nor checkpointed)
    return rng


def act(agent: Agent, obs: Any, info: Mapping[str, Any] | None = None, *, epsilon: float = 0.0,
        use_masks: bool | None = None, rng: np.random.Generator | None = None) -> int:
    """The learned policy's action (tau = 0): epsilon-greedy on Q, within the tutor's mask
    when the agent has a tutor and ``use_masks`` (None: as it trained, ``config.use_masks``).
    Random draws come from ``rng``, else from the agent's own acting generator — never the
    training loop's, so acting between ``learn()`` calls does not change the run."""
    agent.updater.finish()
    mask = None
    masks = agent.config.use_masks if use_masks is None else use_masks
    if agent.tutoring is not None and masks:
        mask = agent.tutoring.advise(obs, info or {}, record=False).mask
    if rng is None:
        rng = own_rng(agent, "_act_rng", 0xAC7)
    if epsilon > 0 and rng.random() < epsilon:
        return random_action(rng, mask, agent.n_actions)
    return greedy(agent.read_q(obs, agent.learner.q_net, agent.step, policy=True), mask)


def evaluate(agent: Agent, episodes: int = 10, epsilon: float | None = None, *, env: Any = None,
             use_masks: bool | None = None, seed: int | None = None,
             max_episode_steps: int | None = None) -> list[float]:
    """Play the learned policy alone (tau = 0, no feedback to the tutor); returns each
    episode's raw return. Constrain masks still apply unless ``use_masks=False`` (None: as
    the agent trained, ``config.use_masks``).

    ``env`` defaults to the training env; then the training episode in progress is abandoned
    (the next ``learn()`` starts a new one). Uses its own RNG (``seed``, default
    ``config.seed + 1``), so evaluating never changes the training run.
    """
    eps = agent.config.eval_epsilon if epsilon is None else epsilon
    play_env = env if env is not None else agent.env
    if env is None:
        agent.abandon_episode()
    base = agent.config.seed + 1 if seed is None else seed
    rng = np.random.default_rng([base, 0xE7A1])
    return play(lambda obs, info: act(agent, obs, info, epsilon=eps, use_masks=use_masks,
                                      rng=rng),
                play_env, episodes, seed=base, max_episode_steps=max_episode_steps)
