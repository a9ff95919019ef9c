"""The report for a person: a compact terminal table, its legend, polarity and findings.

:class:`knowfn.report.AccuracyReport` holds every column (JSON, CSV, markdown and pandas show
them all); a terminal has 100 columns, so the table here shows a subset, with short headers
and percentages, and explains each shown column in one legend line under it. Columns empty
in every row (no ablation yet: no ``effect``; no handover yet: no ``own%``) are left out.
Then *findings*: sentences that say what the numbers mean, each from one rule below
(docs/report.md lists them, with their thresholds):

* the effect's interval excludes 0 → the rule lowers (or raises) the tutor's return;
* a guide's agreement interval lies below 1/2 → the agent contradicts it;
* a constrain forbids an action the agent has not tried enough for its Q to be informed →
  that Q is never learned (masked actions are never learned);
* a constrain blocks the agent's informed choice in over 1% of the feedback states;
* a function faulted; a guide never voted.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol

from knowfn.analysis import FEATURE

Row = Mapping[str, Any]


class AccuracyReport(Protocol):
    """What is read here of :class:`knowfn.report.AccuracyReport` (which imports this
    module, so it cannot be imported back)."""

    @property
    def rows(self) -> Sequence[Row]: ...

    @property
    def meta(self) -> Mapping[str, Any]: ...


def polarity_text(polarity: Mapping[str, float] | None) -> str:
    """``{"right": 0.62, "left": 0.38}`` → ``right 62% left 38%`` (the order given)."""
    return " ".join(f"{a} {100 * f:.0f}%" for a, f in (polarity or {}).items())
NAME_MAX = 24
"""Longer names are cut (with …) in the table; the findings name them in full."""
MASK_NOTE = ("masked actions are never learned: the agent never takes a forbidden action, so "
             "its Q-value is never trained; `knowfn eval RUN --no-masks` plays the learned "
             "policy without the constrain masks (the real test of what it learned)")


def _pct(x: Any) -> str:
    return "" if x is None else f"{100 * x:.0f}"


def _decimals(half: float) -> int:
    """Decimals that show one significant digit of ``half`` (0..4)."""
    if not half > 0 or not math.isfinite(half):
        return 2
    return min(4, max(0, -math.floor(math.log10(half))))


def _pm(v: Any, lo: Any, hi: Any) -> str:
    """``v ± half`` of the interval [lo, hi] (``v`` alone without one)."""
    if v is None:
        return ""
    if lo is None or hi is None:
        return f"{v:+.3g}"
    value, width = _pair(v, (hi - lo) / 2, "+")
    return f"{value}±{width}"


def _pair(v: float, half: float, sign: str = "") -> tuple[str, str]:
    """``v`` and the half-width of its interval, written alike wherever the report shows
    them (the table's cell and the finding): to one significant digit of the half-width
    below 10 (0.42, 0.05), to its tens (or hundreds...) above, with two significant digits
    of it (350, 120: one digit, 300 ± 100, would imply an interval that misses the real one)."""
    if half >= 10 and math.isfinite(half):
        place = 10 ** (math.floor(math.log10(half)) - 1)
        return (f"{round(v / place) * place:{sign}.0f}", f"{round(half / place) * place:.0f}")
    d = _decimals(half)
    return f"{v:{sign}.{d}f}", f"{half:.{d}f}"


def _agree(r: Row) -> str:
    a, lo, hi = r.get("policy_agreement"), r.get("agreement_lo"), r.get("agreement_hi")
    if a is None:
        return ""
    return f"{_pct(a)} [{_pct(lo)}–{_pct(hi)}]" if lo is not None and hi is not None \
        else _pct(a)


def _blocked(r: Row) -> str:
    if r.get("kind") != "constrain":
        return ""
    return f"{r.get('blocked') or 0}/{r.get('untried') or 0}"


def _num(x: Any, fmt: str) -> str:
    return "" if x is None else format(x, fmt)


def _weight(x: Any) -> str:
    return "" if x is None else f"{x:.2f}" if abs(x) < 100 else f"{x:.0f}"


#: (header, cell, legend): the terminal table's columns.
COLUMNS: tuple[tuple[str, Callable[[Row], str], str], ...] = (
    ("rule", lambda r: str(r["name"]), "the knowledge function (by effect, else by weight)"),
    ("kind", lambda r: "constr" if r.get("kind") == "constrain" else str(r.get("kind")),
     "guide (votes for actions) or constr (constrain: forbids actions)"),
    ("effect", lambda r: _pm(r.get("effect"), r.get("effect_lo"), r.get("effect_hi")),
     "tutor's return with the rule − without it (ablation.json) ± half its interval"),
    ("weight", lambda r: _weight(r.get("weight")),
     "effective weight in the tutor's vote: prior × trust"),
    ("trust", lambda r: _num(r.get("trust"), ".2f"),
     "learned accuracy factor p/p0 in [0, 2] (1 = neutral; weight / prior)"),
    ("agree%", _agree,
     "% of its evidence states where the agent's greedy action is its top action [90% CI]"),
    ("own%", lambda r: _pct(r.get("own_agreement")),
     "% of its states after the handover (tau = 0) where the agent took its action"),
    ("adv", lambda r: _pm(r.get("advantage"), r.get("advantage_lo"), r.get("advantage_hi")),
     "mean advantage of its vote under the agent's Q (Q units, >0 = better) ± 90% CI"),
    ("cover%", lambda r: _pct(r.get("coverage")),
     "% of advised states where it voted (guide) or forbade something (constrain)"),
    ("blk/untr", _blocked,
     "states where it forbade the agent's greedy action: informed Q / action untried"),
    ("faults", lambda r: _num(r.get("faults"), "d"),
     "states where it raised or returned something malformed (it abstained there)"),
)


#: column → (the legend's words for its interval, the row key that holds one): short runs
#: and missing ablations have no interval, and the legend then does not promise one.
_INTERVALS = {"effect": (" ± half its interval", "effect_lo"),
              "agree%": (" [90% CI]", "agreement_lo"),
              "adv": (" ± 90% CI", "advantage_lo")}


def _layout(grid: list[list[str]], width: int) -> list[str]:
    """Aligned lines (first two columns left, the rest right), two spaces between columns,
    one where two would not fit ``width``."""
    widths = [max(len(row[i]) for row in grid) for i in range(len(grid[0]))]
    for sep in ("  ", " "):
        lines = []
        for n, row in enumerate(grid):
            cells = [c.ljust(w) if i < 2 else c.rjust(w)
                     for i, (c, w) in enumerate(zip(row, widths, strict=True))]
            lines.append(sep.join(cells).rstrip())
            if n == 0:
                lines.append(sep.join("-" * w for w in widths))
        if max(map(len, lines)) <= width:
            break
    return lines


def _cut(name: str, limit: int = NAME_MAX) -> str:
    return name if len(name) <= limit else name[:limit - 1] + "…"


def function_table(rows: Sequence[Row], width: int) -> list[str]:
    """The table (names cut shorter where it would not fit ``width``) and one legend line
    per shown column."""
    shown = [c for i, c in enumerate(COLUMNS) if i < 2 or any(c[1](r) for r in rows)]
    cells = [[cell(r) for _, cell, _ in shown] for r in rows]
    for limit in (NAME_MAX, 20, 16, 12, 8):
        grid = [[h for h, _, _ in shown]] + [[_cut(c[0], limit), *c[1:]] for c in cells]
        lines = _layout(grid, width)
        if max(map(len, lines)) <= width:
            break
    pad = max(len(h) for h, _, _ in shown) + 2
    lines.append("")
    for h, _, legend in shown:
        suffix, bound = _INTERVALS.get(h, ("", ""))
        if suffix and not any(r.get(bound) is not None for r in rows):
            legend = legend.replace(suffix, "")  # no row shows one: promise none
        lines += textwrap.wrap(legend, width, initial_indent=h.ljust(pad),
                               subsequent_indent=" " * pad)
    if any(r.get("kind") == "constrain" for r in rows):
        lines += textwrap.wrap("note: " + MASK_NOTE, width, subsequent_indent="      ")
    return lines


def polarity_lines(rows: Sequence[Row], width: int) -> list[str]:
    """What each function votes for (guides) or forbids (constrains), % of its states."""
    have = [r for r in rows if r.get("polarity")]
    if not have:
        return []
    pad = min(NAME_MAX, max(len(str(r["name"])) for r in have)) + 4
    out = ["", "polarity (the actions each rule votes for, or forbids; % of its states)"]
    for r in have:
        text = ("forbids " if r.get("kind") == "constrain" else "") + polarity_text(
            r["polarity"])
        out += textwrap.wrap(text, width, initial_indent=("  " + _cut(str(r["name"]))).ljust(
            pad), subsequent_indent=" " * pad)
    return out


def findings(report: AccuracyReport) -> list[str]:
    """Sentences saying what the numbers mean (module docstring; docs/report.md)."""
    meta = report.meta
    out: list[str] = []
    taken = meta.get("taken") if isinstance(meta.get("taken"), Mapping) else None
    if not int(meta.get("evidence_steps") or 0):
        taken = None  # no agent gave Q-values (the tutor alone played): nothing was "tried"
    need = meta.get("informed_min")
    feedback = int(meta.get("feedback") or 0)
    advised = int(meta.get("advised") or 0)
    raised = meta.get("condition_errors")
    raised = raised if isinstance(raised, Mapping) else {}
    faults = meta.get("fault_messages")
    faults = faults if isinstance(faults, Mapping) else {}
    feature_faults = any(r.get("kind") == FEATURE and r.get("faults") for r in report.rows)
    for r in report.rows:
        if r.get("kind") == FEATURE:
            if r.get("faults"):
                first = _first(faults.get("feature:" + str(r["name"])))
                out.append(f"feature `{r['name']}` raised in {r['faults']} states"
                           f"{' (' + first[0] + ')' if first else ''}: the rules that read it "
                           f"(directly or through other features) abstain there")
            continue
        errors = raised.get(r["name"])
        errors = errors if isinstance(errors, Mapping) else None
        out += _effect_finding(r) + _guide_findings(r, advised, errors, feature_faults)
        said = r.get("kind") == "guide" and advised and not r.get("coverage")  # (never voted)
        if errors is not None and not said:
            out.append(f"`{r['name']}`'s condition raised in {errors.get('states')} of its "
                       f"{r.get('undefined')} undefined states (first: {errors.get('first')}); "
                       f"fix or guard it")
        if r.get("kind") == "constrain":
            out += _constrain_findings(r, taken, need, feedback)
        if r.get("faults"):
            parts = [f"{100 * r['faults'] / advised:.1f}% of advised states"] if advised else []
            parts += _first(faults.get(r["name"]))
            share = f" ({'; '.join(parts)})" if parts else ""
            out.append(f"`{r['name']}` faulted in {r['faults']} states{share}: it abstains "
                       f"there (warned once for each kind); Tutor(strict=True) raises at the "
                       f"first fault")
    return out


def _first(messages: object) -> list[str]:
    """["first: raised KeyError(0); returned something malformed: ..."] — each kind of
    fault's first message, as the tutor kept them (``meta["fault_messages"]``), or []."""
    if not isinstance(messages, list) or not messages:
        return []
    return [f"first: {'; '.join(str(m) for m in messages)}"]


def _effect_finding(r: Row) -> list[str]:
    e, lo, hi = r.get("effect"), r.get("effect_lo"), r.get("effect_hi")
    if e is None or lo is None or hi is None or lo <= 0 <= hi:
        return []
    size, half = _pair(abs(e), (hi - lo) / 2)
    if hi < 0:
        return [f"`{r['name']}` lowers the tutor's return by {size} ± {half}: "
                f"consider removing it"]
    return [f"`{r['name']}` raises the tutor's return by {size} ± {half}"]


def _guide_findings(r: Row, advised: int, errors: Mapping[str, Any] | None = None,
                    feature_faults: bool = False) -> list[str]:
    if r.get("kind") != "guide":
        return []
    out = []
    a, hi = r.get("policy_agreement"), r.get("agreement_hi")
    if a is not None and hi is not None and hi < 0.5:
        out.append(f"`{r['name']}` is contradicted by the agent in {100 * (1 - a):.0f}% of its "
                   f"states (agreement {_pct(a)}%, 90% CI {_pct(r.get('agreement_lo'))}–"
                   f"{_pct(hi)}%; trust {_num(r.get('trust'), '.2f')})")
    if advised and not r.get("coverage"):
        why, fix = "", "check its condition"
        if int(r.get("faults") or 0) >= advised:  # (its own fault, said below, is the cause)
            why, fix = " (it faulted in every one)", "fix the fault below"
        elif r.get("undefined") and errors is not None:
            why = (f" (undefined in {r['undefined']}: its condition raised in "
                   f"{errors.get('states')} of them; first: {errors.get('first')})")
        elif r.get("undefined") and feature_faults:
            why = (f" (undefined in {r['undefined']}: a value it reads was missing, a None "
                   f"feature or NaN, or a feature it reads raised there)")
            fix = "check its condition and the features' findings"
        elif r.get("undefined"):
            why = (f" (undefined in {r['undefined']}: a value it reads was missing, a None "
                   f"feature or NaN)")
        out.append(f"`{r['name']}` never voted in {advised} advised states{why}: {fix}")
    return out


def _constrain_findings(r: Row, taken: Mapping[str, Any] | None, need: Any,
                        feedback: int) -> list[str]:
    out = []
    never = []
    blocked = int(r.get("blocked") or 0)
    if taken is not None and isinstance(need, int):
        # (blocked > 0: some action it forbids was informed when it was forbidden — tried
        # enough then; it excuses an action tried a few times, never one tried 0 times)
        never = [a for a in (r.get("polarity") or {}) if int(taken.get(a, 0)) < need
                 and not (blocked and int(taken.get(a, 0)))]
    if never:
        counts = [int(taken.get(a, 0)) if taken else 0 for a in never]
        what = ", ".join(f"{a} (taken {k}×)" for a, k in zip(never, counts, strict=True))
        rarely = f"(fewer than the {need} times an action's Q needs)"
        tried, learned = (("never tried", "never") if not any(counts) else
                          (f"tried too rarely {rarely}", "hardly") if all(counts) else
                          (f"never or too rarely tried {rarely}", "hardly or never"))
        out.append(f"`{r['name']}` forbids an action the agent {tried}: {what}: its Q is "
                   f"{learned} learned (masked actions are never learned; `knowfn eval "
                   f"--no-masks` plays without the masks)")
    elif r.get("untried"):  # (the action was tried later: only early states were uninformed)
        out.append(f"`{r['name']}` forbade the agent's greedy action in {r['untried']} states "
                   f"before that action's Q was informed (tried too rarely then to say what "
                   f"the ban cost)")
    if feedback and blocked > 0.01 * feedback:
        out.append(f"`{r['name']}` forbade the action the agent wanted, and had tried, in "
                   f"{blocked} states ({100 * blocked / feedback:.0f}% of feedback): its Q "
                   f"disagrees with the rule there")
    return out


def meta_parts(meta: Mapping[str, Any]) -> list[str]:
    """The run's counts, ``name=value`` each, as every text format shows them (the table and
    markdown alike): the usual counts first, None left out, the actions as a list."""
    keys = ("advised", "no_advice", "all_forbidden", "feedback", "evidence_steps",
            "dropped_q", "handover_feedback")
    parts = [f"{k}={meta[k]}" for k in keys if meta.get(k) is not None]
    parts += [f"{k}={v}" for k, v in meta.items() if k not in keys and k != "informed_min"
              and v is not None and not isinstance(v, Mapping | list)]
    if isinstance(meta.get("actions"), list):
        parts.append("actions=" + ",".join(map(str, meta["actions"])))
    return parts


def _meta_lines(meta: Mapping[str, Any], width: int) -> list[str]:
    parts = meta_parts(meta)
    return textwrap.wrap(", ".join(parts), width) if parts else []


def feature_lines(rows: Sequence[Row], width: int, shown: bool) -> list[str]:
    """The features' own short table (``shown``), else one line saying how to see it."""
    feats = [r for r in rows if r.get("kind") == FEATURE]
    if not feats:
        return []
    if not shown:
        return ["", f"{len(feats)} features not shown (knowfn report --features; "
                    f"report.to_table(features=True))"]
    grid = [["feature", "", "defined%", "undefined", "faults"]]
    grid += [[_cut(str(r["name"])), "", _pct(r.get("coverage")), str(r.get("undefined") or 0),
              str(r.get("faults") or 0)] for r in feats]
    return ["", *_layout(grid, width), *textwrap.wrap(
        "defined% = % of advised states where the feature was not None; undefined = states "
        "where it was None; faults = where it raised", width)]


def terminal_report(report: AccuracyReport, *, features: bool, width: int) -> str:
    rows = [r for r in report.rows if r.get("kind") != FEATURE]
    out = function_table(rows, width) if rows else ["(no knowledge functions)"]
    out += polarity_lines(rows, width)
    found = findings(report)
    if found:
        out += ["", "findings"]
        for f in found:
            out += textwrap.wrap(f, width, initial_indent="- ", subsequent_indent="  ")
    out += feature_lines(report.rows, width, features)
    meta = _meta_lines(report.meta, width)
    return "\n".join(out + (["", *meta] if meta else []))
