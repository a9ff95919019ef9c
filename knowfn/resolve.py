"""Resolving parameter names to features, once, when a tutor is built.

Every parameter of a knowledge function names ``obs``, ``info`` or a feature. Names are
looked up, in order, in the features the function carries (rules loaded from a YAML file
carry theirs), the ``features=`` given to the Tutor, the registry, and finally the
module the Python function was defined in. Lookup is per function, so two rule files that
both define a feature ``vel`` each get their own. The result is a :class:`Plan`: every
distinct feature object gets one slot, in dependency order, so that advising a state
computes each feature exactly once however many functions read it.
"""

from __future__ import annotations

import difflib
import operator
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from knowfn.core import Feature, KnowledgeFunction
from knowfn.errors import ResolutionError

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
    functions: tuple[Step, ...]
    n_slots: int


def _module_scope(fn: Callable[..., Any]) -> Mapping[str, Any]:
    return getattr(fn, "__globals__", None) or {}


class _Resolver:
    def __init__(self, explicit: Iterable[Feature], registry_features: Iterable[Feature]):
        self.explicit = self._by_name(explicit, "features=")
        self.registry = {f.name: f for f in registry_features}
        self.slot_of: dict[int, int] = {}
        self.order: list[Step] = []
        self.visiting: list[str] = []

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
        for scope in (local, self.explicit, self.registry):
            if name in scope:
                return scope[name]
        found = _module_scope(fn).get(name)
        if isinstance(found, Feature):
            return found
        known = sorted({*local, *self.explicit, *self.registry, "obs", "info"})
        close = difflib.get_close_matches(name, known, n=1)
        hint = f" — did you mean {close[0]!r}?" if close else ""
        raise ResolutionError(
            f"{who} reads {name!r}, which is not obs, info or a known feature{hint} "
            f"(pass features=[...] to the Tutor, register the module that defines it with "
            f"knowfn.register('module'), or define it next to the function)"
        )

    def slots_for(self, params: tuple[str, ...], local: Mapping[str, Feature],
                  fn: Callable[..., Any], who: str, root: str | None = None) -> tuple[int, ...]:
        """Slots of ``params``; ``who`` reads them, on behalf of the function ``root``."""
        root = root or who
        out = []
        for p in params:
            if p == "obs":
                out.append(OBS_SLOT)
            elif p == "info":
                out.append(INFO_SLOT)
            else:
                out.append(self.feature_slot(self.lookup(p, local, fn, who), local, root))
        return tuple(out)

    def feature_slot(self, feat: Feature, local: Mapping[str, Feature], root: str) -> int:
        slot = self.slot_of.get(id(feat))
        if slot is not None:
            return slot
        if feat.name in self.visiting:
            cycle = [*self.visiting[self.visiting.index(feat.name):], feat.name]
            raise ResolutionError(f"{root} reads features that depend on each other in a "
                                  f"cycle: {' -> '.join(cycle)}; break the cycle")
        self.visiting.append(feat.name)
        # A carried feature's own parameters resolve among the features it came with.
        scope = local if local.get(feat.name) is feat else {}
        slots = self.slots_for(feat.params, scope, feat.fn,
                               f"feature {feat.name!r} (read by {root})", root)
        self.visiting.pop()
        slot = 2 + len(self.order)
        self.slot_of[id(feat)] = slot
        self.order.append(Step(feat.name, feat.fn, slots, feat.params, feat.positional, feat))
        return slot


def build_plan(functions: Iterable[KnowledgeFunction], explicit: Iterable[Feature],
               registry_features: Iterable[Feature]) -> Plan:
    """Resolve every function's parameters; raises ResolutionError naming the culprit."""
    r = _Resolver(explicit, registry_features)
    steps = []
    for kf in functions:
        local = r._by_name(kf.features, f"the features of {kf.kind} {kf.name!r}")
        slots = r.slots_for(kf.params, local, kf.fn, f"{kf.kind} {kf.name!r}")
        steps.append(Step(kf.name, kf.fn, slots, kf.params, kf.positional))
    return Plan(tuple(r.order), tuple(steps), 2 + len(r.order))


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
