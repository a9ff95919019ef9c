"""What every compiling stage of one rule file shares: its problems and its budgets.

The stages (:mod:`~knowfn.rules.graph` for features, :mod:`~knowfn.rules.compile` for rules)
report into one :class:`FileContext`, so problems come out in one list (an expert sees them
all at once) and the file-wide budgets hold across stages: all the file's expressions
together are bounded (:data:`~knowfn.rules.limits.MAX_EXPRESSION_CHARS`,
:data:`~knowfn.rules.limits.MAX_EXPRESSION_PARTS`), and so are its "did you mean" hints
(:data:`~knowfn.rules.limits.MAX_HINTS`, :data:`~knowfn.rules.limits.HINT_COMPARISONS`).
That is what keeps loading any file, however hostile, bounded and linear.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from knowfn.core import SourceLocation
from knowfn.rules.expr import Checked, ExprError, check
from knowfn.rules.imports import refused
from knowfn.rules.limits import (
    HINT_COMPARISONS,
    MAX_EXPRESSION_CHARS,
    MAX_EXPRESSION_PARTS,
    MAX_HINTS,
)
from knowfn.rules.loader import DataPath, Document
from knowfn.rules.problems import Problem
from knowfn.suggest import did_you_mean


class Skipped(Exception):
    """An expression left unchecked: the file's expression budget is spent (and reported)."""


def listing(actions: tuple[str, ...]) -> str:
    """The file's actions for a message: all of them when few, else how many."""
    if len(actions) <= 20:
        return f"(actions: {', '.join(actions)})"
    return f"(the file lists {len(actions)} actions: {', '.join(actions[:5])}, ...)"


@dataclass
class FileContext:
    """One rule file being compiled: where problems go, and what its budgets have left."""

    doc: Document
    problems: list[Problem] = field(default_factory=list)
    folder: Path | None = None  # the rule file's folder: its modules win over same-named ones
    allow_imports: bool = True
    compared: int = 0  # spent of the file's hint budget (see hint)
    chars: int = 0  # spent of the file's expression budgets (see check_expr)
    parts: int = 0
    over_budget: bool = False

    @property
    def file(self) -> str:
        return self.doc.file

    def fail(self, path: DataPath, message: str, *, key: bool = False,
             rule: str | None = None) -> None:
        self.problems.append(self.doc.problem(path, message, key=key, rule=rule))

    def expr_fail(self, path: DataPath, exc: ExprError, rule: str | None = None,
                  what: str = "") -> None:
        """``exc`` at its column in the expression at ``path``; ``what`` ("feature 'x': ")
        names what the expression defines where no rule does."""
        line, col = self.doc.expr_position(path, exc.offset)
        self.problems.append(Problem(self.file, line, col, f"{what}{exc.message}", rule))

    def location(self, path: DataPath) -> SourceLocation:
        line, col = self.doc.position(path)
        return SourceLocation(self.file, line, col)

    def check_expr(self, source: str, known: Collection[str]) -> Checked:
        """:func:`~knowfn.rules.expr.check` within the file's budgets: all its expressions
        together may hold at most :data:`MAX_EXPRESSION_CHARS` characters and
        :data:`MAX_EXPRESSION_PARTS` parts, which bounds the time spent parsing and compiling
        them whatever the file. Past a budget the expression is a problem and every later
        one is skipped (:class:`Skipped`: one message is enough)."""
        if self.over_budget:
            raise Skipped
        self.chars += len(source)
        what = None
        if self.chars > MAX_EXPRESSION_CHARS:
            what = f"{MAX_EXPRESSION_CHARS} characters"
        else:
            checked = check(source, known, self.hint)
            self.parts += checked.parts
            if self.parts <= MAX_EXPRESSION_PARTS:
                return checked
            what = f"{MAX_EXPRESSION_PARTS} parts (names, numbers, operators)"
        self.over_budget = True
        raise ExprError(f"the expressions of this file add up to more than {what}, the most "
                        f"one file may hold (later expressions are not checked); move rules "
                        f"into several files, or compute long conditions in a Python "
                        f"@knowfn.feature", 0)

    def hint(self, name: str, choices: Collection[str]) -> str:
        """A "did you mean" suffix, for the first :data:`MAX_HINTS` problems only, and
        while the file's :data:`HINT_COMPARISONS` are not spent (difflib compares the name
        with every candidate, at up to a tenth of a millisecond each)."""
        if len(self.problems) >= MAX_HINTS or self.compared + len(choices) > HINT_COMPARISONS:
            return ""
        self.compared += len(choices)
        return did_you_mean(name, choices)

    def refuse_imports(self, section: str, entries: Sequence[str]) -> bool:
        """With imports disabled, report every entry of ``section``.import; True if so."""
        if self.allow_imports:
            return False
        for j, entry in enumerate(entries):
            self.fail((section, "import", j), refused(entry))
        return True
