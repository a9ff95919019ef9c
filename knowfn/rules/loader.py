"""Safe, position-aware YAML reading for rule files.

PyYAML's ``safe_load`` throws positions away, keeps the last of two duplicate keys silently,
expands aliases (billion-laughs bombs) and resolves YAML 1.1 oddities (``on`` → True,
``010`` → 8). Rule files are written by hand and must fail loudly, so this module composes
the node graph itself and converts it to plain Python values while recording, for every value
and every mapping key, the YAML node it came from. Later stages (schema validation, expression
checks, semantic checks) report problems against those nodes, which is how every error gets
its exact ``FILE:LINE:COL``.

Only the JSON-like core of YAML is accepted: mappings, sequences, strings, numbers, booleans
(``true``/``false`` only) and null. Anchors, aliases, merge keys and any tag outside that core
(``!!python/object``, ``!custom``, ``!!binary``, ``!!set`` …) are rejected.

A rule file may be hostile, so reading is bounded and linear: only regular files of at most
:data:`MAX_FILE_BYTES` are read (never a FIFO or ``/dev/zero``), libyaml's C parser produces
the events (PyYAML's pure-Python parser took seconds per hundred kilobytes), the graph is
composed iteratively with caps on nesting and on the number of values, and number literals
are bounded before Python converts them.
"""

from __future__ import annotations

import os
import re
import stat
from dataclasses import dataclass, field
from pathlib import Path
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

MAX_FILE_BYTES = 1 << 20
"""Rule files are small; anything bigger is a mistake (or an attack) and is refused unread."""
MAX_NESTING = 32
MAX_YAML_NODES = 20_000
"""Values (scalars, lists, mappings, keys included) in one file: a rule is about ten, so this
is room for the 1,000 rules a file may hold with plenty to spare, and it bounds the work of
every later stage whatever the file holds."""
MAX_NUMBER_CHARS = 64
"""A number literal longer than this is refused before it is converted: Python refuses to
print (``repr``) integers of more than 4,300 digits, and no rule needs more than a few."""
PRETTY_ERRORS_BYTES = 16 << 10
"""On a YAML syntax error in a file this small, the pure-Python parser is run again for its
clearer message (``expected ',' or ']', but got ':'``); bigger files keep libyaml's."""

DataPath = tuple[str | int, ...]

_T = "tag:yaml.org,2002:"
STR, INT, FLOAT, BOOL, NULL, MAP, SEQ = (_T + t for t in
                                         ("str", "int", "float", "bool", "null", "map", "seq"))
_ALLOWED_TAGS = frozenset({STR, INT, FLOAT, BOOL, NULL, MAP, SEQ})
_INT_RE = re.compile(r"^(?:[-+]?[0-9]+|0x[0-9a-fA-F]+|0o[0-7]+)$")
_FLOAT_RE = re.compile(r"^(?:[-+]?(?:[0-9]+\.[0-9]*|\.[0-9]+|[0-9]+)(?:[eE][-+]?[0-9]+)?"
                       r"|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$")
_BOOL_RE = re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$")
_NULL_RE = re.compile(r"^(?:~|null|Null|NULL|)$")
_NON_PRINTABLE = Reader.NON_PRINTABLE


# YAML 1.2 core-schema resolution of plain scalars, by first character (PyYAML's resolver
# scheme, without its per-node overhead): no ``yes``/``on``/``010``/dates surprises.
_IMPLICIT: dict[str, list[tuple[str, re.Pattern[str]]]] = {}
for _tag, _regex, _first in ((BOOL, _BOOL_RE, "tTfF"), (INT, _INT_RE, "-+0123456789"),
                             (FLOAT, _FLOAT_RE, "-+0123456789."), (NULL, _NULL_RE, "~nN")):
    for _c in _first:
        _IMPLICIT.setdefault(_c, []).append((_tag, _regex))
_IMPLICIT[""] = [(NULL, _NULL_RE)]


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


