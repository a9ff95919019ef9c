"""Reading config values written as text: ``--set name=value`` and field-name errors.

Kept apart from :mod:`agents.config` so the dataclass module holds the fields, their
docstrings and the presets only.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from agents.errors import ConfigError
from knowfn.suggest import did_you_mean


def unknown_fields_message(names: Sequence[str], known: Sequence[str]) -> str:
    """"unknown config field 'lrr' — did you mean 'lr'?; fields are: ..."."""
    parts = [f"{n!r}{did_you_mean(n, known)}" for n in names]
    return f"unknown config field {', '.join(parts)}; fields are: {', '.join(known)}"


def parse_value(name: str, hint: Any, raw: str) -> Any:
    """``raw`` as a value of the field's type ``hint`` (bool, int, float, int tuples, str,
    ``None`` where the field allows it)."""
    text = str(hint)
    try:
        if raw.lower() in ("none", "null") and "None" in text:
            return None
        if hint is bool:
            if raw.lower() in ("1", "true", "yes", "on"):
                return True
            if raw.lower() in ("0", "false", "no", "off"):
                return False
            raise ValueError(raw)
        if hint is int:
            return int(float(raw)) if "e" in raw.lower() else int(raw)
        if hint is float or "float" in text:
            return float(raw)
        if "tuple" in text:
            return tuple(int(x) for x in raw.replace("(", "").replace(")", "").split(",") if x)
        return raw
    except ValueError:
        raise ConfigError(f"--set {name}={raw}: expected a value of type {text}") from None
