"""Where knowledge comes from on the command line: a YAML rule file or a Python module.

``knowfn play``, ``train``, ``eval`` and ``list`` all take a *source*: a path to a rule file
(``rules/breakout.yaml``), the name of a rule file that ships with knowfn (``breakout``:
:func:`shipped_rules`), a Python file of decorated functions (``my_rules.py``) or the import
path of a module of them (``envs_breakout.knowledge``; a module in the current folder is
found as ``python -m`` would find it, with no ``PYTHONPATH=.``). :func:`load_knowledge` is
the one place that tells them apart and turns every way it can fail into one clear
:class:`KnowfnError`.

Trust: loading a module source imports (runs) it, and a rule file may import Python through
``features.import`` / ``functions.import``. ``allow_imports=False`` refuses both with a clear
error; ``knowfn eval`` uses it for the rules a run folder names, so an edited run.json or
rules copy cannot make it import a module the user did not name (see docs/security.md).
"""

from __future__ import annotations

import hashlib
import importlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from knowfn.core import Feature, KnowledgeFunction
from knowfn.errors import KnowfnError, not_a_bool
from knowfn.suggest import did_you_mean

if TYPE_CHECKING:
    from knowfn.rules import RuleSet
    from knowfn.tutor import Tutor

#: Prefix a run folder records for module sources (``python:envs_breakout.knowledge``).
MODULE_PREFIX = "python:"
#: Prefix a run folder records for Python file sources (``pyfile:my_rules.py``); the folder
#: keeps the file's copy under its own name.
PYFILE_PREFIX = "pyfile:"
#: Where the rule files that ship with knowfn live (``rules/`` in the repository).
SHIPPED = Path(__file__).resolve().parent / "shipped_rules"


def shipped_rules() -> dict[str, Path]:
    """The rule files that ship with knowfn, by name (``breakout`` -> breakout.yaml)."""
    return {p.stem: p for p in sorted(SHIPPED.glob("*.yaml"))} if SHIPPED.is_dir() else {}


def shipped_with_text(path: str | Path) -> Path | None:
    """The shipped rule file whose bytes equal ``path``'s, or None. A run folder's copy of a
    shipped file may then be loaded as that file: its imports (``envs_autoscale.features``)
    are the installed package's own code, not something the folder asks to run."""
    try:
        text = Path(path).read_bytes()
    except OSError:
        return None
    for shipped in shipped_rules().values():
        try:
            if shipped.read_bytes() == text:
                return shipped
        except OSError:
            continue
    return None


