"""Resolving parameter names to features, once, when a tutor is built.

Every parameter of a knowledge function names ``obs``, ``info`` or a feature. Names are
looked up, in order, in the features the function carries (rules loaded from a YAML file
carry theirs), the ``features=`` given to the Tutor, the registry, and finally the
module the Python function was defined in. Lookup is per function, so two rule files that
both define a feature ``vel`` each get their own. The result is a :class:`Plan`: every
distinct feature object gets one slot, in dependency order, so that advising a state
computes each feature exactly once however many functions read it. The order is a
depth-first post-order (:class:`knowfn.toposort.DepthFirst`, the search the rule loader uses
too): iterative, so a long chain of features cannot hit the recursion limit.
"""

from __future__ import annotations

import operator
import os
import types
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from knowfn.core import Feature, KnowledgeFunction, list_of, unordered_actions
from knowfn.errors import ConditionRaised, ResolutionError
from knowfn.suggest import did_you_mean
from knowfn.toposort import DepthFirst

OBS_SLOT = 0
INFO_SLOT = 1

Getter = Callable[[list[Any]], Any]


@dataclass(frozen=True, slots=True)
class Step:
    """One call in the plan: ``fn`` applied to the values in ``slots``."""

    name: str
    fn: Callable[..., Any]
    slots: tuple[int, ...]
    params: tuple[str, ...]
    positional: bool
    feature: Feature | None = None
    """The Feature this step computes (None for a knowledge function's step)."""

    def call(self, values: list[Any]) -> Any:
        """Call with the resolved values (used on slow paths; the tutor inlines the fast one)."""
        args = [values[s] for s in self.slots]
        if self.positional:
            return self.fn(*args)
        return self.fn(**dict(zip(self.params, args, strict=True)))


@dataclass(frozen=True, slots=True)
class Plan:
    """Features in dependency order and, per function, the slots it reads."""

    features: tuple[Step, ...]
    """Slot ``2 + i`` holds ``features[i]``'s value (slots 0 and 1: obs and info)."""
    functions: tuple[Step, ...]


def _module_scope(fn: Callable[..., Any]) -> Mapping[str, Any]:
    return getattr(fn, "__globals__", None) or {}


def _module_feature(fn: Callable[..., Any], name: str, who: str) -> Feature | None:
    """The feature ``name`` defined next to ``fn`` (at its module's top level): the Feature
    held under that variable name, else the one whose ``name=`` it is (``name="ball_x"``)."""
    scope = _module_scope(fn)
    found = scope.get(name)
    if isinstance(found, Feature):
        return found
    named = list({id(v): v for v in scope.values()
                  if isinstance(v, Feature) and v.name == name}.values())
    if len(named) > 1:
        raise ResolutionError(f"{who} reads {name!r}, and {len(named)} features next to it "
                              f"have that name ({', '.join(str(f.source or '?') for f in named)});"
                              f" rename one")
    return named[0] if named else None


