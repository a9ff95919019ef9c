"""Load traces: seeded generators, CSV replay, and the named scenarios.

A :class:`Trace` is the arrival rate (requests/s) of each control interval, with the hour of
day the trace starts at. Generators are pure functions of their parameters and an
``np.random.Generator``, so a seed fixes a trace. Noise is multiplicative and smooth (an AR(1)
process in log space), as real request rates are: they wander, they don't jump white-noise
style from one 30 s interval to the next.

:func:`read_csv` replays a user's own trace: rows ``timestamp,requests`` (a header row first),
timestamps in seconds (from 0 or the Unix epoch) or ISO 8601 (UTC unless it has an offset),
each row the requests that arrived since that timestamp (until the next row's: they are
spread over that span), binned onto the control interval and scaled. Every bad row is an
error naming ``FILE:LINE``, what was expected, what came, and the fix; so are the signs of
milliseconds read as seconds (a timestamp past the year 9999, rows more than 6 hours apart,
a trace longer than a year).
"""

from __future__ import annotations

import csv
import math
import warnings
from array import array
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import numpy.typing as npt

from knowfn.errors import KnowfnError, KnowfnWarning
from knowfn.suggest import closest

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
        try:  # (a list of numbers is fine; strings or objects are not rates)
            rates = np.asarray(self.rates, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"trace {self.name!r}: rates must be numbers (requests/s per "
                             f"interval), got {type(self.rates).__name__}") from None
        object.__setattr__(self, "rates", rates)
        if isinstance(self.start_hour, bool) or not isinstance(self.start_hour, int | float) \
                or not (math.isfinite(self.start_hour) and 0.0 <= self.start_hour <= 24.0):
            raise ValueError(f"trace {self.name!r}: start_hour must be a finite hour of the "
                             f"day (0..24), got {self.start_hour!r}")
        object.__setattr__(self, "start_hour", float(self.start_hour))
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


MIN_TIMESTAMP = -62_135_596_800.0
"""The earliest timestamp a CSV row may have: 0001-01-01T00:00:00 UTC, in seconds."""
MAX_TIMESTAMP = 253_402_300_799.0
"""The latest timestamp a CSV row may have: 9999-12-31T23:59:59 UTC, in seconds (a
millisecond Unix time such as 1700000000000 lies far beyond it)."""
MAX_GAP_S = 6 * 3600.0
"""The most seconds between consecutive CSV rows (6 hours). A longer gap is far more often a
unit or typing error — milliseconds counted from 0 (0, 30000, ...) are 8.3 hours apart — than
a real quiet period; a real one is written as rows with 0 requests, which bins the same."""
MAX_INTERVALS = 366 * DAY
"""The most intervals a CSV trace may bin into (1,054,080: a year of 30 s intervals, 8 MB of
rates); more is a unit error (milliseconds read as seconds) far more often than a trace."""
MAX_RATE = 1e9
"""Requests per second a trace may reach (ten times the busiest services' peaks): past it,
the model's floating-point arithmetic stops meaning anything."""


def _timestamp(text: str, where: str) -> tuple[float, bool]:
    """The row's time in seconds, and whether it was written as a number (not ISO 8601)."""
    try:
        ts, numeric = float(text), True
    except ValueError:
        try:
            when = datetime.fromisoformat(text)
        except ValueError:
            raise TraceError(f"{where}: timestamp {text!r} is neither a number of seconds nor "
                             f"an ISO 8601 time (2026-01-31T12:00:00); fix that row") from None
        if when.tzinfo is None:  # naive: UTC, as start_hour is (not the machine's local time)
            when = when.replace(tzinfo=UTC)
        ts, numeric = when.timestamp(), False
    if not math.isfinite(ts):
        raise TraceError(f"{where}: timestamp {text!r} is not a finite number; timestamps are "
                         f"seconds (from 0 or the Unix epoch) or ISO 8601 times; fix that row")
    if not MIN_TIMESTAMP <= ts <= MAX_TIMESTAMP:
        hint = "fix that row"
        if numeric and MIN_TIMESTAMP <= ts / 1000 <= MAX_TIMESTAMP:
            hint = (f"it looks like milliseconds since the Unix epoch ("
                    f"{_utc(ts / 1000)}): divide the timestamps by 1000")
        raise TraceError(f"{where}: timestamp {text} is out of range: timestamps are seconds, "
                         f"from {MIN_TIMESTAMP:.0f} to {MAX_TIMESTAMP:.0f} (the years 1 to "
                         f"9999); {hint}")
    return ts, numeric


