"""Analysis over recorded votes, separate from the ensemble (like Snorkel's ``LFAnalysis``).

The tutor appends one row of status codes per advised state to a :class:`VoteLog`: one code
per function (see :mod:`knowfn.protocol`) followed by one per feature (0 = defined,
``UNDEFINED`` = None or not computable, ``FAULT`` = it raised). :class:`VoteAnalysis` turns a
matrix of such rows into counts — vectorised in numpy — and the counts into the report's
coverage, overlaps, conflicts, undefined and faults columns.

The log keeps at most ``chunk_rows`` rows: a full chunk is folded into running totals and
dropped, so memory and ``report()`` time stay bounded over millions of steps while the
numbers are exactly those of the whole run.

Polarity (Snorkel's ``lf_summary`` column): a guide's status is its top action, so the log
also counts, per guide, how often each action was its top vote (:meth:`VoteLog.polarity`).
A guide whose top actions tie (``prefer: [a, b]``) is logged as the whole set
(:func:`tie_code`): it conflicts with another guide only when their top actions share none,
and its polarity splits the state over them — whatever order the actions are listed in.
"""

from __future__ import annotations

from array import array
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from knowfn.protocol import FAULT, UNDEFINED

GUIDE, CONSTRAIN, FEATURE = "guide", "constrain", "feature"
TIE_ACTIONS = 14
"""Tutors of at most this many actions log a guide whose top actions tie as one code for the
whole set (:func:`tie_code`; the int16 log holds ``n + 2**n``); with more actions a tie is
logged as its first top action, as the status says it."""


def tie_code(bits: int, n_actions: int) -> int:
    """The log's code for a set of tied top actions (bit ``a`` set: action ``a``): codes
    ``0..n-1`` are single actions, ``n + bits`` a set, so every code stays non-negative
    ("it voted") and a set is told apart from any one action."""
    return n_actions + bits


def _action_bits(g: npt.NDArray[np.integer], n_actions: int) -> npt.NDArray[np.int64]:
    """Each voted guide code as a bit set of its top actions (0 where it did not vote)."""
    g = g.astype(np.int64)
    single = np.left_shift(np.int64(1), np.clip(g, 0, 62))
    return np.where(g >= n_actions, g - n_actions, np.where(g >= 0, single, 0))
# Count columns: opinions (voted / forbade something / defined), overlaps, conflicts,
# undefined, faults.
N_COUNTS = 5


@dataclass(frozen=True)
class FunctionSummary:
    """The vote-derived columns for one function or feature."""

    coverage: float | None
    """None where no state was recorded yet (no data, not 0%)."""
    overlaps: float | None
    conflicts: float | None
    undefined: int
    faults: int


class VoteAnalysis:
    """Counts and summaries over a status matrix (rows = states, columns = ``kinds``).

    For a guide (status = its top action when it voted): *coverage* is the fraction of
    states where it voted, *overlaps* where it voted and another guide voted too,
    *conflicts* where another guide voted for a different top action. For a constrain
    (status = the number of actions it forbade): *coverage* is the fraction of states where
    it forbade something. For a feature, the fraction of states where it was defined, and
    *undefined* counts the states where it was None. Overlaps and conflicts apply to guides
    only (None otherwise).
    """

    def __init__(self, kinds: Sequence[str], n_actions: int = 0):
        self.kinds = tuple(kinds)
        self.is_guide = np.array([k == GUIDE for k in self.kinds], dtype=bool)
        self.n_actions = n_actions
        """0: codes are single actions only (no tie sets to read)."""

    def counts(self, matrix: npt.NDArray[np.integer]) -> npt.NDArray[np.int64]:
        """(n_columns, N_COUNTS) counts over the rows of ``matrix``."""
        m = np.asarray(matrix).reshape(-1, len(self.kinds))
        out = np.zeros((len(self.kinds), N_COUNTS), dtype=np.int64)
        if not len(m):
            return out
        g = m[:, self.is_guide]
        voted = g >= 0
        several = voted.sum(axis=1) > 1
        sets = (_action_bits(g, self.n_actions)
                if 0 < self.n_actions <= TIE_ACTIONS else None)
        gi = 0
        for j, kind in enumerate(self.kinds):
            col = m[:, j]
            out[j, 3] = (col == UNDEFINED).sum()
            out[j, 4] = (col == FAULT).sum()
            if kind == GUIDE:
                mine = voted[:, gi]
                if sets is None:
                    differs = (voted & (g != g[:, [gi]])).any(axis=1)
                else:  # (a conflict: another guide's top actions share none of its own)
                    differs = (voted & ((sets & sets[:, [gi]]) == 0)).any(axis=1)
                out[j, :3] = mine.sum(), (mine & several).sum(), (mine & differs).sum()
                gi += 1
            elif kind == CONSTRAIN:
                out[j, 0] = (col > 0).sum()
            else:
                out[j, 0] = (col == 0).sum()
        return out

    def summaries(self, counts: npt.NDArray[np.integer], n_states: int) -> list[FunctionSummary]:
        def frac(x: Any) -> float | None:
            return float(x) / n_states if n_states else None  # (no states: no data, not 0%)

        return [FunctionSummary(frac(c[0]), frac(c[1]) if k == GUIDE else None,
                                frac(c[2]) if k == GUIDE else None, int(c[3]), int(c[4]))
                for k, c in zip(self.kinds, counts, strict=True)]

    def polarity(self, matrix: npt.NDArray[np.integer], n_actions: int
                 ) -> npt.NDArray[np.float64]:
        """(n_guides, n_actions): how often each action was each guide's top vote, a state
        whose top actions tie counting 1/k for each of its k actions."""
        m = np.asarray(matrix).reshape(-1, len(self.kinds))[:, self.is_guide]
        out = np.zeros((m.shape[1], n_actions), dtype=np.float64)
        for gi in range(m.shape[1]):
            col = m[:, gi]
            one = col[(col >= 0) & (col < n_actions)]
            if one.size:
                out[gi] = np.bincount(one, minlength=n_actions)[:n_actions]
            tied = col[col >= n_actions].astype(np.int64) - n_actions
            if tied.size and n_actions <= TIE_ACTIONS:
                bits = (tied[:, None] >> np.arange(n_actions)) & 1
                out[gi] += (bits / bits.sum(axis=1, keepdims=True)).sum(axis=0)
        return out


