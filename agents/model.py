"""Using a trained agent as SB3 users do: ``DQN.load(path)`` and ``agent.predict(obs)``.

``load`` takes a run folder (``knowfn train --out RUN_DIR``) or a checkpoint file, builds the
env from the run's ``run.json`` when none is given (a Gymnasium id, or a short name such as
``breakout`` through the same ``module:factory`` table ``knowfn eval`` uses), and loads the
weights. It never builds a tutor from the run folder: its rules may import Python modules the
folder names, which would run code on load (``knowfn eval --trust-run-rules`` is the explicit
way to allow that); pass ``tutor=`` to get its constrain masks. ``predict`` is the learned
policy alone (tau = 0), within the tutor's masks when there is one.

Kept out of :mod:`agents.dqn` (the loop); it reads the run folder through :mod:`knowfn.runs`
only, so ``agents.run`` (which imports the loop) is not needed here.
"""

from __future__ import annotations

import importlib
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Protocol, TypeVar

import numpy as np

from agents import checkpoint
from agents.config import DQNConfig
from agents.errors import CheckpointError, ConfigError, EnvError
from agents.networks import QNetworkFactory
from agents.overrides import RunLengthWarning
from knowfn.protocol import TutorProtocol
from knowfn.runs import CHECKPOINT_FILE, RUN_FILE, RunFolder


class Agent(Protocol):
    """What :class:`Model`'s methods use of the agent (``agents.DQN`` has all of it; this
    module does not import it: the loop imports this module)."""

    config: DQNConfig

    def __init__(self, env: Any, config: DQNConfig | None = None,
                 tutor: TutorProtocol | None = None) -> None: ...

    def load_state_dict(self, state: Mapping[str, Any], *, weights_only: bool = False
                        ) -> None: ...

    def act(self, obs: Any, info: Mapping[str, Any] | None = None, *, epsilon: float = 0.0,
            use_masks: bool | None = None, rng: np.random.Generator | None = None) -> int: ...


A = TypeVar("A", bound=Agent)


class Model:
    """``DQN.load`` and ``agent.predict``: a mixin of :class:`agents.DQN` (the loop's module
    stays about the loop)."""

    @classmethod
    def load(cls: type[A], path: str | Path, env: Any = None,
             tutor: TutorProtocol | None = None,
             q_network: QNetworkFactory | None = None) -> A:
        """The trained agent in ``path`` (a run folder or a checkpoint file), ready to
        :meth:`predict`. ``env``: the env to act in (default: built from the run's
        ``run.json``); ``tutor``: masks for ``predict`` (default none: a run folder's rules
        are never imported on load; ``knowfn eval --trust-run-rules`` is the explicit way);
        ``q_network``: the factory the agent was trained with, if not the default network."""
        return load(cls, path, env, tutor, q_network)

    def predict(self: Agent, obs: Any, info: Mapping[str, Any] | None = None,
                deterministic: bool = True) -> int:
        """The learned policy's action for ``obs`` (SB3's ``predict``, one observation, the
        action alone): greedy on Q (``deterministic``), else epsilon-greedy with the config's
        ``epsilon_end``; within the tutor's constrain mask when the agent has a tutor and
        trained with the masks (``config.use_masks``; ``info`` is what the tutor's rules
        may read)."""
        return predict(self, obs, info, deterministic)


#: Env names that are not Gymnasium ids → ``module:factory`` (``seed=`` and keywords), as
#: in :data:`knowfn.envs.FACTORIES` (the CLI's table; agents may not import the CLI's floor).
ENV_FACTORIES: dict[str, str] = {"breakout": "envs_breakout:make_env",
                                 "autoscale": "envs_autoscale:make_env"}
#: Short names that take an argument after a colon (``autoscale:eval-flash``): its keyword.
ENV_ARGUMENTS: dict[str, str] = {"autoscale": "scenario"}