@dataclass
class Document:
    """A rule file read into plain values, with the YAML node behind every value and key."""

    file: str
    text: str
    data: Any
    nodes: dict[DataPath, Node] = field(default_factory=dict)
    keys: dict[DataPath, Node] = field(default_factory=dict)
    _lines: list[str] | None = field(default=None, repr=False)

    @property
    def lines(self) -> list[str]:
        """The text's lines, split once (per-problem splitting made errors quadratic)."""
        if self._lines is None:
            self._lines = self.text.split("\n")
        return self._lines

    def node_at(self, path: DataPath) -> Node | None:
        """The node of the longest prefix of ``path`` that exists."""
        for n in range(len(path), -1, -1):
            node = self.nodes.get(path[:n])
            if node is not None:
                return node
        return None

    def position(self, path: DataPath, *, key: bool = False) -> tuple[int, int]:
        """1-based (line, column) of the value at ``path`` (or of its key with ``key=True``)."""
        node = self.keys.get(path) if key else None
        node = node or self.node_at(path)
        if node is None:
            return 1, 1
        return node.start_mark.line + 1, node.start_mark.column + 1

    def problem(self, path: DataPath, message: str, *, key: bool = False,
                rule: str | None = None) -> Problem:
        line, col = self.position(path, key=key)
        return Problem(self.file, line, col, message, rule)

    def expr_position(self, path: DataPath, offset: int) -> tuple[int, int]:
        """1-based position of character ``offset`` of the string at ``path``.

        Exact for one-line plain or quoted scalars (without escapes) and for literal block
        scalars (``|``); the start of the scalar otherwise.
        """
        node = self.nodes.get(path)
        if not isinstance(node, ScalarNode):
            return self.position(path)
        start, end = node.start_mark, node.end_mark
        raw = self.text[start.index:end.index]
        value = node.value
        if node.style in (None, '"', "'") and "\n" not in raw:
            shift = 0 if node.style is None else 1
            if raw[shift:shift + len(value)] == value and offset <= len(value):
                return start.line + 1, start.column + 1 + shift + offset
        if node.style == "|":
            before = value[:offset]
            k = before.count("\n")
            c = len(before) - (before.rfind("\n") + 1)
            lines = self.lines
            row = start.line + 1 + k
            here = value.split("\n")[k]
            if row < len(lines):
                indent = len(lines[row]) - len(lines[row].lstrip(" "))
                indent -= len(here) - len(here.lstrip(" "))  # the block's own indentation
                return row + 1, indent + c + 1
        return start.line + 1, start.column + 1


def _position_of_index(text: str, index: int) -> tuple[int, int]:
    line = text.count("\n", 0, index) + 1
    return line, index - (text.rfind("\n", 0, index) + 1) + 1


