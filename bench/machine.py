"""The CPU model every benchmark prints beside its numbers (these machines come in two CPU
families, and a figure without its CPU cannot be compared)."""

from __future__ import annotations

import platform
from pathlib import Path


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown CPU"


def scratch_dir(prefix: str) -> Path:
    """A scratch folder (a ``--dry-run``'s derived files), removed when the process exits."""
    import atexit
    import shutil
    import tempfile

    where = tempfile.mkdtemp(prefix=prefix)
    atexit.register(shutil.rmtree, where, ignore_errors=True)
    return Path(where)
