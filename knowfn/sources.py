"""Where knowledge comes from on the command line: a YAML rule file or a Python module.

``knowfn play``, ``train``, ``eval`` and ``list`` all take a *source*: a path to a rule file
(``rules/breakout.yaml``) or the import path of a module of decorated functions
(``envs_breakout.knowledge``). :func:`load_knowledge` is the one place that tells them
apart and turns every way it can fail into one clear :class:`KnowfnError`.
"""

from __future__ import annotations

import hashlib
import importlib
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from knowfn.core import Feature, KnowledgeFunction
from knowfn.errors import KnowfnError

if TYPE_CHECKING:
    from knowfn.rules import RuleSet
    from knowfn.tutor import Tutor

#: Prefix a run folder records for module sources (``python:envs_breakout.knowledge``).
MODULE_PREFIX = "python:"


@dataclass(frozen=True)
class Knowledge:
    """The knowledge functions and features of one source, with its text for provenance."""

    source: str
    """The source as given (a path or a module's import path)."""
    name: str
    """The file name, or ``python:<module>``: what a run folder records."""
    functions: tuple[KnowledgeFunction, ...]
    features: tuple[Feature, ...]
    actions: tuple[str, ...] | None
    """A rule file's actions; None for a module (its functions declare theirs)."""
    text: str
    """The rule file's text, or the module's source file."""
    sha256: str
    rules: RuleSet | None = None
    """The loaded rule set, for rule files."""

    def tutor(self, **options: Any) -> Tutor:
        """A Tutor over this source (a rule set brings its actions)."""
        from knowfn.tutor import Tutor

        if self.rules is not None:
            return Tutor(self.rules, **options)
        return Tutor(self.functions, **options)  # a module's functions find its features


def is_rule_file(source: str) -> bool:
    """A path to a file (or one named like a rule file); a folder that is also a package
    name (``envs_breakout`` from the repository root) is a module, not a rule file."""
    path = Path(source)
    return path.suffix in (".yaml", ".yml") or path.is_file()


def _from_rules(rules: RuleSet, source: str) -> Knowledge:
    return Knowledge(source, Path(source).name, tuple(rules), tuple(rules.features),
                     tuple(rules.actions), rules.source_text, rules.sha256, rules)


def load_knowledge(source: str, *, text: str | None = None, what: str = "--rules",
                   require_functions: bool = True) -> Knowledge:
    """Load ``source``; ``text`` replaces a rule file's contents (a run folder's copy)."""
    from knowfn.rules import load_rules

    if source.startswith(MODULE_PREFIX):
        source, text = source.removeprefix(MODULE_PREFIX), None
    if text is not None:
        with tempfile.TemporaryDirectory() as tmp:
            copy = Path(tmp) / (Path(source).name or "rules.yaml")
            copy.write_text(text, encoding="utf-8")
            return _from_rules(load_rules(copy), source)
    if is_rule_file(source):
        return _from_rules(load_rules(source), source)
    try:
        module = importlib.import_module(source)
    except ImportError as exc:
        kind = "a folder, not a rule file," if Path(source).is_dir() else "no such file, and"
        raise KnowfnError(f"{what} {source}: {kind} not an importable module ({exc}); give a "
                          f"YAML rule file or a module path such as envs_breakout.knowledge"
                          ) from None
    except (Exception, SystemExit) as exc:  # noqa: BLE001 - the module's own error
        raise KnowfnError(f"{what} {source}: importing the module failed "
                          f"({type(exc).__name__}: {exc})") from None
    values = list({id(v): v for v in vars(module).values()}.values())
    fns = tuple(v for v in values if isinstance(v, KnowledgeFunction))
    feats = tuple(v for v in values if isinstance(v, Feature))
    if require_functions and not fns:
        raise KnowfnError(f"{what} {source}: the module defines no knowledge functions "
                          f"(@knowfn.guide / @knowfn.constrain)")
    file = getattr(module, "__file__", None)
    src = Path(file).read_text(encoding="utf-8") if file else ""
    return Knowledge(source, MODULE_PREFIX + source, fns, feats, None, src,
                     hashlib.sha256(src.encode("utf-8")).hexdigest())
