"""Q-networks: an MLP for vector observations, the Nature CNN for image stacks.

The one injection point is a factory ``(obs_space, n_actions) -> nn.Module`` whose module maps
a batch of observations (as the env gives them, converted by ``torch.as_tensor``: float32 for
vectors, uint8 for images) to ``(batch, n_actions)`` Q-values. Pass it as
``agents.DQN(env, q_network=factory)``; the default, :func:`default_q_network`, picks by the
observation space.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable, Sequence
from typing import Any, cast

import gymnasium.spaces as gs
import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812
from torch import nn

from agents.errors import ConfigError, EnvError

QNetworkFactory = Callable[[Any, int], nn.Module]


class DuelingHead(nn.Module):
    """``Q = V + A − mean(A)`` (Wang et al. 2016) on top of a feature vector."""

    def __init__(self, in_features: int, n_actions: int, hidden: int) -> None:
        super().__init__()
        self.value = nn.Sequential(nn.Linear(in_features, hidden), nn.ReLU(),
                                   nn.Linear(hidden, 1))
        self.advantage = nn.Sequential(nn.Linear(in_features, hidden), nn.ReLU(),
                                       nn.Linear(hidden, n_actions))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        a = self.advantage(x)
        out: torch.Tensor = self.value(x) + a - a.mean(dim=1, keepdim=True)
        return out


_LINEAR, _RELU, _MODULE = 0, 1, 2  # MLP plan steps


def _replan_hook(module: nn.Module, _incompatible: Any) -> None:
    cast(MLP, module)._replan()


class MLP(nn.Module):
    """Flatten → ReLU hidden layers → Q-values (or a dueling head)."""

    def __init__(self, obs_dim: int, n_actions: int, hidden: Sequence[int] = (128, 128),
                 dueling: bool = False) -> None:
        super().__init__()
        layers: list[nn.Module] = [nn.Flatten()]
        width = obs_dim
        body_hidden = list(hidden[:-1]) if dueling and len(hidden) > 1 else list(hidden)
        for h in body_hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        self.body = nn.Sequential(*layers)
        self.head: nn.Module = (DuelingHead(width, n_actions, hidden[-1] if hidden else 64)
                                if dueling else nn.Linear(width, n_actions))
        self._plan = self._make_plan()
        # load_state_dict(assign=True) puts new Parameter objects in the layers: plan again
        self.register_load_state_dict_post_hook(_replan_hook)  # (module-level: picklable)

    def _replan(self) -> None:
        self._plan = self._make_plan()

    def _make_plan(self) -> tuple[tuple[Any, ...], ...]:
        """The forward as a tuple of steps holding the Parameter objects themselves."""
        plan: list[tuple[Any, ...]] = []
        for m in (*self.body, self.head):
            if type(m) is nn.Linear:
                plan.append((_LINEAR, m.weight, m.bias))
            elif type(m) is nn.ReLU:
                plan.append((_RELU,))
            elif type(m) is not nn.Flatten:
                plan.append((_MODULE, m))
        return tuple(plan)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # The layers' functions called directly, not through nn.Module.__call__, from a plan
        # made once (no per-layer attribute lookups): for a small MLP the per-module dispatch
        # (hooks, profiler, __getattr__) costs about as much as the matmuls (~20 us of ~60 per
        # forward at batch 64, 4 forwards a step: docs/speed.md). The same parameters,
        # operations and state_dict; module hooks on the layers are not run. The plan holds
        # the Parameter objects, which load_state_dict, .to(), share() and deepcopy keep (or
        # map; load_state_dict(assign=True) plans again); whoever assigns a new Parameter to
        # a layer by hand must call _replan().
        h = x if x.dtype == torch.float32 else x.float()  # (each no-op call is a dispatch)
        if h.dim() != 2:
            h = h.flatten(1)
        for step in self._plan:
            kind = step[0]
            if kind == _LINEAR:
                h = F.linear(h, step[1], step[2])
            elif kind == _RELU:
                h = torch.relu(h)
            else:
                h = step[1](h)
        return h


class OneHotMLP(nn.Module):
    """For ``Discrete(n)`` observations (FrozenLake, Taxi): one-hot encoding, then an MLP."""

    def __init__(self, n_states: int, n_actions: int, hidden: Sequence[int] = (128, 128),
                 dueling: bool = False) -> None:
        super().__init__()
        self.n_states = n_states
        self.mlp = MLP(n_states, n_actions, hidden, dueling)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        onehot = F.one_hot(x.long().reshape(-1), self.n_states).float()
        out: torch.Tensor = self.mlp(onehot)
        return out


class NatureCNN(nn.Module):
    """Mnih et al. (2015): 3 conv layers, 512 hidden units. Input (B, C, H, W) uint8 in
    0..255 (scaled to 0..1 inside); any H, W large enough for the convolutions."""

    def __init__(self, in_shape: Sequence[int], n_actions: int, dueling: bool = False) -> None:
        super().__init__()
        c, h, w = (int(s) for s in in_shape)
        self.features = nn.Sequential(
            nn.Conv2d(c, 32, 8, stride=4), nn.ReLU(),
            nn.Conv2d(32, 64, 4, stride=2), nn.ReLU(),
            nn.Conv2d(64, 64, 3, stride=1), nn.ReLU(),
            nn.Flatten(),
        )
        with torch.no_grad():
            n_flat = int(self.features(torch.zeros(1, c, h, w)).shape[1])
        self.head: nn.Module = (DuelingHead(n_flat, n_actions, 512) if dueling else
                                nn.Sequential(nn.Linear(n_flat, 512), nn.ReLU(),
                                              nn.Linear(512, n_actions)))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        # One pass over the input: uint8 -> the compute dtype (bf16 straight away under CPU
        # autocast; 0..255 are exact in bf16), with the 1/255 scale folded into the first
        # conv's weights (32·4·8·8 numbers) instead of a pass over the batch.
        conv = cast(nn.Conv2d, self.features[0])
        weight = conv.weight
        if not torch.is_autocast_enabled("cpu"):
            dtype = weight.dtype
            if weight.is_contiguous(memory_format=torch.channels_last):
                x = x.contiguous(memory_format=torch.channels_last)
        else:
            dtype = torch.get_autocast_dtype("cpu")
        h = F.conv2d(x.to(dtype), weight * (1.0 / 255.0), conv.bias, conv.stride)
        out: torch.Tensor = self.head(self._rest(h))
        return out

    def _rest(self, h: torch.Tensor) -> torch.Tensor:
        for layer in list(self.features)[1:]:
            h = layer(h)
        return h


def is_image_space(obs_space: Any) -> bool:
    """A uint8 Box of rank 3, channels first (C, H, W): a frame stack."""
    shape = getattr(obs_space, "shape", None)
    return (shape is not None and len(shape) == 3
            and np.dtype(getattr(obs_space, "dtype", np.float32)) == np.uint8)


def default_q_network(obs_space: Any, n_actions: int, *, dueling: bool = False,
                      mlp_hidden: Sequence[int] = (128, 128)) -> nn.Module:
    """The Nature CNN for (C, H, W) uint8 stacks, a one-hot MLP for ``Discrete`` observations,
    an MLP for everything else with a shape."""
    shape = getattr(obs_space, "shape", None)
    n_states = getattr(obs_space, "n", None)
    if not shape and isinstance(n_states, (int, np.integer)):
        return OneHotMLP(int(n_states), n_actions, hidden=tuple(mlp_hidden), dueling=dueling)
    if not shape:
        raise EnvError(f"the default networks need a Box observation space with a shape, got "
                       f"{obs_space!r}; pass q_network=(obs_space, n_actions) -> nn.Module")
    if is_image_space(obs_space):
        c, h, w = shape
        if c > 16 and w <= 4:
            raise EnvError(f"image observations must be channels-first (C, H, W), got shape "
                           f"{tuple(shape)}; stack frames with gymnasium's "
                           f"FrameStackObservation over a grayscale frame")
        if h < 36 or w < 36:
            raise EnvError(f"the Nature CNN needs frames of at least 36×36, got {tuple(shape)}")
        return NatureCNN(shape, n_actions, dueling=dueling)
    return MLP(int(np.prod(shape)), n_actions, hidden=tuple(mlp_hidden), dueling=dueling)


def from_factory(q_network: QNetworkFactory, space: Any, n_actions: int) -> nn.Module:
    """``q_network(space, n_actions)``. A network (or a network class that cannot be called
    with ``(obs_space, n_actions)``) passed instead of a factory fails deep in torch
    ("forward() takes 2 positional arguments but 3 were given"): refused here; the factory's
    own failure names it (the cause stays chained for the traceback); running out of memory
    is left to the caller's message."""
    if isinstance(q_network, nn.Module) or (isinstance(q_network, type) and issubclass(
            q_network, nn.Module) and not _takes_two(q_network)):
        kind = "class" if isinstance(q_network, type) else "network"
        name = q_network.__name__ if isinstance(q_network, type) else type(q_network).__name__
        raise ConfigError(f"q_network= takes a factory (obs_space, n_actions) -> nn.Module, "
                          f"got the {kind} {name}; wrap it: q_network=lambda space, n: "
                          f"{name}(...)")
    try:
        return q_network(space, n_actions)
    except (MemoryError, KeyboardInterrupt):
        raise
    except Exception as exc:
        if isinstance(exc, RuntimeError) and "allocate" in str(exc):
            raise
        name = getattr(q_network, "__qualname__", type(q_network).__name__)
        raise ConfigError(f"the q_network factory {name}(obs_space, n_actions) raised "
                          f"{type(exc).__name__}: {str(exc)[:200]} (obs_space={space!r:.60}, "
                          f"n_actions={n_actions})") from exc


