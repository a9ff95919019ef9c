"""Stage 1 of compiling a rule file: importing the Python modules it names.

``features.import`` and ``functions.import`` entries are module paths (``pkg.mod``) or one
object of a module (``pkg.mod:name``). Importing runs the module, so this is the one stage
that executes code a rule file points at: ``allow_imports=False`` (``knowfn check
--no-imports``, ``knowfn eval``) refuses every entry instead, with :func:`refused`'s message
(see ``docs/security.md``).

Where modules are found: the usual ``sys.path``, plus — while a file's imports run, and only
then (:func:`import_path`) — the working folder and the rule file's folder. A module file
next to the rule file wins over a same-named module imported earlier from elsewhere, so two
rule folders may each have their own ``localfeats.py``.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import ModuleType
from typing import Any

from knowfn.rules.limits import HINT_COMPARISONS
from knowfn.rules.loader import short_repr
from knowfn.suggest import did_you_mean


@contextmanager
def import_path(folder: Path | None) -> Iterator[None]:
    """Let imports find modules in the working folder and in ``folder`` (the rule file's;
    None for rules given as text: the working folder only), for the duration of the block."""
    wanted = [os.getcwd()] if folder is None else [os.getcwd(), str(folder.resolve())]
    added = [p for p in wanted if p not in sys.path]
    sys.path.extend(added)
    try:
        yield
    finally:
        for p in added:
            if p in sys.path:
                sys.path.remove(p)


def refused(entry: str) -> str:
    """The problem reported for each import entry when imports are off."""
    return (f"imports are disabled (allow_imports=False / knowfn check --no-imports): "
            f"importing {short_repr(entry)} would run that Python module, and this "
            f"rule file is treated as untrusted; remove the import, or load the file "
            f"with imports allowed only if you trust its source (docs/security.md)")


def _local_file(folder: Path, module: str) -> Path | None:
    """The file that ``module`` names in the rule file's folder, if there is one."""
    base = folder.joinpath(*module.split("."))
    for candidate in (base.with_suffix(".py"), base / "__init__.py"):
        if candidate.is_file():
            return candidate.resolve()
    return None


def _same_file(module: ModuleType, path: Path) -> bool:
    file = getattr(module, "__file__", None)
    if not file:
        return False
    try:
        return Path(file).resolve() == path
    except OSError:
        return False


def _load_local(module: str, path: Path) -> ModuleType:
    """Load ``path`` under a module name of its own, so that two rule folders may each have a
    ``localfeats.py``. The module stays in ``sys.modules`` under that name, so its features
    pickle by reference within this process."""
    digest = hashlib.sha256(str(path).encode("utf-8")).hexdigest()[:12]
    unique = f"_knowfn_local_{digest}_{module.replace('.', '_')}"
    cached = sys.modules.get(unique)
    if cached is not None and _same_file(cached, path):
        return cached
    return exec_file_module(unique, path)


def exec_file_module(name: str, path: Path) -> ModuleType:
    """Run the Python file ``path`` as the module ``name``, registered in ``sys.modules``
    (so what it defines pickles by reference); a file that fails leaves no module behind.
    Rule files' local imports and ``--rules my_rules.py`` (knowfn.sources) both load this way."""
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ImportError(f"cannot load {path}")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    try:
        spec.loader.exec_module(mod)
    except BaseException:
        sys.modules.pop(name, None)
        raise
    return mod


def _import_module(module: str, folder: Path | None) -> ModuleType:
    """Import ``module``; a module file next to the rule file wins over a same-named module
    imported earlier from elsewhere (another rule folder's ``localfeats.py``, say)."""
    local = _local_file(folder, module) if folder is not None else None
    if local is None:
        return importlib.import_module(module)
    cached = sys.modules.get(module)
    if cached is not None and _same_file(cached, local):
        return cached
    if cached is None:
        mod = importlib.import_module(module)
        if _same_file(mod, local):
            return mod
    if "." in module:
        other = getattr(sys.modules.get(module), "__file__", None) or "another folder"
        raise ImportError(f"{module!r} is already imported from {other}, not from {local}; "
                          f"rename one of them")
    return _load_local(module, local)


def import_objects(entry: str, folder: Path | None = None) -> tuple[list[Any], str | None]:
    """Module-level objects of ``pkg.mod`` (or the one object ``pkg.mod:name``), or an error
    message (whatever the import raised, said as the file's problem)."""
    module, _, attr = entry.partition(":")
    try:
        mod = _import_module(module, folder)
    except (Exception, SystemExit) as exc:  # noqa: BLE001 - any import failure is the user's
        return [], f"cannot import module {module!r} ({type(exc).__name__}: {exc})"
    if not attr:
        return list(vars(mod).values()), None
    if not hasattr(mod, attr):
        names = [n for n in vars(mod) if not n.startswith("_")]
        hint = did_you_mean(attr, names) if len(names) <= HINT_COMPARISONS else ""
        return [], f"module {module!r} has no {attr!r}{hint}"
    return [getattr(mod, attr)], None
