"""The agent's checkpoint: what ``DQN.state_dict()`` holds, and loading it back.

One dict of tensors, numpy arrays and JSON values (``format`` :data:`STATE_FORMAT`): the
networks and the optimizer (from the updater, which brings the update process's optimizer
state home first), the acting copy while updates overlap, the counters, RNG states, history,
schedules and log window, the replay buffer (``DQNConfig.checkpoint_replay``) and the
tutor's own state. Everything a resumed run needs to equal the uninterrupted one; the file
around it is :mod:`agents.checkpoint`'s.

The functions read and write the agent through its public attributes only (:class:`Agent`).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import torch

from agents.config import DQNConfig
from agents.errors import CheckpointError, NonFiniteError
from agents.learner import Learner
from agents.metrics import LearnResult, Metrics
from agents.replay import ReplayBuffer
from agents.schedules import AgentState, Schedule
from agents.updaters import Updater
from knowfn.protocol import StatefulTutor, TutorProtocol

if TYPE_CHECKING:
    from agents.tutoring import Tutoring

STATE_FORMAT = 1


class Agent(Protocol):
    """What a checkpoint reads and writes (``agents.DQN`` has all of it)."""

    config: DQNConfig
    learner: Learner
    updater: Updater
    replay: ReplayBuffer
    rng: np.random.Generator
    replay_rng: np.random.Generator
    state: AgentState
    history: LearnResult
    metrics: Metrics
    tau_schedule: Schedule
    epsilon_schedule: Schedule
    step: int
    resets: int
    updates: int
    pretrained: int
    last_tau: float
    last_epsilon: float
    tutoring: Tutoring | None

    @property
    def tutor(self) -> TutorProtocol | None: ...

    @property
    def mid_episode(self) -> bool: ...

    def abandon_episode(self) -> None: ...


def state_dict(agent: Agent) -> dict[str, Any]:
    """The checkpoint of ``agent`` (the update in flight, if any, is finished first)."""
    agent.updater.finish()
    nets = agent.updater.state_dict()  # (with the update process's optimizer state)
    if not agent.learner.weights_finite():
        raise NonFiniteError(f"refusing to checkpoint non-finite weights at step "
                             f"{agent.step}", step=agent.step, cause="weights")
    tutor = agent.tutor
    st = agent.state
    return {
        "format": STATE_FORMAT,
        "config": agent.config.to_dict(),
        "q_net": nets["q_net"],
        "target_net": nets["target_net"],
        # the acting copy (one update behind q_net while updates overlap)
        "act_net": nets["act_net"],
        "optimizer": nets["optimizer"],
        "meta": {
            "step": agent.step, "resets": agent.resets, "updates": agent.updates,
            "pretrained": agent.pretrained, "episode": st.episode,
            "rng": agent.rng.bit_generator.state,
            "replay_rng": agent.replay_rng.bit_generator.state,
            "history": agent.history.state_dict(),
            "recent_returns": list(st.recent_returns),
            "recent_tutor_share": list(st.recent_tutor_share),
            "tau_schedule": agent.tau_schedule.state_dict(),
            "epsilon_schedule": agent.epsilon_schedule.state_dict(),
            "last_tau": agent.last_tau, "last_epsilon": agent.last_epsilon,
            "mid_episode": agent.mid_episode,
            # the running means of the current log window (pop_metrics), so that a
            # resumed run's first "train" record equals the uninterrupted run's
            "metrics": agent.metrics.state_dict(),
        },
        "torch_rng": torch.get_rng_state(),
        "replay": agent.replay.state_dict() if agent.config.checkpoint_replay else None,
        "tutor": tutor.state_dict() if isinstance(tutor, StatefulTutor) else None,
    }


def load_state_dict(agent: Agent, state: Mapping[str, Any], *, weights_only: bool = False
                    ) -> None:
    """Restore :func:`state_dict` into ``agent`` (``weights_only``: just the networks)."""
    if state.get("format") != STATE_FORMAT:
        raise CheckpointError(f"checkpoint format {state.get('format')!r}, this version "
                              f"reads {STATE_FORMAT}")
    if not weights_only:
        _check_config(agent, state.get("config"))
    if not weights_only and state.get("replay") is not None:
        check = getattr(agent.replay, "check_state", None)  # (a user's buffer may lack it)
        if check is not None:
            check(state["replay"])  # before anything of the agent is overwritten
    agent.updater.close()  # its optimizer state is about to be replaced
    try:
        agent.learner.load_weights(state)
        agent.updater.load_acting(None if weights_only else state.get("act_net"),
                                  state["q_net"])
    except (RuntimeError, KeyError) as exc:
        raise CheckpointError(f"the checkpoint's network does not fit this agent ({exc}); "
                              f"was it trained with another env or network?") from None
    if weights_only:
        return
    agent.learner.optimizer.load_state_dict(state["optimizer"])
    meta = state["meta"]
    agent.step, agent.resets, agent.updates = meta["step"], meta["resets"], meta["updates"]
    # (older checkpoints have none: it is read only at the pre-training step, which a
    # checkpoint of theirs is before, pre-training not begun, or after)
    agent.pretrained = int(meta.get("pretrained", 0))
    st = agent.state
    st.episode = meta["episode"]
    agent.rng.bit_generator.state = meta["rng"]
    agent.replay_rng.bit_generator.state = meta["replay_rng"]
    agent.history = LearnResult.from_state(meta["history"])
    _refill(st.recent_returns, meta["recent_returns"])
    _refill(st.recent_tutor_share, meta["recent_tutor_share"])
    agent.tau_schedule.load_state_dict(meta["tau_schedule"])
    agent.epsilon_schedule.load_state_dict(meta["epsilon_schedule"])
    agent.last_tau, agent.last_epsilon = meta["last_tau"], meta["last_epsilon"]
    agent.metrics.load_state_dict(meta.get("metrics"))  # (older checkpoints: a new window)
    torch.set_rng_state(state["torch_rng"])
    if state.get("replay") is not None:
        agent.replay.load_state_dict(state["replay"])
    tutor = agent.tutor
    if state.get("tutor") is not None and isinstance(tutor, StatefulTutor):
        tutor.load_state_dict(state["tutor"])
    if agent.tutoring is not None:  # (the tutor's state may predate the handover: mark anew)
        agent.tutoring.handed_over = False
    agent.abandon_episode()


def _check_config(agent: Agent, saved: Any) -> None:
    """A full restore continues the checkpoint's run, so the agent's config must be that
    run's (bar :data:`knowfn.runs.RESUMABLE_FIELDS`): else the optimizer would carry the
    checkpoint's learning rate under a config that says another, and so on, silently."""
    from knowfn.runs.resume import config_changes, differences

    if not isinstance(saved, Mapping):
        return  # (older checkpoints hold no config)
    mine = agent.config.to_dict()
    shared = saved.keys() & mine.keys()  # (a field one version lacks is not a difference)
    _, refused = config_changes({k: saved[k] for k in shared}, {k: mine[k] for k in shared})
    if refused:
        raise CheckpointError(f"the checkpoint continues a run of another config ("
                              f"{differences(refused, 'here')}); DQN.load(path) builds the "
                              f"agent from the checkpoint's own config, or restore(path, "
                              f"weights_only=True) takes only its networks")


def _refill(target: deque[float], values: Any) -> None:
    target.clear()
    target.extend(values)