def _warn_if_milliseconds(p: Path, stamps: array[float], numeric: bool) -> None:
    """Milliseconds counted from 0 with rows less than 6 hours apart as seconds pass every
    check above; their sign is that every row is a whole multiple of 1000 s after the one
    before, which a real trace's spacing (30 s, a minute, an hour, a day) never is."""
    if not numeric or len(stamps) < 3:
        return
    gaps = np.diff(np.frombuffer(stamps, dtype=np.float64))
    if bool(np.all(gaps > 0)) and bool(np.all(np.mod(gaps, 1000.0) == 0.0)):
        warnings.warn(f"{p}: every row is a whole multiple of 1000 s after the one before "
                      f"({gaps.min():,.0f} s at least): if the timestamps are milliseconds, "
                      f"divide them by 1000 (read as seconds, the trace spans "
                      f"{_duration(stamps[-1] - stamps[0])})", KnowfnWarning, stacklevel=3)


GAP_FACTOR = 3.0
"""A gap between rows longer than this many times the file's usual (median) spacing is
warned about: a missing stretch of an export reads as a quiet period."""


def _warn_of_gaps(p: Path, stamps: array[float], counts: array[float],
                  lines: array[int], dt: float) -> None:
    """A row followed by a gap far longer than the file's usual spacing has its requests
    spread over the whole gap (the documented reading of a quiet period): an export that
    lost 20 minutes then reads as a 20× drop in load. Warned once, at the longest gap,
    with what was done and the fix; a file whose rows carry no usual spacing (fewer than
    4) is left alone, and so is a gap within two control intervals (``dt``): binned, it
    changes nothing (a 1 s log's 5 s hole)."""
    if len(stamps) < 4:
        return
    gaps = np.diff(np.frombuffer(stamps, dtype=np.float64))
    usual = float(np.median(gaps))
    far = np.flatnonzero(gaps > max(GAP_FACTOR * usual, 2.0 * dt))
    if usual <= 0 or far.size == 0:
        return
    i = int(far[np.argmax(gaps[far])])
    more = f" ({far.size - 1} more gaps over {GAP_FACTOR:g}× the spacing)" if far.size > 1 else ""
    warnings.warn(f"{p}:{lines[i]}: the next row comes {_duration(gaps[i])} later, where rows "
                  f"are usually {_duration(usual)} apart{more}: this row's {counts[i]:,.0f} "
                  f"requests are spread over the whole gap, as a quiet period. If the export "
                  f"lost that stretch, fill it; if the service was idle, write rows of 0 "
                  f"requests to say so", KnowfnWarning, stacklevel=3)


def _utc(ts: float) -> str:
    return datetime.fromtimestamp(ts, tz=UTC).strftime("%Y-%m-%dT%H:%M:%S UTC")


def _duration(seconds: float) -> str:
    """``30 s``, ``21 min``, ``8.3 hours``, ``19.7 days``, ``53.9 years``."""
    hours = seconds / 3600
    if seconds < 120:
        return f"{seconds:,.3g} s"
    if hours < 2:
        return f"{seconds / 60:,.0f} min"
    if hours < 48:
        return f"{hours:.1f} hours"
    return f"{hours / 24:,.1f} days" if hours < 24 * 730 else f"{hours / 24 / 365.25:,.1f} years"


def _gap_error(where: str, text: str, ts: float, prev: float, numeric: bool) -> TraceError:
    """A row more than :data:`MAX_GAP_S` after the previous one: the likely unit error."""
    gap = ts - prev
    if numeric and gap / 1000 <= MAX_GAP_S:
        hint = "; if the timestamps are milliseconds, divide them by 1000"
    elif numeric and prev < 1e9 <= ts:
        hint = (f"; this row looks like Unix time ({_utc(ts)}) after rows counted from 0: use "
                f"one time base in the file")
    else:
        hint = ""
    return TraceError(f"{where}: timestamp {text} is {gap:,.0f} s ({_duration(gap)}) after the "
                      f"previous row's; rows more than {MAX_GAP_S / 3600:g} hours apart are "
                      f"refused as a likely unit or typing error (timestamps are seconds, not "
                      f"milliseconds){hint}; if the service really had no requests that long, "
                      f"add rows with 0 requests at most {MAX_GAP_S / 3600:g} hours apart")


