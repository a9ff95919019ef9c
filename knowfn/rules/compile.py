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
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from types import ModuleType
from typing import Any

from pydantic import ValidationError

from knowfn.core import RESERVED_PARAMS, Feature, Kind, KnowledgeFunction, SourceLocation
from knowfn.rules.expr import FUNCTIONS, HELPER_PREFIX, Checked, ExprError, check
from knowfn.rules.loader import DataPath, Document, read_document
from knowfn.rules.problems import Problem, RuleError
from knowfn.rules.program import Program
from knowfn.rules.ruleset import RuleSet
from knowfn.rules.schema import RuleFile, RuleSpec, validation_problems


def _hint(name: str, choices: list[str] | tuple[str, ...] | set[str]) -> str:
    close = difflib.get_close_matches(name, sorted(choices), n=1)
    return f" — did you mean {close[0]!r}?" if close else ""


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
        return [], f"module {module!r} has no {attr!r}{_hint(attr, names)}"
    return [getattr(mod, attr)], None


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

    @property
    def file(self) -> str:
        return self.doc.file

    def fail(self, path: DataPath, message: str, *, key: bool = False,
             rule: str | None = None) -> None:
        self.problems.append(self.doc.problem(path, message, key=key, rule=rule))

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
        return tuple(self.spec.actions)

    # -- features ---------------------------------------------------------------------------
    def import_features(self) -> None:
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
            source = value if isinstance(value, str) else repr(value)
            try:
                node.checked = check(source, known)
            except ExprError as exc:
                self.expr_fail(node.path, exc)
                self.broken.add(node.name)
                continue
            node.deps = tuple(p for p in node.checked.params if p != "obs")

    def check_graph(self) -> None:
        for node in self.graph.values():
            if node.inline:
                continue
            for dep in node.deps:
                if dep not in self.graph:
                    self.fail(node.path, f"imported feature {node.name!r} reads {dep!r}, which "
                                         f"no imported or inline feature defines"
                                         f"{_hint(dep, set(self.graph))}")
                    self.broken.add(node.name)
        # Cycles: depth-first search with colours; report each cycle once.
        state: dict[str, int] = {}
        stack: list[str] = []

        def visit(name: str) -> None:
            state[name] = 1
            stack.append(name)
            for dep in self.graph[name].deps:
                if dep not in self.graph:
                    continue
                if state.get(dep) == 1:
                    cycle = [*stack[stack.index(dep):], dep]
                    first = self.graph[cycle[0]]
                    self.fail(first.path, "features depend on each other in a cycle: "
                                          f"{' -> '.join(cycle)}; break the cycle",
                              key=first.inline)
                    self.broken.update(cycle)
                elif dep not in state:
                    visit(dep)
            stack.pop()
            state[name] = 2

        for name in self.graph:
            if name not in state:
                visit(name)
        # Anything reading a broken feature is broken too (its error is already reported).
        changed = True
        while changed:
            changed = False
            for node in self.graph.values():
                if node.name not in self.broken and any(d in self.broken for d in node.deps):
                    self.broken.add(node.name)
                    changed = True

    def order(self, names: tuple[str, ...] | list[str]) -> tuple[Feature, ...]:
        """The features ``names`` read, transitively, dependencies first."""
        out: list[Feature] = []
        seen: set[str] = set()

        def visit(name: str) -> None:
            if name in seen or name not in self.graph:
                return
            seen.add(name)
            node = self.graph[name]
            for dep in node.deps:
                visit(dep)
            if node.feature is not None:
                out.append(node.feature)

        for n in names:
            visit(n)
        return tuple(out)

    def compile_features(self) -> None:
        done: set[str] = set()

        def build(name: str) -> None:
            node = self.graph[name]
            if name in done or name in self.broken:
                return
            done.add(name)
            for dep in node.deps:
                build(dep)
            if node.inline and node.checked is not None:
                loc = self.location(node.path)
                try:
                    prog = Program("feature", node.checked.source, node.checked.params, None,
                                   f"feature {name!r} ({loc}): ")
                except ExprError as exc:
                    self.fail(node.path, f"feature {name!r}: {exc.message}", key=True)
                    self.broken.add(name)
                    return
                node.feature = Feature(name, prog.run, node.checked.params,
                                       f"= {node.checked.source}", loc, True)

        for name in list(self.graph):
            build(name)

    # -- rules ------------------------------------------------------------------------------
    def check_actions(self, path: DataPath, names: list[str], actions: tuple[str, ...],
                      rule: str, field_name: str, *, keys: bool = False) -> bool:
        ok = True
        seen: set[str] = set()
        for j, a in enumerate(names):
            p: DataPath = (*path, a) if keys else (*path, j)
            if a not in actions:
                self.fail(p, f"unknown action {a!r}{_hint(a, actions)} (actions: "
                             f"{', '.join(actions)})", key=keys, rule=rule)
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
                if p not in actions:
                    self.fail(fpath, f"unknown action {p!r}{_hint(p, actions)} (actions: "
                                     f"{', '.join(actions)})", rule=r.name)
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
        forbidden = list(names) if kind == "forbid" else [a for a in actions if a not in names]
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
                source = r.when if isinstance(r.when, str) else repr(r.when)
                try:
                    checked = check(source, known)
                except ExprError as exc:
                    self.expr_fail((*path, "when"), exc, r.name)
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
                               f"rule {r.name!r} ({loc}): cannot evaluate 'when': ")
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


def load_rules(path: str | os.PathLike[str]) -> RuleSet:
    """Load a rule file into a :class:`RuleSet` of compiled knowledge functions.

    Raises :class:`RuleError` listing every problem found (``FILE:LINE:COL: ...`` each).
    Nothing is registered globally; modules named under ``features.import`` or
    ``functions.import`` are imported (the working folder and the file's folder are searched
    too).
    """
    p = Path(path)
    doc = read_document(p)
    spec, index, problems = _validate(doc)
    if spec is None:
        raise RuleError(problems)
    c = _Compiler(doc, spec, index, list(problems), folder=p.parent.resolve())
    actions = c.actions()
    with _import_path(p.parent):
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
