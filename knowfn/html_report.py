"""The run's HTML report: one self-contained page a person opens in a browser.

``write_html(run_dir)`` writes ``report.html`` into a run folder: the run's facts (env,
steps, rules file and hash), the accuracy report's rule table (rules first, features in a
table of their own), each guide's learned weight over training and the training-return
curve, both as inline SVG drawn here. The page has no script, no external file, font or
request (a Content-Security-Policy forbids them), so it opens offline, from a mail
attachment or a CI artefact, exactly as written. Every string from the run (rule names,
labels, report cells) is escaped, and control characters (ANSI escapes) are shown as
``\\x1b``, so a rule named ``<script>`` is text, never markup.

Torch-free (floor 1): reads the folder through :mod:`knowfn.runs` and the report through
:class:`knowfn.report.AccuracyReport`; only the standard library and numpy.
"""

from __future__ import annotations

import html
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from knowfn.report import AccuracyReport, load_effects
from knowfn.runs.atomic import atomic_write
from knowfn.runs.folder import REPORT_HTML, RunError, RunFolder

__all__ = ["render_html", "write_html"]

Series = tuple[str, Sequence[tuple[float, float | None]]]
"""One plotted line: its name and (x, y) points; a None y breaks the line there."""

_CONTROL = re.compile(r"[\x00-\x08\x0b-\x1f\x7f-\x9f]")
_PALETTE = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#e377c2",
            "#7f7f7f", "#bcbd22", "#17becf")
_FACTS = (("label", "label"), ("env", "env"), ("status", "status"), ("seed", "seed"),
          ("steps_done", "steps done"), ("total_steps", "total steps"),
          ("rules_file", "rules file"), ("rules_sha256", "rules sha256"),
          ("created", "created"), ("updated", "updated"))
_CSS = """
body{font:14px/1.45 system-ui,-apple-system,"Segoe UI",sans-serif;margin:2em auto;
max-width:1400px;padding:0 1em;color:#222;background:#fff}
h1{font-size:1.5em;margin-bottom:.2em}h2{font-size:1.15em;margin-top:1.6em}
table{border-collapse:collapse;margin:.5em 0;font-size:13px;font-variant-numeric:tabular-nums}
th,td{border:1px solid #ddd;padding:3px 6px;text-align:right;vertical-align:top}
th{background:#f3f3f3}td.t,th.t{text-align:left}
table.facts td,table.facts th{text-align:left}
.note{color:#666}svg{display:block;margin:.5em 0;background:#fff}
svg text{font:11px system-ui,sans-serif;fill:#333}
details{margin:.5em 0}.wide{overflow-x:auto}
"""


def text(value: Any) -> str:
    """``value`` as safe HTML text: control characters shown as ``\\xNN``, markup escaped."""
    return html.escape(_CONTROL.sub(lambda m: f"\\x{ord(m.group()):02x}", str(value)))


