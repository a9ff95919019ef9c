"""A sweep's results: one table per sweep, the curves, and the published copy.

Per variant, mean over seeds ± 90% Student-t half-width of:

* the mean training return over the first 25% / 50% / 100% of steps (the "good from the first
  step" claim: each episode ending inside the window counts once);
* each evaluation of the learned policy alone (and of the tutor alone);
* the **handover windows**: the training return over the 10% of steps before tau reaches 0
  (``tau_decay_steps``) and the 10% after, each episode weighted by how many of its steps
  fall inside the window (an episode spans ``(step - length, step]``, so a long game that
  straddles the edge still counts) — "no dip" is ``after >= before``; and the same
  step-weighted return in 10 equal windows from the handover to the end of the run;
* each rule's prior, learned weight, policy agreement, advantage, coverage and blocks at the
  end of the run (report.json).

Everything is computed once per run (:class:`RunResult`, from the run folder through
:mod:`knowfn.runs`: no torch), so the results come out the same whichever backend ran, and
results can combine runs from several sweep folders (:func:`collect`, :func:`aggregate`) and
runs kept only as a record (:meth:`RunResult.from_record`: the numbers and the episodes;
an older record without episodes draws no curve).
"""

from __future__ import annotations

import json
import math
import os
import statistics
from collections.abc import Iterable, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from knowfn.rules.loader import read_document
from knowfn.runs import RUN_FILE, RunError, RunFolder
from knowfn.sweep.curves import RETURN_RANGE, mean_ci, plot_curves
from knowfn.sweep.metrics import (
    HANDOVER_FRAC,
    RULE_COLUMNS,
    WINDOWS,
    ResultsError,
    RunResult,
    clean_json,
)
from knowfn.sweep.plan import Job
from knowfn.sweep.spec import PUBLISHED, SPEC_COPY, Evaluation, Sweep


# ------------------------------------------------------------ several sweeps, one table
def variant_order(folder: Path) -> list[str]:
    """The variants of a sweep folder in its sweep file's order (the copy it keeps), else
    its subfolders' names sorted."""
    try:
        data = read_document(folder / SPEC_COPY).data
        names = [str(v["name"]) for v in data.get("variants") or [] if isinstance(v, dict)]
    except Exception:  # noqa: BLE001 - no copy, or one that does not parse: fall back
        names = []
    found = sorted(p.name for p in folder.iterdir() if p.is_dir()) if folder.is_dir() else []
    return [n for n in names if n in found] + [n for n in found if n not in names]


def spec_copy(folder: Path) -> dict[str, Any]:
    """The sweep file a sweep folder was run with, as data ({} without one)."""
    try:
        data = read_document(folder / SPEC_COPY).data
    except Exception:  # noqa: BLE001
        return {}
    return data if isinstance(data, dict) else {}


