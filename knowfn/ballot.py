"""One state's ballot: features computed, functions called, votes summed, an action chosen.

This is the per-state half of :class:`knowfn.tutor.Tutor`. The tutor decides once what is
fixed (callers, actions, one-hot votes) and keeps what lasts across states (weights,
counts, warnings); what happens inside one ``advise`` is here, as flat loops over the
precompiled callers, so the hot path reads top to bottom in one place. Faults and
overruled constrains go back to the tutor through the callbacks it passes in, at the
moment they happen, so ``strict=True`` raises before any later function is called.
The rules themselves (read-only values, constrain order, ties) are stated in
:mod:`knowfn.tutor`'s docstring.
"""

from __future__ import annotations

import functools
import math
import random
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from knowfn.analysis import TIE_ACTIONS, tie_code
from knowfn.errors import Undefined
from knowfn.guard import (
    IMMUTABLE,
    PASS_THROUGH,
    describe_exception,
    readonly,
    stopped_inside,
)
from knowfn.protocol import ABSTAIN, FAULT, OVERRULED, UNDEFINED
from knowfn.votes import BadReturn, constrain_forbidden, guide_vote

#: A precompiled caller: reads its arguments from the state's value slots.
Call = Callable[[list[Any]], Any]
#: fault(function name, what went wrong, the exception or None): warn once, or raise.
OnFault = Callable[[str, str, "BaseException | None"], None]
#: overrule(constrain name, what it forbids, the bans applied before it).
OnOverrule = Callable[[str, tuple[int, ...], Mapping[str, tuple[int, ...]]], None]
#: What :meth:`Ballot.cast` returns: combined weights, allowed mask, each voting guide's
#: vote, each applied constrain's ban, the overruled functions' positions, one status each,
#: and (position, code) for each guide whose top actions tie (:func:`knowfn.analysis.tie_code`:
#: the vote log records the whole set, the status its first action).
Cast = tuple[list[float], list[bool], dict[str, tuple[float, ...]], dict[str, tuple[int, ...]],
             list[int], list[int], list[tuple[int, int]]]

#: A sum of weights above this is one addition away from overflow: vote with scaled weights.
_SAFE_WEIGHT_SUM = 1e300


def vote_weights(w: list[float]) -> list[float]:
    """The weights the vote uses: ``w`` itself, or ``w`` divided by its max when their sum
    could overflow (same argmax, same ties), so that the vote stays finite."""
    if sum(w) <= _SAFE_WEIGHT_SUM:
        return w
    top = max(w)
    return [x / top for x in w]


def compute_features(steps: Sequence[tuple[str, Call]], values: list[Any],
                     on_fault: Callable[[str, BaseException], None],
                     reads: Sequence[tuple[int, ...]] = ()) -> tuple[list[int], set[int]]:
    """Fill ``values[2:]`` with the features, in plan order; one status per feature, and the
    slots that a fault left without a value.

    A feature that raises :class:`Undefined` or returns None is undefined; any other
    exception is its fault (``on_fault`` warns or raises) and leaves its slot None. A feature
    that reads a faulted slot (``reads[i]``: the slots step ``i`` reads) is not computed: its
    slot is None and faulted too (undefined in its own status; the fault is counted once, at
    its origin), so that None there never reads as a fact of the state ("no ball").
    """
    fstatus: list[int] = []
    slot = 2
    for name, call in steps:  # (the hot path: _compute inlined)
        try:
            value = call(values)
            if value.__class__ not in IMMUTABLE:  # (arrays, lists, dicts: read-only)
                value = readonly(value)
            values[slot] = value
            fstatus.append(UNDEFINED if value is None else 0)
        except Undefined:
            fstatus.append(UNDEFINED)
        except PASS_THROUGH as exc:
            stopped_inside(exc, f"feature {name!r}")
            raise
        except BaseException as exc:  # noqa: BLE001 - user code: counted, never fatal
            fstatus.append(FAULT)
            on_fault(name, exc)
            # (rare) the rest of the plan minds what this fault reaches
            return fstatus, _after_fault(steps, values, on_fault, reads, slot - 2, fstatus)
        slot += 1
    return fstatus, _NO_FAULTS


_NO_FAULTS: set[int] = set()  # (never written to: compute_features' answer without a fault)


def _compute(name: str, call: Call, values: list[Any], slot: int,
             on_fault: Callable[[str, BaseException], None]) -> int:
    """One feature into ``values[slot]``: its status (0, UNDEFINED or FAULT)."""
    try:
        value = call(values)
        if value.__class__ not in IMMUTABLE:
            value = readonly(value)
        values[slot] = value
        return UNDEFINED if value is None else 0
    except Undefined:
        return UNDEFINED
    except PASS_THROUGH as exc:
        stopped_inside(exc, f"feature {name!r}")
        raise
    except BaseException as exc:  # noqa: BLE001 - user code: counted, never fatal
        on_fault(name, exc)
        return FAULT


def _after_fault(steps: Sequence[tuple[str, Call]], values: list[Any],
                 on_fault: Callable[[str, BaseException], None],
                 reads: Sequence[tuple[int, ...]], first: int, fstatus: list[int]) -> set[int]:
    """compute_features after step ``first`` faulted: the steps that read a faulted slot are
    skipped (and faulted in turn), the others computed. Returns the faulted slots."""
    faulted = {first + 2}
    for i in range(first + 1, len(steps)):
        name, call = steps[i]
        if i < len(reads) and not faulted.isdisjoint(reads[i]):
            status = UNDEFINED
            faulted.add(i + 2)
        else:
            status = _compute(name, call, values, i + 2, on_fault)
            if status == FAULT:
                faulted.add(i + 2)
        fstatus.append(status)
    return faulted


