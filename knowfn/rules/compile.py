"""Rule files → knowledge functions: validation, semantic checks, feature resolution, compilation.

:func:`load_rules` runs the stages in order — read YAML with positions
(:mod:`~knowfn.rules.loader`), validate types (:mod:`~knowfn.rules.schema`), then the checks
that need the whole file (known actions, known features, feature cycles, expressions) — and
collects every problem it finds before raising one :class:`RuleError`, so an expert sees all
of them at once. A file that loads is compiled completely: every rule is a frozen
:class:`~knowfn.core.KnowledgeFunction` carrying the actions and (transitively) every feature
it reads, so rules from several files can be mixed in one tutor without any global registry.
"""

from __future__ import annotations

import dataclasses
import difflib
import hashlib
import importlib
import importlib.util
import keyword
import os
import sys
import unicodedata
from collections.abc import Iterator
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass, field
from itertools import compress
from pathlib import Path
from types import ModuleType
from typing import Any

from pydantic import ValidationError

from knowfn.core import RESERVED_PARAMS, Feature, Kind, KnowledgeFunction, SourceLocation
from knowfn.rules.expr import FUNCTIONS, HELPER_PREFIX, MAX_SOURCE, Checked, ExprError, check
from knowfn.rules.limits import (
    HINT_COMPARISONS,
    MAX_EXPRESSION_CHARS,
    MAX_EXPRESSION_PARTS,
    MAX_HINTS,
    count_problems,
)
from knowfn.rules.loader import DataPath, Document, read_document, short_repr
from knowfn.rules.problems import Problem, RuleError
from knowfn.rules.program import Program
from knowfn.rules.ruleset import RuleSet
from knowfn.rules.schema import RuleFile, RuleSpec, validation_problems


def _hint(name: str, choices: list[str] | tuple[str, ...] | set[str]) -> str:
    close = difflib.get_close_matches(name, sorted(choices), n=1)
    return f" — did you mean {close[0]!r}?" if close else ""


def _listing(actions: tuple[str, ...]) -> str:
    """The file's actions for a message: all of them when few, else how many."""
    if len(actions) <= 20:
        return f"(actions: {', '.join(actions)})"
    return f"(the file lists {len(actions)} actions: {', '.join(actions[:5])}, ...)"


@contextmanager
def _import_path(folder: Path) -> Iterator[None]:
    """Let ``features.import`` find modules next to the rule file or in the working folder."""
    added = [p for p in (os.getcwd(), str(folder.resolve())) if p not in sys.path]
    sys.path.extend(added)
    try:
        yield
    finally:
        for p in added:
            if p in sys.path:
                sys.path.remove(p)


def _local_file(folder: Path, module: str) -> Path | None:
    """The file that ``module`` names in the rule file's folder, if there is one."""
    base = folder.joinpath(*module.split("."))
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate.resolve()
    return None


def _same_file(module: ModuleType, path: Path) -> bool:
    file = getattr(module, "__file__", None)
    if not file:
        return False
    try:
        return Path(file).resolve() == path
    except OSError:
        return False


def _load_local(module: str, path: Path) -> ModuleType:
    """Load ``path`` under a module name of its own, so that two rule folders may each have a
    ``localfeats.py``. The module stays in ``sys.modules`` under that name, so its features
    pickle by reference within this process."""
    digest = hashlib.sha256(str(path).encode("utf-8")).hexdigest()[:12]
    unique = f"_knowfn_local_{digest}_{module.replace('.', '_')}"
    cached = sys.modules.get(unique)
    if cached is not None and _same_file(cached, path):
        return cached
    spec = importlib.util.spec_from_file_location(unique, path)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot load {path}")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[unique] = mod
    try:
        spec.loader.exec_module(mod)
    except BaseException:
        sys.modules.pop(unique, None)
        raise
    return mod


def _import_module(module: str, folder: Path | None) -> ModuleType:
    """Import ``module``; a module file next to the rule file wins over a same-named module
    imported earlier from elsewhere (another rule folder's ``localfeats.py``, say)."""
    local = _local_file(folder, module) if folder is not None else None
    if local is None:
        return importlib.import_module(module)
    cached = sys.modules.get(module)
    if cached is not None and _same_file(cached, local):
        return cached
    if cached is None:
        mod = importlib.import_module(module)
        if _same_file(mod, local):
            return mod
    if "." in module:
        other = getattr(sys.modules.get(module), "__file__", None) or "another folder"
        raise ImportError(f"{module!r} is already imported from {other}, not from {local}; "
                          f"rename one of them")
    return _load_local(module, local)


