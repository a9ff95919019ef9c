"""The one "did you mean" of knowfn: the closest known name to a misspelt one.

Every lookup that fails on a name (an unknown feature in a rule file or a tutor, an unknown
action, field or function) ends its message with the same suffix, computed the same way, so
an expert sees one style everywhere. Torch-free and dependency-free (``difflib``), so the
rule loader, the tutor and the agent's config can all use it.

Cost: :func:`difflib.get_close_matches` compares the name with every candidate (up to a
tenth of a millisecond each); callers that may be asked for many hints on hostile input
bound them themselves (``knowfn.rules.limits.HINT_COMPARISONS``).
"""

from __future__ import annotations

import difflib
from collections.abc import Callable, Collection, Iterable

Hint = Callable[[str, Collection[str]], str]
"""What makes the "did you mean" suffix of an unknown name from the name and the candidates:
:func:`did_you_mean`, or a caller's own that stops once its budget is spent."""


def closest(name: str, choices: Iterable[str]) -> str | None:
    """The known name most like ``name`` (difflib's ratio, at least 0.6), or None."""
    close = difflib.get_close_matches(name, sorted(choices), n=1)
    return close[0] if close else None


def did_you_mean(name: str, choices: Iterable[str]) -> str:
    """``" — did you mean 'ball_x'?"`` for the closest of ``choices``, or ``""`` when none is
    close: a suffix to append to an "unknown name" message as it is."""
    match = closest(name, choices)
    return f" — did you mean {match!r}?" if match is not None else ""
