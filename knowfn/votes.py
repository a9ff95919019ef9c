"""Turning what a knowledge function returns into a vote, or a clear fault.

The design contracts fix the return forms. A guide may return an action name, an action index, a
weight vector of length n_actions, a mapping name → weight, a list of names (equal weights)
or ``None``. A constrain may return forbidden names (a name or a list), a 0/1 mask of length
n_actions (1 = allowed) or ``None``. Anything else raises :class:`BadReturn` with a message
that says what was expected and what came; the tutor turns it into a counted fault that
names the function (or raises it in strict mode).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from numbers import Integral, Real
from typing import Any

import numpy as np


class BadReturn(ValueError):
    """A knowledge function returned something that is not one of the accepted forms."""


def _index(value: Any, n: int) -> int:
    i = int(value)
    if not 0 <= i < n:
        raise BadReturn(f"action index {i} is out of range 0..{n - 1}")
    return i


def _name(name: str, index: Mapping[str, int]) -> int:
    try:
        return index[name]
    except KeyError:
        raise BadReturn(f"{name!r} is not an action; the actions are {list(index)}") from None


def _weights(values: Sequence[Any], n: int) -> list[float]:
    if len(values) != n:
        raise BadReturn(f"a weight vector must have length {n} (one per action), "
                        f"got length {len(values)}")
    out = []
    for v in values:
        if isinstance(v, bool | np.bool_) or not isinstance(v, Real):
            raise BadReturn(f"weight vectors hold numbers, got {v!r}")
        f = float(v)
        if not math.isfinite(f) or f < 0:
            raise BadReturn(f"weights must be finite and >= 0, got {f!r}")
        out.append(f)
    return out


def guide_vote(ret: Any, n: int, index: Mapping[str, int],
               onehot: Sequence[tuple[float, ...]]) -> tuple[int, tuple[float, ...]] | None:
    """(top action, normalised vote summing to 1), or None to abstain."""
    if ret is None:
        return None
    if isinstance(ret, str):
        i = _name(ret, index)
        return i, onehot[i]
    if isinstance(ret, bool | np.bool_):
        raise BadReturn(f"got a bool ({ret!r}); return an action name, index, weights or None")
    if isinstance(ret, Integral):
        i = _index(ret, n)
        return i, onehot[i]
    if isinstance(ret, Mapping):
        w = [0.0] * n
        for k, v in ret.items():
            if not isinstance(k, str):
                raise BadReturn(f"mapping keys must be action names, got {k!r}")
            w[_name(k, index)] += _weights([v], 1)[0]
        return _normalise(w)
    if isinstance(ret, np.ndarray):
        if ret.ndim != 1:
            raise BadReturn(f"a weight vector must be 1-D, got shape {ret.shape}")
        ret = ret.tolist()
    if isinstance(ret, Sequence) and not isinstance(ret, bytes):
        if not ret:  # no candidate names (a filtered list): abstain, as {} and zeros do
            return None
        if all(isinstance(x, str) for x in ret):
            w = [0.0] * n
            for name in ret:
                w[_name(name, index)] = 1.0
            return _normalise(w)
        return _normalise(_weights(ret, n))
    raise BadReturn(f"got {type(ret).__name__} {ret!r}; a guide returns an action name, an "
                    f"index, a weight vector of length {n}, a mapping name -> weight, or None")


def _normalise(w: list[float]) -> tuple[int, tuple[float, ...]] | None:
    top = max(range(len(w)), key=w.__getitem__)
    if w[top] <= 0.0:
        return None  # all-zero weights: no preference, i.e. abstain
    scaled = [x / w[top] for x in w]  # first by the max, so huge weights cannot overflow
    total = sum(scaled)
    return top, tuple(x / total for x in scaled)


def constrain_forbidden(ret: Any, n: int, index: Mapping[str, int]) -> tuple[int, ...] | None:
    """The forbidden action indices (sorted, possibly empty), or None to abstain."""
    if ret is None:
        return None
    if isinstance(ret, str):
        return (_name(ret, index),)
    if isinstance(ret, np.ndarray):
        if ret.ndim != 1:
            raise BadReturn(f"a mask must be 1-D, got shape {ret.shape}")
        ret = ret.tolist()
    if isinstance(ret, Sequence | set | frozenset) and not isinstance(ret, bytes):
        items = list(ret)
        if all(isinstance(x, str) for x in items):
            return tuple(sorted({_name(x, index) for x in items}))
        if isinstance(ret, set | frozenset):  # (unordered: never a positional mask)
            raise BadReturn(f"a set holds forbidden action names, got {sorted(ret, key=repr)!r}"
                            f"; return the names, or a 0/1 list mask of length {n}")
        if len(items) != n:
            raise BadReturn(f"a mask must have length {n} (1 = allowed), got length "
                            f"{len(items)}; or return the forbidden action names")
        out = []
        for i, x in enumerate(items):
            if isinstance(x, bool | np.bool_) or (isinstance(x, Real) and x in (0, 1)):
                if not x:
                    out.append(i)
            else:
                raise BadReturn(f"mask entries must be 0/1 or bool, got {x!r}")
        return tuple(out)
    raise BadReturn(f"got {type(ret).__name__} {ret!r}; a constrain returns forbidden action "
                    f"names, a 0/1 mask of length {n}, or None")