def _import(spec: str, folder: Path | None = None) -> tuple[list[Any], str | None]:
    """Module-level objects of ``pkg.mod`` (or the one object ``pkg.mod:name``), or an error."""
    module, _, attr = spec.partition(":")
    try:
        mod = _import_module(module, folder)
    except (Exception, SystemExit) as exc:  # noqa: BLE001 - any import failure is the user's
        return [], f"cannot import module {module!r} ({type(exc).__name__}: {exc})"
    if not attr:
        return list(vars(mod).values()), None
    if not hasattr(mod, attr):
        names = [n for n in vars(mod) if not n.startswith("_")]
        hint = _hint(attr, names) if len(names) <= HINT_COMPARISONS else ""
        return [], f"module {module!r} has no {attr!r}{hint}"
    return [getattr(mod, attr)], None


class _Skipped(Exception):
    """An expression left unchecked: the file's expression budget is spent (and reported)."""


@dataclass
class _FeatureNode:
    name: str
    path: DataPath
    deps: tuple[str, ...]
    feature: Feature | None = None  # set for imported features, and inline ones once compiled
    checked: Checked | None = None
    inline: bool = False


@dataclass
class _Compiler:
    doc: Document
    spec: RuleFile
    rule_index: list[int]  # spec.rules[k] is rules[rule_index[k]] in the file
    problems: list[Problem] = field(default_factory=list)
    graph: dict[str, _FeatureNode] = field(default_factory=dict)
    broken: set[str] = field(default_factory=set)
    folder: Path | None = None  # the rule file's folder: its modules win over same-named ones
    allow_imports: bool = True
    action_set: frozenset[str] = frozenset()
    compared: int = 0  # spent of the file's hint budget (see hint)
    chars: int = 0  # spent of the file's expression budgets (see check_expr)
    parts: int = 0
    over_budget: bool = False
    _closure: dict[str, int] = field(default_factory=dict)  # see order()
    _topo: list[str] = field(default_factory=list)

    @property
    def file(self) -> str:
        return self.doc.file

    def fail(self, path: DataPath, message: str, *, key: bool = False,
             rule: str | None = None) -> None:
        self.problems.append(self.doc.problem(path, message, key=key, rule=rule))

    def check_expr(self, source: str, known: set[str]) -> Checked:
        """:func:`check` within the file's budgets: all its expressions together may hold
        at most :data:`MAX_EXPRESSION_CHARS` characters and :data:`MAX_EXPRESSION_PARTS`
        parts, which bounds the time spent parsing and compiling them whatever the file.
        Past a budget the expression is a problem and every later one is skipped
        (:class:`_Skipped`: one message is enough)."""
        if self.over_budget:
            raise _Skipped
        self.chars += len(source)
        what = None
        if self.chars > MAX_EXPRESSION_CHARS:
            what = f"{MAX_EXPRESSION_CHARS} characters"
        else:
            checked = check(source, known)
            self.parts += checked.parts
            if self.parts <= MAX_EXPRESSION_PARTS:
                return checked
            what = f"{MAX_EXPRESSION_PARTS} parts (names, numbers, operators)"
        self.over_budget = True
        raise ExprError(f"the expressions of this file add up to more than {what}, the most "
                        f"one file may hold (later expressions are not checked); move rules "
                        f"into several files, or compute long conditions in a Python "
                        f"@knowfn.feature", 0)

    def hint(self, name: str, choices: list[str] | tuple[str, ...] | set[str]) -> str:
        """A "did you mean" suffix, for the first :data:`MAX_HINTS` problems only, and
        while the file's :data:`HINT_COMPARISONS` are not spent (difflib compares the name
        with every candidate, at up to a tenth of a millisecond each)."""
        if len(self.problems) >= MAX_HINTS or self.compared + len(choices) > HINT_COMPARISONS:
            return ""
        self.compared += len(choices)
        return _hint(name, choices)

    def refuse_imports(self, section: str) -> bool:
        """With imports disabled, report every entry of ``section``.import; True if so."""
        if self.allow_imports:
            return False
        entries = getattr(self.spec, section).import_
        for j, spec in enumerate(entries):
            self.fail((section, "import", j),
                      f"imports are disabled (allow_imports=False / knowfn check --no-imports): "
                      f"importing {short_repr(spec)} would run that Python module, and this "
                      f"rule file is treated as untrusted; remove the import, or load the file "
                      f"with imports allowed only if you trust its source (docs/security.md)")
        return True

    def location(self, path: DataPath) -> SourceLocation:
        line, col = self.doc.position(path)
        return SourceLocation(self.file, line, col)

    def expr_fail(self, path: DataPath, exc: ExprError, rule: str | None = None) -> None:
        line, col = self.doc.expr_position(path, exc.offset)
        self.problems.append(Problem(self.file, line, col, exc.message, rule))

    # -- actions ----------------------------------------------------------------------------
    def actions(self) -> tuple[str, ...]:
        seen: dict[str, int] = {}
        for j, a in enumerate(self.spec.actions):
            if a in seen:
                self.fail(("actions", j), f"action {a!r} is listed twice (also at position "
                                          f"{seen[a]}); action names must be unique")
            else:
                seen[a] = j
        self.action_set = frozenset(self.spec.actions)
        return tuple(self.spec.actions)

    # -- features ---------------------------------------------------------------------------
    def import_features(self) -> None:
        if self.refuse_imports("features"):
            return
        for j, spec in enumerate(self.spec.features.import_):
            path: DataPath = ("features", "import", j)
            objs, err = _import(spec, self.folder)
            if err:
                self.fail(path, err)
                continue
            feats = list({id(o): o for o in objs if isinstance(o, Feature)}.values())
            if not feats:
                what = "is not a knowfn.Feature" if ":" in spec else \
                    "defines no knowfn.Feature at module level"
                self.fail(path, f"{spec!r} {what} (Python knowledge functions go under "
                                f"functions.import)")
                continue
            for f in feats:
                self.add_imported(f, path, spec)

    def add_imported(self, f: Feature, path: DataPath, origin: str) -> None:
        old = self.graph.get(f.name)
        if old is not None:
            if old.feature is not f:
                self.fail(path, f"feature {f.name!r} from {origin!r} clashes with another "
                                f"feature of that name (line {self.doc.position(old.path)[0]}); "
                                f"import only one of them")
            return
        deps = tuple(p for p in f.params if p not in RESERVED_PARAMS)
        self.graph[f.name] = _FeatureNode(f.name, path, deps, feature=f)

    def complete_imports(self) -> None:
        """An imported feature may read features of its own module that were not imported."""
        pending = [n for n in self.graph.values() if n.feature is not None]
        while pending:
            node = pending.pop()
            assert node.feature is not None
            scope = getattr(node.feature.fn, "__globals__", {})
            for dep in node.deps:
                if dep in self.graph:
                    continue
                found = scope.get(dep)
                if isinstance(found, Feature) and found.name == dep:
                    self.add_imported(found, node.path, f"the module of {node.name!r}")
                    pending.append(self.graph[dep])

    def define_features(self) -> None:
        defined = self.spec.features.define
        sources: dict[str, Any] = {}
        for key in defined:
            path: DataPath = ("features", "define", key)
            # Python reads identifiers NFKC-normalised ('ﬁ' is 'fi'), so names are too.
            name = unicodedata.normalize("NFKC", key)
            bad = None
            if not name.isidentifier() or keyword.iskeyword(name):
                bad = "feature names must be identifiers (letters, digits, '_'; no keywords)"
            elif name.startswith("__") and name.endswith("__"):
                bad = f"{name!r}: names starting and ending with '__' are reserved by Python"
            elif not _usable_parameter(name):
                bad = f"{name!r} cannot be used as a name in Python; rename the feature"
            elif name in RESERVED_PARAMS or name in ("True", "False", "None"):
                bad = f"{name!r} is reserved (obs is the observation, info the env's info)"
            elif name in FUNCTIONS:
                bad = f"{name!r} is a built-in function of the rule language; rename the feature"
            elif name.startswith(HELPER_PREFIX):
                bad = f"names starting with {HELPER_PREFIX!r} are reserved"
            elif name in sources:
                bad = (f"inline feature {key!r} is the same name as {sources[name]!r} (Python "
                       f"reads names NFKC-normalised); rename one")
            elif name in self.graph:
                bad = (f"inline feature {name!r} clashes with the imported feature of that "
                       f"name; rename it or drop the import")
            if bad:
                self.fail(path, bad, key=True)
                continue
            sources[name] = key
            self.graph[name] = _FeatureNode(name, path, (), inline=True)
        known = set(self.graph)
        for node in list(self.graph.values()):
            if not node.inline:
                continue
            value = defined[str(node.path[-1])]
            # short_repr: repr() of an integer of more than 4,300 digits raises ValueError
            # (the reader bounds number literals; this keeps any value safe to show).
            source = value if isinstance(value, str) else short_repr(value, MAX_SOURCE + 1)
            try:
                node.checked = self.check_expr(source, known)
            except ExprError as exc:
                self.expr_fail(node.path, exc)
                self.broken.add(node.name)
                continue
            except _Skipped:
                self.broken.add(node.name)
                continue
            node.deps = tuple(p for p in node.checked.params if p != "obs")

    def check_graph(self) -> None:
        """Unknown dependencies, cycles, and what they break; iterative and linear in the
        size of the graph (a chain of a thousand features must not hit the recursion limit,
        nor cost a thousand passes)."""
        for node in self.graph.values():
            if node.inline:
                continue
            for dep in node.deps:
                if dep not in self.graph:
                    self.fail(node.path, f"imported feature {node.name!r} reads {dep!r}, which "
                                         f"no imported or inline feature defines"
                                         f"{self.hint(dep, set(self.graph))}")
                    self.broken.add(node.name)
        # Cycles: depth-first search with colours (1 on the path, 2 done); each cycle is
        # reported once, where the search first closes it. ``topo`` gets every feature after
        # its dependencies (post-order), the order order() and compile_features() use.
        state: dict[str, int] = {}
        for root in self.graph:
            if root in state:
                continue
            state[root] = 1
            path, index, deps = [root], {root: 0}, [iter(self.graph[root].deps)]
            while deps:
                step = next(deps[-1], None)
                if step is None:
                    done = path.pop()
                    del index[done]
                    deps.pop()
                    state[done] = 2
                    self._topo.append(done)
                    continue
                dep = step
                if dep not in self.graph:
                    continue
                if state.get(dep) == 1:
                    cycle = [*path[index[dep]:], dep]
                    first = self.graph[cycle[0]]
                    self.fail(first.path, "features depend on each other in a cycle: "
                                          f"{' -> '.join(cycle)}; break the cycle",
                              key=first.inline)
                    self.broken.update(cycle)
                elif dep not in state:
                    state[dep] = 1
                    index[dep] = len(path)
                    path.append(dep)
                    deps.append(iter(self.graph[dep].deps))
        # Anything reading a broken feature is broken too (its error is already reported).
        readers: dict[str, list[str]] = {}
        for node in self.graph.values():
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
            for dep in self.graph[name].deps:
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
        return tuple(f for f in (self.graph[n].feature for n in chosen) if f is not None)

    def compile_features(self) -> None:
        for name in self._topo:  # dependencies first
            node = self.graph[name]
            if name in self.broken or not node.inline or node.checked is None:
                continue
            if any(d in self.broken for d in node.deps):
                self.broken.add(name)
                continue
            loc = self.location(node.path)
            try:
                prog = Program("feature", node.checked.source, node.checked.params, None,
                               f"feature {name!r} ({loc}): ", checked=node.checked)
            except ExprError as exc:
                self.fail(node.path, f"feature {name!r}: {exc.message}", key=True)
                self.broken.add(name)
                continue
            node.feature = Feature(name, prog.run, node.checked.params,
                                   f"= {node.checked.source}", loc, True)

    # -- rules ------------------------------------------------------------------------------
    def check_actions(self, path: DataPath, names: list[str], actions: tuple[str, ...],
                      rule: str, field_name: str, *, keys: bool = False) -> bool:
        ok = True
        seen: set[str] = set()
        for j, a in enumerate(names):
            p: DataPath = (*path, a) if keys else (*path, j)
            if a not in self.action_set:
                self.fail(p, f"unknown action {a!r}{self.hint(a, actions)} "
                             f"{_listing(actions)}", key=keys, rule=rule)
                ok = False
            elif a in seen:
                self.fail(p, f"{field_name}: action {a!r} is listed twice", rule=rule)
                ok = False
            seen.add(a)
        if not names:
            self.fail(path, f"{field_name}: empty; list at least one action", rule=rule)
            ok = False
        return ok

    def result(self, r: RuleSpec, path: DataPath, actions: tuple[str, ...]
               ) -> tuple[Kind, Any] | None:
        which = [k for k in ("prefer", "forbid", "allow") if getattr(r, k) is not None]
        if not which:
            self.fail(path, "a rule needs one of prefer (a guide), forbid or allow (a "
                            "constrain); add one", rule=r.name)
            return None
        if len(which) > 1:
            self.fail((*path, which[1]), f"a rule has exactly one of prefer, forbid or allow, "
                                         f"got {' and '.join(which)}; split it into two rules",
                      key=True, rule=r.name)
            return None
        kind = which[0]
        fpath: DataPath = (*path, kind)
        if r.prefer is not None:
            p = r.prefer
            if isinstance(p, str):
                if p not in self.action_set:
                    self.fail(fpath, f"unknown action {p!r}{self.hint(p, actions)} "
                                     f"{_listing(actions)}", rule=r.name)
                    return None
                return Kind.GUIDE, p
            if isinstance(p, list):
                if not self.check_actions(fpath, p, actions, r.name, "prefer"):
                    return None
                return Kind.GUIDE, (p[0] if len(p) == 1 else {a: 1.0 for a in p})
            if not self.check_actions(fpath, list(p), actions, r.name, "prefer", keys=True):
                return None
            if not any(v > 0 for v in p.values()):
                self.fail(fpath, "prefer: every weight is 0; give at least one action a "
                                 "positive weight", rule=r.name)
                return None
            return Kind.GUIDE, {a: float(v) for a, v in p.items()}
        names = r.forbid if r.forbid is not None else r.allow
        assert names is not None
        if not self.check_actions(fpath, names, actions, r.name, kind):
            return None
        listed = set(names)
        forbidden = list(names) if kind == "forbid" else [a for a in actions if a not in listed]
        if not forbidden:
            self.fail(fpath, "allow: lists every action, so the rule never forbids anything",
                      rule=r.name)
            return None
        if len(forbidden) == len(actions):
            self.fail(fpath, "forbid: lists every action; the tutor would have to ignore it "
                             "(leave at least one action allowed)", rule=r.name)
            return None
        return Kind.CONSTRAIN, forbidden

    def rules(self, actions: tuple[str, ...], taken: dict[str, DataPath]
              ) -> tuple[list[KnowledgeFunction], list[KnowledgeFunction]]:
        enabled: list[KnowledgeFunction] = []
        disabled: list[KnowledgeFunction] = []
        known = set(self.graph)
        for k, r in enumerate(self.spec.rules):
            path: DataPath = ("rules", self.rule_index[k])
            if r.name in taken:
                line = self.doc.position(taken[r.name])[0]
                self.fail((*path, "name"), f"duplicate rule name {r.name!r} (also at line "
                                           f"{line}); rule names must be unique",
                          rule=r.name)
            else:
                taken[r.name] = (*path, "name")
            res = self.result(r, path, actions)
            checked = None
            if r.when is not None:
                source = r.when if isinstance(r.when, str) else short_repr(r.when)
                try:
                    checked = self.check_expr(source, known)
                except ExprError as exc:
                    self.expr_fail((*path, "when"), exc, r.name)
                    continue
                except _Skipped:
                    continue
            if res is None or self.problems:
                continue
            if checked and any(p in self.broken for p in checked.params):
                continue
            kind, value = res
            params = checked.params if checked else ()
            loc = self.location(path)
            try:
                prog = Program("guide" if kind is Kind.GUIDE else "constrain",
                               checked.source if checked else None, params, value,
                               f"rule {r.name!r} ({loc}): cannot evaluate 'when': ",
                               checked=checked)
            except ExprError as exc:
                self.fail((*path, "when") if checked else path, exc.message, rule=r.name)
                continue
            kf = KnowledgeFunction(
                name=r.name, kind=kind, fn=prog.run, actions=actions, weight=float(r.weight),
                params=params, description=r.description, source=loc,
                features=self.order([p for p in params if p != "obs"]), tags=tuple(r.tags),
                positional=True)
            (enabled if r.enabled else disabled).append(kf)
        return enabled, disabled

    def functions(self, actions: tuple[str, ...]) -> tuple[list[KnowledgeFunction],
                                                           dict[str, DataPath]]:
        out: list[KnowledgeFunction] = []
        taken: dict[str, DataPath] = {}
        if self.refuse_imports("functions"):
            return out, taken
        for j, spec in enumerate(self.spec.functions.import_):
            path: DataPath = ("functions", "import", j)
            objs, err = _import(spec, self.folder)
            if err:
                self.fail(path, err)
                continue
            fns = list({id(o): o for o in objs if isinstance(o, KnowledgeFunction)}.values())
            if not fns:
                self.fail(path, f"{spec!r} holds no knowfn.KnowledgeFunction at module level "
                                f"(decorate functions with @knowfn.guide / @knowfn.constrain)")
                continue
            for f in fns:
                if f.actions is not None and tuple(f.actions) != actions:
                    self.fail(path, f"{f.kind} {f.name!r} from {spec!r} declares actions "
                                    f"{list(f.actions)}, but this file's actions are "
                                    f"{list(actions)}")
                    continue
                if f.name in taken:
                    self.fail(path, f"two functions are called {f.name!r}; rename one")
                    continue
                taken[f.name] = path
                out.append(f)
        return out, taken


    def with_features(self, fns: list[KnowledgeFunction]) -> list[KnowledgeFunction]:
        """Imported Python functions, each carrying the file's features it reads (so that
        ``Tutor(load_rules(p))`` resolves them as ``knowfn check`` did)."""
        out = []
        for f in fns:
            carried = {ft.name for ft in f.features}
            wanted = [p for p in f.params if p in self.graph and p not in carried]
            extra = tuple(ft for ft in self.order(wanted) if ft.name not in carried)
            out.append(dataclasses.replace(f, features=(*f.features, *extra)) if extra else f)
        return out


