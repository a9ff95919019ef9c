"""Trace generators (seeded, shaped as named) and CSV replay with clear FILE:LINE errors
(including the implausible timestamps of milliseconds read as seconds), read row by row."""

from __future__ import annotations

import math
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from envs_autoscale import make_env, read_csv
from envs_autoscale.traces import (
    DAY,
    MAX_GAP_S,
    MAX_INTERVALS,
    TraceError,
    bursty,
    diurnal,
    flash_crowd,
    ramp,
    steady,
)


def _rng(seed: int = 0) -> np.random.Generator:
    return np.random.default_rng(seed)


def test_generators_are_seeded_and_shaped() -> None:
    assert np.array_equal(steady(_rng(1), 100, rate=50).rates, steady(_rng(1), 100, rate=50).rates)
    assert not np.array_equal(steady(_rng(1), 100, rate=50).rates,
                              steady(_rng(2), 100, rate=50).rates)
    day = diurnal(_rng(), DAY, low=20, high=140, peak_hour=14, noise=0.0)
    assert np.argmax(day.rates) == 14 * 120 and day.rates.min() == pytest.approx(20)
    flash = flash_crowd(_rng(), 1000, rate=40, height=4, at=0.5, noise=0.0)
    assert flash.rates[:500].max() == pytest.approx(40) and flash.rates.max() == pytest.approx(160)
    r = ramp(_rng(), 100, start=10, end=100, noise=0.0)
    assert r.rates[0] == pytest.approx(10) and r.rates[-1] == pytest.approx(100)
    b = bursty(_rng(), 2000, rate=40, burst=3, noise=0.0)
    assert b.rates.min() == pytest.approx(40) and b.rates.max() <= 40 * 3 * 1.3 + 1e-9


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "trace.csv"
    p.write_text(text, encoding="utf-8")
    return p


def test_csv_is_binned_scaled_and_replayed(tmp_path: Path) -> None:
    # each row's requests arrived over [its timestamp, the next row's), the last row over
    # what the one before it spanned (45 s): spread over 30 s intervals, then scaled by 2
    p = _write(tmp_path, "timestamp,requests\n0,300\n10,300\n30,600\n75,1200\n")
    t = read_csv(p, scale=2.0, start_hour=5)
    assert t.rates.tolist() == pytest.approx([40.0, 2 * 400 / 30, 2 * 600 / 30, 2 * 800 / 30])
    assert t.start_hour == 5
    env = make_env(p, seed=0)
    env.reset(seed=0)
    _, _, _, trunc, info = env.step(2)
    assert info["request_rate"] == pytest.approx(20.0) and not trunc
    iso = _write(tmp_path, "timestamp,requests\n2026-01-01T08:00:00+00:00,30\n"
                           "2026-01-01T08:00:30+00:00,60\n")
    assert read_csv(iso).rates.tolist() == [1.0, 2.0] and read_csv(iso).start_hour == 8


@pytest.mark.parametrize(("text", "line", "what"), [
    ("", "1", "header"),
    ("time,count\n0,1\n", "1", "header"),
    ("timestamp,requests\n0,10\n30,ten\n", "3", "finite number"),
    ("timestamp,requests\n0,10\n30,-4\n", "3", "finite number"),
    ("timestamp,requests\n0,10\n30,nan\n", "3", "finite number"),
    ("timestamp,requests\n0,10\n30\n", "3", "2 fields"),
    ("timestamp,requests\n0,10\n30,1,2\n", "3", "2 fields"),
    ("timestamp,requests\n0,10\n60,1\n30,1\n", "4", "before the previous row's; rows must "
                                                      "be in time order"),
    ("timestamp,requests\n0,10\nyesterday,1\n", "3", "ISO 8601"),
])
def test_bad_csv_names_the_line(tmp_path: Path, text: str, line: str, what: str) -> None:
    p = _write(tmp_path, text)
    with pytest.raises(TraceError, match=f"trace.csv:{line}: .*{what}"):
        read_csv(p)


def test_csv_without_rows_or_unreadable(tmp_path: Path) -> None:
    with pytest.raises(TraceError, match="no data rows"):
        read_csv(_write(tmp_path, "timestamp,requests\n\n"))
    with pytest.raises(TraceError, match="cannot read"):
        read_csv(tmp_path / "missing.csv")
    bad = tmp_path / "bin.csv"
    bad.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(TraceError, match="UTF-8"):
        read_csv(bad)


