"""Replay buffers: frame-once storage for frame stacks, plain arrays for everything else.

Both store, per transition: action, reward (as used for learning, i.e. clipped if the config
says so), ``done`` (terminal for the TD target: a real termination or a lost life, never a
time-limit truncation), the NEXT state's constrain mask, which the TD target's max needs, and
the tutor's label for the state: the action it advised there and the weight of the rules behind
it (every visited state, whether or not its advice was followed: :mod:`agents.imitation`).
A sampled state's own mask is its predecessor's ``next_mask`` (all allowed in an episode's
first state).
With ``n_step > 1`` a sample carries n-step returns (:mod:`agents.nstep`).

:class:`FrameReplay` keeps each 2-D frame of a ``(k, H, W)`` uint8 stack once: an episode's
first stack writes its k frames, every later step one new frame, and a transition is the index
of its state's newest frame. 1M Atari transitions at 84×84 take about 6.6 GiB instead of 53.
It checks during its first transitions that the env really shifts its stacks (else it says to
use :class:`VectorReplay`).

``sample`` returns a :class:`Batch` of torch tensors that are views of buffers reused by the
next-but-one ``sample`` call (two sets alternate; no per-update allocation): an updater may
hold one batch while the next is sampled (:class:`agents.updaters.InProcess`, deferred).
"""

from __future__ import annotations

import mmap
from collections.abc import Mapping
from typing import Any

import numpy as np
import numpy.typing as npt
import torch

from agents.batch import Batch
from agents.errors import CheckpointError, ConfigError
from agents.nstep import nstep

_VERIFY_FIRST = 1_000  # transitions whose stacks FrameReplay verifies in full


def stored_array(shape: tuple[int, ...] | int, dtype: Any, fill: int = 0) -> np.ndarray:
    """A ``fill``-ed array for stored transitions, in its own anonymous mapping that forked
    children do not inherit (``MADV_DONTFORK``; plain ``np.full`` where that is missing or
    the array is small). The overlapped update (:mod:`agents.overlap`) forks a child that
    never reads the replay; were it to inherit these pages, every page the loop rewrites
    while the child lives would be copied: up to a second 6.8 GiB for 1M Atari transitions.
    Pages are still allocated lazily, as they fill."""
    dims = (shape,) if isinstance(shape, int) else tuple(shape)
    dt = np.dtype(dtype)
    nbytes = int(np.prod(dims, dtype=np.int64)) * dt.itemsize
    if nbytes < 1 << 20 or not hasattr(mmap, "MADV_DONTFORK"):
        return np.full(dims, fill, dt)
    region = mmap.mmap(-1, nbytes)
    region.madvise(mmap.MADV_DONTFORK)
    out = np.frombuffer(region, dtype=dt).reshape(dims)
    if fill:
        out.fill(fill)
    return out


class ReplayBuffer:
    """Common interface; see :class:`VectorReplay` and :class:`FrameReplay`."""

    capacity: int
    n_actions: int
    store_masks: bool
    n_step: int = 1
    gamma: float = 0.99

    def add(self, obs: Any, action: int, reward: float, next_obs: Any, done: bool,
            next_mask: npt.NDArray[np.bool_] | None, new_episode: bool,
            from_tutor: bool = False, tutor_weight: float = 0.0, label: int = -1,
            label_weight: float = 0.0) -> None:
        """Store one transition; ``new_episode``: ``obs`` is the first state of an episode;
        ``tutor_weight``: a weight for demonstration losses (``agents.margin``); ``label``,
        ``label_weight``: the tutor's advice for ``obs`` (:mod:`agents.imitation`)."""
        raise NotImplementedError

    def set_n_step(self, n: int, gamma: float) -> None:
        """Sample n-step returns from now on (:mod:`agents.nstep`; 1: one-step)."""
        if n < 1:
            raise ConfigError(f"n_step must be >= 1, got {n}")
        self.n_step, self.gamma = int(n), float(gamma)

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        raise NotImplementedError

    def __len__(self) -> int:
        raise NotImplementedError

    def state_dict(self) -> dict[str, Any]:
        raise NotImplementedError

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        raise NotImplementedError

    def check_state(self, state: Mapping[str, Any]) -> None:
        """Raise :class:`CheckpointError` if ``state`` cannot be loaded into this buffer,
        changing nothing (a restore checks before it overwrites any of the agent)."""

    def nbytes(self) -> int:
        """Memory held by the stored arrays (allocated lazily by the OS as they fill)."""
        return sum(int(a.nbytes) for a in vars(self).values() if isinstance(a, np.ndarray))


