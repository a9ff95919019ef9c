r"""Imitation of the tutor on every state the agent visits, weighted by evidence (DAgger + DQfD).

The tutor can be asked about any state, and the loop asks it about every state it visits, so
every stored transition carries the tutor's *label* for its state: the action the tutor advised
there, ``a_E`` (``Batch.labels``; -1 where every guide abstained), and the effective weight of
the rules behind it (``Batch.label_weight``). Supervising on the agent's own state
distribution, not only on the states the tutor steered into, is DAgger's idea (Ross et al.
2011); the loss is DQfD's large margin (Hester et al. 2018). When ``DQNConfig.imitation`` (λ)
is above 0, every gradient update adds to the TD loss

.. math::
    L_{imit} = \lambda \cdot \frac{1}{B} \sum_{i=1}^{B} w_i \, f_i \,
        \Big( \max_a \big[ Q(s_i, a) + m\,[a \ne a_{E,i}] \big] - Q(s_i, a_{E,i}) \Big)

* ``m`` = ``DQNConfig.margin`` (DQfD's 0.8): the term is 0 on a state whose labelled action
  already beats every other action by ``m``;
* ``w_i`` = the label's weight (``DQNConfig.imitation_weights``), 0 without a label:

  - ``"trust"``: the vote-weighted mean *effective* weight (prior × learned accuracy factor,
    :mod:`knowfn.accuracy`) of the guides that voted for ``a_E`` when the state was visited
    (:func:`agents.margin.advice_weight`). With the default prior 1 it is the accuracy factor
    in [0, 2]: 1 without evidence, towards 0 for rules the agent's Q-values keep contradicting
    (they stop being imitated), towards 2 for rules it keeps confirming (they keep shaping Q
    after tau reaches 0). The supervision then fades by evidence, not by the clock — there is
    no tau factor. A label keeps the weight it had when it was stored. The catch, measured on
    Breakout (docs/transfer.md): the tracker's evidence is the *student's* agreement, so
    early on a rule the student has not learned yet loses weight and is imitated less, and
    the student's bias feeds itself (there: NOOP everywhere);
  - ``"uniform"``: 1 for every label; the evidence then acts through the Q-filter alone;
* ``f_i`` = the Q-filter (after Nair et al. 2018), 1 unless the agent's own Q-values already
  prefer another action by more than ``δ`` = ``DQNConfig.qfilter``:
  :math:`f_i = [\max_{a \in A(s_i)} Q(s_i, a) - Q(s_i, a_{E,i}) \le \delta]` over the
  actions :math:`A(s_i)` the tutor's constrains allow in :math:`s_i` (``Batch.mask``; all of
  them in an episode's first state), computed without gradient. Where TD learning has found
  an action clearly better than the tutor's, imitation steps aside there instead of fighting
  it; ``qfilter = None`` keeps imitating everywhere. Pre-training's updates run without the
  filter (:mod:`agents.pretrain`): until then the Q-values are a random network's. The
  filter asks what the agent would *do*: a forbidden action is never taken, so TD never
  corrects its Q, and counting it would switch imitation off for good on exactly the states
  a constrain guards.

The sum is divided by the whole minibatch size ``B``, so unlabelled transitions dilute the
term. The hinge's max runs over every action, forbidden ones included: the labelled action is
always allowed, and pushing a forbidden action's Q below it keeps the policy sane when it is
played without the masks (``knowfn eval --no-masks``).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

import torch

from agents.margin import stored_weight
from knowfn.protocol import Advice

if TYPE_CHECKING:
    from agents.batch import Batch


class ImitationTerm(NamedTuple):
    """The term of one update, and what the report shows about it."""

    loss: torch.Tensor
    """``L_imit`` (with gradient)."""
    labelled: float
    """Share of the minibatch with a label of positive weight."""
    stepped_aside: float
    """Share of the labelled transitions the Q-filter switched off."""


def imitation_term(q: torch.Tensor, batch: Batch, coef: float, margin: float,
                   qfilter: float | None) -> ImitationTerm | None:
    """``L_imit`` for Q-values ``q`` (B, n_actions) of ``batch.obs`` with λ = ``coef``
    (None when there is nothing to imitate: λ = 0 or no label of positive weight)."""
    labels, weights = batch.labels, batch.label_weight
    if coef <= 0.0 or labels is None or weights is None:
        return None
    labelled = (labels >= 0) & (weights > 0)
    n_labelled = int(labelled.sum())
    if n_labelled == 0:
        return None
    safe = labels.clamp(min=0).unsqueeze(1)
    q_e = q.gather(1, safe).squeeze(1)
    penalty = torch.full_like(q, margin)
    penalty.scatter_(1, safe, 0.0)
    hinge = (q + penalty).max(1).values - q_e
    w = torch.where(labelled, weights, 0.0)
    off = 0
    if qfilter is not None:
        with torch.no_grad():
            allowed = q if batch.mask is None else q.masked_fill(~batch.mask, -math.inf)
            aside = (allowed.max(1).values - q_e) > qfilter
            aside &= labelled
        off = int(aside.sum())
        w = torch.where(aside, 0.0, w)
    loss = coef * (w * hinge).sum() / q.shape[0]
    return ImitationTerm(loss, n_labelled / q.shape[0], off / n_labelled)


def label_weight(advice: Advice | None, label: int, trust: bool) -> float:
    """``w`` stored with a transition whose state the tutor labelled ``label`` (-1: none):
    the rules' effective weight (``trust``, :func:`agents.margin.advice_weight`) or 1."""
    if label < 0 or advice is None:
        return 0.0
    return stored_weight(advice, label) if trust else 1.0
