"""Bit-identical results: short seeded runs (CartPole with a tutor, a CNN three ways, Breakout
with the paper's rules) equal the numbers recorded before the agent was split into loop,
learner, updater and tutoring (``reference_runs.py`` says how they were recorded)."""

from __future__ import annotations

import json
from typing import Any

import pytest

from agents import overlap
from tests.agents import reference_runs as ref

RECORD: dict[str, Any] = json.loads(ref.RECORD.read_text())


@pytest.fixture(autouse=True)
def _same_machine() -> None:
    if RECORD["machine"] != ref.machine():
        pytest.skip("the reference numbers were recorded on another CPU or torch version")


@pytest.mark.parametrize("name", sorted(ref.RUNS))
def test_a_seeded_run_equals_its_recorded_numbers(name: str) -> None:
    if name.endswith("forked") and not overlap.available():
        pytest.skip("needs the fork start method")
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        got = json.loads(json.dumps(ref.RUNS[name]()))
    finally:
        torch.set_num_threads(threads)
    want = RECORD["runs"][name]
    assert got["updates"] == want["updates"] > 0
    for key in sorted(want):  # one field at a time: the first that differs is named
        assert json.dumps(got[key], sort_keys=True) == json.dumps(want[key], sort_keys=True), key
    assert sorted(got) == sorted(want)