def sweep_runs(folder: Path) -> tuple[list[RunResult], list[str]]:
    """The finished runs of a sweep folder (``VARIANT/seedN``), and what was left out and
    why (a run still training, or never started)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ResultsError(f"{folder}: no such sweep folder")
    runs, left_out = [], []
    for variant in variant_order(folder):
        seeds = sorted((p for p in (folder / variant).glob("seed*") if p.name[4:].isdigit()),
                       key=lambda p: int(p.name[4:]))
        for path in seeds:
            if not (path / RUN_FILE).is_file():
                left_out.append(f"{variant}/{path.name}: not started")
                continue
            try:
                info = RunFolder(path).info()
            except RunError as exc:
                left_out.append(f"{variant}/{path.name}: {exc}")
                continue
            done, total = int(info.get("steps_done") or 0), int(info.get("total_steps") or 0)
            if info.get("status") != "finished" or done < total:
                left_out.append(f"{variant}/{path.name}: {info.get('status')} at {done:,} of "
                                f"{total:,} steps")
                continue
            runs.append(RunResult.from_folder(path, variant, int(path.name[4:]), total))
    return runs, left_out


def collect(folders: Iterable[Path], records: Iterable[RunResult] = ()) -> tuple[
        list[RunResult], list[str]]:
    """The finished runs of several sweep folders and the given records, for one table.
    Refuses a (variant, seed) found twice and runs of different lengths."""
    runs: list[RunResult] = []
    left_out: list[str] = []
    for f in folders:
        found, skipped = sweep_runs(Path(f).resolve())
        runs += found
        left_out += [f"{f}: {s}" for s in skipped]
    runs += list(records)
    seen: dict[str, str] = {}
    for r in runs:
        if r.key in seen:
            raise ResultsError(f"{r.key} is in both {seen[r.key]} and {r.source}; give each "
                               f"(variant, seed) once")
        seen[r.key] = r.source
    lengths = {r.steps for r in runs}
    if len(lengths) > 1:
        by = {n: next(r.source for r in runs if r.steps == n) for n in sorted(lengths)}
        raise ResultsError("runs of different lengths cannot share a table: " + ", ".join(
            f"{n:,} steps ({src})" for n, src in by.items()))
    return runs, left_out


# --------------------------------------------------------------------------- the table
def _rules(mine: list[RunResult]) -> dict[str, dict[str, Any]]:
    rows: dict[str, list[dict[str, Any]]] = {}
    for r in mine:
        for row in r.rules:
            rows.setdefault(str(row.get("name")), []).append(row)
    return {name: {k: mean_ci([float(r[k]) for r in rs if _isnum(r.get(k))])
                   for k in RULE_COLUMNS if any(_isnum(r.get(k)) for r in rs)}
            for name, rs in rows.items()}


def _isnum(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _handover(mine: list[RunResult]) -> dict[str, Any] | None:
    per = [{"seed": r.seed, **r.handover} for r in mine if r.handover]
    if not per:
        return None
    before = mean_ci([p["before"] for p in per])
    after = mean_ci([p["after"] for p in per])
    known = [p["no_dip"] for p in per if p["no_dip"] is not None]
    bins = [r.after_handover for r in mine if r.after_handover]
    return {"per_seed": per, "before": before, "after": after,
            "no_dip": None if math.isnan(before[0]) or math.isnan(after[0])
            else after[0] >= before[0],
            "no_dip_every_seed": all(known) if known else None,
            "after_handover": [statistics.fmean(xs) if (xs := [x for x in col
                                                              if not math.isnan(x)])
                               else math.nan for col in zip(*bins, strict=True)]
            if bins and len({len(b) for b in bins}) == 1 else []}


def summarise(runs: Sequence[RunResult | Job]) -> dict[str, Any]:
    """Per variant (in order of first appearance) the numbers of the table; per seed kept."""
    results = [r if isinstance(r, RunResult) else RunResult.from_job(r) for r in runs]
    out: dict[str, Any] = {}
    for variant in dict.fromkeys(r.variant for r in results):
        mine = [r for r in results if r.variant == variant]
        row: dict[str, Any] = {"seeds": [r.seed for r in mine],
                               "episodes": [r.n_episodes for r in mine],
                               "tutored": any(r.tutored for r in mine)}
        for frac in WINDOWS:
            k = f"train_{int(frac * 100)}"
            per = [r.windows.get(k, math.nan) for r in mine]
            row[k] = {"mean": mean_ci(per), "per_seed": per}
        names = list(dict.fromkeys(n for r in mine for n in r.evals))
        names.sort(key=lambda n: n == "learned@det")
        row["evals"] = {}
        for name in names:
            per_seed = {str(r.seed): float(r.evals[name]["mean"]) for r in mine
                        if name in r.evals}
            row["evals"][name] = {"mean": mean_ci(list(per_seed.values())),
                                  "per_seed": per_seed}
        row["handover"] = _handover(mine)
        row["rules"] = _rules(mine)
        out[variant] = row
    return out


def _fmt(mc: Any) -> str:
    m, h = mc
    if m is None or math.isnan(m):
        return "–"
    return f"{m:.2f} (one seed)" if h is None or math.isnan(h) else f"{m:.2f} ± {h:.2f}"


def _eval_text(ev: Evaluation | None) -> str:
    if ev is None:
        return "tau = 0"
    return (f"{ev.episodes} episodes per seed at epsilon {ev.epsilon:g}, tau = 0"
            + (f"; `@sticky`: repeat-action probability {ev.sticky:g}" if ev.sticky else ""))


def markdown(summary: dict[str, Any], meta: dict[str, Any], *, title: str, steps: int,
             evaluation: Evaluation | None = None,
             drawn: dict[str, list[int]] | None = None) -> str:
    """The results page. ``drawn``: the seeds whose episodes the curves draw, per variant
    (older records kept none); where it is not every seed, the page says which it is."""
    lines = [f"# {title}: {len(summary)} variants × seeds, {steps:,} steps per run", ""]
    if meta.get("spec"):
        lines += [f"Sweep file: `{meta['spec']}`. Command: `{meta['command']}`.", ""]
    elif meta.get("command"):
        lines += [f"Command: `{meta['command']}`.", ""]
    if "wall_s" in meta:
        lines += [f"Wall time: {meta['wall_s']:.0f} s on {meta['cores']} cores "
                  f"({meta['backend']} backend; {meta.get('cpu', 'CPU unknown')}; load "
                  f"{meta.get('load', '?')}; {meta.get('date', '')}); "
                  f"{meta['runs_trained']} runs trained now, "
                  f"{_evaluated(meta.get('runs_evaluated', 0))}{meta['runs_reused']} reused.",
                  ""]
    for src in meta.get("sources") or []:
        lines.append(f"- from {src}")
    for skipped in meta.get("left_out") or []:
        lines.append(f"- left out: {skipped}")
    if meta.get("sources") or meta.get("left_out"):
        lines.append("")
    lines += ["Mean training return per episode over the first 25% / 50% / 100% of steps; "
              "mean over seeds ± 90% CI half-width (Student t).", "",
              "| variant | seeds | episodes | first 25% | first 50% | all |",
              "|---|---|---|---|---|---|"]
    for v, r in summary.items():
        n_eps = sum(n for n in r["episodes"] if n is not None)
        lines.append(f"| {v} | {len(r['seeds'])} | {n_eps} | "
                     + " | ".join(_fmt(r[f"train_{int(f * 100)}"]["mean"]) for f in WINDOWS)
                     + " |")
    names = sorted(dict.fromkeys(n for r in summary.values() for n in r["evals"]), key=_eval_order)
    if names:
        lines += ["", f"Evaluation ({_eval_text(evaluation)}): `learned`, the policy alone "
                  f"with the constrain masks; `no-masks`, without them; `tutor-alone`, the "
                  f"tutor playing. Mean over seeds ± 90% CI.", "",
                  "| variant | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
        for v, r in summary.items():
            cells = [_fmt(r["evals"][n]["mean"]) if n in r["evals"] else "–" for n in names]
            lines.append(f"| {v} | " + " | ".join(cells) + " |")
    if any(r["handover"] for r in summary.values()):
        lines += ["", f"Handover: the training return over the {HANDOVER_FRAC:.0%} of steps "
                  f"before tau reaches 0 and the {HANDOVER_FRAC:.0%} after, each episode "
                  f"weighted by its steps inside; mean over seeds ± 90% CI (an untutored "
                  f"variant: its config's tau_decay_steps, the same windows, for reference).", "",
                  "| variant | tau reaches 0 at | before | after | no dip (mean) | "
                  "no dip (every seed) |", "|---|---|---|---|---|---|"]
        for v, r in summary.items():
            h = r["handover"]
            if not h:
                continue
            at = ", ".join(f"{x:,}" for x in sorted({p["handover_step"]
                                                     for p in h["per_seed"]}))
            dips = (f"{yes_no(h['no_dip'])} | {yes_no(h['no_dip_every_seed'])}" if r["tutored"]
                    else "no tutor | no tutor")
            lines.append(f"| {v} | {at} | {_fmt(h['before'])} | {_fmt(h['after'])} | "
                         f"{dips} |")
    if any(r["rules"] for r in summary.values()):
        lines += ["", "Rules at the end of the runs (report.json; mean over seeds ± 90% CI):",
                  "", "| variant | rule | prior | learned weight | policy agreement | "
                  "advantage | coverage | blocked |", "|---|---|---|---|---|---|---|---|"]
        for v, r in summary.items():
            for name, s in r["rules"].items():
                cells = [_fmt(s[k]) if k in s else "" for k in
                         ("prior", "weight", "policy_agreement", "advantage", "coverage",
                          "blocked")]
                lines.append(f"| {v} | {name} | " + " | ".join(cells) + " |")
    lines += ["", "![learning curves](curves.png)", ""]
    drawn = drawn or {}
    if any(len(s) < len(summary[v]["seeds"]) for v, s in drawn.items()):
        parts = [f"{v} {_seed_list(drawn[v]) if drawn[v] else 'none'} "
                 f"(of {len(summary[v]['seeds'])})" for v in summary if v in drawn]
        lines += ["The curves draw only the runs that kept their episodes (records written "
                  "before records kept them have none): " + "; ".join(parts) + ".", ""]
    return "\n".join(lines)


def _seed_list(seeds: list[int]) -> str:
    return ("seed " if len(seeds) == 1 else "seeds ") + ", ".join(str(s) for s in seeds)


def yes_no(x: bool | None) -> str:
    """A results table's cell: yes, **no** (bold: a check that fails), or – (not measured)."""
    return "–" if x is None else ("yes" if x else "**no**")


