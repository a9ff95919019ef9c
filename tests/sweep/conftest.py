"""Tiny CartPole sweep files for the sweep tests (a few hundred steps per run)."""

from __future__ import annotations

import argparse
from pathlib import Path

import pytest

from knowfn.commands import sweep as sweep_cmd

ROOT = Path(__file__).resolve().parents[2]

TINY = f"""\
knowfn-sweep: 1
name: tiny
env: CartPole-v1
steps: 600
seeds: 2
preset: classic
set:
  learning_starts: 200
  log_interval: 100
  checkpoint_interval: 200
  buffer_size: 1000
variants:
  - name: plain
    tutor: false
  - name: tutor
    rules: {ROOT / "rules" / "cartpole.yaml"}
    set: {{tau_decay_steps: 300}}
evaluation:
  episodes: 1
  no_masks: false
  tutor_alone: false
"""


@pytest.fixture
def tiny_spec(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.yaml"
    path.write_text(TINY)
    return path


def run_command(*argv: str) -> int:
    """``knowfn sweep ARGV`` through the command module (cli.py registers it)."""
    parser = argparse.ArgumentParser()
    sweep_cmd.add_arguments(parser)
    return sweep_cmd.run(parser.parse_args(list(argv)))
