"""Trace generators (seeded, shaped as named) and CSV replay with clear FILE:LINE errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from envs_autoscale import make_env, read_csv
from envs_autoscale.traces import DAY, TraceError, bursty, diurnal, flash_crowd, ramp, steady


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
    p = _write(tmp_path, "timestamp,requests\n0,300\n10,300\n30,600\n75,1200\n")
    t = read_csv(p, scale=2.0, start_hour=5)
    assert t.rates.tolist() == [40.0, 40.0, 80.0] and t.start_hour == 5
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
    ("timestamp,requests\n0,10\n60,1\n30,1\n", "4", "increasing time"),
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
