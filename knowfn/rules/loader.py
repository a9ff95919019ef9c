"""Safe, position-aware reading of rule files into plain values.

Rule files are written by hand and must fail loudly, so reading keeps, for every value and
every mapping key, the YAML node it came from (:mod:`~knowfn.rules.compose` builds the
nodes). Later stages (schema validation, expression checks, semantic checks) report problems
against those nodes, which is how every error gets its exact ``FILE:LINE:COL``. Duplicate
keys (which YAML would silently resolve to the last one) are problems here.

Only the JSON-like core of YAML is accepted: mappings, sequences, strings, numbers, booleans
(``true``/``false`` only) and null. Anchors, aliases, merge keys and any tag outside that core
(``!!python/object``, ``!custom``, ``!!binary``, ``!!set`` …) are rejected.

A rule file may be hostile, so reading is bounded and linear: only regular files of at most
:data:`MAX_FILE_BYTES` are read (never a FIFO or ``/dev/zero``), the same cap holds for rules
given as text (:func:`read_text_document`), and number literals are bounded before Python
converts them.
"""

from __future__ import annotations

import os
import re
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from yaml.nodes import MappingNode, Node, ScalarNode, SequenceNode

from knowfn.rules.compose import (
    ALLOWED_TAGS,
    BOOL,
    BOOL_RE,
    FLOAT,
    FLOAT_RE,
    INT,
    INT_RE,
    MAP,
    MAX_NESTING,
    MAX_YAML_NODES,
    NULL,
    NULL_RE,
    SEQ,
    STR,
    TAG_PREFIX,
    compose,
    position_of_index,
)
from knowfn.rules.problems import Problem, RuleError

MAX_FILE_BYTES = 1 << 20
"""Rule files are small; anything bigger is a mistake (or an attack) and is refused unread."""
MAX_NUMBER_CHARS = 64
"""A number literal longer than this is refused before it is converted: Python refuses to
print (``repr``) integers of more than 4,300 digits, and no rule needs more than a few."""

DataPath = tuple[str | int, ...]

__all__ = ["MAX_FILE_BYTES", "MAX_NESTING", "MAX_NUMBER_CHARS", "MAX_YAML_NODES", "DataPath",
           "Document", "read_document", "read_text_document", "rule_at", "short_repr"]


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


def negated(text: str) -> str:
    """``text`` with every C-style ``!`` that starts a word written as ``not`` (``!=`` kept):
    ``!done or !ready`` → ``not done or not ready``."""
    return re.sub(r"(?<![\w)\]'\"])!(?!=)\s*", "not ", text)