def machine() -> dict[str, str]:
    """The CPU model, the load (1, 5, 15 min) and the time, for the results' header."""
    cpu = "unknown CPU"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        load = " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        load = "unknown"
    return {"cpu": cpu, "load": load,
            "date": datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")}


def report(runs: Sequence[RunResult], out: Path, meta: dict[str, Any], *, title: str,
           steps: int, evaluation: Evaluation | None = None, env: str | None = None) -> Path:
    """``results.md``, ``results.json`` (with every run's record) and ``curves.png`` into
    ``out``; returns the markdown's path. ``env``: the sweep's env, whose possible returns
    (where known) clip the curves' bands."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    summary = summarise(runs)
    groups = {v: [[(s, ret) for s, _, ret in r.episodes] for r in runs
                  if r.variant == v and r.episodes] for v in summary}
    plot_curves({v: g for v, g in groups.items() if g}, out / "curves.png", window=20,
                level=90, steps=dict.fromkeys(groups, steps),
                title=f"{title} (band: 90% CI over seeds)",
                bounds=RETURN_RANGE.get(env) if env else None)
    drawn = {v: [r.seed for r in runs if r.variant == v and r.episodes] for v in summary}
    (out / "results.md").write_text(markdown(summary, meta, title=title, steps=steps,
                                             evaluation=evaluation, drawn=drawn),
                                    encoding="utf-8")
    (out / "results.json").write_text(results_json(meta, summary, runs), encoding="utf-8")
    return out / "results.md"


def results_json(meta: dict[str, Any], summary: dict[str, Any],
                 runs: Sequence[RunResult]) -> str:
    """``{"meta", "summary", "runs"}`` as JSON: the summary indented, each run's record (with
    its episodes: hundreds of triples) on one line, so the file stays readable and small."""
    head = json.dumps(clean_json({"meta": meta, "summary": summary}), indent=2)
    lines = [json.dumps(clean_json(r.to_record())) for r in runs]
    body = ",\n".join(f"    {line}" for line in lines)
    return f'{head[:-2]},\n  "runs": [\n{body}\n  ]\n}}\n'


def write_results(sweep: Sweep, jobs: list[Job], out: Path, meta: dict[str, Any]) -> Path:
    """A sweep's own results, into its folder."""
    return report([RunResult.from_job(j) for j in jobs], out, meta, title=sweep.spec.name,
                  steps=sweep.spec.steps, evaluation=sweep.spec.evaluation, env=sweep.spec.env)


