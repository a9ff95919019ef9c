"""knowfn: teach a reinforcement-learning agent what you already know (Tutor4RL).

Write *knowledge functions* — ``@knowfn.guide`` (which action looks right) and
``@knowfn.constrain`` (which actions are forbidden) over named ``@knowfn.feature`` values, or
YAML rule files loaded with :func:`load_rules` — and combine them into a :class:`Tutor`, a
weighted, accuracy-tracked ensemble that an agent consults early in training.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from knowfn.core import Feature, Kind, KnowledgeFunction, SourceLocation, constrain, feature, guide
from knowfn.errors import (
    ConditionRaised,
    DefinitionError,
    KnowfnError,
    KnowfnWarning,
    KnowledgeFault,
    RegistryError,
    ResolutionError,
    Undefined,
)
from knowfn.protocol import Advice, TutorProtocol
from knowfn.registry import Registry, default_registry, register
from knowfn.report import AccuracyReport
from knowfn.tutor import Tutor

if TYPE_CHECKING:
    from knowfn.rules import RuleError, RuleSet

__version__ = "0.1.0"


def load_rules(path: str | Path | None = None, **options: Any) -> RuleSet:
    """Load a YAML rule file into a list-like RuleSet of knowledge functions.

    The rule set carries the file's actions and features, so ``knowfn.Tutor(load_rules(p))``
    works. Errors name ``FILE:LINE:COL`` and the rule (see :mod:`knowfn.rules`). Rules held
    in memory load the same way, without a temporary file:
    ``load_rules(text=..., name="run/rules.yaml")`` (errors then name ``name``).
    """
    from knowfn.rules import load_rules as _load

    return _load(path, **options)


def __getattr__(name: str) -> Any:
    # The YAML side (pydantic, pyyaml) is imported on first use, not with ``import knowfn``.
    if name in ("RuleSet", "RuleError"):
        from knowfn import rules

        return getattr(rules, name)
    raise AttributeError(f"module 'knowfn' has no attribute {name!r}")


__all__ = [
    "AccuracyReport", "Advice", "ConditionRaised", "DefinitionError", "Feature", "Kind",
    "KnowfnError",
    "KnowfnWarning", "KnowledgeFault", "KnowledgeFunction", "Registry", "RegistryError",
    "ResolutionError", "RuleError", "RuleSet",
    "SourceLocation", "Tutor", "TutorProtocol", "Undefined", "constrain",
    "default_registry", "feature", "guide", "load_rules", "register",
]
