"""The accuracy report: one row per knowledge function, the same columns in every format.

Columns (the design contracts; README, "The report"): ``coverage``, ``overlaps`` and
``conflicts`` are fractions 0..1 of advised states; ``undefined``, ``faults``, ``followed``
and ``blocked`` are counts;
``policy_agreement`` is the fraction of evidence states where the guide's top action was
the agent's greedy action; ``advantage`` the mean advantage of its vote under the agent's Q
(Q units; > 0 = better than the average allowed action); ``weight`` the effective weight
(``prior`` × learned accuracy factor); ``evidence`` the number of states with Q-values that
informed it; ``overruled`` (constrains) the states where the constrain was skipped because,
together with the constrains listed before it, it would have forbidden every action (see
:mod:`knowfn.tutor`); ``us_per_call`` the mean wall time of one call in microseconds, filled
only by ``tutor.report(timing=True)`` — timings differ from run to run, and a report is
otherwise a deterministic artefact (same seed, same report; a resumed run's report equals
the uninterrupted run's). Columns that do not apply to a kind are empty (None). Rows of
kind ``feature`` follow the functions: *coverage* is the fraction of advised states where
the feature was defined, *undefined* the states where it was None, *faults* the states
where it raised.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from knowfn.analysis import FEATURE
from knowfn.errors import KnowfnError

if TYPE_CHECKING:
    from knowfn.accuracy import AccuracyTracker
    from knowfn.core import KnowledgeFunction

COLUMNS: tuple[str, ...] = (
    "name", "kind", "coverage", "overlaps", "conflicts", "undefined", "faults", "followed",
    "policy_agreement", "advantage", "weight", "blocked", "prior", "evidence", "overruled",
    "us_per_call",
)
_FRACTIONS = {"coverage", "overlaps", "conflicts", "policy_agreement"}


def _cell(key: str, value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        return f"{value:.3f}" if key in _FRACTIONS else f"{value:.4g}"
    return str(value)


@dataclass(frozen=True)
class AccuracyReport:
    """Rows (dicts keyed by :data:`COLUMNS`) plus run-level facts in ``meta``."""

    rows: tuple[dict[str, Any], ...]
    meta: Mapping[str, Any] = field(default_factory=dict)

    def to_records(self) -> list[dict[str, Any]]:
        return [dict(r) for r in self.rows]

    def to_json(self, indent: int | None = 2) -> str:
        """Strict JSON: non-finite numbers become null (never NaN/Infinity)."""
        def clean(v: Any) -> Any:
            if isinstance(v, float) and not math.isfinite(v):
                return None
            if isinstance(v, dict):
                return {k: clean(x) for k, x in v.items()}
            if isinstance(v, list):
                return [clean(x) for x in v]
            return v
        return json.dumps(clean({"columns": list(COLUMNS), "meta": dict(self.meta),
                                 "rows": self.to_records()}), indent=indent, allow_nan=False)

    def to_csv(self) -> str:
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=list(COLUMNS), lineterminator="\n")
        w.writeheader()
        for r in self.rows:
            w.writerow({k: "" if r.get(k) is None else r.get(k) for k in COLUMNS})
        return buf.getvalue()

    def _grid(self) -> list[list[str]]:
        return [list(COLUMNS)] + [[_cell(k, r.get(k)) for k in COLUMNS] for r in self.rows]

    def _meta_line(self) -> str:
        return ", ".join(f"{k}={v}" for k, v in self.meta.items() if not isinstance(v, dict))

    def to_markdown(self) -> str:
        grid = self._grid()
        lines = ["| " + " | ".join(grid[0]) + " |",
                 "|" + "|".join("---" if i < 2 else "---:" for i in range(len(COLUMNS))) + "|"]
        lines += ["| " + " | ".join(row) + " |" for row in grid[1:]]
        if self.meta:
            lines += ["", self._meta_line()]
        return "\n".join(lines) + "\n"

    def __str__(self) -> str:
        grid = self._grid()
        widths = [max(len(row[i]) for row in grid) for i in range(len(COLUMNS))]
        out = []
        for n, row in enumerate(grid):
            cells = [c.ljust(w) if i < 2 else c.rjust(w) for i, (c, w) in
                     enumerate(zip(row, widths, strict=True))]
            out.append("  ".join(cells).rstrip())
            if n == 0:
                out.append("  ".join("-" * w for w in widths))
        if self.meta:
            out.append(self._meta_line())
        return "\n".join(out)

    def row(self, name: str) -> dict[str, Any]:
        for r in self.rows:
            if r["name"] == name:
                return dict(r)
        raise KeyError(f"no row {name!r}; the report has {[r['name'] for r in self.rows]}")

    def format(self, fmt: str) -> str:
        """``table`` | ``markdown`` | ``json`` | ``csv``."""
        render = {"table": lambda: str(self) + "\n", "markdown": self.to_markdown,
                  "json": lambda: self.to_json() + "\n", "csv": self.to_csv}
        if fmt not in render:
            raise KnowfnError(f"unknown report format {fmt!r}; use one of {sorted(render)}")
        return render[fmt]()

    @classmethod
    def from_records(cls, rows: Sequence[Mapping[str, Any]],
                     meta: Mapping[str, Any] | None = None) -> AccuracyReport:
        return cls(tuple({k: r.get(k) for k in COLUMNS} for r in rows), dict(meta or {}))

    @classmethod
    def from_json(cls, text: str, *, source: str = "<json>") -> AccuracyReport:
        try:
            data = json.loads(text)
            rows, meta = data["rows"], data.get("meta", {})
            if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
                raise TypeError("'rows' must be a list of objects")
        except (ValueError, KeyError, TypeError) as exc:
            raise KnowfnError(f"{source}: not a knowfn report ({exc}); expected the JSON "
                              f"written by AccuracyReport.to_json()") from None
        return cls.from_records(rows, meta)

    @classmethod
    def load(cls, path: str | Path) -> AccuracyReport:
        p = Path(path)
        return cls.from_json(p.read_text(encoding="utf-8"), source=str(p))

    def save(self, path: str | Path) -> None:
        """Write JSON atomically (temp file + rename) so a crash never leaves half a report."""
        from knowfn.runs.atomic import atomic_write

        atomic_write(path, self.to_json() + "\n")


def tutor_report(functions: Sequence[KnowledgeFunction], feature_names: Sequence[str],
                 summaries: Sequence[Any], tracker: AccuracyTracker,
                 weights: Mapping[str, float], overruled: Sequence[int],
                 us_per_call: Sequence[float | None], meta: Mapping[str, Any]
                 ) -> AccuracyReport:
    """The report of a tutor: one row per function, then one per feature, from the vote
    log's ``summaries`` (functions first, in order, then features) and the accuracy
    ``tracker``; ``weights`` are the guides' effective weights."""
    rows: list[dict[str, Any]] = []
    nf = len(functions)
    for i, (f, s) in enumerate(zip(functions, summaries[:nf], strict=True)):
        row: dict[str, Any] = {"name": f.name, "kind": f.kind.value, "coverage": s.coverage,
                               "overlaps": s.overlaps, "conflicts": s.conflicts,
                               "undefined": s.undefined, "faults": s.faults,
                               "us_per_call": us_per_call[i]}
        if f.is_guide:
            g = tracker.guides[f.name]
            row.update(followed=g.followed,
                       policy_agreement=g.agree_sum / g.evidence_n if g.evidence_n else None,
                       advantage=g.adv_sum / g.evidence_n if g.evidence_n else None,
                       weight=weights[f.name], prior=f.weight, evidence=g.evidence_n)
        else:
            row.update(blocked=tracker.constrains[f.name], overruled=overruled[i])
        rows.append(row)
    for j, (name, s) in enumerate(zip(feature_names, summaries[nf:], strict=True)):
        rows.append({"name": name, "kind": FEATURE, "coverage": s.coverage,
                     "undefined": s.undefined, "faults": s.faults,
                     "us_per_call": us_per_call[nf + j]})
    return AccuracyReport.from_records(rows, dict(meta))
