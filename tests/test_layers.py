"""The floors, read from the source: who may import whom, and no import circles.

Bottom-up (see :mod:`knowfn.commands`):

1. knowfn's core (every module under knowfn/ except knowfn/commands/, knowfn/cli.py,
   knowfn/__main__.py and knowfn/envs.py, which finds env packages by name for the CLI)
   imports nothing of ``agents``, of an ``envs_*`` package, or of that top floor;
2. ``agents`` imports knowfn only through ``knowfn.protocol``, the torch-free
   ``knowfn.runs`` (agents/run.py trains into the run folder it defines; agents/checkpoint.py
   writes with its atomic-write primitive) and ``knowfn.suggest`` (the one "did you mean",
   for config field names), and no env package;
3. env packages (``envs_*``) ship knowledge functions, so they may import knowfn, never
   ``agents``;
4. knowfn/commands/, knowfn/cli.py and knowfn/envs.py sit on top and may import anything.

Beside the core, ``knowfn.integrations`` (the optional Stable-Baselines3 / sb3-contrib extra)
builds on knowfn's core and never on ``agents``, an env package or the top floor; the core
never imports it (so ``import knowfn`` never needs SB3). The top floor may.

These rules count every import: at module level, under ``if TYPE_CHECKING:`` and inside
functions — a lazy import of an upper floor is still a dependency on it.

Import circles are checked twice. At module level (what Python executes at import time) there
must be none. Counting ``TYPE_CHECKING`` and function-level imports too (the design's
dependency graph: a lazy import only hides a circle from the interpreter, not from a reader)
there must be none either; each circle found is printed as ``a -> b -> a``.
"""

from __future__ import annotations

import ast
import itertools
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("knowfn", "agents", *sorted(p.name for p in ROOT.glob("envs_*") if p.is_dir()))
TOP = ("knowfn.commands", "knowfn.cli", "knowfn.__main__", "knowfn.envs")
INTEGRATIONS = "knowfn.integrations"


@dataclass(frozen=True)
class Import:
    module: str  # the importing module
    target: str  # the imported module (a submodule where ``from pkg import sub`` names one)
    kind: str  # "module", "type_checking" or "function"
    line: int


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = path.relative_to(ROOT).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    return out


MODULES = _modules()


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING")


def _ours(name: str) -> bool:
    return name.split(".")[0] in PACKAGES


def _imports(module: str, path: Path) -> Iterator[Import]:
    tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]

    def visit(node: ast.AST, kind: str) -> Iterator[Import]:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
                yield from visit(child, "function")
            elif isinstance(child, ast.If) and _is_type_checking(child.test):
                inner = "function" if kind == "function" else "type_checking"
                for stmt in child.body:
                    yield from visit(ast.Module(body=[stmt], type_ignores=[]), inner)
                for stmt in child.orelse:
                    yield from visit(ast.Module(body=[stmt], type_ignores=[]), kind)
            elif isinstance(child, ast.Import):
                for alias in child.names:
                    if _ours(alias.name):
                        yield Import(module, alias.name, kind, child.lineno)
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    anchor = package.split(".")
                    anchor = anchor[:len(anchor) - (child.level - 1)]
                    base = ".".join([*anchor, *([base] if base else [])])
                if not _ours(base):
                    continue
                for alias in child.names:
                    sub = f"{base}.{alias.name}"
                    yield Import(module, sub if sub in MODULES else base, kind, child.lineno)
            else:
                yield from visit(child, kind)

    yield from visit(tree, "module")


IMPORTS = [imp for name, path in MODULES.items() for imp in _imports(name, path)]


def _under(name: str, prefix: str) -> bool:
    return name == prefix or name.startswith(prefix + ".")


def _where(imp: Import) -> str:
    return (f"{MODULES[imp.module].relative_to(ROOT)}:{imp.line}: {imp.module} imports "
            f"{imp.target} ({imp.kind})")


