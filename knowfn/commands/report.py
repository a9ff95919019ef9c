"""`knowfn report`: the accuracy report of a run's tutor.

Reads the run folder through :mod:`knowfn.runs` only: no torch, no agent.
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
                        default="table", help="output format (table)")


def run(args: argparse.Namespace) -> int:
    from knowfn.errors import KnowfnError
    from knowfn.report import AccuracyReport
    from knowfn.runs import RunFolder

    folder = RunFolder(args.run_dir)
    path = folder.report_file()
    try:
        text = AccuracyReport.load(path).format(args.format)
    except KnowfnError:
        raise
    except Exception as exc:  # noqa: BLE001 - a damaged report is the user's to fix, not a bug
        raise KnowfnError(f"{path}: damaged ({type(exc).__name__}: {exc})") from None
    if args.format in ("table", "markdown"):
        text = text.rstrip("\n") + "\n" + _transfer_lines(folder)
    sys.stdout.write(_args.escape_controls(text))  # rule names may hold ANSI escapes
    return 0


def _transfer_lines(folder: RunFolder) -> str:
    """The knowledge-transfer summary (:mod:`knowfn.runs.transfer`); a line saying why it is
    missing where the folder's config or metrics cannot be read (the accuracy report above
    stands without it)."""
    from knowfn.runs.transfer import summary

    try:
        lines = summary(folder.config_data(), folder.metrics("train"))
    except Exception as exc:  # noqa: BLE001 - say what is wrong, keep the report
        lines = [f"knowledge transfer: not shown, {type(exc).__name__}: {exc}"]
    return "\n" + "\n".join(lines) + "\n" if lines else ""
