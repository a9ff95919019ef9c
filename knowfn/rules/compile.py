"""Stage 3 of compiling a rule file, and the pipeline: rules → knowledge functions.

:func:`load_rules` runs the stages in order — read YAML with positions
(:mod:`~knowfn.rules.loader`), validate types (:mod:`~knowfn.rules.schema`), import the
modules the file names (:mod:`~knowfn.rules.imports`), build and check its feature graph
(:mod:`~knowfn.rules.graph`), then the rules themselves (:class:`RuleCompiler`: known
actions, the semantics of ``prefer`` / ``forbid`` / ``allow``, ``when`` expressions) — and
collects every problem it finds (:class:`~knowfn.rules.context.FileContext`) before raising
one :class:`RuleError`, so an expert sees all of them at once. A file that loads is compiled
completely: every rule is a frozen :class:`~knowfn.core.KnowledgeFunction` carrying the
actions and (transitively) every feature it reads, so rules from several files can be mixed
in one tutor without any global registry.
"""

from __future__ import annotations

import dataclasses
import os
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from knowfn.core import Kind, KnowledgeFunction
from knowfn.errors import not_a_bool
from knowfn.rules.context import FileContext, Skipped, listing
from knowfn.rules.expr import ExprError
from knowfn.rules.graph import FeatureGraph
from knowfn.rules.imports import import_objects, import_path
from knowfn.rules.limits import count_problems
from knowfn.rules.loader import DataPath, Document, read_document, read_text_document, short_repr
from knowfn.rules.problems import Problem, RuleError
from knowfn.rules.program import Program
from knowfn.rules.ruleset import RuleSet
from knowfn.rules.schema import RuleFile, RuleSpec, validation_problems


