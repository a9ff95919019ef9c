r"""A DQfD-style large-margin loss on the tutor's transitions (Hester et al. 2018).

Off by default (``DQNConfig.margin_loss = 0``). When on, every gradient update adds, to the
TD loss of the minibatch,

.. math::
    L_{margin} = \lambda \, b_t \cdot \frac{1}{B} \sum_{i=1}^{B} [\text{tutor}_i] \; w_i \,
        \Big( \max_a \big[ Q(s_i, a) + l(a_{E,i}, a) \big] - Q(s_i, a_{E,i}) \Big),
    \qquad l(a_E, a) = \begin{cases} 0 & a = a_E \\ m & a \ne a_E \end{cases}

* ``λ`` = ``DQNConfig.margin_loss``, ``m`` = ``DQNConfig.margin`` (0.8 as in DQfD);
* ``b_t`` = the tutoring budget at the update's step, :meth:`agents.schedules.Schedule.budget`:
  tau itself for the ``linear`` (or any plain) schedule, the budget ceiling of an adaptive
  gate, so the supervised pull fades as the tutor is phased out and is 0 once tau is;
* ``[tutor_i]`` = the transition's action was the tutor's (the tau draw chose it,
  ``Batch.from_tutor``) and ``a_E`` that action; the sum runs over the whole minibatch and is
  divided by its size ``B``, so the term shrinks as tutor transitions leave the buffer;
* ``w_i`` = the per-transition weight stored with it (``Batch.tutor_weight``), computed when it
  was collected by :func:`advice_weight`: the mean effective weight (prior × learned accuracy
  factor) of the guides that voted for the chosen action. With the default prior weight 1 it
  is the mean learned accuracy factor, in [0, 2]: 1 without evidence, towards 0 for rules the
  agent keeps contradicting, towards 2 for rules it keeps confirming. It is the weight the
  tutor had *then* (a transition's weight is not revised later).

The max runs over all actions, forbidden ones included (the tutor's action is always allowed,
and pushing a forbidden action's Q down keeps the policy sane when it is played without the
masks; there is no filter here that a forbidden action's Q could switch off). The
term is 0 for a transition whose tutor action already beats every other action by ``m``; else
its gradient raises ``Q(s, a_E)`` and lowers the offending competitor.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import torch

from knowfn.protocol import Advice

if TYPE_CHECKING:
    from agents.batch import Batch
    from agents.schedules import AgentState, Schedule


def advice_weight(advice: Advice, action: int) -> float:
    """``w`` for a transition that took the tutor's ``action``: ``advice.weights[a]`` (the
    combined, weighted vote for ``a``) divided by the sum of the normalised votes for ``a``
    — i.e. the vote-weighted mean effective weight of the guides that voted for ``a``
    (0 when no guide voted for it). Uses only :class:`knowfn.protocol.Advice`."""
    votes = sum(v[action] for v in advice.votes.values())
    if votes <= 0.0:
        return 0.0
    return float(advice.weights[action]) / votes


def stored_weight(advice: Advice | None, action: int) -> float:
    """:func:`advice_weight`, or 0 without advice (what the agent stores per transition)."""
    return 0.0 if advice is None else advice_weight(advice, action)


def margin_loss(q: torch.Tensor, actions: torch.Tensor, from_tutor: torch.Tensor,
                weights: torch.Tensor | None, margin: float) -> torch.Tensor:
    """``(1/B) Σ_i [tutor_i] w_i (max_a [Q(s_i,a) + l(a_i,a)] − Q(s_i,a_i))`` for a batch of
    Q-values ``q`` (B, n_actions) — the module docstring without ``λ b_t``."""
    q_e = q.gather(1, actions.unsqueeze(1)).squeeze(1)
    penalty = torch.full_like(q, margin)
    penalty.scatter_(1, actions.unsqueeze(1), 0.0)
    j = (q + penalty).max(1).values - q_e
    w = from_tutor.to(q.dtype)
    if weights is not None:
        w = w * weights
    return (w * j).sum() / q.shape[0]


def coefficient(margin_loss: float, tau_schedule: Schedule, state: AgentState) -> float:
    """``λ b_t`` for an update now: ``margin_loss`` (``λ``) times the tutoring budget of
    ``tau_schedule`` at ``state``. Read when the update is submitted (the agent's state moves
    on while an overlapped update runs)."""
    if margin_loss <= 0.0:
        return 0.0
    return margin_loss * float(tau_schedule.budget(state))


def term(coef: float, q: torch.Tensor, batch: Batch, margin: float) -> torch.Tensor | None:
    """``L_margin`` for one update with coefficient ``coef`` (None when it adds nothing)."""
    if coef <= 0.0 or not bool(batch.from_tutor.any()):
        return None
    return coef * margin_loss(q, batch.actions, batch.from_tutor, batch.tutor_weight, margin)
