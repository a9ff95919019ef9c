"""Caps on what one rule file may hold, checked before any costly stage runs.

A rule file may come from anyone (a shared repository, a downloaded run folder), and
``knowfn check`` runs in CI, so loading has to finish quickly whatever the file holds. The
caps below make every stage's work bounded and linear in the file's size; together they keep
``knowfn check`` of any file under the size cap well inside two seconds (the test
``tests/adversarial/test_rules_hostile.py::test_worst_case_files_check_quickly`` builds the
worst cases just under each cap). They are generous for files written by people: the
Breakout rules are a few dozen lines.

The caps that the reader and the expression checker enforce themselves live with them and are
re-exported here, so this module lists them all (``docs/rules.md`` documents them).
"""

from __future__ import annotations

from typing import Any

from knowfn.rules.expr import MAX_DEPTH, MAX_INT_DIGITS, MAX_NODES, MAX_SOURCE
from knowfn.rules.loader import (
    MAX_FILE_BYTES,
    MAX_NESTING,
    MAX_NUMBER_CHARS,
    MAX_YAML_NODES,
    DataPath,
    Document,
)
from knowfn.rules.problems import MAX_PROBLEMS, Problem

MAX_RULES = 1_000
"""Rules in one file (enabled or not). Every rule is compiled into a Python function."""
MAX_ACTIONS = 1_000
"""Action names in one file (Atari games have at most 18)."""
MAX_FEATURES = 500
"""Inline features (``features.define``) in one file."""
MAX_EXPRESSION_CHARS = 50_000
"""Characters of all the expressions of one file together (``when`` and inline features):
parsing costs time per character. A thousand conditions of fifty characters fit."""
MAX_EXPRESSION_PARTS = 10_000
"""Parts (syntax-tree nodes: names, numbers, operators) of all the expressions of one file
together: checking and compiling cost time per part. ``ball_x < paddle_left`` has six."""
MAX_IMPORTS = 100
"""Entries in ``features.import`` and in ``functions.import``, each."""
MAX_HINTS = 50
"""Only the first problems of a file get a "did you mean" hint: each hint compares a name
with every candidate, and a hostile file could otherwise ask for a hundred thousand."""
HINT_COMPARISONS = 1_000
"""Name comparisons all the hints of one file may make together."""

#: (where in the file, the cap, what is counted, the advice)
_COUNTED: tuple[tuple[DataPath, int, str, str], ...] = (
    (("rules",), MAX_RULES, "rules", "split it into several rule files"),
    (("actions",), MAX_ACTIONS, "actions", "no environment needs that many names"),
    (("features", "define"), MAX_FEATURES, "inline features",
     "compute several values in one Python @knowfn.feature"),
    (("features", "import"), MAX_IMPORTS, "features.import entries", "import whole modules"),
    (("functions", "import"), MAX_IMPORTS, "functions.import entries", "import whole modules"),
)

__all__ = ["HINT_COMPARISONS", "MAX_ACTIONS", "MAX_DEPTH", "MAX_EXPRESSION_CHARS",
           "MAX_EXPRESSION_PARTS", "MAX_FEATURES", "MAX_FILE_BYTES", "MAX_HINTS",
           "MAX_IMPORTS", "MAX_INT_DIGITS", "MAX_NESTING", "MAX_NODES", "MAX_NUMBER_CHARS",
           "MAX_PROBLEMS", "MAX_RULES", "MAX_SOURCE", "MAX_YAML_NODES", "count_problems"]


def count_problems(doc: Document) -> list[Problem]:
    """One problem per list or mapping of ``doc`` that holds more than its cap, at the first
    item past the cap (nothing else is checked in such a file: it is refused as a whole)."""
    out = []
    for path, cap, what, advice in _COUNTED:
        value: Any = doc.data
        for part in path:
            value = value.get(part) if isinstance(value, dict) else None
        if not isinstance(value, (list, dict)) or len(value) <= cap:
            continue
        first_over: DataPath = (*path, cap if isinstance(value, list) else list(value)[cap])
        out.append(doc.problem(first_over, f"{'.'.join(map(str, path))}: the file has "
                                           f"{len(value)} {what}, at most {cap} are allowed "
                                           f"per file ({advice})",
                               key=isinstance(value, dict)))
    return out