def test_the_scan_sees_the_packages() -> None:
    assert {"knowfn.runs", "knowfn.tutor", "agents.run", "agents.dqn"} <= set(MODULES)
    assert any(i.module == "agents.run" and _under(i.target, "knowfn.runs") for i in IMPORTS)


def test_knowfn_core_imports_no_agent_env_or_cli() -> None:
    bad = [_where(i) for i in IMPORTS
           if _under(i.module, "knowfn") and not any(_under(i.module, t) for t in TOP)
           and not _under(i.module, INTEGRATIONS)
           and (i.target.split(".")[0] != "knowfn" or _under(i.target, INTEGRATIONS)
                or any(_under(i.target, t) for t in TOP))]
    assert not bad, "knowfn's core reaches up a floor:\n" + "\n".join(bad)


def test_integrations_build_on_the_core_only() -> None:
    assert any(_under(m, INTEGRATIONS) for m in MODULES)
    bad = [_where(i) for i in IMPORTS if _under(i.module, INTEGRATIONS)
           and (i.target.split(".")[0] != "knowfn" or any(_under(i.target, t) for t in TOP))]
    assert not bad, ("knowfn.integrations imports agents, an env package or the command "
                     "line:\n" + "\n".join(bad))


def test_agents_know_knowfn_only_through_protocol_and_runs() -> None:
    allowed = ("knowfn.protocol", "knowfn.runs", "knowfn.suggest")
    bad = [_where(i) for i in IMPORTS if _under(i.module, "agents")
           and not _under(i.target, "agents")
           and not any(_under(i.target, a) for a in allowed)]
    assert not bad, ("agents import more of knowfn than its protocol, runs and suggest:\n"
                     + "\n".join(bad))


def test_env_packages_do_not_import_the_agent_or_the_cli() -> None:
    bad = [_where(i) for i in IMPORTS if i.module.startswith("envs_")
           and (_under(i.target, "agents") or any(_under(i.target, t) for t in TOP))]
    assert not bad, "\n".join(bad)


def _cycles(kinds: set[str]) -> list[list[str]]:
    """Every strongly connected component of the import graph with more than one module (or
    a module importing itself), each as a circle a -> ... -> a through its modules."""
    graph: dict[str, set[str]] = {m: set() for m in MODULES}
    for i in IMPORTS:
        if i.kind in kinds and i.target in MODULES:
            graph[i.module].add(i.target)
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[list[str]] = []

    def connect(v: str) -> None:  # Tarjan's algorithm (~100 modules: recursion is fine)
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                connect(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1 or v in graph[v]:
                found.append(_circle(graph, set(component)))

    for v in sorted(graph):
        if v not in index:
            connect(v)
    return found


def _circle(graph: dict[str, set[str]], component: set[str]) -> list[str]:
    """A shortest circle through the component's first module (breadth-first)."""
    start = min(component)
    paths = {start: [start]}
    queue = [start]
    while queue:
        v = queue.pop(0)
        for w in sorted(graph[v] & component):
            if w == start:
                return [*paths[v], start]
            if w not in paths:
                paths[w] = [*paths[v], w]
                queue.append(w)
    return [start, start]


def _describe(cycles: list[list[str]], kinds: set[str]) -> str:
    lines = []
    for circle in cycles:
        lines.append(" -> ".join(circle))
        for a, b in itertools.pairwise(circle):
            how = sorted({f"{MODULES[i.module].relative_to(ROOT)}:{i.line} ({i.kind})"
                          for i in IMPORTS
                          if i.module == a and i.target == b and i.kind in kinds})
            lines.append(f"    {a} -> {b}: {', '.join(how)}")
    return "\n".join(lines)


def test_no_import_circle_at_module_level() -> None:
    cycles = _cycles({"module"})
    assert not cycles, "import circles:\n" + _describe(cycles, {"module"})


def test_no_import_circle_counting_type_checking_and_lazy_imports() -> None:
    kinds = {"module", "type_checking", "function"}
    cycles = _cycles(kinds)
    assert not cycles, "import circles (lazy or type-only imports included):\n" + _describe(
        cycles, kinds)
