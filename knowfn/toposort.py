"""Dependency order and cycles: the one depth-first search of knowfn.

Two places order features so that each comes after the features it reads: the rule loader
(:mod:`knowfn.rules.graph`, over a file's imported and inline features, reporting every
cycle and going on) and the tutor's resolver (:mod:`knowfn.resolve`, over the feature
objects the functions read, stopping at the first cycle). Both use :class:`DepthFirst`.

The search is iterative, so a chain of a thousand features cannot hit Python's recursion
limit, and linear in the size of the graph (each node is entered once, each edge followed
once, a cycle test is a dict lookup). A node's dependencies are asked for only when the
search enters it, and consumed one at a time, so a caller that looks them up lazily (and
may raise on an unknown name) sees the lookups in exactly the order a recursive walk makes.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Iterable, Iterator
from typing import Generic, TypeVar

N = TypeVar("N")


def _identity(node: object) -> Hashable:
    return node


class DepthFirst(Generic[N]):
    """Post-order depth-first search that remembers what it has finished across calls.

    ``deps(node)``: the nodes ``node`` depends on (an iterable, consumed lazily).
    ``on_cycle(cycle)``: called with ``[a, b, ..., a]`` when the search meets a node that is
    on its current path; it may raise (the resolver does) or return (the loader records the
    problem, and the search goes on without following that edge). ``key``: what makes a node
    finished-once (default: the node itself); ``path_key``: what makes two nodes "the same"
    on the current path (default: ``key``; the resolver uses the feature's name, as its
    message names names).
    """

    def __init__(self, deps: Callable[[N], Iterable[N]],
                 on_cycle: Callable[[list[N]], None], *,
                 key: Callable[[N], Hashable] = _identity,
                 path_key: Callable[[N], Hashable] | None = None) -> None:
        self._deps = deps
        self._on_cycle = on_cycle
        self._key = key
        self._path_key = path_key or key
        self.done: set[Hashable] = set()
        """Keys of the nodes finished so far (by every :meth:`visit`)."""

    def visit(self, root: N) -> list[N]:
        """The nodes first finished by searching from ``root``, dependencies first
        (``[]`` when ``root`` was finished before)."""
        key, path_key, done = self._key, self._path_key, self.done
        if key(root) in done:
            return []
        finished: list[N] = []
        path: list[N] = [root]
        on_path: dict[Hashable, int] = {path_key(root): 0}
        todo: list[Iterator[N]] = [iter(self._deps(root))]
        while todo:
            dep = next(todo[-1], None)
            if dep is None:
                node = path.pop()
                del on_path[path_key(node)]
                todo.pop()
                done.add(key(node))
                finished.append(node)
                continue
            if key(dep) in done:
                continue
            at = on_path.get(path_key(dep))
            if at is not None:
                self._on_cycle([*path[at:], dep])
                continue
            on_path[path_key(dep)] = len(path)
            path.append(dep)
            todo.append(iter(self._deps(dep)))
        return finished
