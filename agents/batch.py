"""A sampled minibatch: what the replay hands the learner (:mod:`agents.replay`)."""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass(frozen=True, slots=True)
class Batch:
    """A sampled minibatch (torch tensors on the CPU)."""

    obs: torch.Tensor
    """States, (B, *obs_shape), the env's dtype (uint8 frames or float32 vectors)."""
    actions: torch.Tensor
    """Actions taken, (B,) int64."""
    rewards: torch.Tensor
    """Rewards for learning, (B,) float32."""
    next_obs: torch.Tensor
    """Next states, (B, *obs_shape)."""
    dones: torch.Tensor
    """(B,) bool: the TD target does not bootstrap from ``next_obs``."""
    next_mask: torch.Tensor | None
    """(B, n_actions) bool: actions allowed in ``next_obs`` (None: all allowed)."""
    from_tutor: torch.Tensor
    """(B,) bool: the action was the tutor's (the tau draw chose it) — for demonstration
    losses such as DQfD's large margin."""
    tutor_weight: torch.Tensor | None = None
    """(B,) float32: the weight stored with a tutor transition (``agents.margin``; 0 for the
    agent's own actions)."""
    labels: torch.Tensor | None = None
    """(B,) int64: the tutor's advised action in ``obs`` (-1: no advice there), whoever
    acted (:mod:`agents.imitation`)."""
    label_weight: torch.Tensor | None = None
    """(B,) float32: the effective weight of the rules behind each label (0: no label)."""
    discounts: torch.Tensor | None = None
    """(B,) float32: the factor of the bootstrapped value, ``gamma ** K`` for an n-step return
    over K transitions (None: one-step returns, the factor is ``gamma``)."""
    mask: torch.Tensor | None = None
    """(B, n_actions) bool: actions allowed in ``obs`` (None: all allowed) — the previous
    transition's ``next_mask``; all allowed in an episode's first state, whose mask is not
    stored (:mod:`agents.imitation`'s Q-filter compares with the allowed actions only)."""