class _Common(ReplayBuffer):
    def __init__(self, capacity: int, n_actions: int, store_masks: bool) -> None:
        if capacity <= 0:
            raise ConfigError(f"replay capacity must be > 0, got {capacity}")
        self.capacity, self.n_actions, self.store_masks = capacity, n_actions, store_masks
        self.actions = stored_array(capacity, np.int64)
        self.rewards = stored_array(capacity, np.float32)
        self.dones = stored_array(capacity, np.bool_)
        self.from_tutor = stored_array(capacity, np.bool_)
        self.tutor_weight = stored_array(capacity, np.float32)
        self.labels = stored_array(capacity, np.int64, -1)
        self.label_weight = stored_array(capacity, np.float32)
        self.first = stored_array(capacity, np.bool_)
        self.next_mask = stored_array((capacity if store_masks else 1, n_actions), np.bool_, 1)
        self.count = 0  # transitions ever added (monotonic)
        self.oldest = 0  # oldest transition still valid (monotonic id)
        self._out: dict[str, np.ndarray] = {}
        self._tensors: dict[str, torch.Tensor] = {}
        self._sets: list[tuple[dict[str, np.ndarray], dict[str, torch.Tensor]]] = []
        self._flip = 0

    def __len__(self) -> int:
        return self.count - self.oldest

    def _put_common(self, slot: int, action: int, reward: float, done: bool,
                    next_mask: npt.NDArray[np.bool_] | None, from_tutor: bool,
                    tutor_weight: float, label: int, label_weight: float,
                    first: bool) -> None:
        self.actions[slot] = action
        self.from_tutor[slot] = from_tutor
        self.tutor_weight[slot] = tutor_weight
        self.labels[slot] = label
        self.label_weight[slot] = label_weight
        self.first[slot] = first
        self.rewards[slot] = reward
        self.dones[slot] = done
        if self.store_masks:  # (never all-False: the agent reads an empty mask as all-allowed)
            self.next_mask[slot] = True if next_mask is None else next_mask

    def _buffers(self, batch_size: int, obs_shape: tuple[int, ...], dtype: Any) -> None:
        """Switch to the other set of sample buffers (made on first use, or when the batch
        size changes)."""
        if not self._sets or len(self._sets[0][0]["actions"]) != batch_size:
            self._sets = [self._new_buffers(batch_size, obs_shape, dtype) for _ in range(2)]
        self._flip ^= 1
        self._out, self._tensors = self._sets[self._flip]

    def _new_buffers(self, batch_size: int, obs_shape: tuple[int, ...], dtype: Any
                     ) -> tuple[dict[str, np.ndarray], dict[str, torch.Tensor]]:
        out = {
            "obs": np.empty((batch_size, *obs_shape), dtype),
            "next_obs": np.empty((batch_size, *obs_shape), dtype),
            "actions": np.empty(batch_size, np.int64),
            "rewards": np.empty(batch_size, np.float32),
            "dones": np.empty(batch_size, np.bool_),
            "from_tutor": np.empty(batch_size, np.bool_),
            "tutor_weight": np.empty(batch_size, np.float32),
            "next_mask": np.empty((batch_size, self.n_actions), np.bool_),
            "labels": np.empty(batch_size, np.int64),
            "label_weight": np.empty(batch_size, np.float32),
            "discounts": np.empty(batch_size, np.float32),
            "mask": np.empty((batch_size, self.n_actions), np.bool_),
        }
        return out, {k: torch.from_numpy(v) for k, v in out.items()}

    def _sample_common(self, batch_size: int, rng: np.random.Generator
                       ) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
        """Draws the minibatch and fills all but the observations; returns the slots of the
        states and of the transitions whose next state is used (the same for one-step
        returns)."""
        n = len(self)
        if n < 1:
            raise ConfigError("cannot sample from an empty replay buffer")
        ids = rng.integers(self.oldest, self.count, size=batch_size, dtype=np.int64)
        slots = ids % self.capacity
        o = self._out
        self.actions.take(slots, out=o["actions"])
        self.from_tutor.take(slots, out=o["from_tutor"])
        self.tutor_weight.take(slots, out=o["tutor_weight"])
        self.labels.take(slots, out=o["labels"])
        self.label_weight.take(slots, out=o["label_weight"])
        next_slots = slots
        if self.n_step > 1:
            ns = nstep(ids, self.count, self.capacity, rewards=self.rewards, dones=self.dones,
                       first=self.first, n=self.n_step, gamma=self.gamma)
            next_slots = ns.last
            o["rewards"][:] = ns.returns
            o["dones"][:] = ns.dones
            o["discounts"][:] = ns.discounts
        else:
            self.rewards.take(slots, out=o["rewards"])
            self.dones.take(slots, out=o["dones"])
        if self.store_masks:
            self.next_mask.take(next_slots, axis=0, out=o["next_mask"])
            self._state_masks(ids, slots)
        return slots, next_slots

    def _state_masks(self, ids: npt.NDArray[np.int64], slots: npt.NDArray[np.int64]) -> None:
        """The masks of the sampled states: the previous transition's ``next_mask`` (its next
        state is this one), all allowed where there is none — an episode's first state, or
        the oldest one kept."""
        out = self._out["mask"]
        self.next_mask.take((ids - 1) % self.capacity, axis=0, out=out)
        own = ~self.first[slots] & (ids > self.oldest)
        out[~own] = True

    def _batch(self) -> Batch:
        t = self._tensors
        return Batch(t["obs"], t["actions"], t["rewards"], t["next_obs"], t["dones"],
                     t["next_mask"] if self.store_masks else None, t["from_tutor"],
                     t["tutor_weight"], t["labels"], t["label_weight"],
                     t["discounts"] if self.n_step > 1 else None,
                     t["mask"] if self.store_masks else None)

    def _common_state(self, n_filled: int) -> dict[str, Any]:
        state: dict[str, Any] = {
            "kind": type(self).__name__, "capacity": self.capacity, "count": self.count,
            "oldest": self.oldest, "n_actions": self.n_actions, "store_masks": self.store_masks,
            "actions": self.actions[:n_filled], "rewards": self.rewards[:n_filled],
            "dones": self.dones[:n_filled], "from_tutor": self.from_tutor[:n_filled],
            "tutor_weight": self.tutor_weight[:n_filled], "labels": self.labels[:n_filled],
            "label_weight": self.label_weight[:n_filled], "first": self.first[:n_filled],
        }
        if self.store_masks:
            state["next_mask"] = self.next_mask[:n_filled]
        return state

    def check_state(self, state: Mapping[str, Any]) -> None:
        if state.get("kind") != type(self).__name__ or int(state["capacity"]) != self.capacity:
            raise CheckpointError(
                f"the checkpoint's replay buffer is a {state.get('kind')} of capacity "
                f"{state.get('capacity')}, this agent has a {type(self).__name__} of capacity "
                f"{self.capacity}; resume with the run's own config")

    def _load_common(self, state: Mapping[str, Any]) -> int:
        self.check_state(state)
        n = len(state["actions"])
        self.count, self.oldest = int(state["count"]), int(state["oldest"])
        self.actions[:n] = state["actions"]
        self.rewards[:n] = state["rewards"]
        self.dones[:n] = state["dones"]
        self.from_tutor[:n] = state["from_tutor"]
        # (checkpoints from before agents.margin / agents.imitation lack these)
        for name in ("tutor_weight", "labels", "label_weight", "first"):
            if name in state:
                getattr(self, name)[:n] = state[name]
        if self.store_masks and "next_mask" in state:
            self.next_mask[:n] = state["next_mask"]
        return n

    def _rebuild_first(self, continues: Any) -> None:
        """Episode starts for a checkpoint saved without them (before n-step returns, which
        must not run across them): a transition starts an episode unless ``continues(ids)``
        says its state is its predecessor's next state; the oldest kept starts one."""
        ids = np.arange(self.oldest + 1, self.count, dtype=np.int64)
        self.first[self.oldest % self.capacity] = True
        for chunk in np.array_split(ids, max(1, len(ids) // 65_536)):
            self.first[chunk % self.capacity] = ~continues(chunk)


class VectorReplay(_Common):
    """Stores obs and next_obs as arrays: any observation shape and dtype."""

    def __init__(self, capacity: int, obs_shape: tuple[int, ...], obs_dtype: Any,
                 n_actions: int, store_masks: bool = True) -> None:
        super().__init__(capacity, n_actions, store_masks)
        self.obs_shape, self.obs_dtype = tuple(obs_shape), np.dtype(obs_dtype)
        self.obs = stored_array((capacity, *self.obs_shape), self.obs_dtype)
        self.next_obs = stored_array((capacity, *self.obs_shape), self.obs_dtype)

    def add(self, obs: Any, action: int, reward: float, next_obs: Any, done: bool,
            next_mask: npt.NDArray[np.bool_] | None, new_episode: bool,
            from_tutor: bool = False, tutor_weight: float = 0.0, label: int = -1,
            label_weight: float = 0.0) -> None:
        slot = self.count % self.capacity
        self.obs[slot] = obs
        self.next_obs[slot] = next_obs
        self._put_common(slot, action, reward, done, next_mask, from_tutor, tutor_weight,
                         label, label_weight, new_episode)
        self.count += 1
        self.oldest = max(self.oldest, self.count - self.capacity)

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        self._buffers(batch_size, self.obs_shape, self.obs_dtype)
        slots, next_slots = self._sample_common(batch_size, rng)
        self.obs.take(slots, axis=0, out=self._out["obs"])
        self.next_obs.take(next_slots, axis=0, out=self._out["next_obs"])
        return self._batch()

    def state_dict(self) -> dict[str, Any]:
        n = min(self.count, self.capacity)
        state = self._common_state(n)
        state["obs"], state["next_obs"] = self.obs[:n], self.next_obs[:n]
        return state

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        n = self._load_common(state)
        self.obs[:n] = state["obs"]
        self.next_obs[:n] = state["next_obs"]
        if "first" not in state and n:
            self._rebuild_first(self._continues)

    def _continues(self, ids: npt.NDArray[np.int64]) -> npt.NDArray[np.bool_]:
        a = self.obs[ids % self.capacity].reshape(len(ids), -1)
        b = self.next_obs[(ids - 1) % self.capacity].reshape(len(ids), -1)
        return np.asarray((a == b).all(axis=1))


class FrameReplay(_Common):
    """Frame-once storage for ``(k, H, W)`` uint8 stacks that shift by one frame per step."""

    def __init__(self, capacity: int, obs_shape: tuple[int, ...], n_actions: int,
                 store_masks: bool = True, frame_capacity: int | None = None) -> None:
        super().__init__(capacity, n_actions, store_masks)
        if len(obs_shape) != 3:
            raise ConfigError(f"FrameReplay needs (k, H, W) observations, got {obs_shape}")
        self.obs_shape = tuple(int(s) for s in obs_shape)
        self.k = self.obs_shape[0]
        # Each episode start writes k-1 extra frames; the slack keeps ~capacity transitions
        # valid for episodes of >= 100 steps (older ones are dropped when their frames go).
        self.frame_capacity = frame_capacity or capacity + max(8 * self.k, capacity // 32)
        self.frames = stored_array((self.frame_capacity, *self.obs_shape[1:]), np.uint8)
        self.frame_count = 0
        self.end = stored_array(capacity, np.int64)  # monotonic index of obs's newest frame
        self._offsets = np.arange(-self.k + 1, 1, dtype=np.int64)

    def _write_frame(self, frame: npt.NDArray[np.uint8]) -> None:
        self.frames[self.frame_count % self.frame_capacity] = frame
        self.frame_count += 1

    def _stack(self, end: int) -> npt.NDArray[np.uint8]:
        return self.frames[(end + self._offsets) % self.frame_capacity]

    def add(self, obs: Any, action: int, reward: float, next_obs: Any, done: bool,
            next_mask: npt.NDArray[np.bool_] | None, new_episode: bool,
            from_tutor: bool = False, tutor_weight: float = 0.0, label: int = -1,
            label_weight: float = 0.0) -> None:
        obs = np.asarray(obs)
        next_obs = np.asarray(next_obs)
        if obs.shape != self.obs_shape or obs.dtype != np.uint8:
            raise ConfigError(f"FrameReplay expected uint8 stacks of shape {self.obs_shape}, "
                              f"got {obs.dtype} {obs.shape}")
        if new_episode or self.frame_count == 0:
            for frame in obs:
                self._write_frame(frame)
        end = self.frame_count - 1
        if self.count < _VERIFY_FIRST and not (
                np.array_equal(self._stack(end), obs) and np.array_equal(obs[1:], next_obs[:-1])):
            raise ConfigError(
                "FrameReplay: the env's observation stacks do not shift by one frame per step "
                "(or new_episode was not passed after a reset); use VectorReplay for this env")
        self._write_frame(next_obs[-1])
        slot = self.count % self.capacity
        self.end[slot] = end
        self._put_common(slot, action, reward, done, next_mask, from_tutor, tutor_weight,
                         label, label_weight, new_episode or self.count == 0)
        self.count += 1
        self.oldest = max(self.oldest, self.count - self.capacity)
        first_kept = self.frame_count - self.frame_capacity
        while self.oldest < self.count and \
                self.end[self.oldest % self.capacity] - self.k + 1 < first_kept:
            self.oldest += 1

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        self._buffers(batch_size, self.obs_shape, np.uint8)
        slots, next_slots = self._sample_common(batch_size, rng)
        pos = (self.end[slots][:, None] + self._offsets[None, :]) % self.frame_capacity
        self.frames.take(pos, axis=0, out=self._out["obs"])
        if next_slots is not slots:
            pos = (self.end[next_slots][:, None] + self._offsets[None, :]) % self.frame_capacity
        self.frames.take((pos + 1) % self.frame_capacity, axis=0, out=self._out["next_obs"])
        return self._batch()

    def state_dict(self) -> dict[str, Any]:
        n = min(self.count, self.capacity)
        state = self._common_state(n)
        state["frame_capacity"] = self.frame_capacity
        state["frame_count"] = self.frame_count
        state["frames"] = self.frames[:min(self.frame_count, self.frame_capacity)]
        state["end"] = self.end[:n]
        return state

    def check_state(self, state: Mapping[str, Any]) -> None:
        if int(state.get("frame_capacity", -1)) != self.frame_capacity:
            raise CheckpointError("the checkpoint's frame buffer has another size; resume with "
                                  "the run's own config")
        super().check_state(state)

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        n = self._load_common(state)
        self.frame_count = int(state["frame_count"])
        f = len(state["frames"])
        self.frames[:f] = state["frames"]
        self.end[:n] = state["end"]
        if "first" not in state and n:  # (an episode's first stack writes k frames, not 1)
            self._rebuild_first(lambda ids: self.end[ids % self.capacity]
                                == self.end[(ids - 1) % self.capacity] + 1)


def make_replay(obs_space: Any, n_actions: int, capacity: int, store_masks: bool
                ) -> ReplayBuffer:
    """FrameReplay for (k, H, W) uint8 stacks, VectorReplay otherwise."""
    shape = tuple(getattr(obs_space, "shape", None) or ())
    dtype = np.dtype(getattr(obs_space, "dtype", None) or np.float32)
    if len(shape) == 3 and dtype == np.uint8 and shape[0] <= 16:
        return FrameReplay(capacity, shape, n_actions, store_masks)
    if dtype == np.float64:
        dtype = np.dtype(np.float32)
    return VectorReplay(capacity, shape, dtype, n_actions, store_masks)