def load(cls: type[A], path: str | Path, env: Any = None,
         tutor: TutorProtocol | None = None, q_network: QNetworkFactory | None = None) -> A:
    """The trained agent in ``path`` (a run folder or a checkpoint file), ready to
    :func:`predict`. ``env``: the env to act in (default: built from the run's ``run.json``);
    ``tutor``: masks for ``predict`` (default none: a run folder's rules are not imported)."""
    p = Path(path)
    folder = RunFolder(p if p.is_dir() else p.parent)
    file = p / CHECKPOINT_FILE if p.is_dir() else p
    if not file.is_file():
        raise CheckpointError(f"{file}: no checkpoint there; give a run folder (knowfn train "
                              f"--out RUN_DIR) or a checkpoint file written by agent.save()")
    state = checkpoint.load(file)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RunLengthWarning)  # (the run is over)
        try:
            config = DQNConfig.from_dict(state.get("config") or folder.config_data())
        except (ConfigError, OSError, ValueError) as exc:
            raise CheckpointError(f"{file}: its config cannot be read ({exc})") from None
    if env is None:
        env = _env_of(folder, config.seed, file)
    agent = cls(env, config, tutor=tutor, q_network=q_network)  # type: ignore[call-arg]
    try:
        agent.load_state_dict(state, weights_only=True)
    except CheckpointError as exc:
        if q_network is not None or "network does not fit" not in str(exc):
            raise
        raise CheckpointError(f"{exc} (an agent trained with its own q_network loads with "
                              f"DQN.load(path, q_network=the same factory))") from None
    except (ValueError, KeyError, TypeError, IndexError) as exc:
        raise CheckpointError(f"{file}: its weights do not fit this env's spaces ({exc}); "
                              f"pass the env the run was trained on") from None
    return agent


def _env_of(folder: RunFolder, seed: int, file: Path) -> Any:
    """The env a run was trained on, from its run.json (name and keywords)."""
    if not folder.file(RUN_FILE).is_file():
        raise EnvError(f"{file}: no {RUN_FILE} beside it names the env; pass env= "
                       f"(e.g. DQN.load(path, env=gym.make('CartPole-v1')))")
    info = folder.info()
    name, kwargs = str(info.get("env") or ""), dict(info.get("env_kwargs") or {})
    base, sep, arg = name.partition(":")
    if sep and arg and base.lower() in ENV_ARGUMENTS:
        name, kwargs = base, {ENV_ARGUMENTS[base.lower()]: arg, **kwargs}
    target = ENV_FACTORIES.get(name.lower())
    import gymnasium as gym

    try:
        if target is not None:
            module, attr = target.split(":")
            return getattr(importlib.import_module(module), attr)(seed=seed, **kwargs)
        if name.startswith("ALE/"):
            gym.register_envs(importlib.import_module("ale_py"))
        made = gym.make(name, **kwargs)
    except (ImportError, TypeError, ValueError, gym.error.Error) as exc:
        raise EnvError(f"{folder.file(RUN_FILE)}: cannot build its env {name!r} with "
                       f"{kwargs} ({type(exc).__name__}: {exc}); pass env=") from None
    made.reset(seed=seed)
    return made


def predict(agent: Agent, obs: Any, info: Mapping[str, Any] | None = None,
            deterministic: bool = True) -> int:
    """The learned policy's action for ``obs`` (SB3's ``predict``, one observation, the
    action alone): greedy on Q (``deterministic``), else epsilon-greedy with the config's
    ``epsilon_end``; within the tutor's constrain mask when the agent has a tutor and trained
    with the masks (``config.use_masks``; ``info`` is what the tutor's rules may read). Draws
    come from an RNG of their own, so predicting between ``learn()`` calls does not change
    the training run."""
    from agents.evaluation import own_rng

    rng = own_rng(agent, "_predict_rng", 0x9E3D)
    epsilon = 0.0 if deterministic else agent.config.epsilon_end
    return agent.act(obs, info, epsilon=epsilon, rng=rng)
