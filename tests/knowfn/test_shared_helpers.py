"""knowfn's shared helpers (one "did you mean", one depth-first search) and its import floors."""

from __future__ import annotations

import ast
from collections.abc import Mapping, Sequence
from pathlib import Path

import pytest

import knowfn
from knowfn.errors import ResolutionError
from knowfn.resolve import Plan, build_plan
from knowfn.suggest import closest, did_you_mean
from knowfn.toposort import DepthFirst

ROOT = Path(__file__).resolve().parents[2]


def test_did_you_mean() -> None:
    assert did_you_mean("bal_x", ["ball_x", "paddle_left"]) == " — did you mean 'ball_x'?"
    assert did_you_mean("zzz", ["ball_x"]) == ""
    assert closest("wieght", {"weight", "name"}) == "weight"
    assert closest("x", []) is None


def test_hand_written_hints_are_gone() -> None:
    """Every "did you mean" of the project's packages comes from knowfn.suggest."""
    for path in [p for pkg in ("knowfn", "agents", "envs_autoscale", "envs_breakout", "bench")
                 for p in (ROOT / pkg).rglob("*.py")]:
        if path.name == "suggest.py":
            continue
        text = path.read_text(encoding="utf-8")
        assert "get_close_matches" not in text, path
        assert "import difflib" not in text, path


def _graph(edges: Mapping[str, Sequence[str]]) -> DepthFirst[str]:
    """``edges``: each node's dependencies (a string of one-letter names, or a list)."""
    cycles: list[list[str]] = []
    search: DepthFirst[str] = DepthFirst(lambda n: iter(edges.get(n, "")), cycles.append)
    search.cycles = cycles  # type: ignore[attr-defined]
    return search


def test_depth_first_orders_dependencies_first_and_remembers() -> None:
    search = _graph({"a": "bc", "b": "c", "d": "a"})
    assert search.visit("a") == ["c", "b", "a"]
    assert search.visit("d") == ["d"]
    assert search.visit("b") == []


def test_depth_first_reports_each_cycle_and_goes_on() -> None:
    search = _graph({"a": "b", "b": "ca", "c": "b"})
    assert search.visit("a") == ["c", "b", "a"]
    assert search.cycles == [["b", "c", "b"], ["a", "b", "a"]]  # type: ignore[attr-defined]


def test_depth_first_is_iterative() -> None:
    n = 20_000  # far past the recursion limit
    search = _graph({str(i): [str(i + 1)] for i in range(n)})
    assert search.visit("0")[:2] == [str(n), str(n - 1)]


def test_resolver_handles_long_chains_and_names_cycles() -> None:
    feats: list[knowfn.Feature] = []
    for i in range(1500):  # deeper than the recursive resolver could go
        params = ("obs",) if i == 0 else (f"f{i - 1}",)
        feats.append(knowfn.Feature(f"f{i}", lambda v: v, params))
    guide = knowfn.KnowledgeFunction(name="g", kind=knowfn.Kind.GUIDE, fn=lambda v: 0,
                                     actions=("A",), params=("f1499",), positional=True)
    plan = build_plan([guide], feats, ())
    assert isinstance(plan, Plan) and len(plan.features) == 1500
    assert plan.features[0].slots == (0,) and plan.functions[0].slots == (2 + 1499,)
    assert not hasattr(plan, "n_slots")
    a = knowfn.Feature("a", lambda v: v, ("b",))
    b = knowfn.Feature("b", lambda v: v, ("a",))
    with pytest.raises(ResolutionError, match=r"guide 'g' reads features that depend on each "
                                              r"other in a cycle: a -> b -> a"):
        build_plan([knowfn.KnowledgeFunction(name="g", kind=knowfn.Kind.GUIDE, fn=lambda v: 0,
                                             actions=("A",), params=("a",))], [a, b], ())


def _imports(path: Path) -> set[str]:
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.ImportFrom) and node.module:
            found.add(node.module)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
    return found


def test_registry_is_below_the_tutor() -> None:
    """No import circle knowfn.tutor <-> knowfn.registry (not even a lazy import)."""
    assert "knowfn.tutor" not in _imports(ROOT / "knowfn" / "registry.py")
    assert "knowfn.registry" in _imports(ROOT / "knowfn" / "tutor.py")


def test_rules_modules_form_no_circle() -> None:
    """knowfn.rules' modules import one another bottom-up only."""
    folder = ROOT / "knowfn" / "rules"
    graph = {p.stem: {m.removeprefix("knowfn.rules.") for m in _imports(p)
                      if m.startswith("knowfn.rules.")} for p in folder.glob("*.py")}
    cycles: list[list[str]] = []
    search: DepthFirst[str] = DepthFirst(lambda m: iter(sorted(graph.get(m, ()))),
                                         cycles.append)
    for module in sorted(graph):
        search.visit(module)
    assert cycles == []


def test_touched_modules_are_small() -> None:
    for rel in ("knowfn/rules", "knowfn/resolve.py", "knowfn/registry.py",
                "knowfn/suggest.py", "knowfn/toposort.py"):
        target = ROOT / rel
        for path in [target] if target.is_file() else sorted(target.glob("*.py")):
            lines = path.read_text(encoding="utf-8").count("\n")
            assert lines <= 400, f"{path}: {lines} lines"
