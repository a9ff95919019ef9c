"""What generated rule code may call: the runtime helpers, and nothing else.

:mod:`~knowfn.rules.expr` emits Python source that calls these helpers (under names that
start with :data:`HELPER_PREFIX`, which no feature may take) for the operations whose plain
Python meaning is wrong for rules: division by zero and ``%`` on strings are *undefined*
(numpy would give inf with a warning), integers that outgrow :data:`MAX_INT_BITS` become
floats so chained features cannot build ever larger numbers, and ``sqrt``/``clip`` are the
language's own functions. :func:`namespace` is the whole global namespace of generated code:
these helpers and no builtins. The checker folds constants with the same functions
(:data:`FOLD`), so a folded constant means what it would at run time.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Callable
from typing import Any

import numpy as np

HELPER_PREFIX = "__kf_"

#: What Python raises when an expression cannot be evaluated in a state; mapped to Undefined.
RUNTIME_ERRORS: tuple[type[BaseException], ...] = (
    TypeError, ArithmeticError, ValueError, IndexError, KeyError,
)

_SEQUENCES = (str, bytes, bytearray, list, tuple)


def _div(a: Any, b: Any) -> Any:
    if b == 0:  # numpy would return inf/nan with a warning; rules want "undefined"
        raise ZeroDivisionError("division by zero")
    return a / b


def _floordiv(a: Any, b: Any) -> Any:
    if b == 0:
        raise ZeroDivisionError("division by zero")
    return a // b


def _mod(a: Any, b: Any) -> Any:
    if isinstance(a, _SEQUENCES):
        raise TypeError("'%' on strings is not allowed")
    if b == 0:
        raise ZeroDivisionError("modulo by zero")
    return a % b


MAX_INT_BITS = 64
"""Integers from ``+``, ``*`` and ``**`` that outgrow this many bits become floats (or, past
the float range, undefined), so chained features cannot build ever larger numbers."""


def _small(x: Any) -> Any:
    if type(x) is int and x.bit_length() > MAX_INT_BITS:
        return float(x)  # OverflowError (undefined) past the float range
    return x


def _operands(a: Any, b: Any, what: str) -> tuple[Any, Any]:
    if isinstance(a, _SEQUENCES) or isinstance(b, _SEQUENCES):
        raise TypeError(f"'{what}' on strings or sequences is not allowed")
    return _small(a), _small(b)


def _add(a: Any, b: Any) -> Any:
    if type(a) is float and type(b) is float:  # the common case, no checks needed
        return a + b
    a, b = _operands(a, b, "+")
    return _small(a + b)


def _mul(a: Any, b: Any) -> Any:
    if type(a) is float and type(b) is float:
        return a * b
    a, b = _operands(a, b, "*")
    return _small(a * b)


def _pow(a: Any, b: Any) -> Any:
    a, b = _operands(a, b, "**")
    value = a ** b
    if type(value) is complex:
        raise ValueError("'**' gives a complex number (a negative base and a fractional "
                         "exponent)")
    return _small(value)


class Missing(TypeError):
    """A value the expression reads is missing in this state: a feature that is None, or an
    element of obs that is NaN. Generated rule code tells it apart from the expression
    itself raising (:class:`knowfn.errors.ConditionRaised`): the first is a fact of the state,
    the second usually a mistake in the rule, which the report and a warning show (an inline
    feature is None where a value is missing, and faults where it raises)."""


def _nan(read: str) -> Any:
    raise Missing(f"{read} is NaN")


def _clip(x: Any, lo: Any, hi: Any) -> Any:
    if x < lo:
        return lo
    if x > hi:
        return hi
    return x


def _sqrt(x: Any) -> float:
    return math.sqrt(x)


def _num(x: Any) -> Any:
    """A numpy scalar as the Python number it holds; anything else as it is.

    Rule arithmetic is Python's (docs/rules.md), and numpy's differs where it matters to a
    rule: ``uint8`` wraps (``10 - 50`` is 216 on an Atari frame or RAM byte), float32
    ``0 ** -1`` is ``inf`` and a negative ``** 0.5`` is NaN with a warning instead of an
    undefined state, int64 overflows silently. Every value an expression reads (an element
    of ``obs``, a feature) goes through here; Python functions still get the values as they
    are."""
    return x.item() if isinstance(x, np.generic) else x


def nan_guarded(read: str) -> str:
    """Generated code for reading ``read`` (``obs[0]``), undefined where it is NaN.

    NaN compares False with everything, so ``not (obs[0] > 0)`` would hold wherever obs[0]
    is NaN: a NaN element is a missing value, like a None feature. The test is inline
    (``x == x`` is False only for NaN) and calls out only when it fails. The value is read
    as a Python number (:func:`_num`)."""
    t = f"{HELPER_PREFIX}v"
    return (f"({t} if ({t} := {HELPER_PREFIX}num({read})) == {t} "
            f"else {HELPER_PREFIX}nan({read!r}))")


PLAIN = frozenset({float, int, bool, str})
"""Types a feature's value is read as it is, with no call (the usual case)."""


