"""Q-values of single states, for acting: the loop's forward with a preallocated input.

One object per agent, so the loop's forward on one state allocates nothing: the state is
copied into a ``(1, *obs_shape)`` array whose tensor view the network reads. Non-finite
Q-values stop training with an error naming the likely fix, as a non-finite loss does.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt
import torch
from torch import nn

from agents.errors import NonFiniteError
from agents.networks import infer


class QReader:
    """``QReader(obs_shape, obs_dtype, lr)``; ``reader(obs, net, step)`` → Q(obs, ·)."""

    __slots__ = ("_obs_np", "_obs_row", "_obs_t", "lr")

    def __init__(self, obs_shape: tuple[int, ...], obs_dtype: np.dtype[Any], lr: float) -> None:
        self._obs_np = np.zeros((1, *obs_shape), obs_dtype)
        self._obs_row = self._obs_np[0, ...]  # [0, ...]: a view also for shape ()
        self._obs_t = torch.from_numpy(self._obs_np)
        self.lr = lr

    def __call__(self, obs: Any, net: nn.Module, step: int, *,
                 policy: bool = False) -> npt.NDArray[np.float32]:
        """Q(obs, ·) from ``net``; ``policy``: as the learned policy alone (eval mode, see
        :func:`agents.networks.infer`), else as the training loop acts."""
        if getattr(obs, "shape", None) != self._obs_row.shape:  # (else copyto broadcasts)
            check_obs(obs, self._obs_row.shape)
        # numpy indexing, not torch's: a few microseconds less on every greedy step
        np.copyto(self._obs_row, obs, casting="unsafe")
        with torch.inference_mode():
            q: npt.NDArray[np.float32] = infer(net, self._obs_t, policy=policy).numpy()[0]
        if not np.isfinite(q).all():  # (a sum would be cheaper but warns on inf - inf)
            raise NonFiniteError(
                f"non-finite Q-values {q.tolist()} at step {step}: the network diverged "
                f"(or the observation holds NaN/inf). Likely fix: lower lr (now "
                f"{self.lr:g}), set clip_rewards or max_grad_norm", step=step,
                cause="q_values")
        return q


def check_obs(obs: Any, shape: tuple[int, ...], where: str = "an observation") -> None:
    """Raise an EnvError unless ``obs`` has the agent's observation ``shape`` (a list or a
    scalar of that shape is fine): numpy would broadcast one feature into four, or fail
    with "could not broadcast" deep inside."""
    from agents.errors import EnvError

    if isinstance(obs, tuple) and len(obs) == 2 and isinstance(obs[1], dict):
        raise EnvError(f"{where} is an (obs, info) pair, as env.reset() returns it; pass "
                       f"obs alone: obs, info = env.reset()")
    try:
        got = np.shape(obs)
    except ValueError:  # (ragged)
        raise EnvError(f"{where} is not an array of shape {shape}: got "
                       f"{type(obs).__name__} {obs!r:.60}") from None
    if got != shape:
        batch = " (one state at a time: loop over a batch)" if got[1:] == shape else ""
        raise EnvError(f"{where} has shape {got}, the agent's observation space has shape "
                       f"{shape}{batch}; is it from another env?")