def short_repr(value: Any, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters; never fails (an int of more than 4,300
    digits has no ``repr`` in Python 3.11+, and a megabyte key is no use in a message)."""
    if type(value) is int and value.bit_length() > 4 * limit:
        return f"<an integer of about {int(value.bit_length() * 0.30103) + 1} digits>"
    if isinstance(value, str) and len(value) > limit:
        value = value[:limit]
    try:
        text = repr(value)
    except ValueError:  # pragma: no cover - guarded above
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _scalar(node: ScalarNode) -> Any:
    tag, v = node.tag, node.value
    if tag == STR:
        return v
    if tag in (INT, FLOAT) and len(v) > MAX_NUMBER_CHARS:
        raise ValueError(f"number {v[:20]}... is {len(v)} characters long; numbers in rule "
                         f"files have at most {MAX_NUMBER_CHARS} (quote it if it is a name)")
    if tag == NULL and _NULL_RE.match(v):
        return None
    if tag == BOOL and _BOOL_RE.match(v):
        return v.lower() == "true"
    if tag == INT and _INT_RE.match(v):
        base = 16 if v.startswith("0x") else 8 if v.startswith("0o") else 10
        return int(v[2:] if base != 10 else v, base)
    if tag == FLOAT and (_FLOAT_RE.match(v) or _INT_RE.match(v)):
        low = v.lower().lstrip("+")
        if low in (".inf", "-.inf", ".nan"):
            return float(low.replace(".", ""))
        return float(v)
    raise ValueError(f"{v!r} is not a valid {tag.removeprefix(_T)}")


class _Converter:
    def __init__(self, doc: Document) -> None:
        self.doc = doc
        self.failures: list[tuple[Node, str, DataPath]] = []

    def fail(self, node: Node, message: str, path: DataPath = ()) -> None:
        self.failures.append((node, message, path))

    @property
    def problems(self) -> list[Problem]:
        """The failures as problems, naming the rule each is in (known once all is read)."""
        out = []
        for node, message, path in self.failures:
            m = node.start_mark
            out.append(Problem(self.doc.file, m.line + 1, m.column + 1, message,
                               rule_at(self.doc.data, path)))
        return out

    def convert(self, node: Node, path: DataPath) -> Any:
        self.doc.nodes[path] = node
        if node.tag not in _ALLOWED_TAGS:
            self.fail(node, f"YAML tag {short_repr(node.tag.replace(_T, '!!'))} is not allowed "
                            f"in rule files (only plain strings, numbers, true/false, null, "
                            f"lists and mappings); remove the tag", path)
            return None
        if isinstance(node, ScalarNode):
            try:
                return _scalar(node)
            except ValueError as exc:
                self.fail(node, str(exc), path)
                return None
        if isinstance(node, SequenceNode):
            return [self.convert(item, (*path, i)) for i, item in enumerate(node.value)]
        assert isinstance(node, MappingNode)
        out: dict[Any, Any] = {}
        first: dict[tuple[str, Any], Node] = {}
        for key_node, value_node in node.value:
            if not isinstance(key_node, ScalarNode) or key_node.tag not in _ALLOWED_TAGS:
                self.fail(key_node, "mapping keys must be plain names", path)
                continue
            try:
                key = _scalar(key_node)
            except ValueError as exc:
                self.fail(key_node, str(exc), path)
                continue
            ident = (type(key).__name__, key)
            if ident in first:
                self.fail(key_node, f"duplicate key {short_repr(key)} (first at line "
                                    f"{first[ident].start_mark.line + 1}); YAML would keep only "
                                    f"the last one — remove or rename one of them", path)
                continue
            first[ident] = key_node
            self.doc.keys[(*path, key)] = key_node
            out[key] = self.convert(value_node, (*path, key))
        return out


def rule_at(data: Any, path: DataPath) -> str | None:
    """The name of the rule that ``path`` is inside (``#N`` when unnamed), or None."""
    if len(path) < 2 or path[0] != "rules" or not isinstance(path[1], int):
        return None
    rules = data.get("rules") if isinstance(data, dict) else None
    if not isinstance(rules, list) or path[1] >= len(rules):
        return None
    rule = rules[path[1]]
    name = rule.get("name") if isinstance(rule, dict) else None
    ok = isinstance(name, str) and 0 < len(name) <= 100
    return name if ok else f"#{path[1] + 1}"


_KINDS = ((stat.S_ISFIFO, "a FIFO (named pipe)"), (stat.S_ISCHR, "a character device"),
          (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"))


def _not_regular(mode: int) -> str | None:
    """Why a file of this mode is not read as a rule file (None: it is a regular file)."""
    if stat.S_ISREG(mode):
        return None
    if stat.S_ISDIR(mode):
        return "is a folder, not a rule file"
    kind = next((name for test, name in _KINDS if test(mode)), "not a regular file")
    return (f"is {kind}, not a regular file; rule files are read only from regular files "
            f"(copy it to one)")


def _too_big(size: int) -> str:
    return (f"file is {size} bytes; rule files are limited to {MAX_FILE_BYTES} bytes "
            f"(split it into several files)")


def _read_text(path: Path, file: str) -> str:
    """The file's text. Only a regular file of at most :data:`MAX_FILE_BYTES` is read: the
    type is checked before opening (a FIFO would block ``open``, ``/dev/zero`` never ends),
    the file is opened non-blocking and checked again on the open descriptor (it may have
    been swapped in between), and at most one byte past the cap is ever read."""
    def cannot(exc: OSError) -> RuleError:
        return RuleError([Problem(file, 1, 1, f"cannot read: {exc.strerror or exc}")])

    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise RuleError([Problem(file, 1, 1, "no such file")]) from None
    except OSError as exc:
        raise cannot(exc) from None
    for why in (_not_regular(st.st_mode), _too_big(st.st_size)
                if st.st_size > MAX_FILE_BYTES else None):
        if why:
            raise RuleError([Problem(file, 1, 1, why)])
    try:
        fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0)
                     | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise cannot(exc) from None
    try:
        why = _not_regular(os.fstat(fd).st_mode)
        if why:
            raise RuleError([Problem(file, 1, 1, why)])
        chunks: list[bytes] = []
        left = MAX_FILE_BYTES + 1
        while left > 0:
            chunk = os.read(fd, left)
            if not chunk:
                break
            chunks.append(chunk)
            left -= len(chunk)
        raw = b"".join(chunks)
    except OSError as exc:
        raise cannot(exc) from None
    finally:
        os.close(fd)
    if len(raw) > MAX_FILE_BYTES:
        raise RuleError([Problem(file, 1, 1, _too_big(len(raw)).replace(
            f"is {len(raw)} bytes", f"is over {MAX_FILE_BYTES} bytes"))])
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        col = exc.start - (raw.rfind(b"\n", 0, exc.start) + 1) + 1
        raise RuleError([Problem(file, line, col, "file is not UTF-8 text")]) from None


def _char_index(text: str, byte_offset: int) -> int:
    """libyaml reports reader errors at a UTF-8 byte offset; positions count characters."""
    return len(text.encode("utf-8")[:byte_offset].decode("utf-8", "ignore"))


def _syntax_problem(exc: yaml.MarkedYAMLError, file: str) -> Problem:
    m = exc.problem_mark or exc.context_mark
    line, col = (m.line + 1, m.column + 1) if m is not None else (1, 1)
    problem = exc.problem or "invalid YAML"
    context = f" ({exc.context})" if exc.context else ""
    return Problem(file, line, col, f"YAML syntax error: {problem}{context}")


def _compose(text: str, file: str) -> Node | None:
    bad = _NON_PRINTABLE.search(text)
    if bad is not None:  # PyYAML's rule, checked the same way whichever parser runs
        line, col = _position_of_index(text, bad.start())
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
        problem = _syntax_problem(exc, file)
        if "maximum nesting depth" in str(exc.problem):  # libyaml's own limit, 1000 deep
            problem = Problem(problem.file, problem.line, problem.column,
                              f"values are nested more than {MAX_NESTING} levels deep")
        if _CParser is not None and len(text) <= PRETTY_ERRORS_BYTES:
            try:
                _compose_events(_PyParser(text))
            except yaml.MarkedYAMLError as again:
                problem = _syntax_problem(again, file)
            except _Fatal as again:  # e.g. nested too deep, found before libyaml's limit
                m = again.mark
                problem = Problem(file, m.line + 1, m.column + 1, again.message)
            except (yaml.YAMLError, RecursionError):
                pass
        raise RuleError([problem]) from None
    except yaml.reader.ReaderError as exc:
        index = _char_index(text, exc.position) if _CParser is not None else exc.position
        line, col = _position_of_index(text, index)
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


def read_document(path: str | Path) -> Document:
    """Read a rule file into a :class:`Document`; raise :class:`RuleError` on YAML problems.

    The document must be a single mapping. Tag, duplicate-key and scalar problems are all
    collected before raising; syntax errors, anchors and aliases stop at the first.
    """
    file = str(path)
    text = _read_text(Path(path), file)
    root = _compose(text, file)
    if root is None:
        raise RuleError([Problem(file, 1, 1, "empty rule file; expected a mapping with "
                                             "'knowfn: 1', 'actions' and 'rules'")])
    doc = Document(file, text, None)
    conv = _Converter(doc)
    doc.data = conv.convert(root, ())
    if conv.failures:
        raise RuleError(conv.problems)
    if not isinstance(doc.data, dict):
        m = root.start_mark
        names: dict[type, str] = {list: "a list", str: "a string"}
        kind = names.get(type(doc.data), type(doc.data).__name__)
        raise RuleError([Problem(file, m.line + 1, m.column + 1,
                                 f"a rule file must be a mapping (knowfn: 1, actions: [...], "
                                 f"rules: [...]), got {kind}")])
    return doc

