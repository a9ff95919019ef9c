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

The agent's view (formulas in :mod:`knowfn.accuracy`): ``trust`` the learned factor
(weight / prior, prior-free); ``agreement_lo/hi`` and ``advantage_lo/hi`` 90% batch-means
intervals (None before two blocks of evidence); ``own_agreement`` the fraction of the guide's
states after the handover (tau = 0) where the agent took its action; ``untried`` (constrains)
the states where it forbade the agent's greedy action while that action was not yet informed
(``blocked`` now counts only the informed ones); ``polarity`` a mapping action → fraction of
the function's states where that action was its top vote (guides) or was forbidden
(constrains). ``effect``, ``effect_lo``, ``effect_hi``: the measured effect of the rule on
the tutor's return (with it − without it, from a run folder's ``ablation.json``; see
:func:`attach_effects`). Rows: functions first — by effect when known, else by weight,
descending — then features. docs/report.md defines every column, the terminal legend and
the findings.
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
from knowfn.report_text import polarity_text, terminal_report

if TYPE_CHECKING:
    import numpy.typing as npt

    from knowfn.accuracy import AccuracyTracker
    from knowfn.core import KnowledgeFunction

TABLE_WIDTH = 100
"""The terminal report's width (a Breakout run's report fits it, legend included)."""

COLUMNS: tuple[str, ...] = (
    "name", "kind", "coverage", "overlaps", "conflicts", "undefined", "faults", "followed",
    "policy_agreement", "advantage", "weight", "blocked", "prior", "evidence", "overruled",
    "us_per_call", "trust", "agreement_lo", "agreement_hi", "advantage_lo", "advantage_hi",
    "own_agreement", "polarity", "untried", "effect", "effect_lo", "effect_hi",
)
_FRACTIONS = {"coverage", "overlaps", "conflicts", "policy_agreement", "agreement_lo",
              "agreement_hi", "own_agreement"}
_COUNTS = {"undefined", "faults", "followed", "blocked", "evidence", "overruled", "untried"}
"""The columns that count states: whole numbers (a report.json read back is checked)."""


