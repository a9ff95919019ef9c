"""Registries: named collections of knowledge functions and features.

Decorating a function registers nothing (a KnowledgeFunction is a value); a registry is an
explicit, named collection — the default one, or your own — with unique names per kind of
object. Registering a whole module by import path collects its module-level objects, which
is how a tutor is assembled from a package of knowledge (``envs_breakout.knowledge``).
The Tutor looks up features it cannot find elsewhere in the default registry
(``Tutor.from_registry(reg)`` is a tutor over one registry). This module sits below the
tutor and imports nothing of it.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Iterable, Iterator
from typing import Any

from knowfn.core import Feature, Kind, KnowledgeFunction, make_feature, make_function
from knowfn.errors import RegistryError

Item = KnowledgeFunction | Feature


def _where(obj: Item) -> str:
    return str(obj.source) if obj.source else "an unknown place"


class Registry:
    """Functions and features by unique name (separate namespaces)."""

    def __init__(self, name: str = "registry"):
        self.name = name
        self._functions: dict[str, KnowledgeFunction] = {}
        self._features: dict[str, Feature] = {}

    def __repr__(self) -> str:
        return (f"Registry({self.name!r}, functions={list(self._functions)}, "
                f"features={list(self._features)})")

    def add(self, obj: Item) -> Item:
        """Add one object; the same object twice is a no-op, another of the same name an error."""
        table: dict[str, Any]
        if isinstance(obj, KnowledgeFunction):
            table, what = self._functions, "knowledge function"
        elif isinstance(obj, Feature):
            table, what = self._features, "feature"
        else:
            raise RegistryError(f"{self.name}: can register KnowledgeFunction and Feature "
                                f"objects, got {obj!r}; decorate it with @knowfn.guide, "
                                f"@knowfn.constrain or @knowfn.feature first")
        old = table.get(obj.name)
        if old is not None and old is not obj:
            raise RegistryError(
                f"{self.name}: {what} {obj.name!r} is defined twice: at {_where(old)} and at "
                f"{_where(obj)}; rename one (name=...) or use a separate Registry"
            )
        table[obj.name] = obj  # type: ignore[assignment]
        return obj

    def register(self, *items: Item | str | Iterable[Item]) -> list[Item]:
        """Add objects, iterables of objects (a loaded rule set) or modules by import path."""
        added: list[Item] = []
        for item in items:
            if isinstance(item, str):
                added += self.register_module(item)
            elif isinstance(item, KnowledgeFunction | Feature):
                added.append(self.add(item))
            else:
                for obj in item:
                    added.append(self.add(obj))
        return added

    def register_module(self, path: str) -> list[Item]:
        """Import ``path`` and add every module-level KnowledgeFunction and Feature in it."""
        try:
            module = importlib.import_module(path)
        except ImportError as exc:
            raise RegistryError(f"{self.name}: cannot import module {path!r} ({exc}); check the "
                                f"dotted path and that the package is installed") from None
        objs = [v for v in vars(module).values() if isinstance(v, KnowledgeFunction | Feature)]
        return [self.add(o) for o in objs]

    def _decorator(self, make: Callable[[Callable[..., Any]], Item]) -> Callable[..., Any]:
        def wrap(fn: Callable[..., Any]) -> Any:
            return self.add(make(fn))
        return wrap

    def guide(self, fn: Callable[..., Any] | None = None, /, **options: Any) -> Any:
        """``@registry.guide(...)``: like ``@knowfn.guide`` and registered here."""
        wrap = self._decorator(lambda f: make_function(f, Kind.GUIDE, **options))
        return wrap(fn) if fn is not None else wrap

    def constrain(self, fn: Callable[..., Any] | None = None, /, **options: Any) -> Any:
        """``@registry.constrain(...)``: like ``@knowfn.constrain`` and registered here."""
        wrap = self._decorator(lambda f: make_function(f, Kind.CONSTRAIN, **options))
        return wrap(fn) if fn is not None else wrap

    def feature(self, fn: Callable[..., Any] | None = None, /, **options: Any) -> Any:
        """``@registry.feature``: like ``@knowfn.feature`` and registered here."""
        wrap = self._decorator(lambda f: make_feature(f, **options))
        return wrap(fn) if fn is not None else wrap

    def functions(self) -> tuple[KnowledgeFunction, ...]:
        return tuple(self._functions.values())

    def features(self) -> tuple[Feature, ...]:
        return tuple(self._features.values())

    def get(self, name: str) -> Item:
        if name in self._functions:
            return self._functions[name]
        if name in self._features:
            return self._features[name]
        raise RegistryError(f"{self.name}: nothing called {name!r}; known: "
                            f"{sorted({*self._functions, *self._features})}")

    def remove(self, name: str) -> None:
        self.get(name)
        self._functions.pop(name, None)
        self._features.pop(name, None)

    def clear(self) -> None:
        self._functions.clear()
        self._features.clear()

    def __contains__(self, name: object) -> bool:
        return name in self._functions or name in self._features

    def __iter__(self) -> Iterator[Item]:
        yield from self._functions.values()
        yield from self._features.values()

    def __len__(self) -> int:
        return len(self._functions) + len(self._features)


default_registry = Registry("default")


def register(*items: Item | str | Iterable[Item]) -> list[Item]:
    """Register into the default registry (objects, rule sets or module import paths)."""
    return default_registry.register(*items)
