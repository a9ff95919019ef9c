"""Test-wide settings: one torch thread per worker (tests run as 2 xdist workers on 2 cores)."""

from __future__ import annotations

import atexit
import os
import shutil
import signal
import tempfile
from collections.abc import Iterator

import pytest

os.environ.setdefault("OMP_NUM_THREADS", "1")
# One scratch folder per test process, removed when it exits: agents.speed caches measured
# choices per machine (tests start from an empty cache of their own, never the user's), and
# every SB3 learn() makes a log folder (SB3_LOGDIR, else a new /tmp/SB3-<time> each call).
_SCRATCH = tempfile.mkdtemp(prefix="knowfn-test-")
atexit.register(shutil.rmtree, _SCRATCH, ignore_errors=True)
os.environ["KNOWFN_CACHE_DIR"] = os.path.join(_SCRATCH, "cache")
os.environ["SB3_LOGDIR"] = os.path.join(_SCRATCH, "sb3")
os.environ.setdefault("MKL_NUM_THREADS", "1")

try:  # torch is only needed by the agent tests; the knowfn core never imports it
    import torch

    torch.set_num_threads(1)
    torch.set_num_interop_threads(1)
except ImportError:  # pragma: no cover
    pass


@pytest.fixture
def ctrl_c_raises() -> Iterator[None]:
    """Ctrl-C raises KeyboardInterrupt in this test, as in a terminal: a process a shell
    starts in the background (``make test &``, ``nohup``, some CI runners) begins with SIGINT
    ignored, and then neither a SIGINT nor ``_thread.interrupt_main`` arrives at all."""
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, before)