class _Resolver:
    def __init__(self, explicit: Iterable[Feature], registry_features: Iterable[Feature]):
        self.explicit = self._by_name(explicit, "features=")
        self.registry = {f.name: f for f in registry_features}
        self.slot_of: dict[int, int] = {}
        self.order: list[Step] = []
        # Per feature being resolved (by id): the feature each non-obs/info parameter names,
        # found while the search walks it; its slots once they are all resolved.
        self.found: dict[int, list[Feature]] = {}
        self.scope: Mapping[str, Feature] = {}  # the scope of the reader being followed
        self.root = ""
        # Finished by id (two files may each define a feature 'vel'), on the path by name.
        self.search: DepthFirst[Feature] = DepthFirst(self.deps, self.cycle, key=id,
                                                      path_key=operator.attrgetter("name"))

    @staticmethod
    def _by_name(features: Iterable[Feature], where: str) -> dict[str, Feature]:
        out: dict[str, Feature] = {}
        for f in features:
            if not isinstance(f, Feature):
                raise ResolutionError(f"{where} must hold knowfn.Feature objects, got {f!r}")
            if f.name in out and out[f.name] is not f:
                raise ResolutionError(
                    f"two different features are both called {f.name!r} in {where}: "
                    f"{out[f.name].source or '?'} and {f.source or '?'}; rename one"
                )
            out[f.name] = f
        return out

    def lookup(self, name: str, local: Mapping[str, Feature], fn: Callable[..., Any],
               who: str) -> Feature:
        for scope in (local, self.explicit):
            if name in scope:
                return scope[name]
        beside = _module_feature(fn, name, who)
        registered = self.registry.get(name)
        if beside is not None and registered is not None and beside is not registered:
            raise ResolutionError(
                f"{who} reads {name!r}, and two different features have that name: "
                f"{registered.source or '?'} (registered) and {beside.source or '?'} (next to "
                f"the function); rename one, or pass the one you mean in features=[...]")
        found = registered or beside
        if found is not None:
            return found
        near = (v.name for v in _module_scope(fn).values() if isinstance(v, Feature))
        hint = did_you_mean(name, {*local, *self.explicit, *self.registry, *near, "obs",
                                   "info"})
        raise ResolutionError(
            f"{who} reads {name!r}, which is not obs, info or a known feature{hint} "
            f"(pass features=[...] to the Tutor, register the module that defines it with "
            f"knowfn.register('module'), or define it next to the function)"
        )

    def slots_for(self, params: tuple[str, ...], local: Mapping[str, Feature],
                  fn: Callable[..., Any], who: str) -> tuple[int, ...]:
        """Slots of ``who``'s ``params``, resolving every feature they read on first use."""
        self.root = who
        out = []
        for p in params:
            if p == "obs":
                out.append(OBS_SLOT)
            elif p == "info":
                out.append(INFO_SLOT)
            else:
                feat = self.lookup(p, local, fn, who)
                slot = self.slot_of.get(id(feat))
                if slot is None:
                    self.scope = local
                    for done in self.search.visit(feat):  # dependencies first
                        self.add_step(done)
                    slot = self.slot_of[id(feat)]
                out.append(slot)
        return tuple(out)

    def deps(self, feat: Feature) -> Iterator[Feature]:
        """The features ``feat`` reads, looked up one by one as the search follows them
        (the search enters ``feat`` right after its reader yielded it, so ``self.scope`` is
        still that reader's)."""
        # A carried feature's own parameters resolve among the features it came with.
        scope = self.scope if self.scope.get(feat.name) is feat else {}
        found: list[Feature] = []
        self.found[id(feat)] = found
        return self._lookups(feat, scope, f"feature {feat.name!r} (read by {self.root})", found)

    def _lookups(self, feat: Feature, scope: Mapping[str, Feature], who: str,
                 found: list[Feature]) -> Iterator[Feature]:
        for p in feat.params:
            if p != "obs" and p != "info":
                dep = self.lookup(p, scope, feat.fn, who)
                found.append(dep)
                self.scope = scope
                yield dep

    def cycle(self, cycle: list[Feature]) -> None:
        names = " -> ".join(f.name for f in cycle)
        raise ResolutionError(f"{self.root} reads features that depend on each other in a "
                              f"cycle: {names}; break the cycle")

    def add_step(self, feat: Feature) -> None:
        """Give ``feat`` the next slot; every feature it reads has one already."""
        found = iter(self.found.pop(id(feat)))
        slots = tuple(OBS_SLOT if p == "obs" else INFO_SLOT if p == "info"
                      else self.slot_of[id(next(found))] for p in feat.params)
        self.slot_of[id(feat)] = 2 + len(self.order)
        self.order.append(Step(feat.name, feat.fn, slots, feat.params, feat.positional, feat))


def build_plan(functions: Iterable[KnowledgeFunction], explicit: Iterable[Feature],
               registry_features: Iterable[Feature]) -> Plan:
    """Resolve every function's parameters; raises ResolutionError naming the culprit."""
    r = _Resolver(explicit, registry_features)
    steps = []
    for kf in functions:
        local = r._by_name(kf.features, f"the features of {kf.kind} {kf.name!r}")
        who = f"{kf.kind} {kf.name!r}" + (f" ({kf.source})" if kf.source is not None else "")
        slots = r.slots_for(kf.params, local, kf.fn, who)
        steps.append(Step(kf.name, kf.fn, slots, kf.params, kf.positional))
    return Plan(tuple(r.order), tuple(steps))


