"""The ``knowfn`` command line: one sub-command per module in :mod:`knowfn.commands`.

Each command module defines ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int`` and imports nothing heavy at module level, so ``knowfn check`` never
pays for torch. Errors a user can fix (:class:`knowfn.errors.KnowfnError`, a missing file)
print one clear line and exit 1 instead of a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from types import ModuleType

from knowfn.errors import KnowfnError

COMMANDS: tuple[str, ...] = (
    "check", "schema", "list", "play", "train", "eval", "report", "compare",
)


def _module(name: str) -> ModuleType:
    return importlib.import_module(f"knowfn.commands.{name.replace('list', 'list_')}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="knowfn",
        description="Knowledge functions that tutor a reinforcement-learning agent (Tutor4RL).",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        mod = _module(name)
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args._run(args))
    except KnowfnError as exc:
        print(f"knowfn {args.command}: error: {exc}", file=sys.stderr)
        return 1
    except FileNotFoundError as exc:
        print(f"knowfn {args.command}: error: {exc.filename or exc}: no such file or folder",
              file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"knowfn {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
