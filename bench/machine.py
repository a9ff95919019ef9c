"""The CPU model every benchmark prints beside its numbers (these machines come in two CPU
families, and a figure without its CPU cannot be compared)."""

from __future__ import annotations

import platform
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def cpu_ms(fn: Callable[[], Any], calls: int, blocks: int) -> list[float]:
    """Milliseconds of this process's CPU per call of ``fn``, one figure per block of
    ``calls`` (after two warm-up calls): with one torch thread, the call's own work whatever
    else the machine runs."""
    fn()
    fn()
    out = []
    for _ in range(blocks):
        start = time.process_time()
        for _ in range(calls):
            fn()
        out.append((time.process_time() - start) / calls * 1e3)
    return out


def scratch_dir(prefix: str) -> Path:
    """A scratch folder (a ``--dry-run``'s derived files), removed when the process exits."""
    import atexit
    import shutil
    import tempfile

    where = tempfile.mkdtemp(prefix=prefix)
    atexit.register(shutil.rmtree, where, ignore_errors=True)
    return Path(where)