def _scalar(node: ScalarNode) -> Any:
    tag, v = node.tag, node.value
    if tag == STR:
        return v
    if tag in (INT, FLOAT) and len(v) > MAX_NUMBER_CHARS:
        raise ValueError(f"number {v[:20]}... is {len(v)} characters long; numbers in rule "
                         f"files have at most {MAX_NUMBER_CHARS} (quote it if it is a name)")
    if tag == NULL and NULL_RE.match(v):
        return None
    if tag == BOOL and BOOL_RE.match(v):
        return v.lower() == "true"
    if tag == INT and INT_RE.match(v):
        base = 16 if v.startswith("0x") else 8 if v.startswith("0o") else 10
        return int(v[2:] if base != 10 else v, base)
    if tag == FLOAT and (FLOAT_RE.match(v) or INT_RE.match(v)):
        low = v.lower().lstrip("+")
        if low in (".inf", "-.inf", ".nan"):
            return float(low.replace(".", ""))
        return float(v)
    raise ValueError(f"{v!r} is not a valid {tag.removeprefix(TAG_PREFIX)}")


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
        if node.tag not in ALLOWED_TAGS:
            tag = short_repr(node.tag.replace(TAG_PREFIX, "!!"))
            fix = "remove the tag"
            if node.tag.startswith("!") and not node.tag.startswith("!!") and \
                    isinstance(node, ScalarNode):  # (when: !done — meant as a negation)
                rest = f" {node.value}" if node.value else ""
                fix = (f"if {node.tag}{rest} was meant as a negation, write "
                       f"'{negated(node.tag + rest)}' (a leading '!' is YAML's tag; removing "
                       f"it would invert the condition)")
            self.fail(node, f"YAML tag {tag} is not allowed "
                            f"in rule files (only plain strings, numbers, true/false, null, "
                            f"lists and mappings); {fix}", path)
            return None
        # (a tag that contradicts the value, !!str [a, b] or !!int {a: 1}, is not ignored)
        kind = MAP if isinstance(node, MappingNode) else SEQ if isinstance(node, SequenceNode) \
            else None
        said = node.tag if node.tag in (MAP, SEQ) else None
        if said != kind:
            what = {MAP: "a mapping", SEQ: "a list", None: "a single value"}
            self.fail(node, f"YAML tag {node.tag.replace(TAG_PREFIX, '!!')} says "
                            f"{what[said]} but the value is {what[kind]}; remove the tag", path)
            return None
        if isinstance(node, ScalarNode):
            m = node.start_mark
            here = self.doc.lines[m.line][m.column:] if m.line < len(self.doc.lines) else ""
            # (YAML drops a lone '!' tag: a plain value anywhere, and a quoted or block
            #  expression, would run inverted; a quoted name is only forced to a string)
            if re.match(r"!(\s|$)", here) and node.value.strip() and (
                    node.style is None or path[-1:] == ("when",) or path[-2:-1] == ("define",)):
                value = " ".join(node.value.split())
                self.fail(node, f"a value that starts with a lone '!' is YAML's tag syntax, "
                                f"and YAML drops it: '{here.strip()}' would read as '{value}', "
                                f"the opposite of a negation; write 'not {value}'", path)
                return None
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
            if not isinstance(key_node, ScalarNode) or key_node.tag not in ALLOWED_TAGS:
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


#: A rule file's name, its top-level keys, and their shape (said when a file is empty or
#: is not a mapping).
RULE_FILE = ("rule file", "'knowfn: 1', 'actions' and 'rules'",
             "knowfn: 1, actions: [...], rules: [...]")


def _parse(text: str, file: str, kind: tuple[str, str, str] = RULE_FILE) -> Document:
    """The document of ``text``; raise :class:`RuleError` on YAML problems.

    The document must be a single mapping (``kind``: the file's name, its top-level keys and
    their shape, as :data:`RULE_FILE`, for the message when it is empty or is not). Tag,
    duplicate-key and scalar problems are all collected before raising; syntax errors,
    anchors and aliases stop at the first.
    """
    root = compose(text, file)
    if root is None:
        raise RuleError([Problem(file, 1, 1, f"empty {kind[0]}; expected a mapping with "
                                             f"{kind[1]}")])
    doc = Document(file, text, None)
    conv = _Converter(doc)
    doc.data = conv.convert(root, ())
    if conv.failures:
        raise RuleError(conv.problems)
    if not isinstance(doc.data, dict):
        m = root.start_mark
        names: dict[type, str] = {list: "a list", str: "a string"}
        got = names.get(type(doc.data), type(doc.data).__name__)
        raise RuleError([Problem(file, m.line + 1, m.column + 1,
                                 f"a {kind[0]} must be a mapping ({kind[2]}), got {got}")])
    return doc


def read_document(path: str | Path, kind: tuple[str, str, str] = RULE_FILE) -> Document:
    """Read a rule file (or, ``kind``, another file of this YAML dialect: a sweep file) into
    a :class:`Document`; raise :class:`RuleError` on any problem (problems name the file as
    ``str(path)``)."""
    file = str(path)
    return _parse(_read_text(Path(path), file), file, kind)


def read_text_document(text: str, file: str) -> Document:
    """A :class:`Document` of rules given as text (a run folder's copy, an editor buffer),
    read exactly as a file holding ``text`` would be, problems naming ``file``."""
    try:
        size = len(text.encode("utf-8"))
    except UnicodeEncodeError as exc:  # a lone surrogate: no file could hold it
        line, col = position_of_index(text, exc.start)
        raise RuleError([Problem(file, line, col, "file is not UTF-8 text")]) from None
    if size > MAX_FILE_BYTES:
        raise RuleError([Problem(file, 1, 1, _too_big(size))])
    return _parse(text.removeprefix("\ufeff"), file)  # what utf-8-sig decoding drops