def _usable_parameter(name: str) -> bool:
    """Whether Python accepts ``name`` as a parameter (``__debug__`` it does not)."""
    try:
        compile(f"def f({name}):\n    return {name}\n", "<name>", "exec")
    except (SyntaxError, ValueError):
        return False
    return True


def _validate(doc: Document) -> tuple[RuleFile | None, list[int], list[Problem]]:
    """Validate; when only some rules are malformed, validate the rest so later checks run."""
    data = doc.data
    try:
        return RuleFile.model_validate(data), list(range(len(data.get("rules") or []))), []
    except ValidationError as exc:
        problems = validation_problems(doc, exc)
        locs = [tuple(e["loc"]) for e in exc.errors()]
    rules = data.get("rules")
    if not isinstance(rules, list) or not all(
            len(loc) >= 2 and loc[0] == "rules" and isinstance(loc[1], int) for loc in locs):
        return None, [], problems
    bad = {loc[1] for loc in locs}
    keep = [i for i in range(len(rules)) if i not in bad]
    try:
        spec = RuleFile.model_validate({**data, "rules": [rules[i] for i in keep]})
    except ValidationError:
        return None, [], problems
    return spec, keep, problems


def load_rules(path: str | os.PathLike[str], *, allow_imports: bool = True) -> RuleSet:
    """Load a rule file into a :class:`RuleSet` of compiled knowledge functions.

    Raises :class:`RuleError` listing every problem found (``FILE:LINE:COL: ...`` each).
    Nothing is registered globally; modules named under ``features.import`` or
    ``functions.import`` are imported (the working folder and the file's folder are searched
    too), which runs them: a rule file that imports is as trusted as Python code.
    ``allow_imports=False`` is the mode for files from untrusted sources: no module is
    imported and every import entry is a problem saying so (``docs/security.md``). Whatever
    the file holds, loading does bounded, linear work (:mod:`knowfn.rules.limits`).
    """
    p = Path(path)
    doc = read_document(p)
    too_many = count_problems(doc)
    if too_many:
        raise RuleError(too_many)
    spec, index, problems = _validate(doc)
    if spec is None:
        raise RuleError(problems)
    c = _Compiler(doc, spec, index, list(problems), folder=p.parent.resolve(),
                  allow_imports=allow_imports)
    actions = c.actions()
    with _import_path(p.parent) if allow_imports else nullcontext():
        c.import_features()
        c.complete_imports()
        imported_fns, taken = c.functions(actions)
    c.define_features()
    c.check_graph()
    c.compile_features()
    enabled, disabled = c.rules(actions, taken)
    if c.problems:
        raise RuleError(c.problems)
    imported_fns = c.with_features(imported_fns)
    return RuleSet([*imported_fns, *enabled], actions=actions,
                   features=c.order(list(c.graph)), path=str(p), name=spec.name or p.stem,
                   description=spec.description, source_text=doc.text, disabled=disabled)