@dataclass
class RuleCompiler:
    """The rules of one validated file: actions, imported functions, compiled rules."""

    ctx: FileContext
    spec: RuleFile
    rule_index: list[int]  # spec.rules[k] is rules[rule_index[k]] in the file
    graph: FeatureGraph
    action_set: frozenset[str] = frozenset()

    @property
    def doc(self) -> Document:
        return self.ctx.doc

    def fail(self, path: DataPath, message: str, *, key: bool = False,
             rule: str | None = None) -> None:
        self.ctx.fail(path, message, key=key, rule=rule)

    def hint(self, name: str, choices: tuple[str, ...]) -> str:
        return self.ctx.hint(name, choices)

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

    # -- rules ------------------------------------------------------------------------------
    def check_actions(self, path: DataPath, names: list[str], actions: tuple[str, ...],
                      rule: str, field_name: str, *, keys: bool = False) -> bool:
        ok = True
        seen: set[str] = set()
        for j, a in enumerate(names):
            p: DataPath = (*path, a) if keys else (*path, j)
            if a not in self.action_set:
                self.fail(p, f"unknown action {a!r}{self.hint(a, actions)} "
                             f"{listing(actions)}", key=keys, rule=rule)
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
                                     f"{listing(actions)}", rule=r.name)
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

    def explicit_nulls(self, path: DataPath, r: RuleSpec) -> set[str]:
        """Refuse ``when:`` (or ``prefer:``, ``forbid:``, ``allow:``) written with no value.

        YAML reads an empty value as null, which the models cannot tell from an absent key,
        so a ``when:`` whose condition was left out would silently mean "always" (and an
        empty ``prefer:`` next to a ``forbid:`` would vanish). An absent ``when`` does mean
        always (docs/rules.md); an empty one is a problem at its line. Returns those keys.
        """
        raw = self.doc.data["rules"][path[1]]
        found: set[str] = set()
        for key in ("when", "prefer", "forbid", "allow"):
            if key in raw and raw[key] is None:
                found.add(key)
                fix = ("write a condition (when: ball_x < paddle_left), or remove the 'when:' "
                       "line for a rule that always applies" if key == "when" else
                       "give the actions, or remove the line")
                self.fail((*path, key), f"{key}: has no value (YAML reads an empty value as "
                                        f"null); {fix}", key=True, rule=r.name)
        return found

    def check_tags(self, path: DataPath, r: RuleSpec) -> None:
        """A tag listed twice is a slip, said at its line like an action listed twice."""
        seen: set[str] = set()  # (a set: a hostile file may list 100,000 tags)
        for j, tag in enumerate(r.tags):
            if tag in seen:
                self.fail((*path, "tags", j), f"tags: {tag!r} is listed twice", rule=r.name)
            seen.add(tag)

    def rules(self, actions: tuple[str, ...], taken: dict[str, DataPath]
              ) -> tuple[list[KnowledgeFunction], list[KnowledgeFunction]]:
        enabled: list[KnowledgeFunction] = []
        disabled: list[KnowledgeFunction] = []
        known = set(self.graph.nodes)
        for k, r in enumerate(self.spec.rules):
            path: DataPath = ("rules", self.rule_index[k])
            nulls = self.explicit_nulls(path, r)
            self.check_tags(path, r)
            if r.name in taken:
                line = self.doc.position(taken[r.name])[0]
                self.fail((*path, "name"), f"duplicate rule name {r.name!r} (also at line "
                                           f"{line}); rule names must be unique",
                          rule=r.name)
            else:
                taken[r.name] = (*path, "name")
            # (an empty prefer/forbid/allow is reported above; "needs one of" would repeat it)
            res = None if nulls - {"when"} else self.result(r, path, actions)
            if res is not None and res[0] is Kind.CONSTRAIN and "weight" in r.model_fields_set:
                self.fail((*path, "weight"), "weight: a constrain has no weight (its forbidden "
                                             "actions are masked, never outvoted), so this "
                                             "would have no effect; remove it, or use prefer: "
                                             "(a guide) if the rule should vote",
                          key=True, rule=r.name)
                res = None
            checked = None
            if r.when is not None:
                source = r.when if isinstance(r.when, str) else short_repr(r.when)
                try:
                    checked = self.ctx.check_expr(source, known)
                    if checked.string_truth is not None:
                        raise ExprError("a string is not a condition: it is the same "
                                        "whatever the state (true unless empty); if the "
                                        "condition itself is quoted (\"'x > 0'\"), remove "
                                        "the inner quotes", checked.string_truth)
                except ExprError as exc:
                    self.ctx.expr_fail((*path, "when"), exc, r.name)
                    continue
                except Skipped:
                    continue
            if res is None or self.ctx.problems:
                continue
            if checked and any(p in self.graph.broken for p in checked.params):
                continue
            kind, value = res
            params = checked.params if checked else ()
            loc = self.ctx.location(path)
            try:
                prog = Program("guide" if kind is Kind.GUIDE else "constrain",
                               checked.source if checked else None, params, value,
                               f"rule {r.name!r} ({loc}): cannot evaluate 'when': ",
                               checked=checked)
            except ExprError as exc:
                self.fail((*path, "when") if checked else path, exc.message, rule=r.name)
                continue
            if checked and not params and r.enabled and \
                    self._never_fires(prog, (*path, "when"), r.name):
                continue
            kf = KnowledgeFunction(
                name=r.name, kind=kind, fn=prog.run, actions=actions, weight=float(r.weight),
                params=params, description=r.description, source=loc,
                features=self.graph.order([p for p in params if p != "obs"]),
                tags=tuple(r.tags),
                positional=True)
            (enabled if r.enabled else disabled).append(kf)
        return enabled, disabled

    def _never_fires(self, prog: Program, path: DataPath, name: str) -> bool:
        """A ``when`` that reads no feature is decided once, here: always false (``when:
        false``, ``when: None``, ``when: 1 > 2``) is a rule that never fires, and one that
        raises (``1e300 ** 2``) would raise in every state; both are refused, saying why."""
        try:
            fires = prog.run() is not None
        except Exception as exc:  # noqa: BLE001 - whatever it is, it is the rule's fault
            said = str(exc).rpartition("cannot evaluate 'when': ")[2] or repr(exc)
            self.fail(path, f"'when' reads no feature and cannot be evaluated ({said}); it "
                            f"would fail in every state", rule=name)
            return True
        if not fires:
            self.fail(path, "'when' reads no feature and is always false, so this rule never "
                            "fires; to switch a rule off write 'enabled: false', else make "
                            "the condition read a feature or obs", rule=name)
            return True
        return False

    def functions(self, actions: tuple[str, ...]) -> tuple[list[KnowledgeFunction],
                                                           dict[str, DataPath]]:
        out: list[KnowledgeFunction] = []
        taken: dict[str, DataPath] = {}
        entries = self.spec.functions.import_
        if self.ctx.refuse_imports("functions", entries):
            return out, taken
        for j, spec in enumerate(entries):
            path: DataPath = ("functions", "import", j)
            objs, err = import_objects(spec, self.ctx.folder)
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
            extra = tuple(ft for ft in self.graph.order(wanted) if ft.name not in carried)
            out.append(dataclasses.replace(f, features=(*f.features, *extra)) if extra else f)
        return out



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


