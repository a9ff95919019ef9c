"""Composing a rule file's YAML into a node graph: safely, boundedly, with positions.

PyYAML's ``safe_load`` throws positions away, expands aliases (billion-laughs bombs) and
resolves YAML 1.1 oddities (``on`` → True, ``010`` → 8). This module turns the parser's
events into PyYAML nodes itself, so that every node keeps its start mark: libyaml's C parser
produces the events (PyYAML's pure-Python parser took seconds per hundred kilobytes; it is
kept for its clearer syntax messages on small files), the graph is composed iteratively
with caps on nesting and on the number of values, anchors and aliases are refused, and plain
scalars resolve by the YAML 1.2 core schema. :mod:`~knowfn.rules.loader` converts the graph
to plain values.
"""

from __future__ import annotations

import re
from typing import Any

import yaml
from yaml.events import (
    AliasEvent,
    DocumentEndEvent,
    DocumentStartEvent,
    MappingEndEvent,
    MappingStartEvent,
    ScalarEvent,
    SequenceEndEvent,
    SequenceStartEvent,
    StreamEndEvent,
    StreamStartEvent,
)
from yaml.nodes import CollectionNode, MappingNode, Node, ScalarNode, SequenceNode
from yaml.parser import Parser
from yaml.reader import Reader
from yaml.scanner import Scanner

from knowfn.rules.problems import Problem, RuleError

_CParser: Any
try:  # libyaml's C parser: ~20x faster than PyYAML's pure-Python one (see _parser)
    from yaml._yaml import CParser as _CParser
except ImportError:  # pragma: no cover - PyYAML built without libyaml
    _CParser = None


MAX_NESTING = 32
MAX_YAML_NODES = 20_000
"""Values (scalars, lists, mappings, keys included) in one file: a rule is about ten, so this
is room for the 1,000 rules a file may hold with plenty to spare, and it bounds the work of
every later stage whatever the file holds."""
PRETTY_ERRORS_BYTES = 16 << 10
"""On a YAML syntax error in a file this small, the pure-Python parser is run again for its
clearer message (``expected ',' or ']', but got ':'``); bigger files keep libyaml's."""

TAG_PREFIX = "tag:yaml.org,2002:"
STR, INT, FLOAT, BOOL, NULL, MAP, SEQ = (TAG_PREFIX + t for t in
                                         ("str", "int", "float", "bool", "null", "map", "seq"))
