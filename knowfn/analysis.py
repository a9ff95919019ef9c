"""Analysis over recorded votes, separate from the ensemble (like Snorkel's ``LFAnalysis``).

The tutor appends one row of status codes per advised state to a :class:`VoteLog` (see
:mod:`knowfn.protocol` for the codes). :class:`VoteAnalysis` turns that matrix into the
report's coverage, overlaps, conflicts, undefined and faults columns, vectorised in numpy.
"""

from __future__ import annotations

from array import array
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from knowfn.protocol import FAULT, UNDEFINED


class VoteLog:
    """A growable (n_states, n_functions) int16 matrix of status codes, cheap to append to."""

    def __init__(self, n_functions: int):
        self.n_functions = n_functions
        self._data = array("h")

    def append(self, status: Sequence[int]) -> None:
        self._data.extend(status)

    def __len__(self) -> int:
        return len(self._data) // self.n_functions if self.n_functions else 0

    def matrix(self) -> npt.NDArray[np.int16]:
        flat = np.frombuffer(self._data, dtype=np.int16) if self._data else np.zeros(0, np.int16)
        return flat.reshape(-1, max(self.n_functions, 1)).copy()

    def load(self, matrix: npt.NDArray[np.integer]) -> None:
        m = np.asarray(matrix, dtype=np.int16)
        if m.size and (m.ndim != 2 or m.shape[1] != self.n_functions):
            raise ValueError(f"saved votes have shape {m.shape}, expected (n, {self.n_functions})")
        self._data = array("h", m.ravel().tolist())


@dataclass(frozen=True)
class FunctionSummary:
    """The vote-derived columns for one function."""

    coverage: float
    overlaps: float | None
    conflicts: float | None
    undefined: int
    faults: int


def _frac(x: npt.NDArray[np.bool_]) -> float:
    return float(x.mean()) if len(x) else 0.0


class VoteAnalysis:
    """Coverage, overlaps and conflicts from a status matrix.

    For a guide (status = its top action when it voted): *coverage* is the fraction of
    advised states where it voted, *overlaps* where it voted and another guide voted too,
    *conflicts* where another guide voted for a different top action. For a constrain
    (status = the number of actions it forbade): *coverage* is the fraction of states where
    it forbade something; overlaps and conflicts do not apply (None).
    """

    def __init__(self, matrix: npt.NDArray[np.integer], is_guide: Sequence[bool]):
        self.m = np.asarray(matrix)
        self.is_guide = np.asarray(is_guide, dtype=bool)

    def summaries(self) -> list[FunctionSummary]:
        m, n = self.m, len(self.m)
        g = m[:, self.is_guide] if n else np.zeros((0, int(self.is_guide.sum())), np.int16)
        voted = g >= 0
        n_voted = voted.sum(axis=1)
        out = []
        gi = 0
        for j, guide in enumerate(self.is_guide):
            col = m[:, j]
            undefined, faults = int((col == UNDEFINED).sum()), int((col == FAULT).sum())
            if not guide:
                cov = float((col > 0).mean()) if n else 0.0
                out.append(FunctionSummary(cov, None, None, undefined, faults))
                continue
            mine = voted[:, gi]
            overlaps = mine & (n_voted > 1)
            differs = voted & (g != g[:, [gi]])
            conflicts = mine & differs.any(axis=1)
            out.append(FunctionSummary(_frac(mine), _frac(overlaps), _frac(conflicts),
                                       undefined, faults))
            gi += 1
        return out
