"""Knowledge functions and features: the decorators and the immutable objects they make.

A decorated function becomes a frozen :class:`KnowledgeFunction` (or :class:`Feature`) that
keeps everything the tutor and the report need — name, kind, prior weight, declared actions,
the names it reads, where it was defined — and is still callable like the plain function.
Like Snorkel's ``LabelingFunction``, it is a value: decorating registers nothing globally
(use :class:`knowfn.Registry` for that), so redefining a function in a notebook or two modules
with a ``ball_x`` feature never clash.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import importlib
import inspect
import math
import numbers
import re
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from collections.abc import Set as AbstractSet
from dataclasses import dataclass, field
from typing import Any, overload

from knowfn.errors import DefinitionError

#: Parameter names that are not features: the raw observation and the env's info mapping.
RESERVED_PARAMS: frozenset[str] = frozenset({"obs", "info"})

#: The largest prior weight a knowledge function may have (decorators, ``make_function``,
#: rules loaded from YAML). Weights only matter relative to each other, so a million to one
#: is more than any ensemble needs, and the bound keeps every sum of weighted votes far from
#: float overflow (two guides at 1e308 would sum to inf, and inf - inf is NaN).
MAX_WEIGHT: float = 1e6
#: What a name may not hold: C0 and C1 control characters (a newline, an ANSI escape), which
#: would break every table and command line that shows it. Rule files check it too.
NAME_CONTROLS = re.compile(r"[\x00-\x1f\x7f-\x9f]")


class Kind(enum.StrEnum):
    """What a knowledge function does."""

    GUIDE = "guide"
    """Says which action(s) look right in a state."""
    CONSTRAIN = "constrain"
    """Says which actions are forbidden in a state."""

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True, slots=True)
class SourceLocation:
    """Where a function, feature or rule was defined (1-based line and column)."""

    file: str
    line: int | None = None
    column: int | None = None

    def __str__(self) -> str:
        parts = [self.file]
        if self.line is not None:
            parts.append(str(self.line))
            if self.column is not None:
                parts.append(str(self.column))
        return ":".join(parts)

    @classmethod
    def of(cls, fn: Callable[..., Any]) -> SourceLocation | None:
        """The file and first line of a Python function, or None for builtins."""
        try:
            file = inspect.getsourcefile(fn) or inspect.getfile(fn)
        except TypeError:
            return None
        code = getattr(fn, "__code__", None)
        return cls(file, code.co_firstlineno if code is not None else None)


def _params_of(fn: Callable[..., Any], what: str) -> tuple[tuple[str, ...], bool]:
    """The names ``fn`` reads, and whether they can all be passed positionally."""
    if inspect.isclass(fn):  # (calling it builds an object, which is no answer)
        raise DefinitionError(f"{what}: {fn.__name__!r} is a class; a knowledge function is "
                              f"a plain def called once per state that returns its answer")
    kind = ("an async function (it returns a coroutine, not an action)"
            if inspect.iscoroutinefunction(fn) or inspect.isasyncgenfunction(fn) else
            "a generator function (it returns a generator, not an action)"
            if inspect.isgeneratorfunction(fn) else None)
    if kind is not None:  # (each call would fault, in every state)
        raise DefinitionError(f"{what}: {getattr(fn, '__name__', fn)!r} is {kind}; a knowledge "
                              f"function is called once per state and returns its answer: "
                              f"write a plain def that returns (no async, no yield)")
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError) as exc:
        raise DefinitionError(f"{what}: cannot read the parameters of {fn!r} ({exc})") from None
    names: list[str] = []
    positional = True
    bound = set(fn.keywords) if isinstance(fn, functools.partial) else set()
    for p in sig.parameters.values():
        if p.name in bound:  # functools.partial(f, margin=5): configuration, not a feature
            continue
        if p.default is not p.empty:
            raise DefinitionError(
                f"{what}: parameter {p.name!r} has a default ({p.default!r}), but every "
                f"parameter is filled by name (obs, info or a feature), so the default would "
                f"never be used, or would hide a feature that is missing; drop the default, "
                f"or bind settings with functools.partial(fn, {p.name}=...)")
        if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            raise DefinitionError(
                f"{what}: parameters are resolved by name (obs, info or a feature), so "
                f"*{p.name}/**{p.name} cannot be filled; list the features you read explicitly"
            )
        if p.kind is p.POSITIONAL_ONLY:
            raise DefinitionError(f"{what}: parameter {p.name!r} is positional-only; drop the '/'")
        if p.kind is p.KEYWORD_ONLY:
            positional = False
        if p.name in ("self", "cls") and not names:
            raise DefinitionError(
                f"{what}: {getattr(fn, '__name__', fn)!r} takes {p.name!r} first: a method, "
                f"whose parameters would be read as features; decorate a module-level "
                f"function (or a @staticmethod) that takes obs, info or features")
        names.append(p.name)
    return tuple(names), positional


def _unnamed(fn: Callable[..., Any]) -> str:
    """What a function without a usable ``__name__`` is, for "give it a name=..."."""
    if isinstance(fn, functools.partial):
        return f"a functools.partial (of {getattr(fn.func, '__name__', fn.func)!r})"
    if getattr(fn, "__name__", None) == "<lambda>":
        return "a lambda"
    return f"a callable {type(fn).__name__} object"


def _import_object(module: str, qualname: str) -> Any:
    """Unpickling helper: fetch a module-level object by reference."""
    obj: Any = importlib.import_module(module)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    return obj


def _replaced(module: str, qualname: str, changes: dict[str, Any]) -> Any:
    """Unpickling helper: a module-level KnowledgeFunction, fetched by reference, with some
    fields replaced (a rule file gives an imported Python function the file's features)."""
    return dataclasses.replace(_import_object(module, qualname), **changes)


def _reference(obj: Any, fn: Callable[..., Any]) -> tuple[str, str] | None:
    """(module, qualname) if ``obj`` is reachable there, so it can pickle by reference."""
    module, qualname = getattr(fn, "__module__", None), getattr(fn, "__qualname__", None)
    if not module or not qualname or "<locals>" in qualname:
        return None
    try:
        found = _import_object(module, qualname)
    except Exception:  # noqa: BLE001 - any failure just means "not by reference"
        return None
    return (module, qualname) if found is obj else None


@dataclass(frozen=True, slots=True, eq=False)
class Feature:
    """A named state feature: computed at most once per state, ``None`` when undefined.

    ``params`` are the names it reads: ``obs``, ``info`` or other features.
    """

    name: str
    fn: Callable[..., Any] = field(repr=False)
    params: tuple[str, ...] = ()
    description: str = ""
    source: SourceLocation | None = None
    positional: bool = field(default=True, repr=False)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self.fn(*args, **kwargs)

    def __repr__(self) -> str:
        return f"Feature({self.name!r}, reads={list(self.params)})"

    def __reduce__(self) -> Any:
        ref = _reference(self, self.fn)
        if ref is not None:
            return (_import_object, ref)
        return (Feature, (self.name, self.fn, self.params, self.description, self.source,
                          self.positional))


@dataclass(frozen=True, slots=True, eq=False)
class KnowledgeFunction:
    """A guide or constrain function with everything the tutor and the report need.

    ``actions`` are the action names it was written for (None: it uses the tutor's);
    ``weight`` is its prior weight in the ensemble; ``params`` the names it reads;
    ``features`` Feature objects it carries with it (rules loaded from YAML carry theirs,
    so a plain list of rules works in a Tutor).
    """

    name: str
    kind: Kind
    fn: Callable[..., Any] = field(repr=False)
    actions: tuple[str, ...] | None = None
    weight: float = 1.0
    params: tuple[str, ...] = ()
    description: str = ""
    source: SourceLocation | None = None
    features: tuple[Feature, ...] = field(default=(), repr=False)
    tags: tuple[str, ...] = ()
    positional: bool = field(default=True, repr=False)

    def __post_init__(self) -> None:
        self._check_fields()
        what = f"{self.kind} {self.name!r}" + (f" ({self.source})" if self.source else "")
        if not isinstance(self.weight, numbers.Real) or isinstance(self.weight, bool):
            raise DefinitionError(f"{what}: weight must be a number, got {self.weight!r}")
        object.__setattr__(self, "weight", float(self.weight))  # numpy scalars included
        if not math.isfinite(self.weight) or not 0 <= self.weight <= MAX_WEIGHT:
            raise DefinitionError(
                f"{what}: weight must be a finite number in 0..{MAX_WEIGHT:g} "
                f"(knowfn.core.MAX_WEIGHT), got {self.weight!r}; weights only matter relative "
                f"to each other, so scale them down (e.g. 1.0 and 3.0 rather than 1e300 and "
                f"3e300)")
        if self.actions is not None and (
                len(self.actions) == 0 or len(set(self.actions)) != len(self.actions)):
            raise DefinitionError(f"{what}: actions must be a non-empty list of unique names, "
                                  f"got {list(self.actions)!r}")

    def _check_fields(self) -> None:
        """The fields' types, for objects built directly (``KnowledgeFunction(...)``, which
        is exported) as the decorators build them: ``kind`` may be given as its name."""
        what = "KnowledgeFunction(...)"
        if not (isinstance(self.name, str) and self.name):
            raise DefinitionError(f"{what}: name must be a non-empty string, got {self.name!r}")
        if NAME_CONTROLS.search(self.name):
            raise DefinitionError(f"{what}: name may not hold control characters (it names "
                                  f"the function in reports and command lines), got "
                                  f"{self.name!r}")
        what = f"KnowledgeFunction({self.name!r}, ...)"
        if not isinstance(self.kind, Kind):
            try:
                object.__setattr__(self, "kind", Kind(self.kind))
            except ValueError:
                raise DefinitionError(
                    f"{what}: kind must be 'guide' or 'constrain' (or knowfn.core.Kind), got "
                    f"{self.kind!r}") from None
        if not callable(self.fn):
            raise DefinitionError(f"{what}: fn must be callable, got {self.fn!r}")
        object.__setattr__(self, "actions", _check_actions(self.actions, what))
        params = _strings(self.params, "params", "parameter names", what)
        if not all(n.isidentifier() for n in params):
            raise DefinitionError(f"{what}: params must be identifiers (the names the "
                                  f"function reads), got {list(params)!r}")
        object.__setattr__(self, "params", params)
        object.__setattr__(self, "tags", _tags(self.tags, what))
        features = tuple(self.features) if isinstance(self.features, (list, tuple)) else None
        if features is None or not all(isinstance(f, Feature) for f in features):
            raise DefinitionError(f"{what}: features must be knowfn.Feature objects, got "
                                  f"{self.features!r}")
        object.__setattr__(self, "features", features)

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self.fn(*args, **kwargs)

    def __repr__(self) -> str:
        where = f" at {self.source}" if self.source else ""
        return (f"KnowledgeFunction({self.name!r}, kind={self.kind.value}, "
                f"weight={self.weight:g}, reads={list(self.params)}{where})")

    @property
    def is_guide(self) -> bool:
        return self.kind is Kind.GUIDE

    def __reduce__(self) -> Any:
        ref = _reference(self, self.fn)
        if ref is not None:
            return (_import_object, ref)
        module, qualname = getattr(self.fn, "__module__", None), getattr(self.fn, "__qualname__",
                                                                         None)
        if module and qualname and "<locals>" not in qualname:
            try:
                orig = _import_object(module, qualname)
            except Exception:  # noqa: BLE001 - not reachable: pickle by value below
                orig = None
            if isinstance(orig, KnowledgeFunction) and orig.fn is self.fn:
                changes = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                           if f.name != "fn" and getattr(self, f.name) is not getattr(orig,
                                                                                      f.name)}
                return (_replaced, (module, qualname, changes))
        return (KnowledgeFunction, (self.name, self.kind, self.fn, self.actions, self.weight,
                                    self.params, self.description, self.source, self.features,
                                    self.tags, self.positional))


