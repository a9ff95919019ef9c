"""Containing knowledge functions' mistakes: read-only state, timing, fault wording.

Knowledge functions are ordinary Python, trusted like any library code (see docs/security.md),
but they can still make mistakes that would silently corrupt training: writing into the
observation that the other functions, the agent and its replay buffer share, or ending the
program with ``SystemExit``. This module holds the small, hot-path-cheap pieces the tutor
uses to contain such mistakes (see :mod:`knowfn.tutor` for the guarantees).
"""

from __future__ import annotations

import sys
import time
import types
from collections.abc import Callable
from typing import Any

import numpy as np

#: Exceptions a knowledge function may raise that still stop the program (Ctrl-C, and the
#: interpreter closing a generator); every other BaseException is the function's fault.
PASS_THROUGH = (KeyboardInterrupt, GeneratorExit)
#: The start of the note a Ctrl-C carries out of a knowledge function (:func:`stopped_inside`).
STOPPED_INSIDE = "knowfn: stopped inside "


def stopped_inside(exc: BaseException, what: str) -> None:
    """Note on a ``KeyboardInterrupt`` which function it stopped (``what``: "guide 'g'").

    A function that never returns (a loop waiting on a socket, a retry without a limit)
    hangs training with nothing to say which one; the user's Ctrl-C then names it
    (``knowfn`` prints the note). Only the innermost function is named; costs nothing until
    the interrupt."""
    notes = getattr(exc, "__notes__", ())
    if isinstance(exc, KeyboardInterrupt) and not any(
            isinstance(n, str) and n.startswith(STOPPED_INSIDE) for n in notes):
        exc.add_note(STOPPED_INSIDE + what)


def stopped_where(exc: BaseException) -> str | None:
    """The function :func:`stopped_inside` named on ``exc`` ("guide 'g' (file.py:4)"), or
    None."""
    for n in getattr(exc, "__notes__", ()):
        if isinstance(n, str) and n.startswith(STOPPED_INSIDE):
            return n[len(STOPPED_INSIDE):]
    return None


#: Values that cannot be changed in place: handed to functions as they are.
IMMUTABLE = frozenset({int, float, bool, str, bytes, complex, type(None), np.float64,
                       np.float32, np.float16, np.int64, np.int32, np.int16, np.int8,
                       np.uint64, np.uint32, np.uint16, np.uint8, np.bool_})
_READONLY_DEPTH = 4


def readonly_array(a: np.ndarray[Any, Any]) -> np.ndarray[Any, Any]:
    """A read-only view of ``a`` (no copy); ``a`` keeps its own flags, so the caller's
    array stays writable."""
    view = a.view()
    view.setflags(write=False)  # cheaper than reading a.flags first (a flags object each)
    return view


def readonly(value: Any, _depth: int = 0) -> Any:
    """What knowledge functions get for ``value``: arrays as read-only views (no copy),
    dicts as read-only mappings, lists as tuples, sets as frozensets, nested a few levels
    deep; anything else as it is."""
    cls = value.__class__
    if cls in IMMUTABLE:
        return value
    if isinstance(value, np.ndarray):
        return readonly_array(value)
    if _depth >= _READONLY_DEPTH:
        return value
    if isinstance(value, dict):
        if IMMUTABLE.issuperset(map(type, value.values())):
            return types.MappingProxyType(value)
        return types.MappingProxyType({k: readonly(v, _depth + 1) for k, v in value.items()})
    if isinstance(value, list):
        if IMMUTABLE.issuperset(map(type, value)):
            return tuple(value)
        return tuple(readonly(v, _depth + 1) for v in value)
    if isinstance(value, tuple):
        items = [readonly(v, _depth + 1) for v in value]
        if all(a is b for a, b in zip(items, value, strict=True)):
            return value
        make = getattr(cls, "_make", None)  # a namedtuple keeps its type
        return make(items) if make is not None else tuple(items)
    if isinstance(value, set):
        return frozenset(value)
    return value


def timed_caller(call: Callable[[list[Any]], Any], ns: list[int],
                 i: int) -> Callable[[list[Any]], Any]:
    """``call``, adding its wall time in ns to ``ns[i]`` (whatever it returns or raises)."""
    clock = time.perf_counter_ns

    def timed(values: list[Any]) -> Any:
        t0 = clock()
        try:
            return call(values)
        finally:
            ns[i] += clock() - t0
    return timed


def clean_weight(w: float) -> float:
    """A learned weight as the vote can use it: finite and >= 0 (NaN counts as 0)."""
    if w != w or w <= 0.0:
        return 0.0
    return min(w, sys.float_info.max)


def describe_exception(exc: BaseException) -> str:
    """How a fault message describes an exception (with a hint for writes into the state)."""
    if isinstance(exc, ValueError) and "read-only" in str(exc):
        return (f"tried to write into the state it was given ({exc!r}); knowledge functions "
                f"see read-only obs, info and feature arrays, so that no function changes what "
                f"the others, the agent or its replay buffer see; copy first (np.array(obs)) "
                f"to get a scratch array")
    if not isinstance(exc, Exception):
        return (f"raised {exc!r} ({type(exc).__name__} is not an Exception, but a knowledge "
                f"function cannot end training)")
    return f"raised {exc!r}"


def slow_call_warnings(labels: list[str], ns: list[int], n: int,
                       limit_ns: float) -> list[tuple[str, str]]:
    """(key, message) for each function whose mean time per call over ``n`` timed calls
    exceeds ``limit_ns``, or, when none does, for the whole advise if the functions together
    do (the tutor warns once per key)."""
    out = []
    for label, total in zip(labels, ns, strict=True):
        if total / n > limit_ns:
            out.append(("slow:" + label, (
                f"{label} takes {total / n / 1e6:.3g} ms per call on average over {n} calls "
                f"(more than slow_call_ms={limit_ns / 1e6:g}); the tutor calls it on every "
                f"env step, so training runs at most {1e9 * n / total:.3g} steps/s. Make it "
                f"cheaper (compute shared work once, as a feature), or raise "
                f"Tutor(slow_call_ms=...) (warned once)")))
    together = sum(ns)
    if not out and together / n > limit_ns:
        out.append(("__slow_advise__", (
            f"the tutor's functions take {together / n / 1e6:.3g} ms per advised state "
            f"together (more than slow_call_ms={limit_ns / 1e6:g}); report(timing=True) "
            f"shows each one's us_per_call (warned once)")))
    return out
