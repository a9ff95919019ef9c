"""Parsing one rule expression: the text to a syntax tree, or a positioned :class:`ExprError`.

The first step of :func:`knowfn.rules.expr.check`: bound the text (:data:`MAX_SOURCE`),
parse it with :func:`ast.parse` in ``eval`` mode, and turn Python's syntax errors into
messages for experts (``=`` where ``==`` was meant, ``&&`` for ``and``) at a character offset
into the expression, which the loader maps to the file's line and column.
"""

from __future__ import annotations

import ast
import re

MAX_SOURCE = 500
"""Characters in one expression (a longer one is split into inline features)."""


class ExprError(Exception):
    """An expression is not in the language. ``offset`` is a 0-based character offset."""

    def __init__(self, message: str, offset: int = 0) -> None:
        super().__init__(message)
        self.message = message
        self.offset = max(0, offset)


def blank_comments(source: str) -> str:
    """``source`` with every ``#`` comment (outside string quotes) replaced by spaces up to
    the end of its line. In a YAML block scalar a ``#`` is part of the text, so an expert's
    ``obs[2] > 0   # leaning right`` reaches the expression; it means what it would in
    Python, a comment to the end of that line."""
    if "#" not in source:
        return source
    out: list[str] = []
    quote = ""
    i, n = 0, len(source)
    while i < n:
        ch = source[i]
        if quote:
            if ch == "\\" and i + 1 < n:
                out.append(source[i:i + 2])
                i += 2
                continue
            if ch == quote or ch == "\n":  # (an unclosed quote ends with its line)
                quote = ""
        elif ch in "'\"":
            quote = ch
        elif ch == "#":
            end = source.find("\n", i)
            end = n if end < 0 else end
            out.append(" " * (end - i))
            i = end
            continue
        out.append(ch)
        i += 1
    return "".join(out)


def char_offset(source: str, node: ast.AST) -> int:
    """ast column offsets count UTF-8 bytes; positions in the file count characters."""
    line = getattr(node, "lineno", 1)
    col = getattr(node, "col_offset", 0)
    lines = source.split("\n")
    before = sum(len(ln) + 1 for ln in lines[: line - 1])
    here = lines[line - 1] if line - 1 < len(lines) else ""
    return before + len(here.encode("utf-8")[:col].decode("utf-8", "ignore"))


#: Other languages' spellings that Python rejects, with the word to write instead; checked
#: in this order (reversed operators before the negation; a lone ``=`` last: ``<=``, ``>=``,
#: ``!=`` and ``==`` are not one).
_SPELLINGS = ((re.compile(r"&&|\|\|"), "write 'and' / 'or'"),
              (re.compile(r"<>"), "write '!=' for 'not equal'"),
              (re.compile(r"=<|=>"), "write '<=' / '>=': the '=' goes second"),
              (re.compile(r"(?<![=<>!])=!(?!=)"), "write '!=': the '=' goes second"),
              (re.compile(r"!\s+="), "write '!=' without a space"),
              (re.compile(r"!(?!=)"), "write 'not x' for the negation"),
              (re.compile(r"(?<![<>=!:])=(?![=<>!])"), "to compare, write '=='"))
#: A quoted string (its content is no operator): blanked before the spellings are looked for.
_STRING = re.compile(r"""'(?:[^'\\]|\\.)*'?|"(?:[^"\\]|\\.)*"?""")


def _hint(body: str) -> str:
    """The fix for the first foreign spelling in a condition that did not parse, if any
    (outside its quoted strings: 'hi!' holds no negation)."""
    code = _STRING.sub(lambda m: " " * len(m.group()), body)
    return next((fix for pattern, fix in _SPELLINGS if pattern.search(code)), "")


def parse(source: str) -> tuple[ast.Expression, str, int]:
    """The tree, the text it was parsed from, and how many leading characters were dropped."""
    if len(source) > MAX_SOURCE:
        raise ExprError(f"expression is {len(source)} characters long, the limit is "
                        f"{MAX_SOURCE}; split it into inline features", 0)
    # Comments end at their line (blanked, not cut: offsets still match); then newlines become
    # spaces so that long conditions can use YAML block scalars without parentheses. (Joined
    # first, a comment would swallow every line after it.)
    text = blank_comments(source).replace("\r", " ").replace("\n", " ").replace("\t", " ")
    if not text.strip():  # (nothing but blanks and comments: '# TODO' is no condition either)
        raise ExprError("empty expression; write a condition such as 'ball_x < paddle_left'")
    body = text.lstrip()
    lead = len(text) - len(body)
    try:
        return ast.parse(body, mode="eval"), body, lead
    except SyntaxError as exc:
        offset = lead + (exc.offset or 1) - 1
        msg = exc.msg or "invalid syntax"
        hint = _hint(body)
        if hint and "Maybe" not in msg:  # (Python's own "Maybe you meant '=='" says it)
            msg += f" ({hint})"
        raise ExprError(f"invalid expression: {msg}", offset) from None
    except (MemoryError, RecursionError, ValueError, OverflowError) as exc:
        raise ExprError(f"expression cannot be parsed ({type(exc).__name__}: {exc}); "
                        f"simplify it", 0) from None