def _doc(fn: Callable[..., Any]) -> str:
    return inspect.cleandoc(fn.__doc__).split("\n\n")[0] if fn.__doc__ else ""


def list_of(text: str) -> str:
    """How to write a string given where a list of names belongs: ``'left,right'`` →
    ``['left', 'right']`` (its names, split at commas and blanks), ``'left'`` →
    ``['left', ...]``."""
    parts = [p.strip("[]()'\"") for p in re.split(r"[,\s]+", text)]  # ('[a, b]' too)
    parts = [p for p in parts if p]
    if len(parts) > 1:
        return repr(parts)
    return f"[{(parts[0] if parts else text)!r}, ...]"


def _names(value: Any, field: str, what: str) -> tuple[Any, ...]:
    """``actions=`` / ``tags=`` as a tuple: a list of names, not one string (which would be
    its letters) nor a non-iterable."""
    if isinstance(value, str):
        raise DefinitionError(f"{what}: {field} must be a list of names, got the string "
                              f"{value!r}; write {field}={list_of(value)}")
    try:
        return tuple(value)
    except TypeError:
        raise DefinitionError(f"{what}: {field} must be a list of names, got {value!r}; "
                              f"write {field}=[...]") from None


def _check_text(name: str | None, description: str | None, what: str) -> None:
    if name is not None and not (isinstance(name, str) and name):
        raise DefinitionError(f"{what}: name= must be a non-empty string, got {name!r}")
    if description is not None and not isinstance(description, str):
        raise DefinitionError(f"{what}: description= must be a string, got {description!r}")


