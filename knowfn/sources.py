"""Where knowledge comes from on the command line: a YAML rule file or a Python module.

``knowfn play``, ``train``, ``eval`` and ``list`` all take a *source*: a path to a rule file
(``rules/breakout.yaml``) or the import path of a module of decorated functions
(``envs_breakout.knowledge``). :func:`load_knowledge` is the one place that tells them
apart and turns every way it can fail into one clear :class:`KnowfnError`.

Trust: loading a module source imports (runs) it, and a rule file may import Python through
``features.import`` / ``functions.import``. ``allow_imports=False`` refuses both with a clear
error; ``knowfn eval`` uses it for the rules a run folder names, so an edited run.json or
rules copy cannot make it import a module the user did not name (see docs/security.md).
"""

from __future__ import annotations

import hashlib
import importlib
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


def imports_of(path: str | Path) -> list[str]:
    """The modules a rule file imports (``features.import`` and ``functions.import``),
    read with a plain YAML parse (nothing runs); [] when the file cannot be parsed."""
    try:
        return _imports_in(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError):
        return []


def _imports_in(text: str) -> list[str]:
    """:func:`imports_of` for rules given as text."""
    import yaml

    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError:
        return []
    found: list[str] = []
    if isinstance(doc, dict):
        for section in ("features", "functions"):
            part = doc.get(section)
            names = part.get("import") if isinstance(part, dict) else None
            if isinstance(names, list):
                found += [str(n) for n in names]
            elif names is not None:
                found.append(str(names))
    return found


def _load_rules(source: Path | str, text: str | None, *, allow_imports: bool,
                what: str) -> RuleSet:
    """The rule file ``source`` (or, with ``text``, those rules under the name ``source``:
    no temporary file), refusing imports up front with a clear message when they are off."""
    from knowfn.rules import load_rules

    if not allow_imports:
        modules = imports_of(source) if text is None else _imports_in(text)
        if modules:
            raise KnowfnError(f"{what} {source}: this rule file imports Python modules "
                              f"({', '.join(modules)}), and imports are off for it")
    if text is None:
        return load_rules(source, allow_imports=allow_imports)
    return load_rules(text=text, name=str(source), allow_imports=allow_imports)


def load_knowledge(source: str, *, text: str | None = None, copy: str | Path | None = None,
                   what: str = "--rules", require_functions: bool = True,
                   allow_imports: bool = True) -> Knowledge:
    """Load ``source``.

    ``copy``: a run folder's copy of the rule file, loaded instead of ``source`` (its errors
    name the copy; the result keeps ``source``'s name). ``text`` replaces a rule file's
    contents (errors then name ``source``). ``allow_imports=False`` refuses module sources
    and rule files that import Python (see the module docstring).
    """
    if source.startswith(MODULE_PREFIX):
        source, text, copy = source.removeprefix(MODULE_PREFIX), None, None
        if not allow_imports:
            raise KnowfnError(f"{what} {MODULE_PREFIX}{source}: a Python module; importing "
                              f"it would run its code, and imports are off for it")
    if copy is not None:
        return _from_rules(_load_rules(Path(copy), None, allow_imports=allow_imports,
                                       what=what), source)
    if text is not None:  # errors name the source (the rules are read from memory)
        return _from_rules(_load_rules(source, text, allow_imports=allow_imports, what=what),
                           source)
    if is_rule_file(source):
        return _from_rules(_load_rules(Path(source), None, allow_imports=allow_imports,
                                       what=what), source)
    if not allow_imports:
        raise KnowfnError(f"{what} {source}: not a rule file; importing it as a module would "
                          f"run its code, and imports are off for it")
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
