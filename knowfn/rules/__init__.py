"""YAML rule files: the declarative way to write knowledge functions.

``load_rules(path)`` reads a rule file (format in ``docs/rules.md``) into a :class:`RuleSet`
of compiled :class:`~knowfn.core.KnowledgeFunction` objects (``load_rules(text=...,
name=...)`` does the same for rules held in memory); :func:`rule_schema` is the JSON Schema
of the format; :class:`RuleError` carries every problem found, one ``FILE:LINE:COL: ...``
line each.

The stages, bottom-up: :mod:`~knowfn.rules.compose` (YAML events to nodes) and
:mod:`~knowfn.rules.loader` (nodes to values with positions); :mod:`~knowfn.rules.schema`
(types); :mod:`~knowfn.rules.syntax`, :mod:`~knowfn.rules.expr`, :mod:`~knowfn.rules.sense` and
:mod:`~knowfn.rules.runtime` (the expression language: parsing, the allow-list checker and
code generator, expressions that could never be evaluated, what generated code may call)
and :mod:`~knowfn.rules.program` (compiling it); :mod:`~knowfn.rules.imports` (modules a
file names), :mod:`~knowfn.rules.graph` (its features), :mod:`~knowfn.rules.compile` (its
rules, and the pipeline), sharing one :mod:`~knowfn.rules.context` of problems and budgets.
"""

from __future__ import annotations

from knowfn.rules.compile import load_rules
from knowfn.rules.expr import ExprError
from knowfn.rules.problems import Problem, RuleError
from knowfn.rules.ruleset import RuleSet
from knowfn.rules.schema import FORMAT_VERSION, rule_schema

__all__ = ["FORMAT_VERSION", "ExprError", "Problem", "RuleError", "RuleSet", "load_rules",
           "rule_schema"]