def cell(value: Any) -> str:
    """A report cell as plain text: None empty, floats to 4 significant digits, a mapping
    (``polarity``) as ``a: 0.5, b: 0.25``, a list comma-joined."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:.4g}" if math.isfinite(value) else str(value)
    if isinstance(value, Mapping):
        return ", ".join(f"{k}: {cell(v)}" for k, v in value.items())
    if isinstance(value, (list, tuple)):
        return ", ".join(cell(v) for v in value)
    return str(value)


def _table(rows: Sequence[Mapping[str, Any]], css: str = "") -> str:
    """An HTML table of ``rows`` with every column that any row fills (in first-seen order),
    so columns the report adds later appear without a change here."""
    columns: list[str] = []
    for r in rows:
        columns += [k for k, v in r.items() if v is not None and k not in columns]
    left = {"name", "kind"}
    # a header may break after "_" (policy_agreement), so a wide report still fits a screen
    head = "".join(f'<th class="t">{text(c)}</th>' if c in left else
                   f"<th>{text(c).replace('_', '_<wbr>')}</th>" for c in columns)
    body = []
    for r in rows:
        cells = "".join(f'<td class="t">{text(cell(r.get(c)))}</td>' if c in left
                        or isinstance(r.get(c), (str, Mapping))
                        else f"<td>{text(cell(r.get(c)))}</td>" for c in columns)
        body.append(f"<tr>{cells}</tr>")
    cls = f' class="{css}"' if css else ""
    return (f'<div class="wide"><table{cls}><thead><tr>{head}</tr></thead>'
            f"<tbody>{''.join(body)}</tbody></table></div>")


def _ticks(lo: float, hi: float, n: int = 6) -> list[float]:
    """At most about ``n`` round tick values (1, 2, 2.5, 5 x 10^k apart) inside [lo, hi]."""
    if hi <= lo:
        return [lo]
    raw = (hi - lo) / n
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw)
    first = math.ceil(lo / step) * step
    count = math.floor((hi - first) / step + 1e-9) + 1
    return [round(first + i * step, 12) for i in range(count)]


def _num(x: float) -> str:
    return f"{x:.4g}" if abs(x) < 1e5 else f"{x:.3g}"


def svg_plot(series: Sequence[Series], *, title: str, xlabel: str, ylabel: str,
             width: int = 760, height: int = 300) -> str:
    """Lines as an inline SVG with axes, round ticks and a legend; an empty list or series
    without a finite point give a short note instead (the page still renders)."""
    pts = [(x, y) for _, s in series for x, y in s if y is not None and math.isfinite(y)]
    if not pts:
        return f'<p class="note">{text(title)}: nothing to plot yet.</p>'
    xs, ys = np.array([p[0] for p in pts], float), np.array([p[1] for p in pts], float)
    x0, x1 = float(xs.min()), float(xs.max())
    y0, y1 = float(ys.min()), float(ys.max())
    if x1 == x0:
        x0, x1 = x0 - 1, x1 + 1
    pad = (y1 - y0) * 0.05 or max(abs(y0) * 0.05, 0.05)
    y0, y1 = y0 - pad, y1 + pad
    left, right, top, bottom = 60, 170, 28, 42
    pw, ph = width - left - right, height - top - bottom

    def sx(x: float) -> float:
        return left + (x - x0) / (x1 - x0) * pw

    def sy(y: float) -> float:
        return top + (y1 - y) / (y1 - y0) * ph

    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
           f'viewBox="0 0 {width} {height}" role="img" aria-label="{text(title)}">',
           f"<title>{text(title)}</title>",
           f'<text x="{left}" y="16" font-weight="bold">{text(title)}</text>',
           f'<rect x="{left}" y="{top}" width="{pw}" height="{ph}" fill="none" '
           f'stroke="#999"/>']
    for t in _ticks(y0, y1):
        out.append(f'<line x1="{left}" x2="{left + pw}" y1="{sy(t):.1f}" y2="{sy(t):.1f}" '
                   f'stroke="#eee"/><text x="{left - 6}" y="{sy(t) + 4:.1f}" '
                   f'text-anchor="end">{_num(t)}</text>')
    for t in _ticks(x0, x1):
        out.append(f'<text x="{sx(t):.1f}" y="{top + ph + 16}" text-anchor="middle">'
                   f"{_num(t)}</text>")
    out.append(f'<text x="{left + pw / 2:.0f}" y="{height - 6}" text-anchor="middle">'
               f"{text(xlabel)}</text>")
    out.append(f'<text transform="translate(14 {top + ph / 2:.0f}) rotate(-90)" '
               f'text-anchor="middle">{text(ylabel)}</text>')
    for i, (name, s) in enumerate(series):
        color = _PALETTE[i % len(_PALETTE)]
        for seg in _segments(s):
            coords = " ".join(f"{sx(x):.1f},{sy(y):.1f}" for x, y in seg)
            shape = (f'<polyline points="{coords}"' if len(seg) > 1 else
                     f'<circle cx="{sx(seg[0][0]):.1f}" cy="{sy(seg[0][1]):.1f}" r="2"')
            out.append(f'{shape} class="series" fill="none" stroke="{color}" '
                       f'stroke-width="1.8"><title>{text(name)}</title>'
                       f'{"</polyline>" if len(seg) > 1 else "</circle>"}')
        ly = top + 12 + 16 * i
        out.append(f'<line x1="{left + pw + 10}" x2="{left + pw + 28}" y1="{ly - 4}" '
                   f'y2="{ly - 4}" stroke="{color}" stroke-width="3"/>'
                   f'<text x="{left + pw + 32}" y="{ly}">{text(_clip(name))}</text>')
    out.append("</svg>")
    return "".join(out)


def _segments(points: Sequence[tuple[float, float | None]]) -> list[list[tuple[float, float]]]:
    """The runs of finite points between None or non-finite ones."""
    segs: list[list[tuple[float, float]]] = [[]]
    for x, y in points:
        if y is None or not math.isfinite(y):
            segs.append([])
        else:
            segs[-1].append((x, y))
    return [s for s in segs if s]


def _clip(name: str, n: int = 22) -> str:
    return name if len(name) <= n else name[: n - 1] + "…"


def weight_series(train: Sequence[Mapping[str, Any]]) -> list[Series]:
    """Each guide's weight over training from the ``weights`` of the train records (a guide
    missing from a record is a gap); empty for runs that logged none."""
    names = list(dict.fromkeys(n for r in train for n in (r.get("weights") or {})))
    return [(n, [(float(r["step"]), (r.get("weights") or {}).get(n)) for r in train])
            for n in names]


def _upto(records: list[dict[str, Any]], step: int | None) -> list[dict[str, Any]]:
    """The records up to ``step`` (None: all of them)."""
    if step is None:
        return records
    return [r for r in records if isinstance(r.get("step"), (int, float)) and r["step"] <= step]


def with_final_weights(weights: list[Series], rows: Sequence[Mapping[str, Any]],
                       done: Any) -> list[Series]:
    """``weights`` (:func:`weight_series`) with the report's own weights at ``done`` (the
    run's steps) where the run went on after its last train record (it did not end on
    ``log_interval``): the plot then ends where the table's weights are."""
    last = max((x for _, pts in weights for x, _ in pts), default=0.0)
    if not weights or not isinstance(done, int) or done <= last:
        return weights
    final = {str(r["name"]): r.get("weight") for r in rows if r.get("kind") == "guide"}
    return [(n, [*pts, (float(done), final.get(n))]) for n, pts in weights]