def _strings(value: Any, field: str, label: str, what: str) -> tuple[str, ...]:
    """:func:`_names` whose every entry is a non-empty string (``label`` names them)."""
    out = _names(value, field, what)
    bad = [a for a in out if not isinstance(a, str) or not a]
    if bad:
        raise DefinitionError(f"{what}: {label} must be non-empty strings, got {bad!r}")
    return out


def _tags(value: Any, what: str) -> tuple[str, ...]:
    """``tags=``: non-empty strings, each once (a tag listed twice is a slip, refused as a
    rule file refuses it)."""
    tags = _strings(value, "tags", "tags", what)
    twice = sorted(t for t, n in Counter(tags).items() if n > 1)
    if twice:
        raise DefinitionError(f"{what}: tags= lists {', '.join(map(repr, twice))} twice; "
                              f"list each tag once")
    return tags


def unordered_actions(actions: Any, where: str) -> str | None:
    """The message for ``actions`` given as a set (None if they are not): a set's order, and
    so each name's action index, changes from run to run with Python's string hashing."""
    if not isinstance(actions, AbstractSet):
        return None
    return (f"{where} must be a list in the env's action order, got a "
            f"{type(actions).__name__}: its order (each action's index) changes from run to "
            f"run; write actions=[...] in the env's order")


