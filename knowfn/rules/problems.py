"""Problems found in a rule file, and the exception that carries all of them.

Loading collects every problem it can find instead of stopping at the first, so that one
``knowfn check`` run shows an expert everything to fix. Each problem prints as one line,
``FILE:LINE:COL: rule 'NAME': message`` (1-based; the rule part only inside a rule), the
format editors and CI annotators already understand.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from knowfn.errors import KnowfnError


@dataclass(frozen=True, slots=True)
class Problem:
    """One thing wrong in a rule file, at a 1-based line and column."""

    file: str
    line: int
    column: int
    message: str
    rule: str | None = None

    def __str__(self) -> str:
        where = f"rule {self.rule!r}: " if self.rule is not None else ""
        return f"{self.file}:{self.line}:{self.column}: {where}{self.message}"


MAX_PROBLEMS = 100
"""At most this many problems are listed; one more line says how many were left out."""


class RuleError(KnowfnError, ValueError):
    """A rule file cannot be loaded; ``problems`` lists the problems found, in file order.

    Past :data:`MAX_PROBLEMS` only the first are kept, and a last problem (at the position of
    the first left out) says how many more there were: a hostile file could have tens of
    thousands, and nobody reads past the first hundred.
    """

    def __init__(self, problems: Iterable[Problem]) -> None:
        found = sorted(problems, key=lambda p: (p.file, p.line, p.column))
        if len(found) > MAX_PROBLEMS + 1:
            first_left_out = found[MAX_PROBLEMS]
            more = len(found) - MAX_PROBLEMS
            found = [*found[:MAX_PROBLEMS], Problem(
                first_left_out.file, first_left_out.line, first_left_out.column,
                f"... and {more} more problems from here on (only the first {MAX_PROBLEMS} "
                f"are listed); fix these and check again")]
        self.problems: list[Problem] = found
        super().__init__("\n".join(str(p) for p in self.problems))

    def __reduce__(self) -> tuple[type[RuleError], tuple[list[Problem]]]:
        return (RuleError, (self.problems,))