def _takes_two(cls: type) -> bool:
    """Whether ``cls(obs_space, n_actions)`` binds: a network class built so is a factory."""
    import inspect

    try:
        inspect.signature(cls).bind(None, 0)
    except (TypeError, ValueError):
        return False
    return True


#: Modules whose forward does not read ``self.training``: a network made only of these acts
#: the same in train and eval mode, so :func:`infer` leaves its mode alone (no cost).
_MODE_FREE: tuple[type[nn.Module], ...] = (
    nn.Sequential, nn.ModuleList, nn.ModuleDict, nn.Linear, nn.Conv1d, nn.Conv2d, nn.Conv3d,
    nn.Flatten, nn.Unflatten, nn.Identity, nn.ReLU, nn.LeakyReLU, nn.ELU, nn.GELU, nn.SiLU,
    nn.Tanh, nn.Sigmoid, nn.Softplus, nn.Mish, nn.LayerNorm, nn.GroupNorm, nn.Embedding,
    nn.MaxPool2d, nn.AvgPool2d, nn.AdaptiveAvgPool2d, MLP, OneHotMLP, NatureCNN, DuelingHead)
_NORMS = (nn.modules.batchnorm._BatchNorm, nn.modules.instancenorm._InstanceNorm)
_Modes = tuple[list[nn.Module], list[nn.Module]]
_modal: weakref.WeakKeyDictionary[nn.Module, _Modes] = weakref.WeakKeyDictionary()