def aggregate(folders: Sequence[Path], out: Path, *, records: Sequence[RunResult] = (),
              meta: dict[str, Any] | None = None, title: str | None = None,
              spec: Path | None = None) -> Path:
    """One table from the finished runs of several sweep folders (and records): the results
    of :func:`report` into ``out``. Title and evaluation come from the first folder's sweep
    file, or from ``spec`` (a sweep file) when no folder has one: records alone keep no
    sweep file, and without it the table would lose the sticky-action column names."""
    folders = [Path(f).resolve() for f in folders]
    runs, left_out = collect(folders, records)
    if not runs:
        raise ResultsError("no finished runs in " + ", ".join(str(f) for f in folders)
                           + (f" (left out: {'; '.join(left_out)})" if left_out else ""))
    data = next((d for f in folders if (d := spec_copy(Path(f)))), {})
    if not data and spec is not None:
        data = read_document(spec).data
    try:
        evaluation = Evaluation.model_validate(data.get("evaluation") or {})
    except ValueError:
        evaluation = None
    sources = [f"{f} ({sum(Path(r.source).parent.parent == f for r in runs)} runs)"
               for f in folders] + [f"{r.source} ({r.key}, a record)" for r in records]
    runs = _in_file_order(runs, data)
    info = {**(meta or {}), "sources": sources, "left_out": left_out, **machine()}
    return report(runs, out, info, title=title or str(data.get("name") or "sweep"),
                  steps=runs[0].steps, evaluation=evaluation,
                  env=str(data["env"]) if data.get("env") else None)


def _in_file_order(runs: list[RunResult], data: dict[str, Any]) -> list[RunResult]:
    """Runs in the sweep file's variant order, then by seed (variants it lacks last), so
    the table's rows do not depend on the order the folders and records were given in."""
    names = [v.get("name") for v in data.get("variants") or [] if isinstance(v, dict)]
    rank = {n: i for i, n in enumerate(names)}
    return sorted(runs, key=lambda r: (rank.get(r.variant, len(rank)), r.variant, r.seed))


_POLICIES = ("learned", "no-masks", "tutor-alone")


def _eval_order(name: str) -> tuple[int, str, str]:
    """Table columns in one order whatever order the runs recorded them in: the learned
    policy first, then without masks, then the tutor; each deterministic before sticky."""
    policy, _, mode = name.partition("@")
    rank = _POLICIES.index(policy) if policy in _POLICIES else len(_POLICIES)
    return rank, policy, "" if mode == "det" else mode


def publish(out: Path, where: Path) -> list[Path]:
    """Copy the results (markdown + PNG + JSON) into ``where`` (docs)."""
    where.mkdir(parents=True, exist_ok=True)
    copied = []
    for name in PUBLISHED:
        target = where / name
        target.write_bytes((out / name).read_bytes())
        copied.append(target)
    return copied


def _evaluated(n: int) -> str:
    """``N evaluated again, `` (runs whose training was done: only their evaluations ran)."""
    return f"{n} evaluated again (trained before), " if n else ""