def is_python_file(source: str) -> bool:
    return Path(source).suffix == ".py"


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
    return path.suffix in (".yaml", ".yml") or (path.is_file() and path.suffix != ".py")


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
    and rule files that import Python (see the module docstring). ``require_functions``: a
    source with no knowledge function (a module without any, a rule file whose rules are
    all ``enabled: false`` or that has none) is an error naming it, rather than a tutor
    that fails later without saying which file.
    """
    for flag, value in (("allow_imports", allow_imports), ("require_functions",
                                                           require_functions)):
        if type(value) is not bool:  # (allow_imports is the trust switch: "no" isn't yes)
            raise not_a_bool(f"load_knowledge({flag}=...)", value)
    if isinstance(source, os.PathLike):
        source = os.fspath(source)
    if not isinstance(source, str):
        raise TypeError(f"load_knowledge takes a source as a str: a rule file's path, a "
                        f"shipped rule file's name or a module's import path, got "
                        f"{type(source).__name__} {source!r:.60}")
    knowledge = _load_knowledge(source, text, copy, what, require_functions, allow_imports)
    empty = knowledge.rules.empty_reason() if knowledge.rules is not None else None
    if require_functions and empty:
        raise KnowfnError(f"{what} {source}: {empty.removeprefix(f'rule file {source}: ')}")
    return knowledge


def _load_knowledge(source: str, text: str | None, copy: str | Path | None, what: str,
                    require_functions: bool, allow_imports: bool) -> Knowledge:
    """:func:`load_knowledge`, its arguments checked."""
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
    shipped = shipped_rules()
    if source in shipped and shadowing_module(source) is None:
        # a shipped rule file by name; a module of that name next to the user wins
        return _from_rules(_load_rules(shipped[source], None, allow_imports=allow_imports,
                                       what=what), str(shipped[source]))
    if source.startswith(PYFILE_PREFIX):
        source = source.removeprefix(PYFILE_PREFIX)
    if is_python_file(source):
        if not allow_imports:
            raise KnowfnError(f"{what} {source}: a Python file; loading it would run its code, "
                              f"and imports are off for it")
        return _from_module(_import_file(Path(source), what), source,
                            PYFILE_PREFIX + Path(source).name, require_functions, what)
    if not allow_imports:
        raise KnowfnError(f"{what} {source}: not a rule file; importing it as a module would "
                          f"run its code, and imports are off for it")
    find_modules_here()
    try:
        module = importlib.import_module(source)
    except ImportError as exc:
        kind = "a folder, not a rule file," if Path(source).is_dir() else "no such file, and"
        hint = did_you_mean(source, shipped)
        raise KnowfnError(f"{what} {source}: {kind} not an importable module ({exc}){hint}; "
                          f"give a YAML rule file, a shipped rule set ({', '.join(shipped)}) "
                          f"or a module path such as envs_breakout.knowledge") from None
    except (Exception, SystemExit) as exc:  # noqa: BLE001 - the module's own error
        raise KnowfnError(f"{what} {source}: importing the module failed "
                          f"({type(exc).__name__}: {exc})") from None
    return _from_module(module, source, MODULE_PREFIX + source, require_functions, what)


def shadowing_module(name: str) -> Path | None:
    """The Python module next to the user that ``--rules NAME`` imports instead of the
    shipped rule set ``NAME``: ``NAME.py``, or a package ``NAME/__init__.py``. A plain folder
    of that name (a run folder: ``--out cartpole``) is not a module and shadows nothing."""
    for p in (Path(name + ".py"), Path(name) / "__init__.py"):
        if p.is_file():
            return p
    return None


def find_modules_here() -> None:
    """Let ``--rules my_rules`` (and ``--env my_env:MyEnv-v0``) find ``./my_rules.py`` as
    ``python -m knowfn`` would: the ``knowfn`` script does not put the current folder on
    ``sys.path``. Appended, so it can never shadow an installed module."""
    import os
    import sys

    here = os.getcwd()
    if here not in sys.path and "" not in sys.path:
        sys.path.append(here)


def _import_file(path: Path, what: str) -> Any:
    """Import the Python file ``path`` as the module named by its stem (its folder goes on
    ``sys.path``, so its functions pickle by reference, e.g. into a forked update process)."""
    import sys

    from knowfn.rules.imports import exec_file_module

    if not path.is_file():
        raise SourceError.at(what, str(path), "no such Python file")
    name = path.stem
    if not name.isidentifier():
        raise SourceError.at(what, str(path), f"{name!r} is not a valid module name; rename "
                             f"the file (letters, digits and underscores, e.g. my_rules.py)")
    old = sys.modules.get(name)
    if old is not None and Path(getattr(old, "__file__", "") or "").resolve() != path.resolve():
        # Another file of that name is loaded (a run folder's copy of the rules beside the
        # original): load this one under a name of its own rather than replace that one.
        digest = hashlib.sha256(str(path.resolve()).encode()).hexdigest()[:8]
        name = f"{name}__{digest}"
    folder = str(path.resolve().parent)
    if folder not in sys.path:
        sys.path.append(folder)
    try:
        return exec_file_module(name, path)
    except (Exception, SystemExit) as exc:  # noqa: BLE001 - the file's own error
        line, col = _where(path, exc)
        raise SourceError.at(what, str(path), f"running the file failed "
                             f"({type(exc).__name__}: {exc})", line, col) from None


class SourceError(KnowfnError):
    """A Python file of knowledge functions cannot be loaded: its message is ``"{what}
    {FILE}[:LINE]: {detail}"``; ``line`` / ``col`` say where in that file (None where it is
    in no line of it) and ``detail`` what, so ``knowfn check`` can say ``FILE:LINE:COL:
    detail`` once."""

    def __init__(self, message: str, line: int | None = None, col: int | None = None,
                 detail: str | None = None) -> None:
        super().__init__(message)  # (args = (message,): a copy unpickles without its place)
        self.line, self.col = line, col
        self.detail = message if detail is None else detail  # (the message after its place)

    @classmethod
    def at(cls, what: str, file: str, detail: str, line: int | None = None,
           col: int | None = None) -> SourceError:
        where = f"{file}:{line}" if line is not None else file
        return cls(f"{what} {where}: {detail}", line, col, detail)


def _where(path: Path, exc: BaseException) -> tuple[int | None, int | None]:
    """The line (and column, for a SyntaxError) in the user's file where ``exc`` happened:
    a SyntaxError's own position when it is in that file, else the deepest frame of the
    traceback there; (None, None) when it is in no line of that file."""
    import traceback

    def same(name: str | None) -> bool:
        try:
            return name is not None and Path(name).resolve() == path.resolve()
        except (OSError, ValueError):
            return False

    if isinstance(exc, SyntaxError) and exc.lineno and same(exc.filename):
        return exc.lineno, exc.offset
    line = None
    for frame in traceback.extract_tb(exc.__traceback__):
        if same(frame.filename):
            line = frame.lineno
    return line, None


def _from_module(module: Any, source: str, name: str, require_functions: bool,
                 what: str) -> Knowledge:
    values = list({id(v): v for v in vars(module).values()}.values())
    fns = tuple(v for v in values if isinstance(v, KnowledgeFunction))
    feats = tuple(v for v in values if isinstance(v, Feature))
    if require_functions and not fns:
        raise SourceError.at(what, source, "the module defines no knowledge functions "
                                           "(@knowfn.guide / @knowfn.constrain)")
    src = _module_source(module, source, what)
    return Knowledge(source, name, fns, feats, None, src,
                     hashlib.sha256(src.encode("utf-8")).hexdigest())


def python_file_sha256(path: str | Path) -> str:
    """The sha256 a run records for the Python file of knowledge functions ``path``
    (:func:`load_knowledge`'s), read without running it: a sweep compares it once per run,
    and running the file again each time would repeat its side effects (a
    ``knowfn.register`` would refuse the second time)."""
    import tokenize

    with tokenize.open(path) as f:
        return hashlib.sha256(f.read().encode("utf-8")).hexdigest()


def _module_source(module: Any, source: str, what: str) -> str:
    """The Python source text of ``module`` ("" for a namespace package, which has none).

    Read as Python reads it: in the encoding its ``# -*- coding: ... -*-`` line declares
    (:func:`tokenize.open`), not always UTF-8. A module without Python source — built in
    (``sys``), a C extension (``math``, ``_json``: a ``.so``), frozen, or compiled only
    (``.pyc``) — cannot hold decorated knowledge functions, and is one clear error.
    """
    import importlib.machinery
    import tokenize

    spec = getattr(module, "__spec__", None)
    file = getattr(module, "__file__", None)
    if file is None and spec is not None and spec.submodule_search_locations is not None \
            and spec.origin in (None, "namespace"):
        return ""  # a namespace package (a folder without __init__.py)
    kind = None
    loader = getattr(spec, "loader", None)
    if isinstance(loader, importlib.machinery.ExtensionFileLoader) or (
            isinstance(file, str) and file.endswith(tuple(importlib.machinery.EXTENSION_SUFFIXES))):
        kind = "a C-extension module"
    elif not isinstance(file, str):
        kind = "a built-in or frozen module"
    elif not file.endswith(".py"):
        kind = f"a module without Python source ({Path(file).name})"
    if kind or not isinstance(file, str):
        raise KnowfnError(f"{what} {source}: {module.__name__} is {kind} with no Python "
                          f"source; knowledge functions live in a .py module (a file of "
                          f"@knowfn.guide / @knowfn.constrain functions)")
    try:
        with tokenize.open(file) as f:
            return f.read()
    except (OSError, SyntaxError, UnicodeDecodeError) as exc:
        # (SyntaxError: a coding line naming an unknown encoding; Python could import it
        # from a cache, the source itself is unreadable)
        raise KnowfnError(f"{what} {source}: cannot read the module's source {file} "
                          f"({type(exc).__name__}: {exc})") from None
