"""YAML rule files: the declarative way to write knowledge functions.

``load_rules(path)`` reads a rule file (format in ``docs/rules.md``) into a :class:`RuleSet`
of compiled :class:`~knowfn.core.KnowledgeFunction` objects; :func:`rule_schema` is the JSON
Schema of the format; :class:`RuleError` carries every problem found, one
``FILE:LINE:COL: ...`` line each.
"""

from __future__ import annotations

from knowfn.rules.compile import load_rules
from knowfn.rules.expr import ExprError
from knowfn.rules.problems import Problem, RuleError
from knowfn.rules.ruleset import RuleSet
from knowfn.rules.schema import FORMAT_VERSION, rule_schema

__all__ = ["FORMAT_VERSION", "ExprError", "Problem", "RuleError", "RuleSet", "load_rules",
           "rule_schema"]