def _upstream_fault(_values: list[Any]) -> Any:
    """The caller of a function that reads a faulted feature: it cannot be evaluated."""
    raise Undefined("a feature it reads raised")


def without_faulted(calls: Sequence[tuple[str, bool, Call]], reads: Sequence[tuple[int, ...]],
                    faulted: set[int]) -> list[tuple[str, bool, Call]]:
    """``calls`` with every function that reads a slot in ``faulted`` made to abstain
    (undefined): a rule never acts on the None a fault left (DESIGN: a fault abstains)."""
    return [(name, g, _upstream_fault if not faulted.isdisjoint(r) else call)
            for (name, g, call), r in zip(calls, reads, strict=True)]


class Ballot:
    """The fixed part of every state's vote: the actions, their index and one-hot votes."""

    __slots__ = ("actions", "index", "onehot")

    def __init__(self, actions: tuple[str, ...]):
        n = len(actions)
        self.actions = actions
        self.index = {a: i for i, a in enumerate(actions)}
        self.onehot = [tuple(1.0 if j == i else 0.0 for j in range(n)) for i in range(n)]

    def cast(self, calls: Sequence[tuple[str, bool, Call]], values: list[Any],
             w: Sequence[float], on_fault: OnFault, on_overrule: OnOverrule) -> Cast:
        """Call every function in order: guides add ``w[i] * vote``, constrains AND their
        bans into the mask (one that alone forbids everything is a fault; one that would
        forbid everything together with the earlier ones is overruled)."""
        n = len(self.actions)
        index = self.index
        combined = [0.0] * n
        allowed = [True] * n
        n_allowed = n
        votes: dict[str, tuple[float, ...]] = {}
        forbidden: dict[str, tuple[int, ...]] = {}
        overruled: list[int] = []
        status: list[int] = []
        ties: list[tuple[int, int]] = []
        logs_ties = n <= TIE_ACTIONS
        for i, (name, is_guide, call) in enumerate(calls):
            try:
                ret = call(values)
            except Undefined:
                status.append(UNDEFINED)
                continue
            except PASS_THROUGH as exc:
                stopped_inside(exc, f"{'guide' if is_guide else 'constrain'} {name!r}")
                raise
            except BaseException as exc:  # noqa: BLE001 - user code: counted, never fatal
                status.append(FAULT)
                on_fault(name, describe_exception(exc), exc)
                continue
            # The tutor's own callbacks (warn, or raise in strict mode) run after this try,
            # never inside it: their exceptions are not the user function's second fault.
            later: Callable[[], None] | None = None
            try:
                if is_guide:
                    vote = guide_vote(ret, n, index, self.onehot)
                    if vote is None:
                        status.append(ABSTAIN)
                        continue
                    top, v = vote
                    votes[name] = v
                    wi = w[i]
                    level, tied = v[top] - 1e-12, 0
                    for a in range(n):
                        if v[a]:
                            combined[a] += wi * v[a]
                            if v[a] >= level:
                                tied |= 1 << a
                    if logs_ties and tied & (tied - 1):  # (two or more top actions)
                        ties.append((len(status), tie_code(tied, n)))
                    status.append(top)
                else:
                    forb = constrain_forbidden(ret, n, index)
                    if forb is None:
                        status.append(ABSTAIN)
                    elif len(forb) == n:  # alone it forbids everything: its fault
                        status.append(FAULT)
                        later = functools.partial(
                            on_fault, name, f"forbade every action {list(self.actions)} on "
                                            f"its own, which no agent can obey; forbid only "
                                            f"the actions that are wrong here, or return None",
                            None)
                    elif forb:
                        left = n_allowed
                        for a in forb:
                            if allowed[a]:
                                left -= 1
                        if left > 0:
                            forbidden[name] = forb
                            for a in forb:
                                allowed[a] = False
                            n_allowed = left
                            status.append(len(forb))
                        else:  # jointly with earlier ones it would forbid everything
                            status.append(OVERRULED)
                            overruled.append(i)
                            later = functools.partial(on_overrule, name, forb, forbidden)
                    else:
                        status.append(0)
            except BadReturn as exc:
                status.append(FAULT)
                on_fault(name, f"returned something malformed: {exc}", exc)
            except PASS_THROUGH:
                raise
            except BaseException as exc:  # noqa: BLE001 - user code: counted, never fatal
                status.append(FAULT)
                on_fault(name, f"returned something that could not be read ({exc!r})", exc)
            if later is not None:
                later()
        return combined, allowed, votes, forbidden, overruled, status, ties


def choose(combined: Sequence[float], allowed: Sequence[bool],
           rng: random.Random) -> int | None:
    """The allowed action with the largest positive weight (ties within 1e-9 of the best
    drawn by ``rng``, one draw only when there are several); None when no allowed action
    has a positive weight."""
    best = 0.0
    for a, ok in enumerate(allowed):
        if ok and combined[a] > best:
            best = combined[a]
    if not 0.0 < best < math.inf:  # votes are finite (vote_weights); defensive
        return None
    tol = 1e-9 * best
    ties = [a for a, ok in enumerate(allowed) if ok and combined[a] >= best - tol]
    if len(ties) <= 1:
        return ties[0] if ties else None
    return rng.choice(ties)
