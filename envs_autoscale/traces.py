"""Load traces: seeded generators, CSV replay, and the named scenarios.

A :class:`Trace` is the arrival rate (requests/s) of each control interval, with the hour of
day the trace starts at. Generators are pure functions of their parameters and an
``np.random.Generator``, so a seed fixes a trace. Noise is multiplicative and smooth (an AR(1)
process in log space), as real request rates are: they wander, they don't jump white-noise
style from one 30 s interval to the next.

:func:`read_csv` replays a user's own trace: rows ``timestamp,requests`` (a header row first),
timestamps in seconds (any number) or ISO 8601, each row the requests that arrived since that
timestamp; rows are binned onto the control interval and can be scaled. Every bad row is an
error naming ``FILE:LINE``, what was expected, what came, and the fix.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import numpy.typing as npt

from knowfn.errors import KnowfnError

DT = 30.0
"""Seconds per control interval."""
DAY = int(24 * 3600 / DT)
"""Intervals in a day (2,880)."""


@dataclass(frozen=True)
class Trace:
    """Arrival rates per interval (req/s), starting at ``start_hour`` (0..24) of the day."""

    rates: npt.NDArray[np.float64]
    start_hour: float = 0.0
    name: str = "trace"

    def __post_init__(self) -> None:
        if self.rates.ndim != 1 or len(self.rates) == 0:
            raise ValueError(f"trace {self.name!r}: rates must be a non-empty 1-D array, got "
                             f"shape {self.rates.shape}")
        if not np.all(np.isfinite(self.rates)) or np.any(self.rates < 0):
            raise ValueError(f"trace {self.name!r}: rates must be finite and >= 0")

    def __len__(self) -> int:
        return len(self.rates)

    def scaled(self, factor: float) -> Trace:
        """The same trace with every rate multiplied by ``factor``."""
        return Trace(self.rates * float(factor), self.start_hour, self.name)


def _noise(rng: np.random.Generator, n: int, sigma: float, corr: float = 0.9
           ) -> npt.NDArray[np.float64]:
    """Multiplicative AR(1) log-noise with stationary std ``sigma`` (mean 1)."""
    if sigma <= 0:
        return np.ones(n)
    eps = rng.normal(0.0, sigma * math.sqrt(1 - corr * corr), n)
    x = np.empty(n)
    x[0] = rng.normal(0.0, sigma)
    for i in range(1, n):
        x[i] = corr * x[i - 1] + eps[i]
    return np.exp(x - 0.5 * sigma * sigma)


def steady(rng: np.random.Generator, n: int, *, rate: float, noise: float = 0.05) -> Trace:
    """A constant rate with noise."""
    return Trace(rate * _noise(rng, n, noise), name="steady")


def diurnal(rng: np.random.Generator, n: int, *, low: float, high: float, peak_hour: float = 14,
            start_hour: float = 0.0, noise: float = 0.08) -> Trace:
    """A day's cycle: a raised cosine from ``low`` (at night) to ``high`` (at ``peak_hour``)."""
    hours = start_hour + np.arange(n) * DT / 3600
    shape = 0.5 * (1 + np.cos(2 * np.pi * (hours - peak_hour) / 24))
    return Trace((low + (high - low) * shape) * _noise(rng, n, noise), start_hour, "diurnal")