#: The most actions a tutor may have: the log stores an action index per state in 16 bits.
MAX_ACTIONS = 32_767


class VoteLog:
    """Recorded status rows: a bounded chunk plus folded totals (see the module docstring)."""

    def __init__(self, kinds: Sequence[str], chunk_rows: int = 65_536, n_actions: int = 0):
        self.analysis = VoteAnalysis(kinds, n_actions)
        self.width = len(self.analysis.kinds)
        self.chunk_rows = chunk_rows
        self.n_actions = n_actions
        self._chunk = array("h")
        self._totals = np.zeros((self.width, N_COUNTS), dtype=np.int64)
        self._polarity = np.zeros((int(self.analysis.is_guide.sum()), n_actions), np.float64)
        self._folded = 0

    def append(self, row: Sequence[int]) -> None:
        self._chunk.extend(row)
        if len(self._chunk) >= self.chunk_rows * self.width:
            self._fold()

    def _fold(self) -> None:
        rows = self.rows()
        self._totals += self.analysis.counts(rows)
        self._polarity += self.analysis.polarity(rows, self.n_actions)
        self._folded += len(self._chunk) // self.width if self.width else 0
        self._chunk = array("h")

    def __len__(self) -> int:
        return self._folded + (len(self._chunk) // self.width if self.width else 0)

    def rows(self) -> npt.NDArray[np.int16]:
        """The status rows not yet folded into the totals (the most recent states)."""
        flat = np.frombuffer(self._chunk, dtype=np.int16) if self._chunk else np.zeros(
            0, np.int16)
        return flat.reshape(-1, max(self.width, 1)).copy()

    def summaries(self) -> list[FunctionSummary]:
        counts = self._totals + self.analysis.counts(self.rows())
        return self.analysis.summaries(counts, len(self))

    def polarity(self) -> npt.NDArray[np.float64]:
        """(n_guides, n_actions) top-vote counts over every recorded state (a tie's share
        split over its actions)."""
        return self._polarity + self.analysis.polarity(self.rows(), self.n_actions)

    def state_dict(self) -> dict[str, Any]:
        return {"totals": self._totals.tolist(), "folded": self._folded, "rows": self.rows(),
                "polarity": self._polarity.tolist()}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        totals = np.asarray(state["totals"], dtype=np.int64)
        rows = np.asarray(state["rows"], dtype="<i2")
        if totals.shape != (self.width, N_COUNTS) or (rows.size and rows.shape[1] != self.width):
            raise ValueError(f"saved votes are for {totals.shape[0]} functions and features, "
                             f"this tutor has {self.width}; resume with the same rules")
        self._totals = totals
        self._folded = int(state["folded"])
        # (a state saved before polarity existed: its folded chunks' polarity is unknown)
        pol = np.asarray(state.get("polarity", np.zeros_like(self._polarity)), dtype=np.float64)
        if pol.size == 0 == self._polarity.size:
            pol = pol.reshape(self._polarity.shape)
        if pol.shape != self._polarity.shape:
            raise ValueError(f"saved polarity counts have shape {pol.shape}, this tutor has "
                             f"{self._polarity.shape} (guides, actions); resume with the same "
                             f"rules")
        self._polarity = pol
        self._chunk = array("h")
        self._chunk.frombytes(rows.tobytes())
