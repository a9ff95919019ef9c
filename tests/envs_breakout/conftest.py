"""Real Breakout frames for every test in this folder, recorded once per test session."""

from __future__ import annotations

import pytest

from tests.envs_breakout.recording import Record, record_game


@pytest.fixture(scope="session")
def game() -> list[Record]:
    """One whole deterministic game (≈1,900 steps, ≈1.5 s to record)."""
    return record_game(seed=0)