@pytest.mark.parametrize(("text", "line", "what"), [
    ("timestamp,requests\n0,10\nnan,1\n", "3", "'nan' is not a finite number"),
    ("timestamp,requests\ninf,1\n", "2", "'inf' is not a finite number"),
    ("timestamp,requests\n-inf,1\n", "2", "not a finite number"),
    ("timestamp,requests\n1e300,1\n", "2", "out of range: timestamps are seconds"),
    ("timestamp,requests\n-1e18,1\n1e18,2\n", "2", "out of range"),
    ("timestamp,requests\n1700000000000,1\n1700000030000,2\n", "2",
     r"milliseconds since the Unix epoch \(2023-11-14T22:13:20 UTC\): divide .* by 1000"),
    ("timestamp,requests\n0,100\n1700000000,5\n", "3",
     r"53.9 years\) after the previous row's; rows more than 6 hours apart .* Unix time"),
    ("timestamp,requests\n0,1\n30000,2\n60000,3\n", "3",
     r"8.3 hours\).*if the timestamps are milliseconds, divide them by 1000"),
    ("timestamp,requests\n0,1\n21601,2\n", "3", "add rows with 0 requests at most 6 hours"),
])
def test_implausible_timestamps_name_the_line(tmp_path: Path, text: str, line: str,
                                              what: str) -> None:
    # These were accepted by float() and crashed deep inside (bincount, datetime), tried to
    # allocate petabytes, or silently made a trace of millions of intervals
    with pytest.raises(TraceError, match=f"trace.csv:{line}: .*{what}"):
        read_csv(_write(tmp_path, text))


def test_a_trace_longer_than_a_year_is_refused_with_the_milliseconds_hint(
        tmp_path: Path) -> None:
    # milliseconds counted from 0, a row a second: 3 hours of data read as 125 days is under
    # the bound; 12 hours (500 days) is over it
    rows = "".join(f"{i * 1000},1\n" for i in range(12 * 3600))
    with pytest.raises(TraceError, match=r"trace.csv: the trace spans 43,200,000 s \(500.0 "
                                         r"days\): 1,440,000 intervals of 30 s, more than the "
                                         r"1,054,080 allowed .*divide them by 1000"):
        read_csv(_write(tmp_path, "timestamp,requests\n" + rows))
    assert MAX_INTERVALS == 366 * DAY and MAX_GAP_S == 6 * 3600
    edge = _write(tmp_path, f"timestamp,requests\n0,1\n{MAX_GAP_S:.0f},1\n")
    assert len(read_csv(edge)) == 2 * MAX_GAP_S / 30  # (exactly 6 hours: allowed; the last
    #                                                   row spans the 6 hours before it too)


def test_bad_arguments_and_overflow_are_trace_errors(tmp_path: Path) -> None:
    p = _write(tmp_path, "timestamp,requests\n0,1e308\n30,1e308\n")
    with pytest.raises(TraceError, match=r"the rates reach (inf|nan) requests/s .*above 1e\+09"):
        read_csv(p)
    for kwargs, what in ((dict(dt=0.0), "dt"), (dict(dt=math.nan), "dt"),
                         (dict(scale=-1.0), "scale"), (dict(start_hour=math.nan), "start_hour")):
        with pytest.raises(TraceError, match=f"trace.csv: {what}"):
            read_csv(p, **kwargs)  # type: ignore[arg-type]