ALLOWED_TAGS = frozenset({STR, INT, FLOAT, BOOL, NULL, MAP, SEQ})
INT_RE = re.compile(r"^(?:[-+]?[0-9]+|0x[0-9a-fA-F]+|0o[0-7]+)$")
FLOAT_RE = re.compile(r"^(?:[-+]?(?:[0-9]+\.[0-9]*|\.[0-9]+|[0-9]+)(?:[eE][-+]?[0-9]+)?"
                       r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$")
BOOL_RE = re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$")
NULL_RE = re.compile(r"^(?:~|null|Null|NULL|)$")
_NON_PRINTABLE = Reader.NON_PRINTABLE


# YAML 1.2 core-schema resolution of plain scalars, by first character (PyYAML's resolver
# scheme, without its per-node overhead): no ``yes``/``on``/``010``/dates surprises.
_IMPLICIT: dict[str, list[tuple[str, re.Pattern[str]]]] = {}
for _tag, _regex, _first in ((BOOL, BOOL_RE, "tTfF"), (INT, INT_RE, "-+0123456789"),
                             (FLOAT, FLOAT_RE, "-+0123456789."), (NULL, NULL_RE, "~nN")):
    for _c in _first:
        _IMPLICIT.setdefault(_c, []).append((_tag, _regex))
_IMPLICIT[""] = [(NULL, NULL_RE)]


def _scalar_tag(event: ScalarEvent) -> str:
    tag = event.tag
    if tag is not None and tag != "!":
        return str(tag)
    if event.implicit[0]:  # plain (unquoted) scalar: resolve by its text
        value = event.value
        for t, regex in _IMPLICIT.get(value[:1], ()):
            if regex.match(value):
                return t
    return STR


class _Fatal(Exception):
    """A problem that stops reading (the node graph cannot be trusted after it)."""

    def __init__(self, mark: Any, message: str) -> None:
        super().__init__(message)
        self.mark = mark
        self.message = message


class _PyParser(Reader, Scanner, Parser):
    """PyYAML's pure-Python event parser (the fallback, and the clearer syntax errors)."""

    def __init__(self, text: str) -> None:
        Reader.__init__(self, text)
        Scanner.__init__(self)
        Parser.__init__(self)


def _parser(text: str) -> Any:
    """An event parser over ``text``: libyaml's where PyYAML has it (fast), else PyYAML's."""
    return _CParser(text) if _CParser is not None else _PyParser(text)


def _compose_events(parser: Any) -> Node | None:
    """The node graph of the one document in ``parser``'s events, built without recursion.

    Refuses anchors and aliases (billion-laughs bombs), more than :data:`MAX_NESTING` levels
    and more than :data:`MAX_YAML_NODES` values, each at the position of the event at fault,
    so the work done for any file is linear in its size and bounded.
    """
    first = parser.get_event()
    assert isinstance(first, StreamStartEvent)
    if parser.check_event(StreamEndEvent):
        return None
    start = parser.get_event()
    assert isinstance(start, DocumentStartEvent)
    root: Node | None = None
    stack: list[CollectionNode] = []
    pending: list[Node | None] = []  # per open mapping: its key waiting for a value
    count = 0
    get_event = parser.get_event
    while True:
        event = get_event()
        cls = event.__class__  # exact classes: both parsers build yaml.events objects
        if cls is SequenceEndEvent or cls is MappingEndEvent:
            stack.pop().end_mark = event.end_mark
            pending.pop()
            continue
        if cls is DocumentEndEvent:
            break
        if cls is AliasEvent:
            raise _Fatal(event.start_mark, f"YAML aliases (*{event.anchor}) are not allowed in "
                                           f"rule files; write the value out")
        if event.anchor is not None:
            raise _Fatal(event.start_mark, f"YAML anchors (&{event.anchor}) are not allowed in "
                                           f"rule files; write the value out where it is used")
        count += 1
        if count > MAX_YAML_NODES:
            raise _Fatal(event.start_mark, f"the file holds more than {MAX_YAML_NODES} values "
                                           f"(list items, keys, numbers, texts); split it into "
                                           f"several rule files")
        node: Node
        if cls is ScalarEvent:
            node = ScalarNode(_scalar_tag(event), event.value, event.start_mark,
                              event.end_mark, event.style or None)
        else:
            if len(stack) >= MAX_NESTING:
                raise _Fatal(event.start_mark, f"values are nested more than {MAX_NESTING} "
                                               f"levels deep")
            tag = event.tag if event.tag is not None and event.tag != "!" else None
            if cls is SequenceStartEvent:
                node = SequenceNode(tag or SEQ, [], event.start_mark, None, event.flow_style)
            else:
                assert cls is MappingStartEvent, cls
                node = MappingNode(tag or MAP, [], event.start_mark, None, event.flow_style)
        if stack:
            parent = stack[-1]
            if parent.__class__ is SequenceNode:
                parent.value.append(node)
            elif pending[-1] is None:
                pending[-1] = node
            else:
                parent.value.append((pending[-1], node))
                pending[-1] = None
        else:
            root = node
        if cls is not ScalarEvent:
            stack.append(node)  # type: ignore[arg-type]
            pending.append(None)
    if not parser.check_event(StreamEndEvent):
        event = parser.get_event()
        raise _Fatal(event.start_mark, "a rule file holds one YAML document; remove the second "
                                       "'---' document")
    return root


def position_of_index(text: str, index: int) -> tuple[int, int]:
    line = text.count("\n", 0, index) + 1
    return line, index - (text.rfind("\n", 0, index) + 1) + 1


def _char_index(text: str, byte_offset: int) -> int:
    """libyaml reports reader errors at a UTF-8 byte offset; positions count characters."""
    return len(text.encode("utf-8")[:byte_offset].decode("utf-8", "ignore"))


#: A line whose value starts with a C negation (``when: !(x > 0)``, ``- !done``): YAML reads
#: the ``!`` as a tag, and then fails on whatever follows it, in any scanner state.
_BANG_VALUE = re.compile(r"\s*(?:-\s+)?(?:[\w.-]+:\s+)?!(?![=!])")  # (not !!str, YAML's)


def _syntax_problem(exc: yaml.MarkedYAMLError, file: str, text: str) -> Problem:
    m = exc.problem_mark or exc.context_mark
    line, col = (m.line + 1, m.column + 1) if m is not None else (1, 1)
    problem = exc.problem or "invalid YAML"
    context = f" ({exc.context})" if exc.context else ""
    lines = text.split("\n")
    here = lines[line - 1] if line <= len(lines) else ""
    if exc.context == "while scanning a tag" or _BANG_VALUE.match(here):  # (when: !x)
        context += ("; a value that starts with '!' is a YAML tag: write the negation as "
                    "'not x' (or quote the value)")
    return Problem(file, line, col, f"YAML syntax error: {problem}{context}")


def compose(text: str, file: str) -> Node | None:
    """The root node of ``text``'s one document (None for an empty stream); every problem
    that stops reading is a :class:`RuleError` at its position in ``file``."""
    bad = _NON_PRINTABLE.search(text)
    if bad is not None:  # PyYAML's rule, checked the same way whichever parser runs
        line, col = position_of_index(text, bad.start())
        raise RuleError([Problem(file, line, col, f"character {bad.group()!r} is not "
                                                  f"allowed in YAML")])
    parser = _parser(text)
    try:
        return _compose_events(parser)
    except _Fatal as exc:
        m = exc.mark
        line, col = (m.line + 1, m.column + 1) if m is not None else (1, 1)
        raise RuleError([Problem(file, line, col, exc.message)]) from None
    except yaml.MarkedYAMLError as exc:
        problem = _syntax_problem(exc, file, text)
        if "maximum nesting depth" in str(exc.problem):  # libyaml's own limit, 1000 deep
            problem = Problem(problem.file, problem.line, problem.column,
                              f"values are nested more than {MAX_NESTING} levels deep")
        if _CParser is not None and len(text) <= PRETTY_ERRORS_BYTES:
            try:
                _compose_events(_PyParser(text))
            except yaml.MarkedYAMLError as again:
                problem = _syntax_problem(again, file, text)
            except _Fatal as again:  # e.g. nested too deep, found before libyaml's limit
                m = again.mark
                problem = Problem(file, m.line + 1, m.column + 1, again.message)
            except (yaml.YAMLError, RecursionError):
                pass
        raise RuleError([problem]) from None
    except yaml.reader.ReaderError as exc:
        index = _char_index(text, exc.position) if _CParser is not None else exc.position
        line, col = position_of_index(text, index)
        char = exc.character if isinstance(exc.character, str) else chr(exc.character)
        raise RuleError([Problem(file, line, col, f"character {char!r} is not allowed in "
                                                  f"YAML ({exc.reason})")]) from None
    except yaml.YAMLError as exc:
        raise RuleError([Problem(file, 1, 1, f"invalid YAML: {exc}")]) from None
    except RecursionError:  # pragma: no cover - composition is iterative
        raise RuleError([Problem(file, 1, 1, "values are nested too deeply")]) from None
    finally:
        dispose = getattr(parser, "dispose", None)
        if dispose is not None:
            dispose()
