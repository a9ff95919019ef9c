r"""n-step returns, computed when a minibatch is sampled (DQfD, Hester et al. 2018, uses n = 10).

For a sampled transition ``i`` (state :math:`s_i`, action :math:`a_i`) the TD target becomes

.. math::
    y_i = \sum_{k=0}^{K-1} \gamma^k r_{i+k} \;+\; [\lnot d_{i+K-1}]\; \gamma^{K}\,
          \max_a Q_{target}(s_{i+K}, a)

where ``K <= n`` is the number of stored transitions that follow on from ``i`` in the same
episode: the sum stops early at a terminal transition (``d``: a termination or a lost life
treated as terminal; it does not bootstrap), at the last transition of an episode that was cut
(it bootstraps from the cut state, as the one-step target does), and at the newest transition
stored (a shorter return, bootstrapped from the newest state: nothing waits for future steps).
The next state, its ``done`` flag and its constrain mask are those of transition ``i + K - 1``.
With ``n = 1`` this is exactly the one-step target (and the replay does not call this module).

Why at sampling time, not when storing: the buffer keeps one-step transitions, so one
buffer layout serves every ``n`` (a resume that changes ``n`` is still refused: it would not
be the run it continues, :mod:`agents.agent_state`), the frame-once
:class:`~agents.replay.FrameReplay` needs no second copy of anything, and the rewards of the
tutor's play reach the Q-values of the states that earned them ``n`` times faster, which matters
within the short CPU runs. The price is the usual n-step bias towards the behaviour policy's
returns (the tutor's, early on), which is what transfer wants.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt


@dataclass(frozen=True, slots=True)
class NStep:
    """Where each sampled transition's n-step return ends, and what it sums to."""

    last: npt.NDArray[np.int64]
    """Slots of transition ``i + K - 1`` (its next state, mask and done flag are used)."""
    returns: npt.NDArray[np.float32]
    """:math:`\\sum_{k<K} \\gamma^k r_{i+k}`."""
    discounts: npt.NDArray[np.float32]
    """:math:`\\gamma^K`, the factor of the bootstrapped value."""
    dones: npt.NDArray[np.bool_]
    """Whether transition ``i + K - 1`` is terminal (no bootstrap)."""


def nstep(ids: npt.NDArray[np.int64], count: int, capacity: int, *,
          rewards: npt.NDArray[np.float32], dones: npt.NDArray[np.bool_],
          first: npt.NDArray[np.bool_], n: int, gamma: float) -> NStep:
    """The n-step returns of the transitions with monotonic ids ``ids`` in a circular buffer
    of ``capacity`` slots holding ids up to ``count - 1``. ``first[slot]``: that transition's
    state began an episode (so the transition before it ended one, cut or not).

    One (B, n) window of ids, so a minibatch costs a dozen numpy calls whatever ``n``: the
    return of row ``i`` stops at its first ``k`` where transition ``i + k`` is terminal, the
    last of its episode or the newest stored (ids past that point are never read: masked)."""
    ids = np.asarray(ids, np.int64)
    k = np.arange(n, dtype=np.int64)
    window = ids[:, None] + k[None, :]
    slots = window % capacity
    following = window + 1
    stop = dones[slots] | (following >= count) | first[following % capacity]
    stop[:, -1] = True
    used = stop.argmax(axis=1)  # K - 1: the index of the first stop
    keep = k[None, :] <= used[:, None]
    discounts = np.power(gamma, k, dtype=np.float64)
    total = (rewards[slots].astype(np.float64) * discounts * keep).sum(axis=1)
    rows = np.arange(len(ids))
    last = slots[rows, used]
    return NStep(last, total.astype(np.float32),
                 np.power(gamma, used + 1).astype(np.float32), dones[last].copy())
