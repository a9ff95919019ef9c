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
        _refuse_to_replace(out)
        if out.is_char_device():  # /dev/null, /dev/stdout: a stream, nothing to replace
            out.write_text(text, encoding="utf-8")
        else:
            from knowfn.runs import atomic_write

            atomic_write(out, text)
    else:
        print(text, end="")
    return 0


def _refuse_to_replace(out: Path) -> None:
    """An existing file is replaced only if it is a JSON Schema (an older copy of this one):
    ``knowfn schema -o rules.yaml`` would otherwise replace a rule file with the schema."""
    from knowfn.errors import KnowfnError

    if not out.is_file() or out.stat().st_size == 0:
        return
    try:
        old = json.loads(out.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        old = None
    if isinstance(old, dict) and "$schema" in old:
        return
    raise KnowfnError(f"schema -o {out}: the file exists and is not a JSON Schema (a rule "
                      f"file?); it was left as it is. Write the schema to a new file, e.g. "
                      f"-o knowfn-rules.schema.json")
