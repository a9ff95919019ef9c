"""Test-wide settings: one torch thread per worker (tests run as 2 xdist workers on 2 cores)."""

from __future__ import annotations

import os
import tempfile

os.environ.setdefault("OMP_NUM_THREADS", "1")
# agents.speed caches measured choices per machine: tests start from an empty cache of
# their own, never the user's
os.environ["KNOWFN_CACHE_DIR"] = tempfile.mkdtemp(prefix="knowfn-test-cache-")
os.environ.setdefault("MKL_NUM_THREADS", "1")

try:  # torch is only needed by the agent tests; the knowfn core never imports it
    import torch

    torch.set_num_threads(1)
    torch.set_num_interop_threads(1)
except ImportError:  # pragma: no cover
    pass
