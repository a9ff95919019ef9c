"""`knowfn config show`: a preset as a commented YAML file, which ``knowfn train --config``
reads back (the reader: :mod:`knowfn.commands._config_file`).

``knowfn config show`` writes each field under its docstring as ``#`` comments, taken from
agents/config.py's source with :mod:`ast` (:func:`field_docs`), so the text lives in one
place; what it prints loads back unchanged (``tests/agents/test_config_files.py``,
``tests/agents/test_config_sections.py``).
"""

from __future__ import annotations

import argparse
import re
from typing import Any

from knowfn.commands import _args
from knowfn.sweep.spec import PRESETS

HELP = "print a config preset as commented YAML (edit it, then knowfn train --config FILE.yaml)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    show = sub.add_parser("show", help="print a preset's fields as YAML",
                          description="print a preset's fields as YAML (knowfn train --config "
                          "reads it back)")
    show.add_argument("--preset", choices=PRESETS, default="classic",
                      help="which preset (default classic)")
    show.add_argument("--steps", type=_args.at_least(1), default=None,
                      help="total_steps (the cpu preset scales its schedules to it)")


def run(args: argparse.Namespace) -> int:
    from agents import DQNConfig

    scaled = {"total_steps": args.steps} if args.steps else {}
    config = DQNConfig.preset_named(args.preset, **scaled)
    steps = f" --steps {args.steps}" if args.steps else ""
    print(to_yaml(config.to_dict(), f"knowfn config show --preset {args.preset}{steps}"), end="")
    return 0


def to_yaml(values: dict[str, Any], origin: str) -> str:
    """``values`` as a YAML mapping in field order, headed by where it came from, each field
    under its docstring (from ``agents/config.py``, :func:`field_docs`) as ``#`` comments: a
    commented config file that ``knowfn train --config`` reads back unchanged."""
    import textwrap

    import yaml

    docs, sections = field_docs(), field_sections()
    lines = [f"# {origin}",
             "# DQNConfig's fields, each under its docstring (agents/config.py); edit the values",
             "# and train with: knowfn train --config FILE.yaml (SB3's names work too).", ""]
    for name, value in values.items():
        if name in sections:
            lines += [f"# === {sections[name]} ===", ""]
        text = " ".join(docs.get(name, "").split()).replace("``", "`")
        lines += [f"# {line}" for line in textwrap.wrap(text, width=94,
                                                        break_on_hyphens=False)]
        flow = None if isinstance(value, list | tuple) else False  # [128, 128] on one line
        lines.append(yaml.safe_dump({name: value}, sort_keys=False,
                                    default_flow_style=flow).rstrip("\n"))
        lines.append("")
    return "\n".join(lines)


def _config_class_node() -> Any:
    """The ``class DQNConfig`` node of agents/config.py's source, and the source's lines."""
    import ast
    import inspect

    import agents.config

    source = inspect.getsource(agents.config)
    tree = ast.parse(source)
    node = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "DQNConfig")
    return node, source.splitlines()


def field_docs() -> dict[str, str]:
    """Each ``DQNConfig`` field's docstring (the string literal under it in agents/config.py),
    read from the source with :mod:`ast`, so the text is written once."""
    import ast
    import inspect
    import itertools

    node, _lines = _config_class_node()
    out: dict[str, str] = {}
    for stmt, after in itertools.pairwise(node.body):
        if (isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name)
                and isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant)
                and isinstance(after.value.value, str)):
            out[stmt.target.id] = inspect.cleandoc(after.value.value)
    return out


def field_sections() -> dict[str, str]:
    """The field each ``# --- title ---`` comment of ``DQNConfig`` heads → the title."""
    import ast

    node, lines = _config_class_node()
    heading = re.compile(r"^\s*#\s*-{3}\s*(.*?)\s*-*\s*$")
    out: dict[str, str] = {}
    previous_end = node.lineno
    for stmt in node.body:
        if isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name):
            for line in lines[previous_end:stmt.lineno - 1]:
                m = heading.match(line)
                if m and m.group(1):
                    out[stmt.target.id] = m.group(1)
        previous_end = stmt.end_lineno or stmt.lineno
    return out