def _check_actions(actions: Iterable[str] | None, what: str) -> tuple[str, ...] | None:
    unordered = unordered_actions(actions, f"{what}: actions")
    if unordered:
        raise DefinitionError(unordered)
    names = None if actions is None else _strings(actions, "actions", "action names", what)
    controlled = [a for a in names or () if NAME_CONTROLS.search(a)]
    if controlled:  # (they name actions in reports and tables: a rule file refuses them too)
        raise DefinitionError(f"{what}: action names may not hold control characters, got "
                              f"{controlled!r}")
    return names


def make_function(
    fn: Callable[..., Any],
    kind: Kind,
    *,
    name: str | None = None,
    actions: Sequence[str] | None = None,
    weight: float = 1.0,
    description: str | None = None,
    tags: Sequence[str] = (),
    features: Iterable[Feature] = (),
) -> KnowledgeFunction:
    """Build a KnowledgeFunction from a plain function (what the decorators call).

    ``features`` are Feature objects the function carries: its parameters are looked up
    among them first, so a knowledge module need not import each feature by the name of
    the parameter that reads it.
    """
    if isinstance(fn, (KnowledgeFunction, Feature)):
        raise DefinitionError(f"{fn!r} is already decorated; decorate the plain function once")
    if not callable(fn):
        raise DefinitionError(f"@knowfn.{kind.value} expects a function, got {fn!r}")
    _check_text(name, description, f"@knowfn.{kind.value}")
    fname = name or getattr(fn, "__name__", None)
    if not fname or fname == "<lambda>":
        raise DefinitionError(f"@knowfn.{kind.value}: give {_unnamed(fn)} a name=...")
    what = f"{kind.value} {fname!r}"
    params, positional = _params_of(fn, what)
    if isinstance(features, Feature):
        raise DefinitionError(f"{what}: features=... takes a list of @knowfn.feature objects, "
                              f"got one; write features=[{features.name}]")
    carried = _names(features, "features", what)
    tags = _tags(tags, what)
    bad = [f for f in carried if not isinstance(f, Feature)]
    if bad:
        raise DefinitionError(f"{what}: features=... must hold @knowfn.feature objects, got "
                              f"{bad[0]!r}")
    kf = KnowledgeFunction(
        name=fname, kind=kind, fn=fn, actions=_check_actions(actions, what), weight=weight,
        params=params, description=_doc(fn) if description is None else description,
        source=SourceLocation.of(fn), features=carried, tags=tags, positional=positional,
    )
    if kind is Kind.CONSTRAIN and kf.weight != 1.0:
        # Accepted, shown by `knowfn list`, and never used: the mask is the AND of the
        # constrains, which no weight enters. Say so rather than let it look like it counts.
        raise DefinitionError(f"{what}: weight={weight!r} has no effect on a constrain (its "
                              f"forbidden actions are masked, never outvoted: constrains "
                              f"have no weight); remove weight=, or make it a @knowfn.guide "
                              f"if it should vote")
    return kf


