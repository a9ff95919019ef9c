"""Bit-identical results: short seeded runs (CartPole with a tutor, a CNN three ways, Breakout
with the paper's rules) equal the numbers recorded for this machine kind — first before the
agent was split into loop, learner, updater and tutoring (``reference_runs.py`` says how they
were recorded). On a machine kind without a record, each run is compared with a second run
of itself instead (seeded runs are reproducible), and the overlapped schedule's forked and
in-process runs with each other: what holds on every CPU."""

from __future__ import annotations

import json
from typing import Any

import pytest

from tests.agents import reference_runs as ref

RECORDED: dict[str, Any] | None = ref.load_record()["machines"].get(ref.machine())


def _same(got: dict[str, Any], want: dict[str, Any]) -> None:
    assert got["updates"] == want["updates"] > 0
    for key in sorted(want):  # one field at a time: the first that differs is named
        assert json.dumps(got[key], sort_keys=True) == json.dumps(want[key], sort_keys=True), key
    assert sorted(got) == sorted(want)


@pytest.mark.parametrize("name", sorted(ref.RUNS))
def test_a_seeded_run_equals_its_recorded_numbers(name: str) -> None:
    got = ref.run_one(name)
    _same(got, RECORDED["runs"][name] if RECORDED is not None else ref.run_one(name))


def test_the_overlapped_schedule_gives_the_same_numbers_forked_and_in_process() -> None:
    forked = ref.run_one("images_forked")
    _same(ref.run_one("images_lagged_in_process"), forked)
    sequential = ref.run_one("images_sequential")  # a different schedule: different numbers
    assert sequential["updates"] == forked["updates"]
    assert sequential["q_net"] != forked["q_net"]
