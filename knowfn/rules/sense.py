"""Expressions that are in the language but could never be evaluated, refused at load.

The allow-list (:mod:`~knowfn.rules.expr`) says which constructs an expression may use; this
module holds the few checks on *what they say*, for mistakes that would otherwise load, pass
``knowfn check``, and then leave the rule undefined in every state (the report showing only
"undefined"): the whole observation used as a value (an array has no truth value), a string
compared with a number, a function of numbers given a string, the square root of a negative
constant — and reading ``info``, which expressions cannot see. Each function returns the
node to point at and the message, or None; the checker turns that into a positioned error.
Only what is certain without knowing the env is refused (``obs[9]`` may be fine elsewhere).
"""

from __future__ import annotations

import ast
from collections.abc import Collection, Mapping

NUMBER_FUNCTIONS = frozenset({"abs", "sqrt", "round"})
"""Functions of numbers only (``min``, ``max`` and ``clip`` also order strings)."""

Finding = tuple[ast.AST, str]

BARE_OBS = ("the whole observation 'obs' cannot be used as a value (an array has no single "
            "truth value, and compares element by element): read one element with constant "
            "indices, e.g. obs[0] > 0 or obs[1][2] == 3 (an observation that is one number is "
            "read by a Python @knowfn.feature)")


def short(node: ast.AST, limit: int = 40) -> str:
    """A subexpression as the expert wrote it, cut for a message."""
    text = ast.unparse(node)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def name_list(names: Collection[str], shown: int = 12) -> str:
    """The first ``shown`` of ``names``, sorted, and how many there are in all: messages list
    what a file knows without growing with it (a hostile file may define hundreds)."""
    ordered = sorted(names)
    more = f", ... ({len(ordered)} in all)" if len(ordered) > shown else ""
    return ", ".join(ordered[:shown]) + more


def info_message(known: Collection[str]) -> str:
    """Why ``info`` cannot be read, and what can: obs and the file's features."""
    what = f" ({name_list(known)})" if known else " (this file has none)"
    return (f"'info' cannot be read in rule expressions: they read obs (obs[0], obs[1][2]) "
            f"and the features{what}; compute what you need from info in a Python "
            f"@knowfn.feature (a parameter named info receives it) and list its module under "
            f"features.import")


def is_str(node: ast.AST) -> bool:
    """A string literal."""
    return isinstance(node, ast.Constant) and isinstance(node.value, str)


def numeric(node: ast.AST) -> bool:
    """Whether ``node`` is a number whatever the features hold (or raises): a numeric
    literal, arithmetic (on strings it is refused or undefined), an element of obs
    (observations hold numbers) or a function of numbers."""
    if isinstance(node, ast.Constant):
        return isinstance(node.value, int | float)
    if isinstance(node, ast.BinOp | ast.UnaryOp | ast.Subscript):
        return True
    return (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)
            and node.func.id in NUMBER_FUNCTIONS)


def number(node: ast.AST) -> float | int | None:
    """The value of a numeric constant (optionally negated), else None."""
    sign = 1
    while isinstance(node, ast.UnaryOp) and isinstance(node.op, (ast.USub, ast.UAdd)):
        sign = -sign if isinstance(node.op, ast.USub) else sign
        node = node.operand
    if (isinstance(node, ast.Constant) and isinstance(node.value, (int, float))
            and not isinstance(node.value, bool)):
        return sign * node.value
    return None


def string_number(left: ast.AST, op: str, right: ast.AST) -> Finding | None:
    """A string literal compared with a number: ``<`` raises in every state and ``==`` is
    always False, so such a rule could never mean anything."""
    for text, other in ((left, right), (right, left)):
        if is_str(text) and numeric(other):
            if op in ("==", "!="):
                outcome = "always False" if op == "==" else "always True"
            else:
                outcome = "an error in every state (the rule would never be evaluated)"
            return text, (f"'{op}' compares the string {short(text)} with a number "
                          f"({short(other)}): that is {outcome}; compare with a number "
                          f"(obs[0] < 0.5), or compare a feature that holds text with a "
                          f"string (mode == 'serve')")
    return None


def never_defined_call(fname: str, args: list[ast.expr],
                       values: Mapping[int, int | float]) -> Finding | None:
    """A call that raises in every state whatever the features hold: a string given to a
    function of numbers, or the square root of a negative constant. ``values``: the
    checker's constant values by node id."""
    texts = [a for a in args if is_str(a)]
    if texts and (fname in NUMBER_FUNCTIONS or any(numeric(a) for a in args)):
        return texts[0], (f"{fname}() is given the string {short(texts[0])}: it takes "
                          f"numbers, so the expression could never be evaluated (undefined in "
                          f"every state); pass a number or a feature")
    if fname == "sqrt":
        value = values.get(id(args[0]))
        if value is not None and value < 0:
            return args[0], (f"sqrt() of the negative constant {value!r} is not a real "
                             f"number, so the expression could never be evaluated (undefined "
                             f"in every state)")
    return None


def not_obs(node: ast.Subscript, known: Collection[str]) -> Finding | None:
    """Indexing anything but obs; ``info["x"]`` is told that info is not readable at all."""
    base: ast.AST = node
    while isinstance(base, ast.Subscript):
        base = base.value
    if isinstance(base, ast.Name) and base.id == "info":
        return base, info_message(known)
    if not (isinstance(base, ast.Name) and base.id == "obs"):
        return node, "only obs can be indexed (obs[0], obs[1][2]); features are plain values"
    return None


def is_none(node: ast.AST) -> bool:
    """The literal ``None``."""
    return isinstance(node, ast.Constant) and node.value is None


NONE_OPERAND = ("None is not a number: {what} could never be evaluated (undefined in every "
                "state); to test for a missing value write 'x is None' / 'x is not None'")


def none_operand(operands: list[ast.expr], what: str) -> Finding | None:
    """``None`` as an operand of arithmetic, of an ordering (``<``), or an argument of a
    function: the expression raises in every state."""
    for x in operands:
        if is_none(x):
            return x, NONE_OPERAND.format(what=what)
    return None


def empty_clip(args: list[ast.expr], values: Mapping[int, int | float]) -> Finding | None:
    """``clip(x, lo, hi)`` with constant bounds the wrong way round."""
    lo, hi = values.get(id(args[1])), values.get(id(args[2]))
    if lo is not None and hi is not None and lo > hi:
        return args[1], (f"clip(x, {lo!r}, {hi!r}): the lower bound is above the upper one; "
                         f"write clip(x, {hi!r}, {lo!r})")
    return None
