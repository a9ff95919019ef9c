"""Which advise calls the tutor times, what they cost, and when to look for slow functions.

Timing every call would cost two clock reads per function per env step; the tutor instead
times every advise call at first (``_TIME_ALL``), then one in ``_TIME_EVERY``, through
separate timed callers, so the other calls pay nothing. Timings are process-local: they
are never checkpointed (a report is a reproducible artefact; see ``Tutor.report``). The
wording of the slow-call warnings is :func:`knowfn.guard.slow_call_warnings`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from knowfn.guard import slow_call_warnings, timed_caller

#: Every advise call is timed until _TIME_ALL advise calls, then one in _TIME_EVERY (a power
#: of two). Slow-call checks run after _FIRST_CHECK timed calls, then at doubling counts, at
#: most every _CHECK_EVERY timed calls.
_TIME_ALL = 64
_TIME_EVERY = 16
_FIRST_CHECK = 32
_CHECK_EVERY = 1024


class CallTimer:
    """Nanoseconds per slot (one per function, then one per feature) over the timed calls.

    ``slow_call_ms`` None: time (for ``report(timing=True)``) but never warn.
    """

    __slots__ = ("calls", "next_check", "ns", "slow_ns", "timed")

    def __init__(self, n_slots: int, slow_call_ms: float | None):
        self.ns = [0] * n_slots
        self.calls = 0  # advise calls so far
        self.timed = 0  # of which timed
        self.next_check = _FIRST_CHECK
        self.slow_ns = None if slow_call_ms is None else slow_call_ms * 1e6

    def wrap(self, call: Callable[[list[Any]], Any], slot: int) -> Callable[[list[Any]], Any]:
        """``call``, adding its time to slot ``slot``."""
        return timed_caller(call, self.ns, slot)

    def sample(self) -> bool:
        """Count one advise call; True when it is to be timed."""
        k = self.calls
        self.calls = k + 1
        return k < _TIME_ALL or not k & (_TIME_EVERY - 1)

    def timed_one(self) -> bool:
        """Count one timed advise call; True when it is time to check for slow functions."""
        self.timed += 1
        return self.timed >= self.next_check

    def slow(self, labels: list[str]) -> list[tuple[str, str]]:
        """(key, warning) for each slot slower than ``slow_call_ms`` (labels: one per slot);
        schedules the next check."""
        self.next_check = self.timed + min(self.timed, _CHECK_EVERY)
        if self.slow_ns is None:
            return []
        return slow_call_warnings(labels, self.ns, self.timed, self.slow_ns)

    def us_per_call(self) -> list[float | None]:
        """Mean µs per call of each slot over the timed calls (None before any)."""
        return [x / self.timed / 1e3 if self.timed else None for x in self.ns]