def _compile(doc: Document, folder: Path | None, allow_imports: bool, stem: str) -> RuleSet:
    """The stages after reading, for a file or for text (``folder`` None: no rule folder)."""
    too_many = count_problems(doc)
    if too_many:
        raise RuleError(too_many)
    spec, index, problems = _validate(doc)
    if spec is None:
        raise RuleError(problems)
    ctx = FileContext(doc, list(problems), folder=folder, allow_imports=allow_imports)
    graph = FeatureGraph(ctx, spec.features)
    c = RuleCompiler(ctx, spec, index, graph)
    actions = c.actions()
    with import_path(folder) if allow_imports else nullcontext():
        graph.import_features()
        graph.complete_imports()
        imported_fns, taken = c.functions(actions)
    graph.define_features()
    graph.check()
    graph.compile_features()
    enabled, disabled = c.rules(actions, taken)
    if ctx.problems:
        raise RuleError(ctx.problems)
    imported_fns = c.with_features(imported_fns)
    return RuleSet([*imported_fns, *enabled], actions=actions,
                   features=graph.order(list(graph.nodes)), path=doc.file,
                   name=spec.name or stem, description=spec.description,
                   source_text=doc.text, disabled=disabled)


def load_rules(path: str | os.PathLike[str] | None = None, *, text: str | None = None,
               name: str | None = None, allow_imports: bool = True) -> RuleSet:
    """Load a rule file — or rules given as ``text`` — into a :class:`RuleSet` of compiled
    knowledge functions.

    ``load_rules("rules/breakout.yaml")`` reads the file. ``load_rules(text=..., name=...)``
    reads rules held in memory (a run folder's copy, an editor buffer) exactly as a file
    holding that text would be read, with no temporary file: ``name`` is the display name
    that problems and the rule set's ``path`` show (default ``"<rules>"``), and imports are
    searched in the working folder only (there is no rule file's folder).

    Raises :class:`RuleError` listing every problem found (``FILE:LINE:COL: ...`` each).
    Nothing is registered globally; modules named under ``features.import`` or
    ``functions.import`` are imported (the working folder and the file's folder are searched
    too), which runs them: a rule file that imports is as trusted as Python code.
    ``allow_imports=False`` is the mode for files from untrusted sources: no module is
    imported and every import entry is a problem saying so (``docs/security.md``). Whatever
    the file holds, loading does bounded, linear work (:mod:`knowfn.rules.limits`).
    """
    if type(allow_imports) is not bool:  # (the trust switch: "no" or "false" isn't yes)
        raise not_a_bool("load_rules(allow_imports=...)", allow_imports, fix=(
            " (any non-empty string is true, so it would have allowed imports)"
            if isinstance(allow_imports, str) else "")
            + "; allow_imports=False refuses every import (docs/security.md)")
    if (path is None) == (text is None):
        raise TypeError("load_rules takes a path or text=..., exactly one of them: "
                        "load_rules('rules.yaml') or load_rules(text=..., name='rules.yaml')")
    if path is not None and not isinstance(path, str | os.PathLike):
        hint = ("; for rules held in memory, decode them and pass load_rules(text=..., "
                "name=...)" if isinstance(path, bytes | bytearray) else "")
        raise TypeError(f"load_rules takes the path of a rule file (a str or pathlib.Path), "
                        f"got {type(path).__name__} {short_repr(path)}{hint}")
    if path is not None and not isinstance(os.fspath(path), str):
        raise TypeError(f"load_rules takes the path of a rule file as a str or pathlib.Path, "
                        f"got a path of bytes {short_repr(os.fspath(path))}; decode it first")
    if text is not None:
        if not isinstance(text, str):
            raise TypeError(f"load_rules(text=...) takes the rules as a str, got "
                            f"{type(text).__name__}; decode bytes first (rule files are UTF-8)")
        shown = "<rules>" if name is None else str(name)
        return _compile(read_text_document(text, shown), None, allow_imports, Path(shown).stem)
    if name is not None:
        raise TypeError("load_rules(path, name=...): name is the display name of rules given "
                        "as text=...; a file is named by its path")
    assert path is not None
    p = Path(path)
    if p.suffix == ".py" and p.is_file():  # (as knowfn check says it)
        raise RuleError([Problem(str(p), 1, 1, (
            f"a Python module of knowledge functions, not a YAML rule file: import it and "
            f"pass its functions to knowfn.Tutor([...]), or load it with knowfn.sources."
            f"load_knowledge({str(p)!r}) (`knowfn list {p}` lists them)"))])
    return _compile(read_document(p), p.parent.resolve(), allow_imports, p.stem)
