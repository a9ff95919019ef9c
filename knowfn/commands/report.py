"""`knowfn report`: the accuracy report of a run's tutor.

Reads the run folder through :mod:`knowfn.runs` only: no torch, no agent. The terminal form is
a compact table with a legend, polarity and findings (:mod:`knowfn.report_text`); where the
folder holds an ``ablation.json`` (``knowfn play --ablate`` / ``knowfn train`` with an
ablation), each rule's measured effect on return joins its row, in every format.
``--html`` writes the HTML report into the run folder instead (:mod:`knowfn.html_report`).
"""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from knowfn.commands import _args

if TYPE_CHECKING:
    from knowfn.runs import RunFolder

HELP = "print the tutor's accuracy report of a run folder"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", metavar="RUN_DIR", type=_args.path,
                        help="a folder written by knowfn train")
    parser.add_argument("--format", choices=("table", "markdown", "json", "csv"),
                        default="table", help="output format (table: the compact terminal "
                        "table with a legend and findings; the others hold every column)")
    parser.add_argument("--features", action="store_true",
                        help="the table also lists the features (defined/undefined/faults)")
    parser.add_argument("--html", action="store_true",
                        help="write the HTML report (rule table, weights over time) into "
                        "the run folder and print its path")


def run(args: argparse.Namespace) -> int:
    from knowfn.errors import KnowfnError
    from knowfn.report import AccuracyReport, load_effects
    from knowfn.runs import RunFolder

    given = [f for f, on in (("--format", args.format != "table"),
                             ("--features", args.features)) if on]
    if args.html and given:  # (the page holds every column; these would be ignored)
        verb = "only change" if len(given) > 1 else "only changes"
        raise KnowfnError(f"{' and '.join(given)} {verb} the text report, and --html "
                          f"writes the page (which holds every column): drop one of them")
    folder = RunFolder(args.run_dir)
    path = folder.report_file()
    if args.html:
        from knowfn.html_report import write_html

        print(_args.escape_controls(str(write_html(args.run_dir))))
        return 0
    try:
        report = AccuracyReport.load(path).sorted()
    except KnowfnError:
        raise
    except Exception as exc:  # noqa: BLE001 - a damaged report is the user's to fix, not a bug
        raise KnowfnError(f"{path}: damaged ({type(exc).__name__}: {exc})") from None
    report, note = load_effects(report, args.run_dir)
    done, unfinished = _progress(folder)
    if unfinished:  # (stderr: the json/csv formats stay parseable)
        print(_args.escape_controls(f"knowfn report: note: {args.run_dir} {unfinished}"),
              file=sys.stderr)
    if args.format == "table":
        text = report.to_table(features=args.features) + "\n"
    else:
        text = report.format(args.format)
    if args.format in ("table", "markdown"):
        text = text.rstrip("\n") + "\n" + ("\n" + note + "\n" if note else "") + \
            _transfer_lines(folder, done)
    elif note:
        print(_args.escape_controls(note), file=sys.stderr)
    sys.stdout.write(_args.escape_controls(text))  # rule names may hold ANSI escapes
    return 0


def _progress(folder: RunFolder) -> tuple[int | None, str | None]:
    """The steps the report covers (run.json's ``steps_done``, the last checkpoint's; None
    where it cannot be read) and, for a run not finished, what to say about it."""
    from knowfn.errors import KnowfnError

    try:
        info = folder.info()
    except KnowfnError:
        return None, None  # (the report stands without it)
    done, status = info.get("steps_done"), info.get("status")
    if status == "finished" or not isinstance(done, int):
        return done if isinstance(done, int) else None, None
    total = info.get("total_steps")
    of = f" of {total:,}" if isinstance(total, int) else ""
    then = ("it is still training: report it again later" if status == "running" else
            "rerun its `knowfn train` command to resume it")
    return done, (f"is {status or 'unfinished'}: this report is of its last checkpoint, "
                  f"step {done:,}{of} ({then})")


def _transfer_lines(folder: RunFolder, done: int | None = None) -> str:
    """The knowledge-transfer summary (:mod:`knowfn.runs.transfer`) over the log records up
    to step ``done`` (those of an interrupted run past its checkpoint are rewritten when it
    resumes); a line saying why it is missing where the folder's config or metrics cannot
    be read (the accuracy report above stands without it)."""
    from knowfn.runs.transfer import summary

    try:
        records = folder.metrics("train")
        if done is not None:
            records = [r for r in records if float(r.get("step", 0)) <= done]
        lines = summary(folder.config_data(), records)
    except Exception as exc:  # noqa: BLE001 - say what is wrong, keep the report
        lines = [f"knowledge transfer: not shown, {type(exc).__name__}: {exc}"]
    return "\n" + "\n".join(lines) + "\n" if lines else ""
