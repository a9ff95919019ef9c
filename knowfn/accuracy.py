r"""Online accuracy of each guide, learned from what the agent knows.

The agent calls :meth:`knowfn.Tutor.feedback` once per step with its Q-values for the state.
For every guide *g* that voted there (normalised vote :math:`v_g`), with the agent's
Q-values :math:`Q` restricted to the allowed actions:

* agreement :math:`a = 1` if the agent's greedy action is among *g*'s top allowed actions,
  else 0;
* advantage :math:`A = \sum_a v_g(a)\,Q(a) - \overline{Q}` over the allowed actions, with
  :math:`v_g` renormalised over them (reported in Q units; a guide whose every voted action
  is forbidden gives no evidence in that state: a forbidden action's Q is never learned), and its
  scale-free form :math:`u = \mathrm{clip}(A / (\max Q - \min Q), -1, 1)`; when the agent
  also passes a one-step TD advantage :math:`\delta` for the action it took and that action
  is *g*'s top action, :math:`u \leftarrow (u + \tanh(\delta / \overline{|\delta|}))/2`;
* score :math:`s = \tfrac12 a + \tfrac12 \cdot \tfrac{1+u}{2} \in [0, 1]`;
* confidence :math:`c = 1 - e^{-\Delta / \overline{\Delta}}`, where :math:`\Delta` is the
  gap between the agent's two best Q-values and :math:`\overline{\Delta}` its running mean:
  states where the agent cannot tell actions apart say little about the rule.

Evidence fades with a half-life of *H* evidence steps (:math:`\lambda = 2^{-1/H}`; an evidence
step is a feedback call with Q-values in a state where some guide voted, the clock of
``evidence_steps``) because
the agent improves: :math:`S \leftarrow \lambda^{\Delta t} S + c\,s`,
:math:`W \leftarrow \lambda^{\Delta t} W + c`. The accuracy estimate starts at the neutral
prior :math:`p_0 = 1/2` with the strength of *k* pseudo-observations,

.. math::  p = \frac{k\,p_0 + S}{k + W},\qquad
           \text{weight} = \text{prior weight} \times \underbrace{p / p_0}_{\in [0, 2]} .

So with no evidence a guide keeps its prior weight; a guide the agent keeps contradicting
tends to a fraction of it, one it keeps confirming towards twice it — not all the way, as
``u`` is centred on the mean Q: where one action is best and the others equal, a guide always
on the best scores :math:`\tfrac12 + (1 + (n-1)/n)/4` and one always on another action
:math:`(1 - 1/n)/4`, so trust tends to 1.75 / 0.25 with 2 actions, 1.875 / 0.375 with 4.
(Evidence fades only when the guide votes again: a silent guide's weight stays where its
last vote left it.) Feedback without Q-values
(the agent's warm-up, when its Q is noise) counts ``followed``, the actions taken and the
own view below, and nothing else. ``trust`` is the learned factor :math:`p/p_0` itself
(weight / prior): prior-free, so rules with different priors compare.

**Intervals (batch means).** ``policy_agreement`` :math:`\bar a` and ``advantage``
:math:`\bar A` are plain (undecayed) means over a guide's evidence states. Consecutive states
are strongly correlated (a pole that leans right leans right for many steps), so a binomial
interval would be far too narrow. Each guide's evidence is cut into consecutive blocks of
*B* states (``block_size``, 500); with :math:`m \ge 2` completed blocks whose means
:math:`x_1..x_m` have sample standard deviation :math:`s_x`, the 90% interval is
:math:`\bar a \pm t_{0.95,\,m-1}\, s_x/\sqrt m` (Student's t; agreement clipped to
[0, 1]); the same for :math:`A`. Centred on the whole-run mean (the states of the unfinished
block count in the mean, not in :math:`s_x`); None before two blocks.

**Own view.** Once the agent acts on its own (:meth:`AccuracyTracker.mark_handover`, which
the agent calls the first time tau = 0), every feedback state where *g* voted counts
:math:`o_n`, and :math:`o_a` where the action the agent took was among *g*'s top actions:
``own_agreement`` :math:`= o_a / o_n` (None before the handover). It counts the action the
agent *took* (its epsilon-greedy choice), not its greedy one: how often it still picks the
rule's action.

**Constrains.** With Q-values, the policy's wanted action is :math:`w = \arg\max Q` over
all actions (masked ones included). A constrain that forbade *w* counts ``blocked`` when the
agent's Q for *w* is *informed*, else ``untried``. Informed means *w* was taken (by anyone:
a tutor's action trains Q as much as the agent's) in at least
:math:`N = \max(100, \lceil 0.01 \cdot \text{feedback calls}\rceil)` earlier feedback
states. Why: a DQN learns Q(s, a) only from replayed transitions that took *a*; an action
taken fewer than 100 times has been seen in a handful of minibatches, and one taken in under
1% of the steps fills under 1% of the replay, so its Q is what the network generalises from
the other actions, not a preference. A masked action is never taken where it is masked, so
an always-on constrain's action stays untried: its Q is never learned, and ``blocked`` would
read as "the agent wanted this" when it only never tried it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

from knowfn.stats import t_quantile

P0 = 0.5
BLOCK_SIZE = 500
"""Evidence states per block of the batch-means intervals."""
MIN_TRIES = 100
"""Times an action must have been taken for its Q to count as informed (see ``informed_min``)."""
MIN_TRIES_SHARE = 0.01
"""...or this share of the feedback calls, whichever is larger."""

def t95(df: int) -> float:
    """The 0.95 quantile of Student's t with ``df`` degrees of freedom: the half-width factor
    of a two-sided 90% interval (:func:`knowfn.stats.t_quantile`)."""
    if df < 1:
        raise ValueError(f"degrees of freedom must be >= 1, got {df}")
    return t_quantile(df, 0.90)


def t_interval(point: float, n: int, m2: float) -> tuple[float, float] | None:
    """``point ± t95(n-1)·s/√n`` where ``s² = m2/(n-1)`` (Welford's sum of squares of ``n``
    values); None for fewer than 2 values."""
    if n < 2:
        return None
    half = t95(n - 1) * math.sqrt(max(m2, 0.0) / (n - 1)) / math.sqrt(n)
    return point - half, point + half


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
    # batch means: the block in progress, then Welford's mean / sum of squares of block means
    block_n: int = 0
    block_agree: float = 0.0
    block_adv: float = 0.0
    blocks: int = 0
    agree_bmean: float = 0.0
    agree_bm2: float = 0.0
    adv_bmean: float = 0.0
    adv_bm2: float = 0.0
    own_n: int = 0               # states after the handover where the guide voted
    own_agree: int = 0           # ... and the agent took one of its top actions

    def factor(self, k: float) -> float:
        return (k * P0 + self.s) / (k + self.w) / P0

    def add_evidence(self, agree: float, adv: float, block_size: int) -> None:
        self.evidence_n += 1
        self.agree_sum += agree
        self.adv_sum += adv
        self.block_n += 1
        self.block_agree += agree
        self.block_adv += adv
        if self.block_n < block_size:
            return
        self.blocks += 1
        xa, xv = self.block_agree / self.block_n, self.block_adv / self.block_n
        da = xa - self.agree_bmean
        self.agree_bmean += da / self.blocks
        self.agree_bm2 += da * (xa - self.agree_bmean)
        dv = xv - self.adv_bmean
        self.adv_bmean += dv / self.blocks
        self.adv_bm2 += dv * (xv - self.adv_bmean)
        self.block_n, self.block_agree, self.block_adv = 0, 0.0, 0.0

    def agreement_interval(self) -> tuple[float, float] | None:
        if not self.evidence_n:
            return None
        iv = t_interval(self.agree_sum / self.evidence_n, self.blocks, self.agree_bm2)
        return None if iv is None else (max(0.0, iv[0]), min(1.0, iv[1]))

    def advantage_interval(self) -> tuple[float, float] | None:
        if not self.evidence_n:
            return None
        return t_interval(self.adv_sum / self.evidence_n, self.blocks, self.adv_bm2)


_GUIDE_FIELDS = {f.name for f in fields(GuideStats)}


@dataclass
class AccuracyTracker:
    """Per-guide accuracy and per-constrain ``blocked``/``untried`` counts; see the module
    docstring."""

    guides: dict[str, GuideStats]
    constrains: dict[str, int]         # blocked
    half_life: float = 50_000.0
    prior_strength: float = 20.0
    block_size: int = BLOCK_SIZE
    step: int = 0                      # feedback calls with Q-values so far
    feedback_calls: int = 0
    gap_mean: float = 0.0
    td_abs_mean: float = 0.0
    untried: dict[str, int] = field(default_factory=dict)
    taken: list[int] = field(default_factory=list)   # feedback calls that took each action
    handover_at: int | None = None     # feedback_calls when the agent began acting alone
    _decay: float = field(init=False, repr=False, default=1.0)

    def __post_init__(self) -> None:
        for name in ("half_life", "prior_strength", "block_size"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{name} must be a finite number, got {v!r}")
        for name in ("half_life", "prior_strength"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if self.block_size < 1:
            raise ValueError(f"block_size must be >= 1, got {self.block_size!r}")
        self._decay = 2.0 ** (-1.0 / self.half_life)
        self.untried = {n: self.untried.get(n, 0) for n in self.constrains}

    @classmethod
    def for_functions(cls, guides: Mapping[str, float], constrains: Sequence[str],
                      n_actions: int = 0, **kw: Any) -> AccuracyTracker:
        return cls({n: GuideStats(prior=p) for n, p in guides.items()},
                   {n: 0 for n in constrains}, taken=[0] * n_actions, **kw)

    def effective_weight(self, name: str) -> float:
        g = self.guides[name]
        return g.prior * g.factor(self.prior_strength)

    def trust(self, name: str) -> float:
        """The learned factor p / p0 (weight / prior), in [0, 2]."""
        return self.guides[name].factor(self.prior_strength)

    def informed_min(self) -> int:
        """Times an action must have been taken for its Q to be informed (module docstring)."""
        return max(MIN_TRIES, math.ceil(MIN_TRIES_SHARE * self.feedback_calls))

    def mark_handover(self) -> None:
        """The agent acts on its own from now on (idempotent: the first call counts)."""
        if self.handover_at is None:
            self.handover_at = self.feedback_calls

    def update(self, votes: Mapping[str, tuple[float, ...]],
               forbidden: Mapping[str, tuple[int, ...]], mask: Sequence[bool], action: int,
               q: Sequence[float] | None, followed: bool,
               td_advantage: float | None) -> list[str]:
        """Fold one feedback call in; returns the guides whose weight changed."""
        self.feedback_calls += 1
        # (the mask never forbids everything; all-False would be a caller's bug: read all)
        allowed = [i for i, ok in enumerate(mask) if ok] or list(range(len(mask)))
        taken_allowed = action in allowed
        if followed or self.handover_at is not None:
            for name, v in votes.items():
                best = max((v[i] for i in allowed if i < len(v)), default=0.0)
                if best <= 0:  # every action it voted for is forbidden: nothing to follow
                    continue
                # (its top among the allowed actions: a forbidden one taken — an agent
                # trained without masks — is not it)
                top = taken_allowed and v[action] >= best - 1e-12
                g = self.guides[name]
                if followed and top:
                    g.followed += 1
                if self.handover_at is not None:
                    g.own_n += 1
                    g.own_agree += top
        if q is not None and forbidden:
            self._count_blocked(forbidden, max(range(len(q)), key=q.__getitem__))
        if len(self.taken) <= action:
            self.taken.extend([0] * (max(len(mask), action + 1) - len(self.taken)))
        self.taken[action] += 1
        if q is None or not votes:
            return []
        self._fold_evidence(votes, allowed, action, q, td_advantage)
        return list(votes)

    def _count_blocked(self, forbidden: Mapping[str, tuple[int, ...]], wanted: int) -> None:
        tries = self.taken[wanted] if wanted < len(self.taken) else 0
        counts = self.constrains if tries >= self.informed_min() else self.untried
        for name, idx in forbidden.items():
            if wanted in idx:
                counts[name] += 1

    def _fold_evidence(self, votes: Mapping[str, tuple[float, ...]], allowed: Sequence[int],
                       action: int, q: Sequence[float], td_advantage: float | None) -> None:
        qa = sorted((q[i] for i in allowed), reverse=True)
        greedy = max(allowed, key=q.__getitem__)
        spread = qa[0] - qa[-1]
        qbar = sum(qa) / len(qa)
        gap = qa[0] - qa[1] if len(qa) > 1 else 0.0
        if not (math.isfinite(spread) and math.isfinite(qbar)):
            return  # finite Q-values whose differences overflow: no evidence, as for inf/nan
        self.step += 1
        self.gap_mean = gap if self.step == 1 else 0.99 * self.gap_mean + 0.01 * gap
        conf = 1.0 - math.exp(-gap / self.gap_mean) if self.gap_mean > 0 else 0.0
        td_u = None  # (a forbidden action taken, masks off: its TD is about no allowed
        #              vote, its Q is never learned, and it must not scale the others)
        if action in allowed and td_advantage is not None and math.isfinite(td_advantage):
            a = abs(td_advantage)
            self.td_abs_mean = a if self.td_abs_mean == 0 else 0.99 * self.td_abs_mean + 0.01 * a
            td_u = math.tanh(td_advantage / self.td_abs_mean) if self.td_abs_mean > 0 else 0.0
        for name, v in votes.items():
            on = sum(v[i] for i in allowed)
            if on <= 0:  # every action it voted for is forbidden: nothing here to judge it by
                continue
            g = self.guides[name]
            top = max(v[i] for i in allowed)  # (its top among the actions it could have had)
            agree = 1.0 if v[greedy] >= top - 1e-12 else 0.0
            # (over the allowed actions only: a forbidden action's Q is never learned)
            adv = sum(v[i] * q[i] for i in allowed if v[i]) / on - qbar
            u = max(-1.0, min(1.0, adv / spread)) if spread > 0 else 0.0
            if td_u is not None and v[action] >= top - 1e-12:
                u = 0.5 * (u + td_u)
            score = 0.5 * agree + 0.25 * (1.0 + u)
            fade = self._decay ** (self.step - g.last)
            g.s = g.s * fade + conf * score
            g.w = g.w * fade + conf
            g.last = self.step
            g.add_evidence(agree, adv, self.block_size)

    def state_dict(self) -> dict[str, Any]:
        return {
            "guides": {n: vars(g).copy() for n, g in self.guides.items()},
            "constrains": dict(self.constrains), "untried": dict(self.untried),
            "taken": list(self.taken), "handover_at": self.handover_at,
            "step": self.step, "feedback_calls": self.feedback_calls,
            "gap_mean": self.gap_mean, "td_abs_mean": self.td_abs_mean,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore :meth:`state_dict`; a state saved before the intervals, the own view,
        ``untried`` and ``taken`` existed loads with those empty (they count from here)."""
        if set(state["guides"]) != set(self.guides) or set(state["constrains"]) != set(
                self.constrains):
            raise ValueError(
                f"saved tutor state is for functions {sorted(state['guides'])} + "
                f"{sorted(state['constrains'])}, this tutor has {sorted(self.guides)} + "
                f"{sorted(self.constrains)}; resume with the same rules"
            )
        for n, g in state["guides"].items():
            unknown = set(g) - _GUIDE_FIELDS
            if unknown:
                raise ValueError(f"saved tutor state for guide {n!r} has unknown fields "
                                 f"{sorted(unknown)}; it was written by a newer knowfn")
            # The prior is the function's, not the checkpoint's: a rule whose weight was
            # edited keeps its learned factor and gets its new prior.
            self.guides[n] = GuideStats(**{**g, "prior": self.guides[n].prior})
        self.constrains = {n: int(c) for n, c in state["constrains"].items()}
        untried = state.get("untried", {})
        self.untried = {n: int(untried.get(n, 0)) for n in self.constrains}
        taken = [int(x) for x in state.get("taken", [])]
        self.taken = taken + [0] * (len(self.taken) - len(taken))
        h = state.get("handover_at")
        self.handover_at = None if h is None else int(h)
        self.step = int(state["step"])
        self.feedback_calls = int(state["feedback_calls"])
        self.gap_mean = float(state["gap_mean"])
        self.td_abs_mean = float(state["td_abs_mean"])