def return_series(episodes: Sequence[Mapping[str, Any]], window: int = 20) -> list[Series]:
    """Episode returns by end step, and their rolling mean of ``window`` episodes."""
    pts = [(float(r["step"]), float(r["return"])) for r in episodes
           if isinstance(r.get("return"), (int, float))]
    if not pts:
        return []
    rets = np.array([y for _, y in pts])
    csum = np.concatenate([[0.0], np.cumsum(rets)])
    lo = np.maximum(np.arange(1, len(rets) + 1) - window, 0)
    mean = (csum[1:] - csum[lo]) / (np.arange(1, len(rets) + 1) - lo)
    return [("episode return", pts),
            (f"mean of last {window}", [(x, float(m)) for (x, _), m in zip(pts, mean,
                                                                            strict=True)])]


def render_html(run_dir: str | Path) -> str:
    """The page of :func:`write_html` as a string (nothing written)."""
    folder = RunFolder(run_dir)
    info = folder.info()
    report_path = folder.report_file()
    # the rows every other format shows: sorted, with the ablation's effects when there is
    # one (knowfn play --ablate --save RUN_DIR), and its note when it cannot be used
    report, effects_note = load_effects(AccuracyReport.load(report_path).sorted(), run_dir)
    rows = report.to_records()
    rules = [r for r in rows if r.get("kind") != "feature"]
    features = [r for r in rows if r.get("kind") == "feature"]
    facts = [(label, info.get(key)) for key, label in _FACTS if info.get(key) is not None]
    facts += [(str(k), v) for k, v in report.meta.items() if not isinstance(v, Mapping)]
    title = f"knowfn report: {info.get('label') or folder.path.name}"
    done = info.get("steps_done")
    # (an interrupted run's records past its checkpoint are rewritten when it resumes: the
    # page, like the report table, is of the checkpoint)
    upto = done if info.get("status") != "finished" and isinstance(done, int) else None
    train = _upto(folder.metrics("train"), upto)
    weights = weight_series(train)
    weights = with_final_weights(weights, rules, info.get("steps_done"))
    parts = [f"<h1>{text(title)}</h1>",
             _table([{"name": k, "value": cell(v)} for k, v in facts], "facts"),
             f"<h2>Rules ({len(rules)})</h2>", _table(rules) if rules else
             '<p class="note">no rules in the report.</p>',
             *([f'<p class="note">{text(effects_note)}</p>'] if effects_note else []),
             "<h2>Guide weights over training</h2>",
             svg_plot(weights, title="learned weight of each guide", xlabel="env steps",
                      ylabel="weight") if weights else
             '<p class="note">no weights in metrics.jsonl (the run was trained before '
             "knowfn logged them, or its tutor has no weights()).</p>",
             "<h2>Training return</h2>",
             svg_plot(return_series(_upto(folder.metrics("episode"), upto)),
                      title="episode return",
                      xlabel="env steps", ylabel="return")]
    if features:
        parts += [f"<h2>Features ({len(features)})</h2>", _table(features)]
    config = _config(folder)
    if config:
        parts += ["<details><summary>config.json</summary>",
                  _table([{"name": k, "value": cell(v)} for k, v in config.items()],
                         "facts"), "</details>"]
    parts.append(f'<p class="note">from {text(report_path.name)} and '
                 f"{text('metrics.jsonl')} of {text(folder.path)}</p>")
    return ('<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
            '<meta http-equiv="Content-Security-Policy" content="default-src \'none\'; '
            "style-src 'unsafe-inline'; img-src data:\">"
            '<meta name="viewport" content="width=device-width, initial-scale=1">'
            f"<title>{text(title)}</title><style>{_CSS}</style></head><body>\n"
            + "\n".join(parts) + "\n</body></html>\n")


def _config(folder: RunFolder) -> dict[str, Any]:
    """config.json's fields, or nothing when it is missing or damaged (the page is about
    the report; a bad config loses only its section)."""
    try:
        return folder.config_data()
    except RunError:
        return {}


def write_html(run_dir: str | Path) -> Path:
    """Write ``report.html`` into the run folder ``run_dir`` (atomically) and return its
    path. A folder without a report (no tutor, not yet checkpointed, not a run folder) is a
    one-line :class:`knowfn.runs.RunError` that says why and what to do."""
    page = render_html(run_dir)
    path = Path(run_dir) / REPORT_HTML
    RunFolder(run_dir).check_target(REPORT_HTML)
    atomic_write(path, page)
    return path