def _header_error(p: Path, header: list[str] | None) -> TraceError:
    got = header if header is not None else "an empty file"
    text = ",".join(header or ())
    names = [c.strip().lower() for c in header or ()]
    fix = "add that header"
    if names == ["requests", "timestamp"]:
        fix = "the columns are swapped: timestamp first, then requests"
    elif len(names) > 2 and names[:2] == ["timestamp", "requests"]:
        fix = (f"drop the extra column{'s' if len(names) > 3 else ''} "
               f"({', '.join(repr(c) for c in (header or [])[2:])}): only timestamp,requests")
    elif "timestamp" in names and "requests" in names:
        fix = "keep only the two columns timestamp,requests, in that order"
    if ";" in text or "\t" in text:
        sep = "';'" if ";" in text else "a tab"
        fix = (f"the delimiter must be a comma, and this header holds {sep}: save the file as "
               f"comma-separated CSV")
    return TraceError(f"{p}:1: expected the header row 'timestamp,requests', got {got!r}; {fix}")


def _undecodable_line(path: Path) -> int:
    """The first line of ``path`` that is not UTF-8 (the decoder's offset is its buffer's,
    not the file's)."""
    # (bytes.splitlines breaks at \n, \r and \r\n, as the newline="" reader counts lines)
    for number, raw in enumerate(path.read_bytes().splitlines(), start=1):
        try:
            raw.decode("utf-8")
        except UnicodeDecodeError:
            return number
    return 1


