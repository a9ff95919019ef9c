"""What a run's knowledge transfer did, from its run folder (torch-free): ``knowfn report``.

The agent writes, in each ``train`` record of metrics.jsonl while imitation is on, the part of
the loss that was imitation (``imitation_share``), the share of the minibatch the tutor had
labelled (``labelled``) and the share of labelled states where the Q-filter stepped aside
(``stepped_aside``); config.json holds the settings. This module turns them into a few lines:
how strongly the tutor was imitated at the start, at the handover (tau reaching 0) and at the
end, so a reader sees whether the supervision kept shaping Q after the tutor stopped acting,
or the agent's own Q-values took over (the Q-filter's share rising).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

#: config.json fields that make up the transfer settings.
FIELDS = ("imitation", "qfilter", "n_step", "pretrain_updates", "handover", "margin_loss")


def summary(config: Mapping[str, Any], records: Sequence[Mapping[str, Any]]) -> list[str]:
    """The report's lines about knowledge transfer (empty when the run had none to show)."""
    settings = {k: config[k] for k in FIELDS if k in config}
    if not settings:
        return []
    lines = ["knowledge transfer: " + ", ".join(f"{k}={v}" for k, v in settings.items())]
    rows = [r for r in records if _finite(r.get("imitation_share"))]
    if not rows:
        if float(settings.get("imitation", 0.0) or 0.0) > 0.0:
            updated = any(int(r.get("updates") or 0) > 0 or _finite(r.get("loss"))
                          for r in records)
            lines.append("  no imitation recorded (no update had a labelled state)" if updated
                         else "  no imitation recorded: no train record after the first "
                              "update (one is written every log_interval steps)")
        return lines
    handover = int(config.get("tau_decay_steps", 0) or 0)
    if len(rows) < 3:  # first and last tenth would be the same record(s): say so
        phases = [(f"whole run ({len(rows)} log record{'s' if len(rows) > 1 else ''})", rows)]
    else:
        phases = [("first 10% of the log records", rows[: max(1, len(rows) // 10)]),
                  ("around the handover (tau = 0)",
                   [r for r in rows if abs(float(r["step"]) - handover) <= _window(rows)]),
                  ("last 10%", rows[-max(1, len(rows) // 10):])]
    lines.append(f"  {'':34} {'loss from imitation':>20} {'labelled':>9} "
                 f"{'Q-filter aside':>15}")
    for name, part in phases:
        if part:
            lines.append(f"  {name:34} {_mean(part, 'imitation_share'):>19.0%} "
                         f"{_mean(part, 'labelled'):>9.0%} {_mean(part, 'stepped_aside'):>15.0%}")
    return lines


def _window(rows: Sequence[Mapping[str, Any]]) -> float:
    steps = [float(r["step"]) for r in rows]
    return max(1.0, (max(steps) - min(steps)) / 20) if len(steps) > 1 else 1.0


def _mean(rows: Sequence[Mapping[str, Any]], key: str) -> float:
    values = [float(r[key]) for r in rows if _finite(r.get(key))]
    return sum(values) / len(values) if values else math.nan


def _finite(value: Any) -> bool:
    return isinstance(value, int | float) and math.isfinite(value)
