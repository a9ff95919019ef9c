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
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from yaml.composer import Composer
from yaml.events import AliasEvent, NodeEvent
from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode
from yaml.parser import Parser
from yaml.reader import Reader
from yaml.resolver import BaseResolver
from yaml.scanner import Scanner

from knowfn.rules.problems import Problem, RuleError

MAX_FILE_BYTES = 1 << 20
"""Rule files are small; anything bigger is a mistake (or an attack) and is refused unread."""
MAX_NESTING = 32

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


class _Resolver(BaseResolver):
    """YAML 1.2 core-schema resolution: no ``yes``/``on``/``010``/dates surprises."""


_Resolver.add_implicit_resolver(BOOL, _BOOL_RE, list("tTfF"))
_Resolver.add_implicit_resolver(INT, _INT_RE, list("-+0123456789"))
_Resolver.add_implicit_resolver(FLOAT, _FLOAT_RE, list("-+0123456789."))
_Resolver.add_implicit_resolver(NULL, _NULL_RE, ["~", "n", "N", ""])


class _Fatal(Exception):
    """A problem that stops reading (the node graph cannot be trusted after it)."""

    def __init__(self, mark: Any, message: str) -> None:
        super().__init__(message)
        self.mark = mark
        self.message = message


class _Loader(Reader, Scanner, Parser, Composer, _Resolver):
    """Composes nodes only (nothing is constructed) and refuses anchors and aliases."""

    def __init__(self, text: str) -> None:
        Reader.__init__(self, text)
        Scanner.__init__(self)
        Parser.__init__(self)
        Composer.__init__(self)
        _Resolver.__init__(self)
        self._depth = 0

    def compose_node(self, parent: Node | None, index: Any) -> Node:
        event = self.peek_event()
        if isinstance(event, AliasEvent):
            raise _Fatal(event.start_mark, f"YAML aliases (*{event.anchor}) are not allowed in "
                                           f"rule files; write the value out")
        if isinstance(event, NodeEvent) and event.anchor is not None:
            raise _Fatal(event.start_mark, f"YAML anchors (&{event.anchor}) are not allowed in "
                                           f"rule files; write the value out where it is used")
        self._depth += 1
        if self._depth > MAX_NESTING:
            raise _Fatal(event.start_mark, f"values are nested more than {MAX_NESTING} levels "
                                           f"deep")
        try:
            node: Node | None = super().compose_node(parent, index)
            assert node is not None
            return node
        finally:
            self._depth -= 1


@dataclass
class Document:
    """A rule file read into plain values, with the YAML node behind every value and key."""

    file: str
    text: str
    data: Any
    nodes: dict[DataPath, Node] = field(default_factory=dict)
    keys: dict[DataPath, Node] = field(default_factory=dict)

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
            lines = self.text.split("\n")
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


def _scalar(node: ScalarNode) -> Any:
    tag, v = node.tag, node.value
    if tag == STR:
        return v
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
        self.problems: list[Problem] = []

    def fail(self, node: Node, message: str) -> None:
        m = node.start_mark
        self.problems.append(Problem(self.doc.file, m.line + 1, m.column + 1, message))

    def convert(self, node: Node, path: DataPath) -> Any:
        self.doc.nodes[path] = node
        if node.tag not in _ALLOWED_TAGS:
            self.fail(node, f"YAML tag {node.tag.replace(_T, '!!')!r} is not allowed in rule "
                            f"files (only plain strings, numbers, true/false, null, lists and "
                            f"mappings); remove the tag")
            return None
        if isinstance(node, ScalarNode):
            try:
                return _scalar(node)
            except ValueError as exc:
                self.fail(node, str(exc))
                return None
        if isinstance(node, SequenceNode):
            return [self.convert(item, (*path, i)) for i, item in enumerate(node.value)]
        assert isinstance(node, MappingNode)
        out: dict[Any, Any] = {}
        first: dict[tuple[str, Any], Node] = {}
        for key_node, value_node in node.value:
            if not isinstance(key_node, ScalarNode) or key_node.tag not in _ALLOWED_TAGS:
                self.fail(key_node, "mapping keys must be plain names")
                continue
            try:
                key = _scalar(key_node)
            except ValueError as exc:
                self.fail(key_node, str(exc))
                continue
            ident = (type(key).__name__, key)
            if ident in first:
                self.fail(key_node, f"duplicate key {key!r} (first at line "
                                    f"{first[ident].start_mark.line + 1}); YAML would keep only "
                                    f"the last one — remove or rename one of them")
                continue
            first[ident] = key_node
            self.doc.keys[(*path, key)] = key_node
            out[key] = self.convert(value_node, (*path, key))
        return out


