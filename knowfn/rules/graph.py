"""Stage 2 of compiling a rule file: its features, as one dependency graph.

A file's features are the ones it imports (``features.import``, plus the features of their
own modules that they read) and the ones it defines inline (``features.define``,
expressions over ``obs`` and other features). :class:`FeatureGraph` collects both, checks
names and expressions, finds unknown dependencies and cycles (with the depth-first search
the tutor's resolver uses, :class:`knowfn.toposort.DepthFirst`), marks everything that reads
a broken feature as broken too (its error is already reported), and compiles the inline
features in dependency order. :meth:`FeatureGraph.order` then gives any rule the features
it reads, transitively, in one order for the whole file.
"""

from __future__ import annotations

import keyword
import math
import unicodedata
from collections.abc import Iterator
from dataclasses import dataclass, field
from itertools import compress
from typing import Any

from knowfn.core import RESERVED_PARAMS, Feature
from knowfn.rules.context import FileContext, Skipped
from knowfn.rules.expr import FUNCTIONS, HELPER_PREFIX, MAX_SOURCE, Checked, ExprError
from knowfn.rules.imports import import_objects
from knowfn.rules.loader import DataPath, short_repr
from knowfn.rules.program import Program
from knowfn.rules.schema import FeaturesSpec
from knowfn.toposort import DepthFirst


@dataclass
class FeatureNode:
    name: str
    path: DataPath
    deps: tuple[str, ...]
    feature: Feature | None = None  # set for imported features, and inline ones once compiled
    checked: Checked | None = None
    inline: bool = False


def _usable_parameter(name: str) -> bool:
    """Whether Python accepts ``name`` as a parameter (``__debug__`` it does not)."""
    try:
        compile(f"def f({name}):\n    return {name}\n", "<name>", "exec")
    except (SyntaxError, ValueError):
        return False
    return True