def _cell(key: str, value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, Mapping):
        return polarity_text(value)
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
            w.writerow({k: "" if r.get(k) is None else polarity_text(r[k]) if isinstance(
                r[k], Mapping) else r[k] for k in COLUMNS})
        return buf.getvalue()

    def _grid(self) -> list[list[str]]:
        return [list(COLUMNS)] + [[_cell(k, r.get(k)) for k in COLUMNS] for r in self.rows]

    def _meta_line(self) -> str:
        """The run's counts as the terminal table shows them (one line, unwrapped)."""
        from knowfn.report_text import meta_parts

        return ", ".join(meta_parts(self.meta))

    def to_markdown(self) -> str:
        grid = [[c.replace("|", "\\|") for c in row] for row in self._grid()]  # (a|b: a cell)
        lines = ["| " + " | ".join(grid[0]) + " |",
                 "|" + "|".join("---" if i < 2 else "---:" for i in range(len(COLUMNS))) + "|"]
        lines += ["| " + " | ".join(row) + " |" for row in grid[1:]]
        if self.meta:
            lines += ["", self._meta_line()]
        return "\n".join(lines) + "\n"

    def to_table(self, *, features: bool = False, width: int = TABLE_WIDTH) -> str:
        """The terminal report: a compact table of the functions, a one-line legend per
        shown column, polarity, findings in words and the run's counts, within ``width``
        columns; ``features=True`` adds the features' own table (else one line about them)."""
        return terminal_report(self, features=features, width=width)

    def __str__(self) -> str:
        return self.to_table()

    def to_pandas(self) -> Any:
        """A ``pandas.DataFrame`` with one row per record and every column (``polarity``
        stays a dict); ``meta`` goes to ``DataFrame.attrs``."""
        import importlib

        try:
            pd = importlib.import_module("pandas")  # optional: pip install pandas
        except ImportError:
            raise KnowfnError("AccuracyReport.to_pandas() needs pandas, which is not "
                              "installed: pip install pandas (or use to_records(), to_csv() "
                              "or to_json(), which need nothing)") from None
        df = pd.DataFrame(self.to_records(), columns=list(COLUMNS))
        df.attrs.update(dict(self.meta))
        return df

    def sorted(self) -> AccuracyReport:
        """Functions first — by effect (descending) where known, then by weight
        (descending), constrains after guides, ties in listed order — then features."""
        def key(r: Mapping[str, Any]) -> tuple[int, int, float, int, float]:
            e, w = r.get("effect"), r.get("weight")
            return (r.get("kind") == FEATURE, e is None, -(e or 0.0), w is None, -(w or 0.0))
        return AccuracyReport(tuple(sorted(self.rows, key=key)), self.meta)

    def as_shown(self, run_dir: str | Path) -> AccuracyReport:
        """This report as ``knowfn report`` shows a run folder's: with the effects of its
        ablation.json (when it fits the run; see :func:`load_effects`), sorted by them —
        what the folder's report.md holds (report.json keeps the tutor's rows as they are)."""
        return load_effects(self, run_dir)[0].sorted()

    def row(self, name: str) -> dict[str, Any]:
        for r in self.rows:
            if r["name"] == name:
                return dict(r)
        raise KeyError(f"no row {name!r}; the report has {[r['name'] for r in self.rows]}")

    def format(self, fmt: str) -> str:
        """``table`` | ``markdown`` | ``json`` | ``csv``."""
        render = {"table": lambda: self.to_table() + "\n", "markdown": self.to_markdown,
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
        problem = _record_problem(rows, meta)
        if problem is not None:
            raise KnowfnError(f"{source}: {problem}; the file was edited or damaged (training "
                              f"or `knowfn eval` writes it again)")
        return cls.from_records(rows, meta)

    @classmethod
    def load(cls, path: str | Path) -> AccuracyReport:
        p = Path(path)
        try:
            text = p.read_text(encoding="utf-8")
        except UnicodeDecodeError as exc:
            raise KnowfnError(f"{p}: damaged, not UTF-8 text (byte {exc.start}); restore it "
                              f"from a copy (knowfn train writes it at each checkpoint and "
                              f"at the end of a run)") from None
        return cls.from_json(text, source=str(p))

    def save(self, path: str | Path) -> None:
        """Write JSON atomically (temp file + rename) so a crash never leaves half a report."""
        from knowfn.runs.atomic import atomic_write

        atomic_write(path, self.to_json() + "\n")


KINDS = ("guide", "constrain", "feature")
"""The ``kind`` of a report row."""
_META_COUNTS = ("advised", "no_advice", "all_forbidden", "feedback", "evidence_steps",
                "dropped_q", "informed_min", "handover_feedback")


def _record_problem(rows: Sequence[Mapping[str, Any]], meta: Any) -> str | None:
    """What in a report file's rows or meta has the wrong type, or None — so that a damaged
    report.json is one line naming the row and field, not a format error in the table code.
    Unknown keys are allowed (a newer knowfn may add columns)."""
    for i, row in enumerate(rows):
        where = f"rows[{i}]" + (f" ({row['name']!r})" if isinstance(row.get("name"), str)
                                else "")
        if not isinstance(row.get("name"), str):
            return f"{where}: 'name' must be a string, got {row.get('name')!r}"
        if row.get("kind") not in KINDS:
            return f"{where}: 'kind' must be one of {', '.join(KINDS)}, got {row.get('kind')!r}"
        for key in COLUMNS[2:]:
            value = row.get(key)
            if value is None:
                continue
            if key == "polarity":
                if not (isinstance(value, Mapping) and all(
                        isinstance(a, str) and _number(v) is not None for a, v in value.items())):
                    return f"{where}: 'polarity' must map action names to numbers, got {value!r}"
            elif _number(value) is None:
                return f"{where}: {key!r} must be a finite number or null, got {value!r}"
            elif key in _COUNTS and not _whole(value):
                return f"{where}: {key!r} counts states: a whole number or null, got {value!r}"
    if not isinstance(meta, Mapping):
        return f"'meta' must be an object, got {meta!r}"
    for key in _META_COUNTS:
        value = meta.get(key)
        if value is not None and not (isinstance(value, int) and not isinstance(value, bool)):
            return f"meta.{key} must be a whole number or null, got {value!r}"
    taken, actions = meta.get("taken"), meta.get("actions")
    if taken is not None and not (isinstance(taken, Mapping) and all(
            isinstance(a, str) and _whole(n) for a, n in taken.items())):
        return f"meta.taken must map action names to whole numbers, got {taken!r}"
    if actions is not None and not (isinstance(actions, list)
                                    and all(isinstance(a, str) for a in actions)):
        return f"meta.actions must be a list of action names, got {actions!r}"
    return None


def _whole(value: Any) -> bool:
    """An int (not a bool), or a float with no fractional part (JSON may write 3.0)."""
    if isinstance(value, bool):
        return False
    return isinstance(value, int) or (isinstance(value, float) and value.is_integer())


def _fractions(counts: Sequence[float], total: float, actions: Sequence[str]
               ) -> dict[str, float] | None:
    """Polarity: action → count / total, largest first, zero counts left out (a guide's
    counts may be fractional: a tie's state is split over its actions)."""
    if total <= 0:
        return None
    pairs = sorted(((a, float(c)) for a, c in zip(actions, counts, strict=True) if c),
                   key=lambda p: -p[1])
    return {a: c / total for a, c in pairs}


def tutor_report(functions: Sequence[KnowledgeFunction], feature_names: Sequence[str],
                 summaries: Sequence[Any], tracker: AccuracyTracker,
                 weights: Mapping[str, float], overruled: Sequence[int],
                 us_per_call: Sequence[float | None], meta: Mapping[str, Any], *,
                 polarity: npt.NDArray[Any] | None = None,
                 forbade: Mapping[str, Sequence[int]] | None = None) -> AccuracyReport:
    """The report of a tutor: one row per function, then one per feature, from the vote
    log's ``summaries`` (functions first, in order, then features) and the accuracy
    ``tracker``; ``weights`` are the guides' effective weights; ``polarity`` the guides'
    top-vote counts (guides in order × actions) and ``forbade`` the constrains' per-action
    ban counts. Rows sorted (:meth:`AccuracyReport.sorted`)."""
    rows: list[dict[str, Any]] = []
    nf = len(functions)
    actions = list(meta.get("actions", []))
    advised = int(meta.get("advised", 0))
    gi = 0
    for i, (f, s) in enumerate(zip(functions, summaries[:nf], strict=True)):
        row: dict[str, Any] = {"name": f.name, "kind": f.kind.value, "coverage": s.coverage,
                               "overlaps": s.overlaps, "conflicts": s.conflicts,
                               "undefined": s.undefined, "faults": s.faults,
                               "us_per_call": us_per_call[i]}
        if f.is_guide:
            g = tracker.guides[f.name]
            n = g.evidence_n
            ai, vi = g.agreement_interval(), g.advantage_interval()
            row.update(followed=g.followed,
                       policy_agreement=g.agree_sum / n if n else None,
                       advantage=g.adv_sum / n if n else None,
                       weight=weights[f.name], prior=f.weight, evidence=n,
                       trust=tracker.trust(f.name),
                       agreement_lo=ai[0] if ai else None, agreement_hi=ai[1] if ai else None,
                       advantage_lo=vi[0] if vi else None, advantage_hi=vi[1] if vi else None,
                       own_agreement=g.own_agree / g.own_n if g.own_n else None)
            if polarity is not None and len(actions):
                counts = [float(x) for x in polarity[gi]]
                row["polarity"] = _fractions(counts, sum(counts), actions)
            gi += 1
        else:
            row.update(blocked=tracker.constrains[f.name], overruled=overruled[i],
                       untried=tracker.untried.get(f.name, 0))
            if forbade is not None and f.name in forbade and actions:
                row["polarity"] = _fractions(forbade[f.name], round((s.coverage or 0.0) * advised),
                                             actions)
        rows.append(row)
    for j, (name, s) in enumerate(zip(feature_names, summaries[nf:], strict=True)):
        rows.append({"name": name, "kind": FEATURE, "coverage": s.coverage,
                     "undefined": s.undefined, "faults": s.faults,
                     "us_per_call": us_per_call[nf + j]})
    return AccuracyReport.from_records(rows, dict(meta)).sorted()


# ----------------------------------------------------------------------------- ablation
ABLATION_FILE = "ablation.json"


def _number(x: Any) -> float | None:
    return float(x) if isinstance(x, int | float) and not isinstance(x, bool) and \
        math.isfinite(x) else None


def attach_effects(report: AccuracyReport, ablation: Any, *,
                   source: str = ABLATION_FILE) -> AccuracyReport:
    """``report`` with ``effect``, ``effect_lo``, ``effect_hi`` filled from an ablation
    (the JSON object of ``ablation.json``: ``{"kind": "knowfn-ablation", "version": 1,
    "baseline": {...}, "rules": [{"name", "effect", "lo", "hi", ...}], ...}``), re-sorted, and
    the ablation's run-level facts in ``meta["ablation"]``. Tolerant: unknown keys are
    ignored, a rule the report lacks is left out, a missing or non-numeric number is None;
    anything that is not an ablation at all is a KnowfnError naming ``source``."""
    if not isinstance(ablation, Mapping) or not isinstance(ablation.get("rules"), list) or \
            ablation.get("kind", "knowfn-ablation") != "knowfn-ablation":
        raise KnowfnError(f"{source}: not a knowfn ablation (expected a JSON object with "
                          f"\"kind\": \"knowfn-ablation\" and a \"rules\" list, as "
                          f"`knowfn play --ablate` writes)")
    effects: dict[str, tuple[float | None, float | None, float | None]] = {}
    for r in ablation["rules"]:
        if isinstance(r, Mapping) and isinstance(r.get("name"), str):
            effects[r["name"]] = _effect(r)
    rows = []
    for row in report.rows:
        e = effects.get(row["name"]) if row.get("kind") != FEATURE else None
        rows.append({**row, "effect": e[0], "effect_lo": e[1], "effect_hi": e[2]} if e
                    else dict(row))
    facts = {k: ablation[k] for k in ("method", "env", "episodes", "seeds", "sticky",
                                      "baseline") if k in ablation}
    return AccuracyReport(tuple(rows), {**report.meta, "ablation": facts}).sorted()


def _effect(r: Mapping[str, Any]) -> tuple[float | None, float | None, float | None]:
    """(effect, lo, hi) of an ablation row; all None where the numbers contradict each
    other (an interval that does not hold its effect: a damaged row, reported as one)."""
    effect, lo, hi = _number(r.get("effect")), _number(r.get("lo")), _number(r.get("hi"))
    if effect is not None and lo is not None and hi is not None and not lo <= effect <= hi:
        return None, None, None
    return effect, lo, hi


def load_effects(report: AccuracyReport, run_dir: str | Path) -> tuple[AccuracyReport,
                                                                       str | None]:
    """``report`` with the effects of ``RUN_DIR/ablation.json`` when the file exists, and a
    line saying why they are missing when it cannot be read (the report stands without)."""
    path = Path(run_dir) / ABLATION_FILE
    if not path.is_file():
        return report, None
    try:
        ablation = json.loads(path.read_text(encoding="utf-8"))
        attached = attach_effects(report, ablation, source=str(path))
    except KnowfnError as exc:  # (its message names the file)
        return report, f"rule effects: not shown, {exc}"
    except (OSError, ValueError) as exc:
        return report, f"rule effects: not shown, {path}: {exc}"
    why = _mismatch(report, ablation, run_dir)
    if why is not None:
        return report, f"rule effects: not shown, {path}: {why}"
    names = {r["name"] for r in report.rows}
    damaged = [r["name"] for r in ablation["rules"] if isinstance(r, Mapping)
               and isinstance(r.get("name"), str) and r["name"] in names
               and _effect(r)[0] is None]
    return attached, (f"rule effects: {path}: no numbers for {', '.join(map(str, damaged))} "
                      f"(damaged rows, left out)" if damaged else None)


def _mismatch(report: AccuracyReport, ablation: Mapping[str, Any],
              run_dir: str | Path) -> str | None:
    """Why an ablation.json is not this run's (another env, other rules, a subset of them,
    none of its rules), or None."""
    from knowfn.runs.folder import RunError, RunFolder

    try:
        info = RunFolder(run_dir).info()
    except RunError:
        info = {}
    env, own = info.get("env"), info.get("rules_sha256")
    played = ablation.get("env")
    if isinstance(env, str) and isinstance(played, str) and played != env:
        return (f"it was played on {played}, this run trained on {env} (knowfn play "
                f"--env {env} --ablate --save {run_dir}/ measures this run's rules)")
    measured = ablation.get("rules_sha256")
    if isinstance(measured, str) and isinstance(own, str) and measured != own:
        return ("it measured other rules than this run trained with (their sha256 differ); "
                f"knowfn play --rules <the run's rule file> --ablate --save {run_dir}/ "
                f"measures this run's")
    only = ablation.get("only")
    if only is not None:
        listed = ",".join(map(str, only)) if isinstance(only, list) else str(only)
        return (f"it measured a subset of the rules (--only {listed}); an effect within a "
                f"subset is not its effect within the run's rules")
    names = {r["name"] for r in report.rows if r.get("kind") != FEATURE}
    theirs = [r["name"] for r in ablation["rules"]
              if isinstance(r, Mapping) and isinstance(r.get("name"), str)]
    if theirs and not names & set(theirs):
        return (f"none of its rules ({', '.join(map(str, theirs[:5]))}) is one of this run's; "
                f"it measured other rules")
    return None
