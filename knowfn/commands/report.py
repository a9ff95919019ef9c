"""`knowfn report`: the accuracy report of a run's tutor.

Reads the run folder through :mod:`knowfn.runs` only: no torch, no agent.
"""

from __future__ import annotations

import argparse
import sys

from knowfn.commands import _args

HELP = "print the tutor's accuracy report of a run folder"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", metavar="RUN_DIR", type=_args.path,
                        help="a folder written by knowfn train")
    parser.add_argument("--format", choices=("table", "markdown", "json", "csv"),
                        default="table", help="output format (table)")


def run(args: argparse.Namespace) -> int:
    from knowfn.errors import KnowfnError
    from knowfn.report import AccuracyReport
    from knowfn.runs import RunFolder

    path = RunFolder(args.run_dir).report_file()
    try:
        text = AccuracyReport.load(path).format(args.format)
    except KnowfnError:
        raise
    except Exception as exc:  # noqa: BLE001 - a damaged report is the user's to fix, not a bug
        raise KnowfnError(f"{path}: damaged ({type(exc).__name__}: {exc})") from None
    sys.stdout.write(_args.escape_controls(text))  # rule names may hold ANSI escapes
    return 0