def _modes(net: nn.Module) -> _Modes:
    """(its normalisation layers with running statistics, every module that may read
    ``self.training``), found once per network object."""
    found = _modal.get(net)
    if found is None:
        norms: list[nn.Module] = [m for m in net.modules() if isinstance(m, _NORMS)
                                  and getattr(m, "track_running_stats", False)]
        found = (norms, [m for m in net.modules() if type(m) not in _MODE_FREE])
        _modal[net] = found
    return found


def is_modal(net: nn.Module) -> bool:
    """Whether ``net`` may compute differently in train and eval mode: it holds a module
    outside :data:`_MODE_FREE` (BatchNorm, Dropout, or any class of the user's own, which may
    read ``self.training``)."""
    return bool(_modes(net)[1])


def infer(net: nn.Module, x: torch.Tensor, *, policy: bool = False) -> torch.Tensor:
    """``net(x)`` for a forward without a gradient. In training's forwards (acting, the TD
    target's Q(s', ·)) the normalisation layers with running statistics (BatchNorm) run in
    eval mode: a single state is a batch of one, which training-mode BatchNorm refuses, and
    acting must not move the statistics the update trains; other layers keep the network's
    mode (a noisy layer's noise is the exploration of a NoisyNet). ``policy=True`` (the
    learned policy alone: evaluation, ``act``, ``q_values``) puts the whole network in eval
    mode: no Dropout, no noise. Networks made only of mode-free modules (every default one)
    are called as they are."""
    if not net.training:
        out: torch.Tensor = net(x)
        return out
    norms, modal = _modes(net)
    switch = [m for m in (modal if policy else norms) if m.training]
    if not switch:
        out = net(x)
        return out
    for m in switch:
        m.training = False
    try:
        out = net(x)
    finally:
        for m in switch:
            m.training = True
    return out


def zero_batch(n: int, obs_shape: tuple[int, ...], dtype: np.dtype[Any]) -> torch.Tensor:
    """``n`` all-zero observations of the agent's shape and dtype (for probing a network)."""
    return torch.zeros((n, *obs_shape), dtype=torch.from_numpy(np.zeros(0, dtype)).dtype)


def draws_random(net: nn.Module, obs_shape: tuple[int, ...], dtype: np.dtype[Any]) -> bool:
    """Whether a training forward of ``net`` draws from torch's global generator (Dropout,
    noisy layers): a forward on a batch of two zeros without a gradient (:func:`infer`, as
    acting runs) and one with (as the update runs; BatchNorm on its running statistics, so
    none move), the generator left as it was."""
    x = zero_batch(2, obs_shape, dtype)
    with torch.random.fork_rng(devices=[]):
        before = torch.random.get_rng_state()
        with torch.no_grad():
            infer(net, x)
        with torch.enable_grad():
            infer(net, x)
        return not torch.equal(before, torch.random.get_rng_state())


