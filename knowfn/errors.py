"""Exceptions and warnings of knowfn. Every message names the function, rule or file at fault."""

from __future__ import annotations

from collections.abc import Mapping


class KnowfnError(Exception):
    """Base class of every error knowfn raises on purpose."""


class DefinitionError(KnowfnError, TypeError):
    """A knowledge function or feature is declared wrongly (bad decorator use, bad weight...)."""


class ResolutionError(KnowfnError, LookupError):
    """A tutor cannot be built: unknown feature, cycle, clashing names or actions."""


class RegistryError(KnowfnError, KeyError):
    """A name is defined twice in one registry, or looked up and missing."""

    def __str__(self) -> str:  # KeyError quotes its argument; we want the plain message
        return str(self.args[0]) if self.args else ""


class KnowledgeFault(KnowfnError, ValueError):
    """A knowledge function raised or returned something malformed (raised in strict mode)."""


class Undefined(Exception):
    """Raise inside a knowledge function to say "I cannot be evaluated in this state".

    The tutor treats it as an abstention and counts it as ``undefined`` in the report (rules
    compiled from YAML raise it when their condition reads a ``None`` feature or divides by
    zero). It is not a fault.
    """


class ConditionRaised(Undefined):
    """A rule's ``when`` raised while being evaluated (``obs[9]`` on a shorter observation,
    a string compared with a number, a division by zero), rather than reading a missing
    value (a None feature, a NaN in obs).

    It is still :class:`~knowfn.errors.Undefined` — the rule abstains there and the report
    counts the state under ``undefined``, as documented — but the tutor tells the two apart:
    a feature being None is a fact of the state, a condition that raises is usually a mistake
    in the rule, so the tutor warns once, naming the rule and the error, and counts such
    states (with the first message) in its report's ``meta["condition_errors"]``. Rules
    compiled from YAML raise it; Python knowledge functions may too.
    """


class KnowfnWarning(UserWarning):
    """Warned once per function and problem: faults, all-forbidding masks."""


def not_a_bool(call: str, value: object, note: str = "", fix: str = "") -> TypeError:
    """The one refusal of a switch that is not a real bool (``call``: ``"advise(record=...)"``;
    ``note``: what the switch means; ``fix``: said last). A truthy string such as ``"no"``
    must not turn a switch on; callers test ``type(x) is bool`` (or ``x is True``) inline,
    on hot paths too, and build the error only when it fails."""
    return TypeError(f"{call} takes True or False{note}, got {type(value).__name__} "
                     f"{value!r:.60}{fix}")


def keywords_refused(kwargs: Mapping[str, object], exc: BaseException) -> str:
    """``k=v, ... (TypeError: the first line of its message)``: a factory's refusal of the
    keywords it was given, in one line (``no keywords`` where there were none)."""
    shown = ", ".join(f"{k}={v!r}" for k, v in kwargs.items()) or "no keywords"
    text = str(exc).strip()
    return f"{shown} ({type(exc).__name__}: {text.splitlines()[0] if text else ''})"


class Terminated(KeyboardInterrupt):
    """A SIGTERM, raised in the main thread by the ``knowfn`` command line (``kill``, ``docker
    stop``, ``timeout``, a batch scheduler taking the node back): a ``KeyboardInterrupt``, so
    a run stops exactly as on Ctrl-C — its run folder marked interrupted, its lock released,
    an SB3 run's model and report kept — instead of dying where it stands."""