@dataclass
class FeatureGraph:
    """The features of one rule file by name, in file order (imported ones first)."""

    ctx: FileContext
    spec: FeaturesSpec
    nodes: dict[str, FeatureNode] = field(default_factory=dict)
    broken: set[str] = field(default_factory=set)
    _closure: dict[str, int] = field(default_factory=dict)  # see order()
    _topo: list[str] = field(default_factory=list)

    def __contains__(self, name: object) -> bool:
        return name in self.nodes

    # -- imported features ------------------------------------------------------------------
    def import_features(self) -> None:
        ctx = self.ctx
        if ctx.refuse_imports("features", self.spec.import_):
            return
        for j, entry in enumerate(self.spec.import_):
            path: DataPath = ("features", "import", j)
            objs, err = import_objects(entry, ctx.folder)
            if err:
                ctx.fail(path, err)
                continue
            feats = list({id(o): o for o in objs if isinstance(o, Feature)}.values())
            if not feats:
                what = "is not a knowfn.Feature" if ":" in entry else \
                    "defines no knowfn.Feature at module level"
                ctx.fail(path, f"{entry!r} {what} (Python knowledge functions go under "
                               f"functions.import)")
                continue
            for f in feats:
                self.add_imported(f, path, entry)

    def add_imported(self, f: Feature, path: DataPath, origin: str) -> None:
        old = self.nodes.get(f.name)
        if old is not None:
            if old.feature is not f:
                self.ctx.fail(path, f"feature {f.name!r} from {origin!r} clashes with another "
                                    f"feature of that name (line "
                                    f"{self.ctx.doc.position(old.path)[0]}); "
                                    f"import only one of them")
            return
        deps = tuple(p for p in f.params if p not in RESERVED_PARAMS)
        self.nodes[f.name] = FeatureNode(f.name, path, deps, feature=f)

    def complete_imports(self) -> None:
        """An imported feature may read features of its own module that were not imported."""
        pending = [n for n in self.nodes.values() if n.feature is not None]
        while pending:
            node = pending.pop()
            assert node.feature is not None
            scope = getattr(node.feature.fn, "__globals__", {})
            for dep in node.deps:
                if dep in self.nodes:
                    continue
                found = scope.get(dep)
                if isinstance(found, Feature) and found.name == dep:
                    self.add_imported(found, node.path, f"the module of {node.name!r}")
                    pending.append(self.nodes[dep])

    # -- inline features --------------------------------------------------------------------
    def _bad_name(self, key: str, name: str, sources: dict[str, Any]) -> str | None:
        """Why ``name`` (``key`` NFKC-normalised) cannot name an inline feature, or None."""
        if not name.isidentifier() or keyword.iskeyword(name):
            return "feature names must be identifiers (letters, digits, '_'; no keywords)"
        if name.startswith("__") and name.endswith("__"):
            return f"{name!r}: names starting and ending with '__' are reserved by Python"
        if not _usable_parameter(name):
            return f"{name!r} cannot be used as a name in Python; rename the feature"
        if name in RESERVED_PARAMS or name in ("True", "False", "None"):
            return f"{name!r} is reserved (obs is the observation, info the env's info)"
        if name in FUNCTIONS:
            return f"{name!r} is a built-in function of the rule language; rename the feature"
        if name.startswith(HELPER_PREFIX):
            return f"names starting with {HELPER_PREFIX!r} are reserved"
        if name in sources:
            return (f"inline feature {key!r} is the same name as {sources[name]!r} (Python "
                    f"reads names NFKC-normalised); rename one")
        if name in self.nodes:
            return (f"inline feature {name!r} clashes with the imported feature of that "
                    f"name; rename it or drop the import")
        return None

    def define_features(self) -> None:
        defined = self.spec.define
        sources: dict[str, Any] = {}
        for key in defined:
            path: DataPath = ("features", "define", key)
            # Python reads identifiers NFKC-normalised ('ﬁ' is 'fi'), so names are too.
            name = unicodedata.normalize("NFKC", key)
            bad = self._bad_name(key, name, sources)
            if bad:
                self.ctx.fail(path, bad, key=True)
                continue
            sources[name] = key
            self.nodes[name] = FeatureNode(name, path, (), inline=True)
        known = set(self.nodes)
        for node in list(self.nodes.values()):
            if not node.inline:
                continue
            value = defined[str(node.path[-1])]
            if isinstance(value, float) and not math.isfinite(value):  # (.nan, .inf, 1e400)
                self.ctx.fail(node.path, f"feature {node.name!r}: {value!r} is not a finite "
                                         f"number; give a finite constant or an expression")
                self.broken.add(node.name)
                continue
            # short_repr: repr() of an integer of more than 4,300 digits raises ValueError
            # (the reader bounds number literals; this keeps any value safe to show).
            source = value if isinstance(value, str) else short_repr(value, MAX_SOURCE + 1)
            try:
                node.checked = self.ctx.check_expr(source, known)
            except ExprError as exc:
                self.ctx.expr_fail(node.path, exc, what=f"feature {node.name!r}: ")
                self.broken.add(node.name)
                continue
            except Skipped:
                self.broken.add(node.name)
                continue
            node.deps = tuple(p for p in node.checked.params if p != "obs")

    # -- the graph --------------------------------------------------------------------------
    def _deps(self, name: str) -> Iterator[str]:
        return (d for d in self.nodes[name].deps if d in self.nodes)

    def _cycle(self, cycle: list[str]) -> None:
        first = self.nodes[cycle[0]]
        self.ctx.fail(first.path, "features depend on each other in a cycle: "
                                  f"{' -> '.join(cycle)}; break the cycle", key=first.inline)
        self.broken.update(cycle)

    def check(self) -> None:
        """Unknown dependencies, cycles, and what they break; iterative and linear in the
        size of the graph (a chain of a thousand features must not hit the recursion limit,
        nor cost a thousand passes)."""
        for node in self.nodes.values():
            if node.inline:
                continue
            for dep in node.deps:
                if dep not in self.nodes:
                    self.ctx.fail(node.path, f"imported feature {node.name!r} reads {dep!r}, "
                                             f"which no imported or inline feature defines"
                                             f"{self.ctx.hint(dep, set(self.nodes))}")
                    self.broken.add(node.name)
        # Cycles: each is reported once, where the search first closes it. ``topo`` gets
        # every feature after its dependencies (post-order), the order order() and
        # compile_features() use.
        search = DepthFirst(self._deps, self._cycle)
        for root in self.nodes:
            self._topo += search.visit(root)
        # Anything reading a broken feature is broken too (its error is already reported).
        readers: dict[str, list[str]] = {}
        for node in self.nodes.values():
            for dep in node.deps:
                readers.setdefault(dep, []).append(node.name)
        todo = list(self.broken)
        while todo:
            for reader in readers.get(todo.pop(), ()):
                if reader not in self.broken:
                    self.broken.add(reader)
                    todo.append(reader)
        # Each feature's transitive dependencies as a bit set over ``topo`` (bit i: topo[i]),
        # so a rule's features are found in one pass however much they share.
        position = {name: i for i, name in enumerate(self._topo)}
        for name in self._topo:  # dependencies first, so theirs are known
            bits = 1 << position[name]
            for dep in self.nodes[name].deps:
                bits |= self._closure.get(dep, 0)
            self._closure[name] = bits

    _BITS = bytes.maketrans(b"01", b"\x00\x01")

    def order(self, names: tuple[str, ...] | list[str]) -> tuple[Feature, ...]:
        """The features ``names`` read, transitively, dependencies first, in the order of the
        file's features (``RuleSet.features``): one order for every rule of the file.

        Linear in the result (a union of precomputed bit sets, read out in topological order
        by C-speed string operations), not in the graph: thousands of rules that each read
        a long chain of features stay cheap.
        """
        bits = 0
        for n in names:
            bits |= self._closure.get(n, 0)
        if not bits:
            return ()
        chosen = compress(self._topo, bin(bits)[:1:-1].encode("ascii").translate(self._BITS))
        return tuple(f for f in (self.nodes[n].feature for n in chosen) if f is not None)

    def compile_features(self) -> None:
        for name in self._topo:  # dependencies first
            node = self.nodes[name]
            if name in self.broken or not node.inline or node.checked is None:
                continue
            if any(d in self.broken for d in node.deps):
                self.broken.add(name)
                continue
            loc = self.ctx.location(node.path)
            try:
                prog = Program("feature", node.checked.source, node.checked.params, None,
                               f"feature {name!r} ({loc}): ", checked=node.checked)
            except ExprError as exc:
                self.ctx.fail(node.path, f"feature {name!r}: {exc.message}", key=True)
                self.broken.add(name)
                continue
            node.feature = Feature(name, prog.run, node.checked.params,
                                   f"= {node.checked.source}", loc, True)
