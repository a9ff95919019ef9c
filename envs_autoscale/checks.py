"""Checks of the numbers a caller passes to the env and the baselines, each naming the option.

One wording for every option: what it is, what came, and what is allowed. Refusing is the
point: ``int(4.7)`` silently makes a 4-replica service, ``nan <= 0`` is False so a NaN passes
a plain comparison, and ``True`` is an ``int`` to Python. Integral floats (``4.0``, as a YAML
or JSON config may write a count) are accepted as the integer they are.
"""

from __future__ import annotations

import math
import numbers
from typing import Any


def count(name: str, value: Any, *, low: int, high: int | None = None, what: str = "") -> int:
    """``value`` as an integer in ``[low, high]`` (``high`` None: no upper bound): an int, a
    numpy integer or an integral float; ``what`` says what the option is, for the message."""
    about = f" ({what})" if what else ""
    allowed = f"a whole number >= {low}" if high is None else \
        f"a whole number in [{low}, {high}]"
    if isinstance(value, bool | str) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name}{about} must be {allowed}, got {value!r} "
                        f"({type(value).__name__})")
    number = float(value)
    if not math.isfinite(number) or number != math.floor(number):
        raise ValueError(f"{name}{about} must be {allowed}, got {value!r}; it is not "
                         f"truncated or rounded for you: pass an integer")
    if number < low or (high is not None and number > high):
        raise ValueError(f"{name}{about} must be {allowed}, got {value!r}")
    return int(value) if isinstance(value, numbers.Integral) else int(number)


def real(name: str, value: Any, *, what: str = "", positive: bool = False) -> float:
    """``value`` as a finite float, ``> 0`` if ``positive`` else ``>= 0``; ``what`` says
    what the option is, for the message."""
    about = f" ({what})" if what else ""
    allowed = "a finite number > 0" if positive else "a finite number >= 0"
    if isinstance(value, bool | str) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name}{about} must be {allowed}, got {value!r} "
                        f"({type(value).__name__})")
    number = float(value)
    if not math.isfinite(number) or number < 0 or (positive and number == 0):
        raise ValueError(f"{name}{about} must be {allowed}, got {value!r}")
    return number


def non_empty(function: str, name: str, items: list[Any], example: str) -> None:
    """Refuse an empty ``name`` argument of ``function`` (``example``: a value that works)."""
    if not items:
        raise ValueError(f"{function}: {name} is empty; give at least one (e.g. "
                         f"{name}={example})")