def fast_caller(step: Step) -> Callable[[list[Any]], Any]:
    """A closure calling ``step.fn`` on its slots with as little overhead as Python allows."""
    fn, slots = step.fn, step.slots
    if not step.positional:
        return step.call
    if len(slots) == 0:
        return lambda values: fn()
    if len(slots) == 1:
        (s,) = slots
        return lambda values: fn(values[s])
    get = operator.itemgetter(*slots)
    return lambda values: fn(*get(values))


def function_caller(step: Step, on_raised: Callable[[ConditionRaised], None]
                    ) -> Callable[[list[Any]], Any]:
    """:func:`fast_caller` for a knowledge function, reporting each
    :class:`~knowfn.errors.ConditionRaised` to ``on_raised`` before it goes on (to the ballot,
    which counts it as undefined like any :class:`~knowfn.errors.Undefined`). The ``try``
    costs nothing unless something is raised (Python 3.11+), so the hot path is as fast."""
    call = fast_caller(step)
    fn, slots = step.fn, step.slots
    if step.positional and len(slots) == 1:
        (s,) = slots

        def one(values: list[Any]) -> Any:
            try:
                return fn(values[s])
            except ConditionRaised as exc:
                on_raised(exc)
                raise
        return one
    if step.positional and len(slots) > 1:
        get = operator.itemgetter(*slots)

        def several(values: list[Any]) -> Any:
            try:
                return fn(*get(values))
            except ConditionRaised as exc:
                on_raised(exc)
                raise
        return several

    def other(values: list[Any]) -> Any:
        try:
            return call(values)
        except ConditionRaised as exc:
            on_raised(exc)
            raise
    return other


#: Float types whose NaN a feature step turns into None (numpy's are not all float subclasses).
_FLOATS = frozenset({float, np.float64, np.float32, np.float16})


def feature_caller(step: Step) -> Callable[[list[Any]], Any]:
    """:func:`fast_caller` for a feature: a float NaN it returns becomes None (undefined).

    NaN compares False with everything, so a rule ``not (x > 0)`` would hold wherever ``x``
    is NaN, and ``x <= 0`` would not: undefined is what such a value means, and a None
    feature is undefined everywhere (rules abstain, Python functions get None, the report
    counts it). One type test per feature and state; arrays and other values pass as they
    are (``v != v`` is only asked of floats)."""
    fn, slots = step.fn, step.slots
    floats = _FLOATS
    if step.positional and len(slots) == 1:
        (s,) = slots

        def one(values: list[Any]) -> Any:
            v = fn(values[s])
            return None if v.__class__ in floats and v != v else v
        return one
    if step.positional and len(slots) > 1:
        get = operator.itemgetter(*slots)

        def several(values: list[Any]) -> Any:
            v = fn(*get(values))
            return None if v.__class__ in floats and v != v else v
        return several
    call = fast_caller(step)

    def other(values: list[Any]) -> Any:
        v = call(values)
        return None if v.__class__ in floats and v != v else v
    return other


def tutor_actions(fns: Sequence[KnowledgeFunction], given: Sequence[str] | None,
                  carried: Sequence[str] | None) -> tuple[str, ...]:
    """The tutor's action names: given, carried by a rule set, or the functions' (agreed)."""
    declared = [(f, f.actions) for f in fns if f.actions is not None]
    if isinstance(given, str):
        raise ResolutionError(f"actions must be a list of names, got the string {given!r}; "
                              f"write actions={list_of(given)}")
    unordered = unordered_actions(given, "Tutor(actions=...)")
    if unordered:
        raise ResolutionError(unordered)
    if given is not None:
        actions = tuple(given)
    elif carried is not None:
        actions = tuple(carried)
    elif declared:
        actions = declared[0][1] or ()
    else:
        shown = ", ".join(f"{f.kind} {f.name!r} ({f.source or '?'})" for f in fns[:3]) + (
            f" and {len(fns) - 3} more" if len(fns) > 3 else "")
        raise ResolutionError(f"no function declares its actions ({shown or 'no functions'}): "
                              f"write @knowfn.guide(actions=[...]) / @knowfn.constrain("
                              f"actions=[...]) with the env's action names in its order (on "
                              f"one function is enough: the others use the tutor's; that is "
                              f"the way for knowfn play / train), or pass actions=[...] to "
                              f"the Tutor")
    if not actions or len(set(actions)) != len(actions):
        raise ResolutionError(f"actions must be non-empty and unique, got {list(actions)}")
    if not all(isinstance(a, str) and a for a in actions):
        raise ResolutionError(f"action names must be non-empty strings, got {list(actions)!r}; "
                              f"name them, e.g. actions=['left', 'right'] (the env's order)")
    for f, acts in declared:
        if acts != actions:
            raise ResolutionError(
                f"{f.kind} {f.name!r} ({f.source or '?'}) was written for actions "
                f"{list(acts or ())}, but the tutor's actions are {list(actions)}; "
                f"declare the same actions, in the same order"
            )
    return actions