def bursty(rng: np.random.Generator, n: int, *, rate: float, burst: float, per_hour: float = 2,
           length: int = 10, noise: float = 0.08) -> Trace:
    """A base rate with random bursts (``per_hour`` on average) of ``burst``× for ~``length``."""
    mult = np.ones(n)
    starts = np.flatnonzero(rng.random(n) < per_hour * DT / 3600)
    for s in starts:  # overlapping bursts don't compound: the larger one holds
        k = int(rng.integers(max(1, length // 2), 2 * length + 1))
        mult[s:s + k] = np.maximum(mult[s:s + k], burst * rng.uniform(0.7, 1.3))
    return Trace(rate * mult * _noise(rng, n, noise), name="bursty")


def flash_crowd(rng: np.random.Generator, n: int, *, rate: float, height: float, at: float = 0.4,
                rise: int = 4, decay: int = 120, noise: float = 0.06) -> Trace:
    """A base rate, then at fraction ``at`` of the trace a crowd of ``height``× base that
    arrives within ``rise`` intervals and fades exponentially over ``decay`` intervals."""
    t = np.arange(n) - int(at * n)
    ramp = np.clip((t + 1) / max(rise, 1), 0.0, 1.0)
    fade = np.where(t > rise, np.exp(-(t - rise) / decay), 1.0)
    crowd = np.where(t >= 0, ramp * fade, 0.0)
    return Trace(rate * (1 + (height - 1) * crowd) * _noise(rng, n, noise), name="flash")


def ramp(rng: np.random.Generator, n: int, *, start: float, end: float, noise: float = 0.06
         ) -> Trace:
    """A slow linear ramp from ``start`` to ``end`` req/s."""
    return Trace(np.linspace(start, end, n) * _noise(rng, n, noise), name="ramp")


class TraceError(KnowfnError, ValueError):
    """A CSV trace that can't be read; the message names FILE:LINE."""


class UnknownScenario(KnowfnError, KeyError):
    """A scenario name that isn't in :data:`SCENARIOS`; the message lists the known ones."""

    def __str__(self) -> str:  # KeyError would repr() the message
        return str(self.args[0])


def _timestamp(text: str, where: str) -> float:
    try:
        return float(text)
    except ValueError:
        pass
    try:
        return datetime.fromisoformat(text).timestamp()
    except ValueError:
        raise TraceError(f"{where}: timestamp {text!r} is neither a number of seconds nor an "
                         f"ISO 8601 time (2026-01-31T12:00:00); fix that row") from None


def read_csv(path: str | Path, *, scale: float = 1.0, dt: float = DT,
             start_hour: float | None = None) -> Trace:
    """A trace from a CSV file of ``timestamp,requests`` rows (see the module doc).

    Requests in a row count from its timestamp on; rows are binned into ``dt``-second
    intervals (rate = requests in the bin / ``dt``), empty bins are 0, and every rate is
    multiplied by ``scale``. ``start_hour`` defaults to the first timestamp's hour (UTC).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise TraceError(f"{p}: cannot read the trace ({exc}); expected a UTF-8 CSV file "
                         f"with rows timestamp,requests") from None
    rows = list(csv.reader(text.splitlines()))
    if not rows or [c.strip().lower() for c in rows[0]] != ["timestamp", "requests"]:
        got = rows[0] if rows else "an empty file"
        raise TraceError(f"{p}:1: expected the header row 'timestamp,requests', got {got!r}; "
                         f"add that header")
    stamps: list[float] = []
    counts: list[float] = []
    for line, row in enumerate(rows[1:], start=2):
        where = f"{p}:{line}"
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != 2:
            raise TraceError(f"{where}: expected 2 fields (timestamp,requests), got "
                             f"{len(row)}: {','.join(row)!r}")
        ts = _timestamp(row[0].strip(), where)
        try:
            n = float(row[1])
        except ValueError:
            n = math.nan
        if not math.isfinite(n) or n < 0:
            raise TraceError(f"{where}: requests must be a finite number >= 0, got "
                             f"{row[1].strip()!r}")
        if stamps and ts <= stamps[-1]:
            raise TraceError(f"{where}: timestamp {row[0].strip()} is not after the previous "
                             f"row's; rows must be in increasing time order")
        stamps.append(ts)
        counts.append(n)
    if not stamps:
        raise TraceError(f"{p}: no data rows after the header; add rows timestamp,requests")
    if not (math.isfinite(scale) and scale > 0):
        raise TraceError(f"{p}: scale must be a positive number, got {scale}")
    ts_a = np.asarray(stamps) - stamps[0]
    bins = (ts_a // dt).astype(np.int64)
    rates = np.bincount(bins, weights=np.asarray(counts)) / dt * scale
    hour = (datetime.fromtimestamp(stamps[0], tz=UTC).hour if start_hour is None
            else start_hour)
    return Trace(rates.astype(np.float64), float(hour), p.name)


@dataclass(frozen=True)
class Scenario:
    """A named workload: a trace generator and its length; ``seed_base`` separates held-out
    evaluation traces from training ones (an env seed ``s`` draws with ``seed_base + s``)."""

    name: str
    pattern: str
    make: Callable[[np.random.Generator, int], Trace] = field(repr=False)
    steps: int = DAY // 4
    seed_base: int = 0

    def trace(self, seed: int) -> Trace:
        """The trace for env seed ``seed`` (the same seed gives the same trace)."""
        rng = np.random.default_rng(self.seed_base + int(seed))
        return self.make(rng, self.steps)


@dataclass(frozen=True)
class MixScenario(Scenario):
    """Several scenarios in turn: env seed ``s`` plays ``parts[s % len(parts)]``'s trace for
    seed ``s`` (consecutive seeds cycle through the parts; an agent's hashed reset seeds mix
    them uniformly at random)."""

    parts: tuple[str, ...] = ()

    def trace(self, seed: int) -> Trace:
        part = SCENARIOS[self.parts[int(seed) % len(self.parts)]]
        return part.trace(seed)


def _scenarios() -> dict[str, Scenario]:
    def s(name: str, pattern: str, make: Callable[[np.random.Generator, int], Trace],
          steps: int, base: int) -> Scenario:
        return Scenario(name, pattern, make, steps, base)

    half = DAY // 2
    return {sc.name: sc for sc in (
        s("train-steady", "steady", lambda r, n: steady(r, n, rate=60), half // 2, 0),
        s("train-diurnal", "diurnal", lambda r, n: diurnal(r, n, low=20, high=140, peak_hour=14,
                                                           start_hour=6), half, 0),
        s("train-bursty", "bursty", lambda r, n: bursty(r, n, rate=40, burst=2.5), half // 2, 0),
        s("train-flash", "flash", lambda r, n: flash_crowd(r, n, rate=40, height=3.5),
          half // 2, 0),
        s("train-ramp", "ramp", lambda r, n: ramp(r, n, start=20, end=120), half // 2, 0),
        # Held out: other seeds (base 10,000) and other shapes (levels, peak hour, heights).
        s("eval-steady", "steady", lambda r, n: steady(r, n, rate=85, noise=0.07), half // 2,
          10_000),
        s("eval-diurnal", "diurnal", lambda r, n: diurnal(r, n, low=30, high=170, peak_hour=11,
                                                          start_hour=4, noise=0.1), half, 10_000),
        s("eval-bursty", "bursty", lambda r, n: bursty(r, n, rate=55, burst=3.0, per_hour=3,
                                                       length=8), half // 2, 10_000),
        s("eval-flash", "flash", lambda r, n: flash_crowd(r, n, rate=50, height=4.5, at=0.3,
                                                          rise=2, decay=80), half // 2, 10_000),
        s("eval-ramp", "ramp", lambda r, n: ramp(r, n, start=120, end=30), half // 2, 10_000),
    )}


def _mix(name: str, parts: tuple[str, ...]) -> MixScenario:
    return MixScenario(name, "mix", lambda r, n: SCENARIOS[parts[0]].make(r, n),
                       max(SCENARIOS[p].steps for p in parts), 0, parts)


SCENARIOS: dict[str, Scenario] = _scenarios()
TRAIN: tuple[str, ...] = tuple(n for n in SCENARIOS if n.startswith("train-"))
"""The five training scenarios, one per workload pattern."""
EVAL: tuple[str, ...] = tuple(n for n in SCENARIOS if n.startswith("eval-"))
"""The five held-out evaluation scenarios, in the same pattern order as :data:`TRAIN`."""
SCENARIOS["train-mix"] = _mix("train-mix", TRAIN)
"""``train-mix``: every training scenario in turn (the multi-scenario training env)."""
SCENARIOS["train-mix-crowds"] = _mix("train-mix-crowds", (
    "train-steady", "train-diurnal", "train-bursty", "train-bursty", "train-flash", "train-flash",
    "train-ramp"))
"""``train-mix-crowds``: the training scenarios with bursts and flash crowds twice as often
(a quarter of the steps each, against a sixth in ``train-mix``)."""


def scenario(name: str) -> Scenario:
    """The scenario called ``name``; an unknown name lists the known ones."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise UnknownScenario(f"unknown autoscale scenario {name!r}; known: {', '.join(SCENARIOS)} "
                       f"(or pass a Trace, or a path to a CSV file)") from None
