"""Checkpoint files: one torch file per checkpoint, written atomically, read with
``torch.load(weights_only=True)`` (no pickle of arbitrary objects, ever).

A state (``DQN.state_dict()``) mixes module state dicts, tensors, numpy arrays and JSON values.
The file holds ``{"knowfn_checkpoint": 1, "modules": {...}, "tensors": [...], "meta": JSON}``:
numpy arrays become tensors (zero-copy), everything else goes through JSON (so NumPy's 128-bit
RNG states and the tutor's counters survive exactly). Writing goes to ``NAME.tmp`` in the same
folder, fsync, then ``os.replace`` — a crash leaves the previous checkpoint intact.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents.errors import CheckpointError

MAGIC = "knowfn_checkpoint"
VERSION = 1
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
    """Write ``state`` to ``path`` atomically (temp file + fsync + rename)."""
    p = Path(path)
    tensors: list[torch.Tensor] = []
    rest = {k: v for k, v in state.items() if k not in MODULE_KEYS}
    payload = {
        MAGIC: VERSION,
        "modules": {k: state[k] for k in MODULE_KEYS if k in state},
        "meta": json.dumps(_encode(rest, tensors)),
        "tensors": tensors,
    }
    tmp = p.with_name(p.name + ".tmp")
    try:
        with open(tmp, "wb") as f:
            torch.save(payload, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, p)
    finally:
        if tmp.exists():
            tmp.unlink()


def load(path: str | Path, *, mmap: bool = True) -> dict[str, Any]:
    """Read a checkpoint written by :func:`save`; a damaged file is a CheckpointError that
    names it. ``mmap`` maps big arrays (replay) lazily instead of reading them at once."""
    p = Path(path)
    if not p.is_file():
        raise CheckpointError(f"{p}: no checkpoint there")
    try:
        payload = torch.load(p, map_location="cpu", weights_only=True, mmap=mmap)
    except Exception as exc:  # noqa: BLE001 - any failure to read is the same user problem
        raise CheckpointError(
            f"{p}: cannot read this checkpoint ({type(exc).__name__}: {exc}). It is truncated "
            f"or corrupted (a crash while copying it?); delete it to retrain from the start, or "
            f"restore a copy") from None
    if not isinstance(payload, dict) or payload.get(MAGIC) != VERSION:
        found = payload.get(MAGIC) if isinstance(payload, dict) else type(payload).__name__
        raise CheckpointError(f"{p}: not a knowfn checkpoint of version {VERSION} "
                              f"(found {found!r})")
    try:
        state: dict[str, Any] = _decode(json.loads(payload["meta"]), list(payload["tensors"]))
        state.update(payload["modules"])
    except (KeyError, ValueError, IndexError, TypeError) as exc:
        raise CheckpointError(f"{p}: checkpoint contents are damaged ({exc})") from None
    return state