def read_csv(path: str | Path, *, scale: float = 1.0, dt: float = DT,
             start_hour: float | None = None) -> Trace:
    """A trace from a CSV file of ``timestamp,requests`` rows (see the module doc).

    Requests in a row count from its timestamp on; rows are binned into ``dt``-second
    intervals (rate = requests in the bin / ``dt``), empty bins are 0, and every rate is
    multiplied by ``scale``. ``start_hour`` defaults to the first timestamp's hour (UTC).

    Timestamps are seconds (from 0 or the Unix epoch) or ISO 8601 times; an ISO time without
    an offset is UTC (not the machine's local time, so a file gives the same trace and
    ``start_hour`` everywhere). A UTF-8 byte-order mark (Excel's "CSV UTF-8") is skipped.
    Refused, naming ``FILE:LINE``: a timestamp that is not finite or not within the years 1 to
    9999 (:data:`MIN_TIMESTAMP`, :data:`MAX_TIMESTAMP`), rows more than :data:`MAX_GAP_S`
    apart, and a trace of more than :data:`MAX_INTERVALS` intervals — the ways milliseconds
    read as seconds show (the messages say so when the numbers look like milliseconds).
    The file is read row by row, its times, counts and line numbers kept packed (24 bytes a
    row).
    """
    p = Path(path)
    if not (math.isfinite(scale) and scale > 0):
        raise TraceError(f"{p}: scale must be a positive number, got {scale}")
    if not (math.isfinite(dt) and dt > 0):
        raise TraceError(f"{p}: dt (seconds per interval) must be a positive number, got {dt}")
    if start_hour is not None and not (math.isfinite(start_hour) and 0.0 <= start_hour <= 24.0):
        raise TraceError(f"{p}: start_hour must be an hour of the day (0..24), got "
                         f"{start_hour}")
    stamps, counts, lines = array("d"), array("d"), array("q")
    numeric = False
    try:
        with p.open(encoding="utf-8-sig", newline="") as f:
            reader = csv.reader(f)
            try:
                header = next(reader, None)
                if header is None or [c.strip().lower() for c in header] != [
                        "timestamp", "requests"]:
                    raise _header_error(p, header)
                before = reader.line_num  # (a quoted field may span lines: a row's first)
                for row in reader:
                    row_line, before = before + 1, reader.line_num
                    where = f"{p}:{row_line}"
                    if not row or all(not c.strip() for c in row):
                        continue
                    if reader.line_num > row_line:
                        raise TraceError(f"{where}: a quote (\") opened on this line is not "
                                         f"closed before line {reader.line_num}, so the row "
                                         f"ran over {reader.line_num - row_line + 1} lines; "
                                         f"remove the quote or close it")
                    if len(row) != 2:
                        raise TraceError(f"{where}: expected 2 fields (timestamp,requests), "
                                         f"got {len(row)}: {','.join(row)!r}")
                    ts, numeric = _timestamp(row[0].strip(), where)
                    try:
                        n = float(row[1])
                    except ValueError:
                        n = math.nan
                    if not math.isfinite(n) or n < 0:
                        raise TraceError(f"{where}: requests must be a finite number >= 0, "
                                         f"got {row[1].strip()!r}")
                    if stamps and ts < stamps[-1]:
                        raise TraceError(f"{where}: timestamp {row[0].strip()} is before "
                                         f"the previous row's; rows must be in time order")
                    if stamps and ts - stamps[-1] > MAX_GAP_S:
                        raise _gap_error(where, row[0].strip(), ts, stamps[-1], numeric)
                    if stamps and ts == stamps[-1]:  # (a log at 1 s resolution): one row
                        counts[-1] += n
                        continue
                    stamps.append(ts)
                    counts.append(n)
                    lines.append(row_line)
            except csv.Error as exc:
                raise TraceError(f"{p}:{reader.line_num}: not a readable CSV row ({exc}); "
                                 f"expected rows timestamp,requests") from None
    except UnicodeDecodeError as exc:
        line = _undecodable_line(p)
        raise TraceError(f"{p}:{line}: not UTF-8 text ({exc.reason}, byte "
                         f"{exc.object[exc.start:exc.start + 1]!r}); save the trace as UTF-8 "
                         f"(a CSV file with rows timestamp,requests)") from None
    except OSError as exc:
        raise TraceError(f"{p}: cannot read the trace ({exc}); expected a UTF-8 CSV file "
                         f"with rows timestamp,requests") from None
    if not stamps:
        raise TraceError(f"{p}: no data rows after the header; add rows timestamp,requests")
    # Each row's requests arrived over [its timestamp, the next row's): spread over that span
    # (a per-minute export is a steady load, not one busy 30 s interval and one idle). The
    # last row spans what the row before it did (one interval for a one-row file).
    last = stamps[-1] - stamps[-2] if len(stamps) > 1 else dt
    span = stamps[-1] + last - stamps[0]
    intervals = math.ceil(span / dt - 1e-9)
    if intervals > MAX_INTERVALS:
        ms = (" (if they are milliseconds, divide them by 1000)"
              if numeric and span / 1000 // dt < MAX_INTERVALS else "")
        raise TraceError(f"{p}: the trace spans {span:,.0f} s ({_duration(span)}): "
                         f"{intervals:,} intervals of {dt:g} s, more than the "
                         f"{MAX_INTERVALS:,} allowed (a year of 30 s intervals); timestamps are "
                         f"seconds{ms}; else cut the file to a shorter period")
    if intervals < 2:
        raise TraceError(f"{p}: the trace covers {span:g} s, less than two control intervals "
                         f"of {dt:g} s; an episode needs more (add rows, or lower dt)")
    _warn_if_milliseconds(p, stamps, numeric)  # (after the refusals: an error says enough)
    _warn_of_gaps(p, stamps, counts, lines, dt)
    # the requests that arrived by time t, piecewise linear between the rows' timestamps;
    # a bin holds what arrived between its edges
    knots = np.append(np.frombuffer(stamps, dtype=np.float64) - stamps[0], span)
    with np.errstate(over="ignore", invalid="ignore"):  # (an overflow is refused just below)
        arrived = np.concatenate(([0.0], np.cumsum(np.frombuffer(counts, dtype=np.float64))))
        edges = np.arange(intervals + 1, dtype=np.float64) * dt
        # divided by the time each bin covers: the last one may be only partly covered
        covered = np.diff(np.minimum(edges, span))
        rates = np.diff(np.interp(edges, knots, arrived)) / covered * scale
        rates = np.maximum(rates, 0.0)  # (rounding in the differences of a cumulative sum)
    if not np.all(np.isfinite(rates)) or float(rates.max()) > MAX_RATE:
        raise TraceError(f"{p}: the rates reach {float(np.nanmax(rates)):g} requests/s "
                         f"(requests {max(counts):g} in one row, scale {scale:g}), above "
                         f"{MAX_RATE:g} (envs_autoscale.traces.MAX_RATE); the requests column is "
                         f"a count per row, not that large")
    first = datetime.fromtimestamp(stamps[0], tz=UTC)
    hour = (first.hour + first.minute / 60 + first.second / 3600 if start_hour is None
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
        close = closest(str(name), SCENARIOS)
        hint = f"did you mean {close!r}? " if close else ""
        raise UnknownScenario(f"unknown autoscale scenario {name!r}; {hint}known: "
                              f"{', '.join(SCENARIOS)} (or pass a Trace, or a path to a CSV "
                              f"file)") from None
