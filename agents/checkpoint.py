"""Checkpoint files: one torch file per checkpoint, written atomically, read with
``torch.load(weights_only=True)`` (no pickle of arbitrary objects, ever).

A state (``DQN.state_dict()``) mixes module state dicts, tensors, numpy arrays and JSON values.
The file holds ``{"knowfn_checkpoint": 1, "modules": {...}, "tensors": [...], "meta": JSON}``:
numpy arrays become tensors (zero-copy), everything else goes through JSON (so NumPy's 128-bit
RNG states and the tutor's counters survive exactly). Writing goes through
:func:`knowfn.runs.atomic_file` (``NAME.tmp`` in the same folder, fsync, then ``os.replace``),
streamed, so the hash below is computed on the way — a crash leaves the previous checkpoint
intact.

Integrity: the file ends with a fixed 80-byte trailer, ``\nknowfn-sha256 <64 hex digits>\n``,
the sha256 of every byte before it (zip headers, pickle bytecode and tensor data alike).
:func:`load` hashes the file (in 1 MiB chunks) and compares *before* torch ever parses it, so
every damaged byte is caught: a flipped exponent in a weight would otherwise load silently
under ``weights_only=True``, and a flipped zip or pickle byte would give a confusing error or a
wrong value. torch's zip reader ignores bytes after the archive, so the trailer costs nothing
at load time beyond the hash. The hash is computed while saving (no second read) and costs
one sequential read when loading: sha256 runs at ~160 MB/s on a CPU without SHA extensions
(measured: +0.6 s per 100 MB, on save and on load, on the 2-core CI machine) and at 1-2 GB/s
with them; the 1M-frame Breakout replay (10 GiB) therefore adds seconds to a minute per
checkpoint, taken every 50,000 steps.
Version-1 files (no trailer, written by older knowfn) still load, unverified.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import IO, Any, cast

import numpy as np
import torch

from agents.errors import CheckpointError
from knowfn.runs.atomic import atomic_file

MAGIC = "knowfn_checkpoint"
VERSION = 2
LEGACY_VERSIONS = (1,)
TRAILER_PREFIX = b"\nknowfn-sha256 "
TRAILER_LEN = len(TRAILER_PREFIX) + 64 + 1
_CHUNK = 1 << 20
_HEX = frozenset(b"0123456789abcdef")
MODULE_KEYS = ("q_net", "target_net", "act_net", "optimizer", "torch_rng")


def _encode(obj: Any, tensors: list[torch.Tensor]) -> Any:
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind in "biuf":
            tensors.append(torch.from_numpy(np.ascontiguousarray(obj)))
            return {"__tensor__": len(tensors) - 1, "numpy": True}
        return {"__array__": obj.tolist(), "dtype": str(obj.dtype)}
    if isinstance(obj, torch.Tensor):
        tensors.append(obj.detach().cpu())
        return {"__tensor__": len(tensors) - 1, "numpy": False}
    if isinstance(obj, Mapping):
        return {str(k): _encode(v, tensors) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_encode(v, tensors) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def _decode(obj: Any, tensors: list[torch.Tensor]) -> Any:
    if isinstance(obj, dict):
        if "__tensor__" in obj:
            t = tensors[int(obj["__tensor__"])]
            return t.numpy() if obj.get("numpy") else t
        if "__array__" in obj:
            return np.asarray(obj["__array__"], dtype=obj["dtype"])
        return {k: _decode(v, tensors) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_decode(v, tensors) for v in obj]
    return obj


def save(path: str | Path, state: Mapping[str, Any]) -> None:
    """Write ``state`` to ``path`` atomically (:func:`knowfn.runs.atomic_file`)."""
    p = Path(path)
    if p.is_dir():
        raise CheckpointError(f"save({str(path)!r}): that is a folder; give a file name, e.g. "
                              f"{str(p / 'agent.pt')!r}")
    if not p.parent.is_dir():
        raise CheckpointError(f"save({str(path)!r}): the folder {str(p.parent)!r} does not "
                              f"exist; create it first (nothing was written)")
    tensors: list[torch.Tensor] = []
    rest = {k: v for k, v in state.items() if k not in MODULE_KEYS}
    payload = {
        MAGIC: VERSION,
        "modules": {k: state[k] for k in MODULE_KEYS if k in state},
        "meta": json.dumps(_encode(rest, tensors)),
        "tensors": tensors,
    }
    with atomic_file(p) as f:
        hashing = _HashingWriter(f)
        try:
            torch.save(payload, cast(IO[bytes], hashing))
        except RuntimeError:
            # torch's zip writer turns whatever our write() raised (Ctrl-C, a full disk)
            # into "RuntimeError: [enforce fail at inline_container.cc...]": raise the cause
            if hashing.error is not None:
                raise hashing.error from None
            raise
        f.write(TRAILER_PREFIX + hashing.digest.hexdigest().encode("ascii") + b"\n")


class _HashingWriter:
    """A write-only file object that hashes what passes through it (no second read)."""

    def __init__(self, f: Any) -> None:
        self.f = f
        self.digest = hashlib.sha256()
        self.error: BaseException | None = None
        """What a write or flush raised (torch.save reports it as its own RuntimeError)."""

    def write(self, data: Any) -> int:
        try:
            self.digest.update(data)
            n: int = self.f.write(data)
        except BaseException as exc:
            self.error = exc
            raise
        return n

    def flush(self) -> None:
        try:
            self.f.flush()
        except BaseException as exc:
            self.error = exc
            raise


def _damaged(p: Path, why: str) -> CheckpointError:
    return CheckpointError(
        f"{p}: the checkpoint is damaged ({why}); it cannot be used. Restore an earlier copy "
        f"of it, or retrain (knowfn train ... --force)")


def verify(path: str | Path) -> bool:
    """Check the file's sha256 trailer: True when verified, False for an unverified legacy
    (version-1) file without one; a mismatch is a :class:`CheckpointError`."""
    p = Path(path)
    size = p.stat().st_size
    with open(p, "rb") as f:
        if size >= TRAILER_LEN:
            f.seek(size - TRAILER_LEN)
            trailer = f.read(TRAILER_LEN)
        else:
            trailer = b""
        hexdigest = trailer[len(TRAILER_PREFIX):-1]
        if not (trailer.startswith(TRAILER_PREFIX) and trailer.endswith(b"\n")
                and len(hexdigest) == 64 and set(hexdigest) <= _HEX):
            return False
        f.seek(0)
        digest, left = hashlib.sha256(), size - TRAILER_LEN
        while left > 0:
            chunk = f.read(min(_CHUNK, left))
            if not chunk:
                raise _damaged(p, "the file ends early")
            digest.update(chunk)
            left -= len(chunk)
    if digest.hexdigest().encode("ascii") != hexdigest:
        raise _damaged(p, "its sha256 does not match the one written with it: a disk error, "
                          "an edit or an incomplete copy")
    return True


def load(path: str | Path, *, mmap: bool = True) -> dict[str, Any]:
    """Read a checkpoint written by :func:`save`; a damaged file is a CheckpointError that
    names it. ``mmap`` maps big arrays (replay) lazily instead of reading them at once."""
    p = Path(path)
    if p.exists() and not p.is_file():
        raise CheckpointError(f"{p}: expected a checkpoint file, found a folder or special "
                              f"file; move it away (knowfn never deletes it)")
    if not p.is_file():
        raise CheckpointError(f"{p}: no checkpoint there")
    try:
        verified = verify(p)
    except OSError as exc:
        raise CheckpointError(f"{p}: cannot read this checkpoint ({exc.strerror or exc})"
                              ) from None
    try:
        payload = torch.load(p, map_location="cpu", weights_only=True, mmap=mmap)
    except Exception as exc:  # noqa: BLE001 - any failure to read is the same user problem
        why = f"{type(exc).__name__}: {exc}".splitlines()[0]
        if len(why) > 200:  # (cut at a word, and say so)
            why = why[:200].rsplit(" ", 1)[0] + " …"
        raise _damaged(p, f"unreadable: {why}; truncated or corrupted") from None
    found = payload.get(MAGIC) if isinstance(payload, dict) else type(payload).__name__
    if not isinstance(payload, dict) or found not in (VERSION, *LEGACY_VERSIONS):
        raise CheckpointError(f"{p}: not a knowfn checkpoint of version {VERSION} "
                              f"(found {found!r})")
    if found == VERSION and not verified:
        raise _damaged(p, "its sha256 trailer is missing or garbled")
    try:
        state: dict[str, Any] = _decode(json.loads(payload["meta"]), list(payload["tensors"]))
        state.update(payload["modules"])
    except (KeyError, ValueError, IndexError, TypeError) as exc:
        raise _damaged(p, f"contents: {exc}") from None
    return state
