"""Compiled rule bodies: fast generated functions that pickle by recompiling from source.

A :class:`Program` turns one checked expression into one real Python function (generated
source, ``compile()``-d once), so the tutor calls a rule exactly as it calls a hand-written
function: ``program.run`` is a bound method whose underlying function has the rule's feature
names as parameters. Generated functions cannot be pickled by reference, so a Program pickles
as its *recipe* (mode, expression text, parameter names, result) and recompiles on load; a
bound method pickles as ``getattr(program, "run")``, so the KnowledgeFunction that holds
``program.run`` pickles too.
"""

from __future__ import annotations

import keyword
import warnings
from types import MethodType
from typing import Any, Literal

from knowfn.errors import ConditionRaised, Undefined
from knowfn.rules.expr import HELPER_PREFIX, RUNTIME_ERRORS, Checked, ExprError, check, namespace
from knowfn.rules.runtime import Missing

Mode = Literal["feature", "guide", "constrain"]
_P = HELPER_PREFIX


def _literal(value: Any) -> str:
    """Python source for a result: an action name, a list of names or a name → weight dict."""
    if isinstance(value, str):
        return repr(value)
    if isinstance(value, (list, tuple)):
        if not all(isinstance(v, str) for v in value):
            raise TypeError(f"result list must hold action names, got {value!r}")
        return "[" + ", ".join(repr(v) for v in value) + "]"
    if isinstance(value, dict):
        items = []
        for k, v in value.items():
            if not isinstance(k, str) or isinstance(v, bool) or not isinstance(v, (int, float)):
                raise TypeError(f"result mapping must be name → number, got {value!r}")
            items.append(f"{k!r}: {float(v)!r}")
        return "{" + ", ".join(items) + "}"
    if value is None:
        return "None"
    raise TypeError(f"unsupported rule result {value!r}")


def generate(mode: Mode, code: str | None, params: tuple[str, ...], result: Any) -> str:
    """The source text of ``run``. ``code`` is checked expression code (or None: always)."""
    args = ", ".join((f"{_P}self", *params))
    head = f"def run({args}):\n"
    if mode == "feature":
        if code is None:
            raise ValueError("a feature needs an expression")
        # A missing value it reads (a None feature, a NaN in obs) makes it None, a fact of
        # the state; its expression raising (obs[9] on a shorter obs, a division by zero) is
        # left to raise, so the tutor counts and warns about it as a feature fault (it is
        # None there too) instead of hiding a mistake in the rule file.
        return (head + f"    try:\n        return {code}\n"
                f"    except {_P}missing:\n        return None\n")
    value = _literal(result)
    if code is None:
        return head + f"    return {value}\n"
    # A missing value (a None feature, a NaN in obs) and the condition itself raising are
    # both undefined; the second is a ConditionRaised, which the tutor warns about and
    # counts apart (see knowfn.errors.ConditionRaised).
    return (head + f"    try:\n        if {code}:\n            return {value}\n"
            f"    except {_P}missing as {_P}e:\n"
            f"        raise {_P}Undefined({_P}label + {_P}str({_P}e)) from None\n"
            f"    except {_P}errors as {_P}e:\n"
            f"        raise {_P}raised({_P}label, {_P}e) from None\n"
            f"    return None\n")


def _raised(label: str, exc: BaseException) -> ConditionRaised:
    """The Undefined a condition that raised gives: the label and what Python said."""
    text = str(exc)
    return ConditionRaised(f"{label}{type(exc).__name__}" + (f": {text}" if text else ""))


class Program:
    """One compiled rule or inline feature; call ``program.run(*values)``.

    A feature program returns the expression's value, or ``None`` where a value it reads is
    missing (features are None when undefined); where the expression itself raises, it
    raises (the tutor counts that as the feature's fault, and what reads the feature
    abstains there).
    A guide/constrain program returns ``result`` where the condition holds, ``None`` where
    it does not, and raises :class:`~knowfn.errors.Undefined` where the condition cannot be
    evaluated: plain ``Undefined`` where a value it reads is missing (a None feature, a NaN
    element of obs), :class:`~knowfn.errors.ConditionRaised` where the condition itself
    raised.
    """

    __slots__ = ("label", "mode", "params", "result", "run", "source", "text")

    def __init__(self, mode: Mode, source: str | None, params: tuple[str, ...], result: Any,
                 label: str, *, checked: Checked | None = None) -> None:
        """``checked``: ``source`` as the loader already checked it, so a file's expressions
        are checked once, not twice; without it (unpickling, direct use) it is checked here."""
        self.mode: Mode = mode
        self.source = source
        self.params = tuple(params)
        self.result = result
        self.label = label
        bad = [p for p in self.params
               if not p.isidentifier() or keyword.iskeyword(p) or p.startswith(_P)]
        if bad or len(set(self.params)) != len(self.params):
            raise ExprError(f"parameters must be distinct identifiers, got {self.params!r}")
        code = None
        if source is not None:
            if checked is None or checked.source != source:
                known = {p for p in self.params if p != "obs"}
                checked = check(source, known)  # checked on every compile, unpickling included
            extra = set(checked.params) - set(self.params)
            if extra:
                raise ExprError(f"expression reads {sorted(extra)} beyond its parameters")
            code = checked.code
        self.text = generate(mode, code, self.params, result)
        ns = namespace()
        ns[f"{_P}Undefined"] = Undefined
        ns[f"{_P}errors"] = RUNTIME_ERRORS
        ns[f"{_P}missing"] = Missing
        ns[f"{_P}raised"] = _raised
        ns[f"{_P}label"] = label
        ns[f"{_P}str"] = str
        with warnings.catch_warnings():  # e.g. SyntaxWarning for "None is not 's'"
            warnings.simplefilter("ignore")
            try:
                code_obj = compile(self.text, f"<knowfn {label}>", "exec")
            except (SyntaxError, ValueError, MemoryError, RecursionError) as exc:
                # e.g. a parameter Python refuses (``__debug__``): the loader reports it
                # with the rule's position instead of a traceback.
                msg = getattr(exc, "msg", None) or str(exc) or type(exc).__name__
                raise ExprError(f"cannot compile: {msg}") from None
        exec(code_obj, ns)  # only checked code is generated
        self.run = MethodType(ns["run"], self)

    def __reduce__(self) -> tuple[type[Program], tuple[Any, ...]]:
        return (Program, (self.mode, self.source, self.params, self.result, self.label))

    def __repr__(self) -> str:
        return f"Program({self.mode}, {self.source!r}, params={list(self.params)})"
