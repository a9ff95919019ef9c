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
import pkgutil
from collections.abc import Callable, Iterable, Iterator, Mapping
from types import ModuleType
from typing import Any, cast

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

    def register(self, *items: Item | str | ModuleType | Iterable[Item]) -> list[Item]:
        """Add objects, iterables of objects (a loaded rule set) or modules (by import path,
        or the module itself)."""
        added: list[Item] = []
        for item in items:
            if isinstance(item, str):
                added += self.register_module(item)
            elif isinstance(item, ModuleType):
                added += self._module_items(item, item.__name__)
            elif isinstance(item, KnowledgeFunction | Feature):
                added.append(self.add(item))
            elif isinstance(item, Iterable) and not isinstance(item, bytes | bytearray | Mapping):
                for obj in cast(Iterable[Item], item):  # (mypy keeps ModuleType here)
                    added.append(self.add(obj))
            else:
                raise RegistryError(f"{self.name}: register takes KnowledgeFunction and Feature "
                                    f"objects, iterables of them (a loaded rule set) or a "
                                    f"module's import path ('pkg.knowledge'), got "
                                    f"{type(item).__name__} {item!r:.60}")
        return added

    def register_module(self, path: str) -> list[Item]:
        """Import ``path`` and add every module-level KnowledgeFunction and Feature in it;
        a module that holds none is an error (as in a rule file's ``functions.import``),
        naming its submodules when it is a package: ``register("envs_breakout")`` means
        ``envs_breakout.knowledge`` or ``envs_breakout.features``."""
        try:
            module = importlib.import_module(path)
        except ImportError as exc:
            raise RegistryError(f"{self.name}: cannot import module {path!r} ({exc}); check the "
                                f"dotted path and that the package is installed") from None
        except (Exception, SystemExit) as exc:  # noqa: BLE001 - the module's own error
            raise RegistryError(f"{self.name}: importing module {path!r} failed "
                                f"({type(exc).__name__}: {exc})") from None
        return self._module_items(module, path)

    def _module_items(self, module: ModuleType, path: str) -> list[Item]:
        objs = [v for v in vars(module).values() if isinstance(v, KnowledgeFunction | Feature)]
        if not objs:
            subs = sorted(f"{path}.{m.name}" for m in pkgutil.iter_modules(
                getattr(module, "__path__", None) or []) if not m.name.startswith("_"))
            hint = (f"; it is a package: register the module that defines them, e.g. "
                    f"{', '.join(subs[:6])}" if subs else "")
            raise RegistryError(f"{self.name}: module {path!r} holds no knowledge functions or "
                                f"features at module level (decorate functions with "
                                f"@knowfn.guide, @knowfn.constrain or @knowfn.feature){hint}")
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

    def remove(self, name: str, kind: str | None = None) -> None:
        """Remove ``name``: the knowledge function or the feature of that name (they are
        separate namespaces; ``kind="function"`` or ``"feature"`` says which when both
        exist)."""
        self.get(name)
        if kind not in (None, "function", "feature"):
            raise RegistryError(f"remove({name!r}, kind={kind!r}): kind is 'function', "
                                f"'feature' or None")
        table = (None if kind is None else
                 self._functions if kind == "function" else self._features)
        if table is not None and name not in table:
            raise RegistryError(f"registry {self.name!r} has no {kind} called {name!r} (it has "
                                f"{'a feature' if kind == 'function' else 'a function'} of "
                                f"that name)")
        both = name in self._functions and name in self._features
        if both and kind is None:
            raise RegistryError(f"registry {self.name!r} has a function and a feature called "
                                f"{name!r}; say which: remove({name!r}, kind='function') or "
                                f"kind='feature'")
        if kind != "feature":
            self._functions.pop(name, None)
        if kind != "function":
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


def register(*items: Item | str | ModuleType | Iterable[Item]) -> list[Item]:
    """Register into the default registry (objects, rule sets, modules or import paths)."""
    return default_registry.register(*items)
