"""`knowfn list FILE|MODULE...`: the knowledge functions and features a source defines.

A rule file (``*.yaml`` / ``*.yml``, or any existing file) is loaded like ``knowfn check``
would; anything else is imported as a Python module (``envs_breakout.knowledge``) and its
module-level KnowledgeFunction and Feature objects are listed.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any

HELP = "list the knowledge functions and features of rule files or Python modules"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("sources", nargs="+", metavar="FILE|MODULE",
                        help="rule files or importable module paths")


def _where(source: Any) -> str:
    if source is None:
        return "?"
    return f"{source.file}:{source.line}" if source.line is not None else str(source.file)


def _does(fn: Any) -> str:
    """What a rule compiled from YAML advises (``prefer FIRE``), from its program."""
    from knowfn.rules.program import Program

    prog = getattr(fn, "__self__", None)
    if not isinstance(prog, Program):
        return ""
    r = prog.result
    if prog.mode == "guide":
        shown = r if isinstance(r, str) else ", ".join(
            f"{k}:{v:g}" if len(set(r.values())) > 1 else k for k, v in r.items())
        when = f" when {' '.join(prog.source.split())}" if prog.source else ""
        return f"prefer {shown}{when}"
    when = f" when {' '.join(prog.source.split())}" if prog.source else ""
    return f"forbid {', '.join(r)}{when}"


def _table(rows: Sequence[Sequence[str]]) -> str:
    from knowfn.commands._args import escape_controls

    rows = [[escape_controls(c) for c in r] for r in rows]  # names may hold ANSI escapes
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return "\n".join("  " + "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip()
                     for r in rows)


def _objects(source: str) -> tuple[str, list[Any], list[Any]]:
    from knowfn.sources import load_knowledge

    k = load_knowledge(source, what="knowfn list", require_functions=False)
    if k.rules is None:
        return f"{source} (module)", list(k.functions), list(k.features)
    rules = k.rules
    header = (f"{source} ({rules.name}; actions: {', '.join(rules.actions)}"
              + (f"; {len(rules.disabled)} disabled" if rules.disabled else "") + ")")
    return header, list(rules), list(rules.features)


def _escape(text: str) -> str:
    from knowfn.commands._args import escape_controls

    return escape_controls(text)


def run(args: argparse.Namespace) -> int:
    from knowfn.errors import KnowfnError
    from knowfn.rules import RuleError

    status = 0
    for source in args.sources:
        try:
            header, fns, feats = _objects(source)
        except RuleError as exc:
            for p in exc.problems:
                print(_escape(str(p)), file=sys.stderr)
            status = 1
            continue
        except KnowfnError as exc:
            print(_escape(str(exc)), file=sys.stderr)
            status = 1
            continue
        print(_escape(header))
        rows = [["NAME", "KIND", "WEIGHT", "ACTIONS", "READS", "SOURCE", "ADVICE"]]
        for f in fns:
            rows.append([f.name, f.kind.value,
                         f"{f.weight:g}" if f.kind.value == "guide" else "-",  # (no weight)
                         ",".join(f.actions) if f.actions else "(tutor's)",
                         ",".join(f.params), _where(f.source), _does(f.fn)])
        for ft in feats:
            rows.append([ft.name, "feature", "", "", ",".join(ft.params), _where(ft.source),
                         " ".join((ft.description or "").split())])  # (one line per row)
        if len(rows) == 1:
            print("  (no knowledge functions or features)")
        else:
            print(_table(rows))
    return status