def check_network(net: nn.Module, obs_shape: tuple[int, ...], dtype: np.dtype[Any],
                  n_actions: int) -> None:
    """Raise :class:`agents.errors.EnvError` unless ``net`` is a module with trainable
    parameters that maps a batch of observations of ``obs_shape`` / ``dtype`` to a
    ``(batch, n_actions)`` tensor of Q-values."""
    if not isinstance(net, nn.Module):
        raise EnvError(f"the q_network factory must return a torch.nn.Module, it returned "
                       f"{type(net).__name__} {net!r:.60}")
    if not any(p.requires_grad for p in net.parameters()):
        raise EnvError(f"the Q-network ({type(net).__name__}) has no trainable parameters "
                       f"(none, or all frozen): DQN learns by training them")
    try:  # in eval mode (a check must not move BatchNorm's statistics), with a gradient:
        with torch.enable_grad():  # an update needs one, and a detached output has none
            out = infer(net, zero_batch(2, obs_shape, dtype), policy=True)
    except Exception as exc:
        raise EnvError(f"the Q-network cannot take a batch of observations of shape "
                       f"{obs_shape} ({type(exc).__name__}: {exc})") from exc
    if not isinstance(out, torch.Tensor):
        raise EnvError(f"the Q-network must return a tensor of (batch, {n_actions}) Q-values, "
                       f"it returned {type(out).__name__}")
    if tuple(out.shape) != (2, n_actions):
        raise EnvError(f"the Q-network must return (batch, {n_actions}) Q-values, it "
                       f"returned {tuple(out.shape)}")
    if not out.is_floating_point():
        raise EnvError(f"the Q-network must return floating-point Q-values, it returned "
                       f"{out.dtype}")
    if not out.requires_grad:
        raise EnvError("the Q-network's output carries no gradient (detached, or not computed "
                       "from its parameters), so no update could train it; return the "
                       "computation on the parameters (no .detach(), no torch.no_grad())")
    try:  # acting is a batch of one, in the loop's mode (infer)
        with torch.no_grad():
            infer(net, zero_batch(1, obs_shape, dtype))
    except Exception as exc:
        hint = (" (a BatchNorm layer without running statistics cannot normalise one state: "
                "give it track_running_stats=True)" if any(
                    isinstance(m, _NORMS) and not getattr(m, "track_running_stats", True)
                    for m in net.modules()) else "")
        raise EnvError(f"the Q-network cannot take a batch of one observation, as acting "
                       f"gives it ({type(exc).__name__}: {exc}){hint}") from exc


def env_spaces(env: Any) -> tuple[int, tuple[int, ...], np.dtype[Any]]:
    """``(n_actions, obs_shape, obs_dtype)`` of a gymnasium env, as the networks and the replay
    see them (float64 observations become float32). Needs a discrete action space."""
    if isinstance(env, str):
        raise EnvError(f"DQN takes an env object, got the string {env!r}: pass "
                       f"gymnasium.make({env!r})")
    space = getattr(env, "action_space", None)
    if hasattr(env, "num_envs") and hasattr(env, "single_action_space"):
        raise EnvError(f"DQN takes one env, not a vector of {env.num_envs} "
                       f"({type(env).__name__}, e.g. gym.make_vec): pass gym.make(...) instead; "
                       f"its action space {env.single_action_space!r} is the one DQN needs")
    if space is None or not hasattr(space, "n") or isinstance(space, gs.MultiBinary):
        raise EnvError(f"DQN needs a discrete action space (gymnasium.spaces.Discrete), got "
                       f"{space!r}; discretise the actions or use another algorithm")
    if int(getattr(space, "start", 0)) != 0:  # (actions are sent as 0..n-1)
        raise EnvError(f"DQN sends actions 0..{int(space.n) - 1}, and this env's action space "
                       f"{space!r} starts at {int(space.start)}: wrap the env so its actions "
                       f"are Discrete({int(space.n)}) (e.g. a gymnasium.ActionWrapper adding "
                       f"{int(space.start)})")
    obs_space = getattr(env, "observation_space", None)
    if obs_space is None:
        raise EnvError(f"{type(env).__name__} has no observation_space: a Gymnasium env "
                       f"declares one (self.observation_space = gymnasium.spaces.Box(...))")
    if isinstance(obs_space, (gs.Dict, gs.Tuple)):
        raise EnvError(f"DQN's replay stores one array per observation, and this env's "
                       f"observation space is a {type(obs_space).__name__}; flatten it "
                       f"(gymnasium.wrappers.FlattenObservation) or pick its array")
    if isinstance(obs_space, gs.Discrete) and int(obs_space.start) != 0:
        raise EnvError(f"the one-hot network reads Discrete observations 0..n-1, and this "
                       f"env's {obs_space!r} starts at {int(obs_space.start)}: wrap it so "
                       f"they start at 0 (a gymnasium.ObservationWrapper subtracting "
                       f"{int(obs_space.start)})")
    dtype = np.dtype(obs_space.dtype or np.float32)
    if dtype == np.float64:
        dtype = np.dtype(np.float32)
    return int(space.n), tuple(obs_space.shape or ()), dtype