def make_feature(fn: Callable[..., Any], *, name: str | None = None,
                 description: str | None = None) -> Feature:
    """Build a Feature from a plain function (what ``@knowfn.feature`` calls)."""
    if isinstance(fn, (KnowledgeFunction, Feature)):
        raise DefinitionError(f"{fn!r} is already decorated; decorate the plain function once")
    if not callable(fn):
        raise DefinitionError(f"@knowfn.feature expects a function, got {fn!r}")
    _check_text(name, description, "@knowfn.feature")
    fname = name or getattr(fn, "__name__", None)
    if not fname or fname == "<lambda>":
        raise DefinitionError(f"@knowfn.feature: give {_unnamed(fn)} a name=...")
    if fname in RESERVED_PARAMS:
        raise DefinitionError(f"feature {fname!r}: 'obs' and 'info' are reserved names")
    params, positional = _params_of(fn, f"feature {fname!r}")
    return Feature(fname, fn, params, _doc(fn) if description is None else description,
                   SourceLocation.of(fn), positional)


Decorator = Callable[[Callable[..., Any]], KnowledgeFunction]
#: The keyword options of ``@knowfn.guide`` / ``@knowfn.constrain``.
_OPTIONS = ("name", "actions", "weight", "description", "tags", "features")


def _decorator(kind: Kind) -> Any:
    @overload
    def deco(fn: Callable[..., Any], /) -> KnowledgeFunction: ...
    @overload
    def deco(*, name: str | None = ..., actions: Sequence[str] | None = ...,
             weight: float = ..., description: str | None = ...,
             tags: Sequence[str] = ..., features: Iterable[Feature] = ...) -> Decorator: ...

    def deco(fn: Callable[..., Any] | None = None, /, *, name: str | None = None,
             actions: Sequence[str] | None = None, weight: float = 1.0,
             description: str | None = None, tags: Sequence[str] = (),
             features: Iterable[Feature] = (), **unknown: Any) -> Any:
        if unknown:  # (Python's own TypeError would name no option the decorator has)
            from knowfn.suggest import did_you_mean

            bad = sorted(unknown)[0]
            raise DefinitionError(
                f"@knowfn.{kind.value}: unknown option {bad}={unknown[bad]!r}"
                f"{did_you_mean(bad, _OPTIONS)} (its options: {', '.join(_OPTIONS)})")
        if fn is not None:
            # Bare ``@knowfn.guide``: fine, the function uses the tutor's actions.
            if not callable(fn) or isinstance(fn, (str, list, tuple)):
                raise DefinitionError(
                    f"@knowfn.{kind.value}: options are keyword-only; write "
                    f"@knowfn.{kind.value}(actions=[...]) — got {fn!r} as a positional argument"
                )
            # (or the functional form, knowfn.guide(fn, name=..., weight=...): its options)
            return make_function(fn, kind, name=name, actions=actions, weight=weight,
                                 description=description, tags=tags, features=features)

        def wrap(f: Callable[..., Any] | None = None) -> KnowledgeFunction:
            if f is None:
                raise DefinitionError(f"@knowfn.{kind.value}(...) decorates a function: write "
                                      f"it above a def, or call knowfn.{kind.value}(fn, ...)")
            return make_function(f, kind, name=name, actions=actions, weight=weight,
                                 description=description, tags=tags, features=features)
        return wrap

    deco.__name__ = kind.value
    deco.__qualname__ = kind.value
    deco.__doc__ = (
        f"Decorate a function as a {kind.value} knowledge function.\n\n"
        f"Use as ``@knowfn.{kind.value}`` or ``@knowfn.{kind.value}(actions=[...], weight=1.0)``."
        " Parameters are resolved by name: ``obs``, ``info`` or any feature (``features=[...]``"
        " lists Feature objects the function carries, looked up first). "
        + ("``weight`` is the prior weight in the ensemble: a finite number in 0..MAX_WEIGHT"
           " (1e6)." if kind is Kind.GUIDE else "A constrain has no weight (its forbidden"
           " actions are masked, never outvoted): ``weight=`` other than 1 is an error.")
    )
    return deco


