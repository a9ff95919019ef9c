"""`knowfn report`: the accuracy report of a run's tutor."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from knowfn.commands import _args

HELP = "print the tutor's accuracy report of a run folder"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", metavar="RUN_DIR", type=_args.path,
                        help="a folder written by knowfn train")
    parser.add_argument("--format", choices=("table", "markdown", "json", "csv"),
                        default="table", help="output format (table)")


def run(args: argparse.Namespace) -> int:
    import json

    from knowfn.errors import KnowfnError
    from knowfn.report import AccuracyReport

    folder = Path(args.run_dir)
    run_file = folder / "run.json"
    if not run_file.is_file():
        raise KnowfnError(f"{folder}: not a run folder (no run.json); train one with "
                          f"`knowfn train --env ENV --rules FILE --steps N --out {folder}`")
    try:
        info = json.loads(run_file.read_text(encoding="utf-8"))
    except (ValueError, OSError) as exc:
        raise KnowfnError(f"{run_file}: damaged ({exc})") from None
    if not isinstance(info, dict):
        raise KnowfnError(f"{run_file}: damaged (expected a JSON object, got "
                          f"{type(info).__name__})")
    if not info.get("tutor"):
        raise KnowfnError(f"{folder} was trained without a tutor (--no-tutor), so it has no "
                          f"accuracy report; train with --rules FILE to get one")
    path = folder / "report.json"
    if not path.is_file():
        raise KnowfnError(f"{path}: no report yet — it is written with each checkpoint; "
                          f"let the run reach its first checkpoint or finish")
    try:
        report = AccuracyReport.load(path)
        text = report.format(args.format)
    except KnowfnError:
        raise
    except Exception as exc:  # noqa: BLE001 - a damaged report is the user's to fix, not a bug
        raise KnowfnError(f"{path}: damaged ({type(exc).__name__}: {exc})") from None
    from knowfn.commands._args import escape_controls

    sys.stdout.write(escape_controls(text))  # rule names may hold ANSI escapes
    return 0
