r"""Online accuracy of each guide, learned from what the agent knows.

The agent calls :meth:`knowfn.Tutor.feedback` once per step with its Q-values for the state.
For every guide *g* that voted there (normalised vote :math:`v_g`), with the agent's
Q-values :math:`Q` restricted to the allowed actions:

* agreement :math:`a = 1` if the agent's greedy action is among *g*'s top actions, else 0;
* advantage :math:`A = \sum_a v_g(a)\,Q(a) - \overline{Q}` (reported in Q units), and its
  scale-free form :math:`u = \mathrm{clip}(A / (\max Q - \min Q), -1, 1)`; when the agent
  also passes a one-step TD advantage :math:`\delta` for the action it took and that action
  is *g*'s top action, :math:`u \leftarrow (u + \tanh(\delta / \overline{|\delta|}))/2`;
* score :math:`s = \tfrac12 a + \tfrac12 \cdot \tfrac{1+u}{2} \in [0, 1]`;
* confidence :math:`c = 1 - e^{-\Delta / \overline{\Delta}}`, where :math:`\Delta` is the
  gap between the agent's two best Q-values and :math:`\overline{\Delta}` its running mean:
  states where the agent cannot tell actions apart say little about the rule.

Evidence fades with a half-life of *H* feedback steps (:math:`\lambda = 2^{-1/H}`) because
the agent improves: :math:`S \leftarrow \lambda^{\Delta t} S + c\,s`,
:math:`W \leftarrow \lambda^{\Delta t} W + c`. The accuracy estimate starts at the neutral
prior :math:`p_0 = 1/2` with the strength of *k* pseudo-observations,

.. math::  p = \frac{k\,p_0 + S}{k + W},\qquad
           \text{weight} = \text{prior weight} \times \underbrace{p / p_0}_{\in [0, 2]} .

So with no evidence a guide keeps its prior weight; a guide the agent keeps contradicting
tends to weight 0, one it keeps confirming to twice its prior. Feedback without Q-values
(the agent's warm-up, when its Q is noise) counts ``followed`` and nothing else.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

P0 = 0.5


@dataclass
class GuideStats:
    """Running statistics of one guide (plain floats: cheap to update, JSON to save)."""

    prior: float
    followed: int = 0
    evidence_n: int = 0          # feedback states with Q-values where the guide voted
    agree_sum: float = 0.0
    adv_sum: float = 0.0
    s: float = 0.0               # decayed, confidence-weighted sum of scores
    w: float = 0.0               # decayed sum of confidences
    last: int = 0                # evidence step of the last update (for the decay)

    def factor(self, k: float) -> float:
        return (k * P0 + self.s) / (k + self.w) / P0


@dataclass
class AccuracyTracker:
    """Per-guide accuracy and per-constrain ``blocked`` counts; see the module docstring."""

    guides: dict[str, GuideStats]
    constrains: dict[str, int]
    half_life: float = 50_000.0
    prior_strength: float = 20.0
    step: int = 0                      # feedback calls with Q-values so far
    feedback_calls: int = 0
    gap_mean: float = 0.0
    td_abs_mean: float = 0.0
    _decay: float = field(init=False, repr=False, default=1.0)

    def __post_init__(self) -> None:
        if self.half_life <= 0 or self.prior_strength <= 0:
            raise ValueError(f"half_life and prior_strength must be > 0, got "
                             f"{self.half_life} and {self.prior_strength}")
        self._decay = 2.0 ** (-1.0 / self.half_life)

    @classmethod
    def for_functions(cls, guides: Mapping[str, float], constrains: Sequence[str],
                      **kw: Any) -> AccuracyTracker:
        return cls({n: GuideStats(prior=p) for n, p in guides.items()},
                   {n: 0 for n in constrains}, **kw)

    def effective_weight(self, name: str) -> float:
        g = self.guides[name]
        return g.prior * g.factor(self.prior_strength)

    def update(self, votes: Mapping[str, tuple[float, ...]],
               forbidden: Mapping[str, tuple[int, ...]], mask: Sequence[bool], action: int,
               q: Sequence[float] | None, followed: bool,
               td_advantage: float | None) -> list[str]:
        """Fold one feedback call in; returns the guides whose weight changed."""
        self.feedback_calls += 1
        if followed:
            for name, v in votes.items():
                if v[action] >= max(v) - 1e-12:
                    self.guides[name].followed += 1
        if q is None:
            return []
        wanted = max(range(len(q)), key=q.__getitem__)
        for name, idx in forbidden.items():
            if wanted in idx:
                self.constrains[name] += 1
        if not votes:
            return []
        allowed = [i for i, ok in enumerate(mask) if ok] or list(range(len(q)))
        qa = sorted((q[i] for i in allowed), reverse=True)
        greedy = max(allowed, key=q.__getitem__)
        spread = qa[0] - qa[-1]
        qbar = sum(qa) / len(qa)
        gap = qa[0] - qa[1] if len(qa) > 1 else 0.0
        self.step += 1
        self.gap_mean = gap if self.step == 1 else 0.99 * self.gap_mean + 0.01 * gap
        conf = 1.0 - math.exp(-gap / self.gap_mean) if self.gap_mean > 0 else 0.0
        td_u = None
        if td_advantage is not None and math.isfinite(td_advantage):
            a = abs(td_advantage)
            self.td_abs_mean = a if self.td_abs_mean == 0 else 0.99 * self.td_abs_mean + 0.01 * a
            td_u = math.tanh(td_advantage / self.td_abs_mean) if self.td_abs_mean > 0 else 0.0
        for name, v in votes.items():
            g = self.guides[name]
            top = max(v)
            agree = 1.0 if v[greedy] >= top - 1e-12 else 0.0
            adv = sum(vi * q[i] for i, vi in enumerate(v) if vi) - qbar
            u = max(-1.0, min(1.0, adv / spread)) if spread > 0 else 0.0
            if td_u is not None and v[action] >= top - 1e-12:
                u = 0.5 * (u + td_u)
            score = 0.5 * agree + 0.25 * (1.0 + u)
            fade = self._decay ** (self.step - g.last)
            g.s = g.s * fade + conf * score
            g.w = g.w * fade + conf
            g.last = self.step
            g.evidence_n += 1
            g.agree_sum += agree
            g.adv_sum += adv
        return list(votes)

    def state_dict(self) -> dict[str, Any]:
        return {
            "guides": {n: vars(g).copy() for n, g in self.guides.items()},
            "constrains": dict(self.constrains),
            "step": self.step, "feedback_calls": self.feedback_calls,
            "gap_mean": self.gap_mean, "td_abs_mean": self.td_abs_mean,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        if set(state["guides"]) != set(self.guides) or set(state["constrains"]) != set(
                self.constrains):
            raise ValueError(
                f"saved tutor state is for functions {sorted(state['guides'])} + "
                f"{sorted(state['constrains'])}, this tutor has {sorted(self.guides)} + "
                f"{sorted(self.constrains)}; resume with the same rules"
            )
        for n, g in state["guides"].items():
            # The prior is the function's, not the checkpoint's: a rule whose weight was
            # edited keeps its learned factor and gets its new prior.
            self.guides[n] = GuideStats(**{**g, "prior": self.guides[n].prior})
        self.constrains = {n: int(c) for n, c in state["constrains"].items()}
        self.step = int(state["step"])
        self.feedback_calls = int(state["feedback_calls"])
        self.gap_mean = float(state["gap_mean"])
        self.td_abs_mean = float(state["td_abs_mean"])
