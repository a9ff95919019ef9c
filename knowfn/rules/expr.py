"""The safe expression language of rule files: parse, check against an allow-list, generate code.

A ``when`` condition or an inline feature is parsed with :func:`ast.parse`, walked once to
check every node against a small allow-list (and bounds on size, depth and exponents), and then
turned into Python *source text* built only from the checked nodes. That text is compiled once,
at load time, into an ordinary function whose parameters are the feature names it reads, so
evaluating a rule costs what the hand-written Python would (no interpretation per node, no
``eval`` of the user's text: the generated text contains nothing the checker did not allow).

Why generated code and not closures: a closure per node costs a Python call per node on every
state; generated code costs one call per rule. The runtime guards that matter (a ``None``
feature in arithmetic, division by zero, an index off the end of ``obs``) come from Python
itself raising ``TypeError``/``ZeroDivisionError``/``IndexError``, which the caller turns into
:class:`knowfn.errors.Undefined` with one ``try`` around the whole body (a missing value — a
None feature, a NaN element of obs, tested inline — apart from the expression raising). The
functions the generated code may call live in :mod:`~knowfn.rules.runtime` (re-exported
here); what is in the language but could never be evaluated is refused by
:mod:`~knowfn.rules.sense`.
"""

from __future__ import annotations

import ast
import math
from collections.abc import Collection
from dataclasses import dataclass

from knowfn.rules import sense
from knowfn.rules.runtime import (
    HELPER_OPS,
    HELPER_PREFIX,
    HELPERS,
    MAX_INT_BITS,
    RUNTIME_ERRORS,
    feature_read,
    fold,
    namespace,
    nan_guarded,
)
from knowfn.rules.syntax import MAX_SOURCE, ExprError, char_offset, parse
from knowfn.suggest import Hint, did_you_mean

#: Bounds on one expression. They keep load time and evaluation time small whatever the text.
MAX_NODES = 400
MAX_DEPTH = 32
MAX_EXPONENT = 16
"""``x ** k`` needs a constant ``k`` with ``|k| <= MAX_EXPONENT``."""
MAX_POWER_PRODUCT = 256
"""Nested powers multiply: ``(x ** 16) ** 16`` is ``x ** 256``, the most allowed."""
MAX_INT_DIGITS = 18
MAX_STRING = 200

#: Functions an expression may call, with the argument counts each accepts.
FUNCTIONS: dict[str, tuple[int, int]] = {
    "abs": (1, 1), "min": (2, 8), "max": (2, 8), "round": (1, 2), "sqrt": (1, 1),
    "clip": (3, 3),
}
RESERVED = frozenset({"obs", "info", "True", "False", "None"})
_BINOPS: dict[type[ast.operator], str] = {
    ast.Add: "+", ast.Sub: "-", ast.Mult: "*", ast.Div: "/", ast.FloorDiv: "//",
    ast.Mod: "%", ast.Pow: "**",
}
_CMPOPS: dict[type[ast.cmpop], str] = {
    ast.Eq: "==", ast.NotEq: "!=", ast.Lt: "<", ast.LtE: "<=", ast.Gt: ">", ast.GtE: ">=",
    ast.Is: "is", ast.IsNot: "is not",
}
_FORBIDDEN_OPS: dict[type[ast.AST], str] = {
    ast.BitAnd: "'&' (use 'and')", ast.BitOr: "'|' (use 'or')", ast.BitXor: "'^'",
    ast.LShift: "'<<'", ast.RShift: "'>>'", ast.MatMult: "'@'", ast.Invert: "'~' (use 'not')",
    ast.In: "'in' (write x == a or x == b)", ast.NotIn: "'not in' (write x != a and x != b)",
}
_NODE_NAMES: dict[type[ast.AST], str] = {
    ast.Attribute: "attribute access (x.y)",
    ast.Lambda: "lambda", ast.ListComp: "a comprehension", ast.SetComp: "a comprehension",
    ast.DictComp: "a comprehension", ast.GeneratorExp: "a generator expression",
    ast.JoinedStr: "an f-string", ast.FormattedValue: "an f-string", ast.NamedExpr: "':=' (walrus)",
    ast.Starred: "'*' unpacking", ast.List: "a list", ast.Tuple: "a tuple", ast.Set: "a set",
    ast.Dict: "a dict", ast.Slice: "a slice", ast.Await: "await", ast.Yield: "yield",
    ast.YieldFrom: "yield",
}