def _read_text(path: Path, file: str) -> str:
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        raise RuleError([Problem(file, 1, 1, "no such file")]) from None
    except OSError as exc:
        raise RuleError([Problem(file, 1, 1, f"cannot read: {exc.strerror or exc}")]) from None
    if path.is_dir():
        raise RuleError([Problem(file, 1, 1, "is a folder, not a rule file")])
    if size > MAX_FILE_BYTES:
        raise RuleError([Problem(file, 1, 1, f"file is {size} bytes; rule files are limited to "
                                             f"{MAX_FILE_BYTES} bytes (split it)")])
    try:
        raw = path.read_bytes()[: MAX_FILE_BYTES + 1]
    except OSError as exc:
        raise RuleError([Problem(file, 1, 1, f"cannot read: {exc.strerror or exc}")]) from None
    if len(raw) > MAX_FILE_BYTES:
        raise RuleError([Problem(file, 1, 1, f"rule files are limited to {MAX_FILE_BYTES} "
                                             f"bytes (split it)")])
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        col = exc.start - (raw.rfind(b"\n", 0, exc.start) + 1) + 1
        raise RuleError([Problem(file, line, col, "file is not UTF-8 text")]) from None


def _compose(text: str, file: str) -> Node | None:
    try:
        loader = _Loader(text)
    except yaml.reader.ReaderError as exc:
        line, col = _position_of_index(text, exc.position)
        raise RuleError([Problem(file, line, col, f"character {chr(exc.character)!r} is not "
                                                  f"allowed in YAML")]) from None
    try:
        root: Node | None = loader.get_single_node()
        return root
    except _Fatal as exc:
        m = exc.mark
        line, col = (m.line + 1, m.column + 1) if m is not None else (1, 1)
        raise RuleError([Problem(file, line, col, exc.message)]) from None
    except yaml.MarkedYAMLError as exc:
        m = exc.problem_mark or exc.context_mark
        line, col = (m.line + 1, m.column + 1) if m is not None else (1, 1)
        problem = exc.problem or "invalid YAML"
        if "expected a single document" in str(exc.context or "") + problem:
            msg = "a rule file holds one YAML document; remove the second '---' document"
        else:
            context = f" ({exc.context})" if exc.context else ""
            msg = f"YAML syntax error: {problem}{context}"
        raise RuleError([Problem(file, line, col, msg)]) from None
    except yaml.reader.ReaderError as exc:
        line, col = _position_of_index(text, exc.position)
        raise RuleError([Problem(file, line, col, f"character {chr(exc.character)!r} is not "
                                                  f"allowed in YAML")]) from None
    except yaml.YAMLError as exc:
        raise RuleError([Problem(file, 1, 1, f"invalid YAML: {exc}")]) from None
    except RecursionError:
        raise RuleError([Problem(file, 1, 1, "values are nested too deeply")]) from None
    finally:
        loader.dispose()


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
    if conv.problems:
        raise RuleError(conv.problems)
    if not isinstance(doc.data, dict):
        m = root.start_mark
        names: dict[type, str] = {list: "a list", str: "a string"}
        kind = names.get(type(doc.data), type(doc.data).__name__)
        raise RuleError([Problem(file, m.line + 1, m.column + 1,
                                 f"a rule file must be a mapping (knowfn: 1, actions: [...], "
                                 f"rules: [...]), got {kind}")])
    return doc