def test_excel_bom_is_skipped_and_naive_iso_times_are_utc(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    bom = tmp_path / "excel.csv"
    bom.write_bytes(b"\xef\xbb\xbftimestamp,requests\r\n0,30\r\n30,60\r\n")
    assert read_csv(bom).rates.tolist() == [1.0, 2.0]
    naive = _write(tmp_path, "timestamp,requests\n2026-07-01T08:00:00,30\n"
                             "2026-07-01T08:00:30,60\n")
    hours = []
    for tz in ("UTC", "America/New_York", "Asia/Kolkata"):
        monkeypatch.setenv("TZ", tz)
        time.tzset()
        hours.append(read_csv(naive).start_hour)
    monkeypatch.undo()
    time.tzset()
    assert hours == [8.0, 8.0, 8.0]


@pytest.mark.parametrize(("header", "says"), [
    ("timestamp;requests\n0;1\n", "the delimiter must be a comma, and this header holds ';'"),
    ("timestamp\trequests\n0\t1\n", "the delimiter must be a comma, and this header holds a tab"),
    ("requests,timestamp\n1,0\n", "the columns are swapped: timestamp first, then requests"),
    ("timestamp,requests,host\n0,1,a\n", "drop the extra column \\('host'\\): only "
                                          "timestamp,requests"),
    ("host,timestamp,requests\na,0,1\n", "keep only the two columns timestamp,requests"),
])
def test_a_header_that_is_not_timestamp_requests_says_the_fix(tmp_path: Path, header: str,
                                                              says: str) -> None:
    with pytest.raises(TraceError, match=f"trace.csv:1: expected the header .*{says}"):
        read_csv(_write(tmp_path, header))


def test_a_bad_csv_row_and_bad_bytes_late_in_the_file(tmp_path: Path) -> None:
    p = tmp_path / "trace.csv"
    p.write_text("timestamp,requests\n0,1\n30,\"" + "9" * 200_000 + "\"\n", encoding="utf-8")
    with pytest.raises(TraceError, match=r"trace\.csv:3: not a readable CSV row"):
        read_csv(p)
    rows = "".join(f"{i},1\n" for i in range(5000)).encode()
    p.write_bytes(b"timestamp,requests\n" + rows + b"\xff,1\n")   # (past the first chunk)
    with pytest.raises(TraceError, match=r"trace\.csv:5002: not UTF-8 text .*byte b'\\xff'"
                                         r"\); save the trace as UTF-8"):
        read_csv(p)


def test_an_unclosed_quote_is_named_at_its_own_line(tmp_path: Path) -> None:
    p = tmp_path / "trace.csv"  # (csv reads on to the end of the file for the closing quote)
    p.write_text('timestamp,requests\n0,1\n60,"10\n120,20\n180,30\n', encoding="utf-8")
    with pytest.raises(TraceError, match=r"trace\.csv:3: a quote \(\"\) opened on this line "
                                         r"is not closed before line 5, so the row ran over 3 "
                                         r"lines; remove the quote or close it"):
        read_csv(p)
    p.write_text('timestamp,requests\n0,1\n"60",2\n90,3\n', encoding="utf-8")
    assert read_csv(p).rates.size == 4  # (a quoted field on one line is fine: 0..120 s)


def test_csv_is_streamed_not_held_as_rows(tmp_path: Path) -> None:
    # read_text + lists of csv rows held ~30x the file size (725 MB for a 23 MB file)
    p = _write(tmp_path, "timestamp,requests\n" + "".join(f"{i},{i % 97}\n"
                                                          for i in range(20_000)))
    tracemalloc.start()
    try:
        trace = read_csv(p)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert len(trace) == 20_000 // 30 + 1
    assert peak < 8 * p.stat().st_size, (peak, p.stat().st_size)


def test_rows_further_apart_than_an_interval_are_spread_not_bunched(tmp_path: Path) -> None:
    # a per-minute export of a steady 50 requests/s: 3,000 per row
    minute = _write(tmp_path, "timestamp,requests\n" + "".join(f"{60 * k},3000\n"
                                                            for k in range(120)))
    t = read_csv(minute)
    assert len(t) == 240 and t.rates.tolist() == [50.0] * 240  # was 100, 0, 100, 0, ...
    # rows at one timestamp (a log at 1 s resolution) share it; a start at 10:45 is 10.75
    log = _write(tmp_path, "timestamp,requests\n2026-03-01T10:45:00,30\n"
                           "2026-03-01T10:45:00,30\n2026-03-01T10:45:30,60\n")
    t = read_csv(log)
    assert t.rates.tolist() == [2.0, 2.0] and t.start_hour == 10.75
    with pytest.raises(TraceError, match=r"less than two control intervals"):
        read_csv(_write(tmp_path, "timestamp,requests\n0,30\n"))
    with pytest.raises(TraceError, match=r"the rates reach 2e\+10 requests/s"):
        read_csv(_write(tmp_path, "timestamp,requests\n0,6e11\n30,6e11\n"))


def test_bytes_that_are_not_utf8_are_named_at_their_line_with_cr_line_ends(
        tmp_path: Path) -> None:
    p = tmp_path / "trace.csv"  # (old Mac line ends: the reader counts \r as a line break)
    p.write_bytes(b"timestamp,requests\r0,5\r30,6\xff\r")
    with pytest.raises(TraceError, match=r"trace\.csv:3: not UTF-8 text"):
        read_csv(p)
