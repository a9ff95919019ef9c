"""The one way knowfn replaces a file: write a temp file beside it, fsync, ``os.replace``.

A reader (or a crash, a ``kill -9``, a power loss) then sees the old file or the new one,
never half of one: ``os.replace`` is atomic on POSIX and Windows within one file system, which
is why the temp file lives in the same folder. The data is fsynced before the rename, so a
power loss cannot leave the *new name* pointing at blocks that were never written (ext4
without ``auto_da_alloc``, XFS). The folder itself is not fsynced: after a power loss the
rename may be lost, which leaves the previous file, intact.

:func:`atomic_file` is the primitive (a binary file object to stream into: checkpoints hash
what they write as they go, see :mod:`agents.checkpoint`); :func:`atomic_write` writes a
``str`` or ``bytes`` through it. The temp file is ``NAME.tmp`` (the run folder's preflight
checks that name, and a leftover from a kill is overwritten by the next write), or
``NAME.tmp<pid>`` with ``unique=True`` where several processes may write the same file at
once (a cache shared by concurrent runs).

This module imports nothing of knowfn: anything may use it.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

TMP_SUFFIX = ".tmp"
"""What :func:`atomic_file` appends to a file's name for its temp file."""


def temp_path(path: str | Path, *, unique: bool = False) -> Path:
    """The temp file :func:`atomic_file` writes before renaming it to ``path``."""
    p = Path(path)
    return p.with_name(p.name + TMP_SUFFIX + (str(os.getpid()) if unique else ""))


@contextlib.contextmanager
def atomic_file(path: str | Path, *, unique: bool = False,
                fsync: bool = True) -> Iterator[BinaryIO]:
    """A binary file that replaces ``path`` when the ``with`` block ends without an error.

    On an error (or a KeyboardInterrupt) inside the block, ``path`` is left as it was and the
    temp file is removed. ``fsync=False`` skips the fsync (for files that are cheap to lose,
    never for a run's records)."""
    tmp = temp_path(path, unique=unique)
    try:
        handle = open(tmp, "wb")  # noqa: SIM115 - (closed by the with below)
    except OSError as exc:  # (name the file asked for, not its temp file)
        raise OSError(exc.errno, exc.strerror, str(path)) from None
    try:
        with handle as f:
            yield f
            f.flush()
            if fsync:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        if exc.filename not in (None, str(tmp)):
            raise  # (about another file, named already)
        # A failed write, flush or fsync (a full disk) names no file: name the one asked for
        raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from exc
    finally:
        if tmp.is_file():  # only when something failed before the rename
            with contextlib.suppress(OSError):
                tmp.unlink()


def atomic_write(path: str | Path, data: str | bytes, *, unique: bool = False,
                 fsync: bool = True, encoding: str = "utf-8") -> None:
    """Replace ``path`` with ``data`` (text is encoded with ``encoding``) atomically."""
    raw = data.encode(encoding) if isinstance(data, str) else data
    with atomic_file(path, unique=unique, fsync=fsync) as f:
        f.write(raw)


def unwritable_reason(folder: str | Path) -> str | None:
    """Why new files cannot be created in ``folder`` (None: they can).

    ``os.access`` answers from permission bits, which root ignores and which miss read-only
    mounts, so a real test file is created and removed as well."""
    if not os.access(folder, os.W_OK | os.X_OK):
        try:  # (os.access is False on a read-only mount too: say which)
            if os.statvfs(folder).f_flag & os.ST_RDONLY:
                return "read-only file system"
        except (OSError, AttributeError):
            pass
        return "permission denied"
    try:
        fd, name = tempfile.mkstemp(dir=folder, prefix=".knowfn-write-test-")
        os.close(fd)
        os.unlink(name)
    except OSError as exc:
        return exc.strerror or str(exc)
    return None
