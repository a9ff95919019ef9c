"""`knowfn schema`: the JSON Schema of the rule file format (for editor validation)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from knowfn.commands import _args

HELP = "print the JSON Schema of the rule file format"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("-o", "--output", metavar="FILE", type=_args.path,
                        help="write the schema to FILE instead of stdout")


def run(args: argparse.Namespace) -> int:
    from knowfn.rules import rule_schema

    text = json.dumps(rule_schema(), indent=2) + "\n"
    if args.output:
        _args.check_output_file(args.output, "schema -o")
        out = Path(args.output)
        if out.is_char_device():  # /dev/null, /dev/stdout: a stream, nothing to replace
            out.write_text(text, encoding="utf-8")
        else:
            from knowfn.runs import atomic_write

            atomic_write(out, text)
    else:
        print(text, end="")
    return 0
