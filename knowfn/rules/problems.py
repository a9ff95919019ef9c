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


class RuleError(KnowfnError, ValueError):
    """A rule file cannot be loaded; ``problems`` lists every problem found, in file order."""

    def __init__(self, problems: Iterable[Problem]) -> None:
        self.problems: list[Problem] = sorted(problems, key=lambda p: (p.file, p.line,
                                                                       p.column))
        super().__init__("\n".join(str(p) for p in self.problems))

    def __reduce__(self) -> tuple[type[RuleError], tuple[list[Problem]]]:
        return (RuleError, (self.problems,))