@dataclass(frozen=True, slots=True)
class Checked:
    """A checked expression: the Python code to emit and the names it reads (first use order)."""

    source: str
    code: str
    params: tuple[str, ...]
    constant: bool
    parts: int = 0
    """How many syntax-tree nodes the expression has (what a file's budget counts)."""
    string_truth: int | None = None
    """Offset of a string literal read as a truth value (the whole, an and/or/not operand, an
    if-test): as a ``when``, a mistake, most often a condition quoted twice (``"'x > 0'"``)."""


class _Checker:
    """Walks an expression once, checking it and building the code to emit."""

    def __init__(self, source: str, known: Collection[str], lead: int = 0,
                 hint: Hint = did_you_mean) -> None:
        self.source = source
        self.lead = lead
        self.known = known
        self.hint = hint
        self.params: dict[str, None] = {}
        self.nodes = 0
        self.unguarded: set[int] = set()  # ids of Name nodes read only by 'is' / 'is not'
        # Filled as nodes are emitted (children first), so that no check walks a subtree
        # again: per node id, the value of a numeric literal or folded constant; and, for the
        # node being emitted, the largest product of constant exponents along nested powers
        # below it. Linear time per expression.
        self.values: dict[int, int | float] = {}
        self.power = 1.0
        self.string_truth: int | None = None

    def fail(self, node: ast.AST, message: str) -> ExprError:
        return ExprError(message, self.lead + char_offset(self.source, node))

    def truth(self, node: ast.AST) -> ast.AST:
        """``node`` is read as a truth value: note the first string literal that is."""
        if self.string_truth is None and sense.is_str(node):
            self.string_truth = self.lead + char_offset(self.source, node)
        return node

    def check(self, tree: ast.Expression) -> str:
        # Depth first, iteratively, so a pathological tree cannot hit the recursion limit.
        # (ast.iter_child_nodes, inlined: this loop is most of the time a check takes.)
        stack: list[tuple[ast.AST, int]] = [(tree.body, 1)]
        AST = ast.AST  # noqa: N806 - a local for speed
        while stack:
            node, depth = stack.pop()
            self.nodes += 1
            if self.nodes > MAX_NODES:
                raise self.fail(node, f"expression has more than {MAX_NODES} parts; split it "
                                      f"into inline features")
            if depth > MAX_DEPTH:
                raise self.fail(node, f"expression is nested more than {MAX_DEPTH} deep; "
                                      f"simplify it")
            depth += 1
            for name in node._fields:
                child = getattr(node, name, None)
                if isinstance(child, AST):
                    stack.append((child, depth))
                elif isinstance(child, list):
                    stack.extend((c, depth) for c in child if isinstance(c, AST))
        return self.emit(self.truth(tree.body))

    # -- code generation (each method also checks its node) ------------------------------------
    def emit(self, node: ast.AST) -> str:
        outer, self.power = self.power, 1.0
        code = self._emit(node)  # children raise self.power to the largest of theirs
        self.power = max(outer, self.power)
        return code

    def _emit(self, node: ast.AST) -> str:
        if isinstance(node, ast.Constant):
            return self.constant(node)
        if isinstance(node, ast.Name):
            return self.name(node)
        if isinstance(node, ast.BinOp):
            return self.binop(node)
        if isinstance(node, ast.UnaryOp):
            if isinstance(node.op, ast.Invert):
                raise self.fail(node, f"operator {_FORBIDDEN_OPS[ast.Invert]} is not allowed")
            op = {ast.USub: "-", ast.UAdd: "+", ast.Not: "not "}[type(node.op)]
            if op != "not ":
                self.refuse(sense.none_operand([node.operand], f"'{op}None'"))
            if op != "not " and sense.is_str(node.operand):
                raise self.fail(node, "arithmetic on strings is not allowed (strings can only "
                                      "be compared: mode == 'serve')")
            operand = self.truth(node.operand) if op == "not " else node.operand
            code = f"({op}{self.emit(operand)})"
            inner = self.values.get(id(node.operand))
            if op != "not " and inner is not None:
                self.values[id(node)] = -inner if op == "-" else inner
            return code
        if isinstance(node, ast.BoolOp):
            op = " and " if isinstance(node.op, ast.And) else " or "
            return "(" + op.join(self.emit(self.truth(v)) for v in node.values) + ")"
        if isinstance(node, ast.Compare):
            return self.compare(node)
        if isinstance(node, ast.IfExp):
            return (f"({self.emit(node.body)} if {self.emit(self.truth(node.test))} "
                    f"else {self.emit(node.orelse)})")
        if isinstance(node, ast.Call):
            return self.call(node)
        if isinstance(node, ast.Subscript):
            return self.subscript(node)
        what = _NODE_NAMES.get(type(node), type(node).__name__)
        raise self.fail(node, f"{what} is not allowed in rule expressions (allowed: numbers, "
                              f"features, obs[i], arithmetic, comparisons, and/or/not, "
                              f"x if c else y, {', '.join(FUNCTIONS)})")

    def constant(self, node: ast.Constant) -> str:
        v = node.value
        if v is None or isinstance(v, bool):
            return repr(v)
        if isinstance(v, int):
            # Compared by size, not by str(): Python refuses to print (str/repr) an integer of
            # more than 4,300 digits, and a hex literal of 500 characters makes one.
            if abs(v) >= 10 ** MAX_INT_DIGITS:
                raise self.fail(node, f"integer constant has more than {MAX_INT_DIGITS} digits")
            self.values[id(node)] = v
            return repr(v)
        if isinstance(v, float):
            if not math.isfinite(v):
                raise self.fail(node, "constant is not a finite number")
            self.values[id(node)] = v
            return repr(v)
        if isinstance(v, str):
            if len(v) > MAX_STRING:
                raise self.fail(node, f"string constant longer than {MAX_STRING} characters")
            return repr(v)
        raise self.fail(node, f"{type(v).__name__} constants are not allowed")

    def name(self, node: ast.Name) -> str:
        n = node.id
        if n == "info":
            raise self.fail(node, sense.info_message(self.known))
        if n.startswith(HELPER_PREFIX):
            raise self.fail(node, f"names starting with {HELPER_PREFIX!r} are reserved")
        if n == "obs" and id(node) not in self.unguarded:
            # (obs[i] is emitted by subscript(); only a bare obs gets here.) An array's truth
            # value is ambiguous: a rule reading it whole would be undefined in every state.
            raise self.fail(node, sense.BARE_OBS)
        if n == "obs" or n in self.known:
            self.params.setdefault(n, None)
            if n == "obs" or id(node) in self.unguarded:
                return n
            # A None feature makes the expression undefined wherever it is read, except as the
            # direct operand of ``is None`` / ``is not None``. The test runs only where the
            # name is evaluated, so ``x is not None and x != 50`` short-circuits as in Python;
            # a numpy scalar is read as its Python number (runtime.feature_read).
            return feature_read(n)
        if n in FUNCTIONS:
            raise self.fail(node, f"{n!r} is a function; call it: {n}(...)")
        choices = {*self.known, "obs", "True", "False", "None"}
        raise self.fail(node, f"unknown feature {n!r}{self.hint(n, choices)} (known: "
                              f"{sense.name_list({*self.known, 'obs'})})")

    def binop(self, node: ast.BinOp) -> str:
        op = type(node.op)
        if op not in _BINOPS:
            raise self.fail(node, f"operator {_FORBIDDEN_OPS.get(op, op.__name__)} is not "
                                  f"allowed")
        if sense.is_str(node.left) or sense.is_str(node.right):
            raise self.fail(node, "arithmetic on strings is not allowed (strings can only be "
                                  "compared: mode == 'serve')")
        self.refuse(sense.none_operand([node.left, node.right],
                                       f"'{sense.short(node)}' (arithmetic on None)"))
        left, right = self.emit(node.left), self.emit(node.right)
        k = sense.number(node.right)
        if op is ast.Pow and k is not None:
            # Nested powers multiply (the exponent is a constant, so self.power is the base's).
            self.power *= abs(k or 1)
        power = self.power
        if op is ast.Pow:
            if k is None:
                raise self.fail(node.right, f"the exponent of '**' must be a constant number "
                                            f"between -{MAX_EXPONENT} and {MAX_EXPONENT}, got "
                                            f"'{ast.unparse(node.right)}'")
            if abs(k) > MAX_EXPONENT:
                raise self.fail(node.right, f"exponent {k} is too large (at most "
                                            f"{MAX_EXPONENT} in absolute value)")
            if power > MAX_POWER_PRODUCT:
                raise self.fail(node, f"nested powers multiply to more than "
                                      f"x**{MAX_POWER_PRODUCT}; simplify")
        if op in (ast.Div, ast.FloorDiv, ast.Mod) and (
                (k is not None and k == 0) or self.values.get(id(node.right)) == 0):
            # (a literal 0, or a constant that folds to it: obs[0] / (1 - 1))
            raise self.fail(node.right, "division by the constant zero")
        folded, why = fold(op, self.values.get(id(node.left)), self.values.get(id(node.right)))
        if why is not None:
            text = ast.get_source_segment(self.source, node) or sense.short(node)
            raise self.fail(node, f"'{text}' is a constant that is not a finite number ({why}); "
                                  f"write the number you mean")
        if folded is not None:
            self.values[id(node)] = folded
            return f"({folded!r})"
        if op in HELPER_OPS:
            return f"{HELPER_PREFIX}{HELPER_OPS[op]}({left}, {right})"
        if op in (ast.Div, ast.FloorDiv) and k is None:
            return f"{HELPER_PREFIX}{'div' if op is ast.Div else 'floordiv'}({left}, {right})"
        return f"({left} {_BINOPS[op]} {right})"

    def compare(self, node: ast.Compare) -> str:
        operands = [node.left, *node.comparators]

        def none_test(j: int) -> bool:  # op j tests for None: 'is (not)', or '==' / '!=' None
            if isinstance(node.ops[j], (ast.Is, ast.IsNot)):
                return True
            return isinstance(node.ops[j], (ast.Eq, ast.NotEq)) and any(
                sense.is_none(x) for x in (operands[j], operands[j + 1]))

        for i, x in enumerate(operands):
            near = [j for j in (i - 1, i) if 0 <= j < len(node.ops)]
            if isinstance(x, ast.Name | ast.Subscript) and all(none_test(j) for j in near):
                self.unguarded.add(id(x))
        parts = [self.emit(node.left)]
        for i, (op, right) in enumerate(zip(node.ops, node.comparators, strict=True)):
            t = type(op)
            if t not in _CMPOPS:
                raise self.fail(node, f"operator {_FORBIDDEN_OPS.get(t, t.__name__)} is not "
                                      f"allowed")
            self.refuse(sense.string_number(operands[i], _CMPOPS[t], right))
            if t in (ast.Lt, ast.LtE, ast.Gt, ast.GtE):
                self.refuse(sense.none_operand([operands[i], right],
                                               f"'{_CMPOPS[t]}' with None"))
            if t in (ast.Is, ast.IsNot):
                left = operands[i]
                nones = [sense.is_none(x) for x in (left, right)]
                literal = [isinstance(x, ast.Constant) for x in (left, right)]
                if not any(nones) or (literal[0] and literal[1] and not all(nones)):
                    raise self.fail(node, "'is' / 'is not' only compare with None; use '==' "
                                          "or '!=' for values")
            parts.append(f"{_CMPOPS[t]} {self.emit(right)}")
        return "(" + " ".join(parts) + ")"

    def call(self, node: ast.Call) -> str:
        if not isinstance(node.func, ast.Name):
            self.emit(node.func)  # a lambda or attribute gets its own message
            raise self.fail(node, "only the functions " + ", ".join(FUNCTIONS) + " can be "
                                  "called (no methods or attribute access)")
        fname = node.func.id
        if fname not in FUNCTIONS:
            raise self.fail(node, f"unknown function {fname!r}{did_you_mean(fname, FUNCTIONS)} "
                                  f"(allowed: {', '.join(FUNCTIONS)})")
        if node.keywords:
            raise self.fail(node, f"{fname}() takes positional arguments only")
        for arg in node.args:
            if isinstance(arg, ast.Starred):
                raise self.fail(arg, f"{_NODE_NAMES[ast.Starred]} is not allowed")
        lo, hi = FUNCTIONS[fname]
        n = len(node.args)
        if not lo <= n <= hi:
            want = str(lo) if lo == hi else f"{lo} to {hi}"
            raise self.fail(node, f"{fname}() takes {want} arguments, got {n}")
        if fname == "round" and n == 2:
            digits = sense.number(node.args[1])
            if not isinstance(digits, int) or abs(digits) > 15:
                raise self.fail(node.args[1], "round(x, n) needs a constant integer n between "
                                              "-15 and 15")
        self.refuse(sense.none_operand(list(node.args), f"{fname}() of None"))
        args = ", ".join(self.emit(a) for a in node.args)
        self.refuse(sense.never_defined_call(fname, node.args, self.values))
        if fname == "clip":
            self.refuse(sense.empty_clip(node.args, self.values))
        return f"{HELPER_PREFIX}{fname}({args})"

    def refuse(self, finding: sense.Finding | None) -> None:
        """Raise a :mod:`~knowfn.rules.sense` finding as a positioned error."""
        if finding is not None:
            raise self.fail(*finding)

    def subscript(self, node: ast.Subscript) -> str:
        self.refuse(sense.not_obs(node, self.known))  # first: info["x"] is about info
        indices: list[str] = []
        part: ast.AST = node
        while isinstance(part, ast.Subscript):
            k = sense.number(part.slice)
            if not isinstance(k, int):
                key = isinstance(part.slice, ast.Constant) and isinstance(part.slice.value, str)
                raise self.fail(part.slice, "obs can only be indexed with constant integers: "
                                            "obs[0], obs[1][2]" + (" (a Dict observation's "
                                            "keys: a Python feature reads them)" if key else ""))
            indices.append(str(k))
            part = part.value
        if len(indices) > 4:
            raise self.fail(node, "obs can be indexed at most 4 levels deep")
        self.params.setdefault("obs", None)
        read = "obs" + "".join(f"[{i}]" for i in reversed(indices))
        # The operand of 'is None' is read as it is; elsewhere a NaN element is undefined.
        return read if id(node) in self.unguarded else nan_guarded(read)


def check(source: str, known: Collection[str], hint: Hint = did_you_mean) -> Checked:
    """Parse and check ``source``; ``known`` are the feature names it may read (besides obs);
    ``hint`` makes the "did you mean" of an unknown name (a file's, within its hint budget).

    Raises :class:`ExprError` (with a character offset into ``source``) when the text is not in
    the language. Never raises anything else, and never runs the expression.
    """
    if not isinstance(source, str):
        raise ExprError(f"expected an expression string, got {source!r}")
    tree, body, lead = parse(source)
    checker = _Checker(body, known, lead, hint)
    try:
        code = checker.check(tree)
    except RecursionError:
        raise ExprError("expression is nested too deeply; simplify it", 0) from None
    return Checked(source, code, tuple(checker.params), not checker.params, checker.nodes,
                   checker.string_truth)


__all__ = ["FUNCTIONS", "HELPERS", "HELPER_PREFIX", "MAX_DEPTH", "MAX_EXPONENT", "MAX_INT_BITS",
           "MAX_INT_DIGITS", "MAX_NODES", "MAX_POWER_PRODUCT", "MAX_SOURCE", "MAX_STRING",
           "RESERVED", "RUNTIME_ERRORS", "Checked", "ExprError", "check", "namespace"]