guide = _decorator(Kind.GUIDE)
constrain = _decorator(Kind.CONSTRAIN)


@overload
def feature(fn: Callable[..., Any], /) -> Feature: ...
@overload
def feature(*, name: str | None = ..., description: str | None = ...
            ) -> Callable[[Callable[..., Any]], Feature]: ...


def feature(fn: Callable[..., Any] | None = None, /, *, name: str | None = None,
            description: str | None = None) -> Any:
    """Decorate a function as a named state feature (``@knowfn.feature`` or with options).

    Its parameters name ``obs``, ``info`` or other features; return ``None`` where the
    feature is undefined (no ball on screen). In a tutor, a feature that returns a float NaN
    is undefined too: the functions that read it get ``None`` (NaN compares False with
    everything, so ``not (x > 0)`` would hold wherever ``x`` is NaN) and the report counts
    it under ``undefined``.
    """
    if fn is not None:
        if not callable(fn):
            raise DefinitionError(f"@knowfn.feature: options are keyword-only, got {fn!r}")
        return make_feature(fn, name=name, description=description)
    def wrap(f: Callable[..., Any] | None = None) -> Feature:
        if f is None:
            raise DefinitionError("@knowfn.feature(...) decorates a function: write it above "
                                  "a def, or call knowfn.feature(fn, ...)")
        return make_feature(f, name=name, description=description)
    return wrap