def feature_labels(features: Sequence[Feature]) -> list[str]:
    """Report names of features: the name, plus where it came from when two share it."""
    names = [f.name for f in features]
    return [f"{f.name} ({f.source or '?'})" if names.count(f.name) > 1 else f.name
            for f in features]


def _not_functions(functions: Any) -> str | None:
    """Why ``functions`` is not a collection of knowledge functions (a path, a module, a
    single object...), or None. A string is iterable (its letters), a Path is not: without
    this check both end in a message about one letter, or in Python's own TypeError."""
    if isinstance(functions, KnowledgeFunction):
        return (f"Tutor takes a list of knowledge functions, got one: write "
                f"Tutor([{functions.name}])")
    if isinstance(functions, str | os.PathLike):
        path = os.fspath(functions)
        what = "the string" if isinstance(functions, str) else "the path"
        head = f"Tutor takes knowledge functions or a RuleSet, got {what} {path!r}"
        rule_file = f"to use a rule file: knowfn.Tutor(knowfn.load_rules({path!r}))"
        if not isinstance(path, str) or Path(path).suffix in (".yaml", ".yml"):
            return f"{head}; {rule_file}"
        if path.endswith(".py") or all(p.isidentifier() for p in path.split(".")):
            return (f"{head}; for Python knowledge (a .py file or a module): "
                    f"knowfn.sources.load_knowledge({path!r}).tutor(); {rule_file}")
        return f"{head}; {rule_file}"
    if isinstance(functions, bytes | bytearray):
        return (f"Tutor takes knowledge functions or a RuleSet, got {type(functions).__name__}; "
                f"to use rules held in memory: knowfn.Tutor(knowfn.load_rules(text=..., "
                f"name=...))")
    if isinstance(functions, types.ModuleType):
        return (f"Tutor takes knowledge functions or a RuleSet, got the module "
                f"{functions.__name__}; pass its functions, e.g. "
                f"knowfn.sources.load_knowledge({functions.__name__!r}).tutor()")
    if isinstance(functions, Mapping) or not isinstance(functions, Iterable):
        return (f"Tutor takes knowledge functions or a RuleSet (a list, "
                f"knowfn.load_rules(path)), got {type(functions).__name__} {functions!r:.60}")
    return None


def checked_functions(functions: Iterable[Any]) -> list[KnowledgeFunction]:
    """The functions a tutor is built from: knowledge functions only, uniquely named, at
    least one."""
    why = _not_functions(functions)
    if why:
        raise ResolutionError(why)
    fns = list(functions)
    for f in fns:
        if not isinstance(f, KnowledgeFunction):
            raise ResolutionError(f"Tutor takes knowledge functions (decorated with "
                                  f"@knowfn.guide/@knowfn.constrain, or loaded rules), "
                                  f"got {f!r}")
    seen: dict[str, KnowledgeFunction] = {}
    for f in fns:
        if f.name in seen and seen[f.name] is f:
            raise ResolutionError(f"{f.kind} {f.name!r} ({f.source or '?'}) is listed twice; "
                                  f"list it once")
        if f.name in seen:
            raise ResolutionError(f"two functions are called {f.name!r}: at "
                                  f"{seen[f.name].source or '?'} and at {f.source or '?'}; "
                                  f"rename one")
        seen[f.name] = f
    if not fns:
        empty = getattr(functions, "empty_reason", None)  # a RuleSet: name its file
        why = empty() if callable(empty) else None
        raise ResolutionError(why or "a Tutor needs at least one guide or constrain "
                                     "function, got an empty list")
    return fns
