"""`knowfn list FILE|MODULE...`: the knowledge functions and features a source defines.

A rule file (``*.yaml`` / ``*.yml``, or any existing file) is loaded like ``knowfn check``
would; anything else is imported as a Python module (``envs_breakout.knowledge``) and its
module-level KnowledgeFunction and Feature objects are listed.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence
from pathlib import Path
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
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    return "\n".join("  " + "  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip()
                     for r in rows)


class _NotASource(Exception):
    """A source that is neither a rule file nor a module (the message says why)."""


def _objects(source: str) -> tuple[str, list[Any], list[Any]]:
    from knowfn.core import Feature, KnowledgeFunction
    from knowfn.rules import load_rules

    path = Path(source)
    if path.suffix in (".yaml", ".yml") or path.is_file():
        rules = load_rules(path)
        header = (f"{source} ({rules.name}; actions: {', '.join(rules.actions)}"
                  + (f"; {len(rules.disabled)} disabled" if rules.disabled else "") + ")")
        return header, list(rules), list(rules.features)
    # Anything else is a module: a folder that is also a package name (envs_breakout, from
    # the repository root) is the package.
    try:
        module = importlib.import_module(source)
    except ImportError as exc:
        if path.is_dir():
            raise _NotASource(f"{source}: is a folder, not a rule file nor an importable "
                              f"module ({exc})") from None
        raise
    values = list({id(v): v for v in vars(module).values()}.values())
    fns = [v for v in values if isinstance(v, KnowledgeFunction)]
    feats = [v for v in values if isinstance(v, Feature)]
    return f"{source} (module)", fns, feats


def run(args: argparse.Namespace) -> int:
    from knowfn.rules import RuleError

    status = 0
    for source in args.sources:
        try:
            header, fns, feats = _objects(source)
        except RuleError as exc:
            for p in exc.problems:
                print(p, file=sys.stderr)
            status = 1
            continue
        except _NotASource as exc:
            print(exc, file=sys.stderr)
            status = 1
            continue
        except (Exception, SystemExit) as exc:  # noqa: BLE001 - an unimportable module is a
            # user error, whatever the module raises
            print(f"{source}: cannot import ({type(exc).__name__}: {exc})", file=sys.stderr)
            status = 1
            continue
        print(header)
        rows = [["NAME", "KIND", "WEIGHT", "ACTIONS", "READS", "SOURCE", "ADVICE"]]
        for f in fns:
            rows.append([f.name, f.kind.value, f"{f.weight:g}",
                         ",".join(f.actions) if f.actions else "(tutor's)",
                         ",".join(f.params), _where(f.source), _does(f.fn)])
        for ft in feats:
            rows.append([ft.name, "feature", "", "", ",".join(ft.params), _where(ft.source),
                         ft.description])
        if len(rows) == 1:
            print("  (no knowledge functions or features)")
        else:
            print(_table(rows))
    return status