def _read(x: Any, name: str) -> Any:
    if x is None:
        raise Missing(f"feature {name!r} is None")
    return _num(x)


def feature_read(name: str) -> str:
    """Generated code for reading feature ``name``: undefined where it is None, a numpy
    scalar as its Python number (:func:`_num`). The test of the type is inline: a plain
    Python value is read with no call."""
    return (f"({name} if {HELPER_PREFIX}type({name}) in {HELPER_PREFIX}plain "
            f"else {HELPER_PREFIX}read({name}, {name!r}))")


HELPERS: dict[str, Callable[..., Any]] = {
    "abs": abs, "min": min, "max": max, "round": round, "sqrt": _sqrt, "clip": _clip,
    "div": _div, "floordiv": _floordiv, "mod": _mod, "mul": _mul, "add": _add, "pow": _pow,
    "nan": _nan, "num": _num, "read": _read,
}

HELPER_OPS: dict[type[ast.operator], str] = {
    ast.Add: "add", ast.Mult: "mul", ast.Pow: "pow", ast.Mod: "mod",
}
FOLD: dict[type[ast.operator], Callable[[Any, Any], Any]] = {
    ast.Add: _add, ast.Sub: lambda a, b: _small(a - b), ast.Mult: _mul, ast.Pow: _pow,
    ast.Div: _div, ast.FloorDiv: _floordiv, ast.Mod: _mod,
}


_NAMESPACE: dict[str, Any] = {HELPER_PREFIX + k: v for k, v in HELPERS.items()}
_NAMESPACE[HELPER_PREFIX + "plain"] = PLAIN
_NAMESPACE[HELPER_PREFIX + "type"] = type


def namespace() -> dict[str, Any]:
    """Globals for generated code: the helpers and nothing else (no builtins)."""
    ns = _NAMESPACE.copy()
    ns["__builtins__"] = {}
    return ns


def fold(op: type[ast.operator], a: int | float | None,
         b: int | float | None) -> tuple[int | float | None, str | None]:
    """Constant-fold ``+ - * ** / // %`` on two numeric constants (literals, possibly
    negated, or folded already), with the runtime helpers' semantics (a huge integer becomes
    a float): ``(value, None)``; ``(None, None)`` where an operand is not constant (the
    helper computes it at run time); ``(None, why)`` where the constants give no finite number
    (``1e308 * 10``, ``10.0 ** 400``, ``(-8) ** 0.5``): such a part is the same in every
    state, inf, NaN or undefined everywhere, and the checker refuses it as it refuses the
    literal ``1e999``. The checker records the operands' values as it emits them, so folding
    a chain of n operators costs O(n), not O(n²)."""
    if a is None or b is None:
        return None, None
    try:
        value = FOLD[op](a, b)
    except OverflowError:
        return None, "overflows"
    except RUNTIME_ERRORS as exc:
        return None, str(exc) or type(exc).__name__
    if type(value) is float and not math.isfinite(value):
        return None, f"gives {value!r}"
    if type(value) not in (int, float):
        return None, None  # (left to the helper at run time, as before)
    return value, None
