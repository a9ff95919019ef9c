"""When a run folder may be resumed with the settings given now: the resume-compatibility rule.

A run is an experiment: an env (and its keywords), the rules (by sha256), and everything the
learning algorithm computes *in exact arithmetic* — every hyperparameter, the seed, and the
order of work. Two settings name the same run when they describe the same experiment; a
resume continues the experiment, so it is refused only when an identity field changed.

Fields that may change on resume (:data:`RESUMABLE_FIELDS`) are of three kinds:

* **bookkeeping** (:data:`BOOKKEEPING_FIELDS`): what is recorded, not what is learned —
  ``total_steps`` (a run may grow), ``log_interval`` (how often a ``train`` record is
  written), ``checkpoint_replay`` (whether a checkpoint holds the replay buffer: it decides
  how much a *future* resume can restore), ``eval_epsilon`` (used by ``knowfn eval`` only)
  and ``preset`` (a label). Changing them leaves the learned numbers identical.
* **schedule** (:data:`SCHEDULE_FIELDS`): ``checkpoint_interval``. With the sequential loop
  (``overlap_update="off"``) it is bookkeeping; with the overlapped schedule a checkpoint
  finishes the update in flight early (its weights must be saved), so acting catches up
  there, and the checkpoints' places are part of the order of work. A resume may change it
  (a run must be able to checkpoint more often), logged with a note that the run then no
  longer equals an uninterrupted one.
* **arithmetic** (:data:`ARITHMETIC_FIELDS`): how this machine carries out the same
  arithmetic — ``update_threads``, ``fused_adam``, ``flush_denormal``, ``channels_last`` and
  ``precision``. They can move float rounding (a thread count changes the order of a sum,
  bf16 autocast rounds the update's matrix products) but not the algorithm. They cannot be
  part of a run's identity because the same config already resolves them differently on
  different machines: ``precision="auto"`` is bf16 on a CPU with native bf16 and fp32
  elsewhere, ``channels_last="auto"`` is measured per machine. Resuming an ``auto`` run on
  another machine has always been allowed; refusing an explicit ``--set precision=fp32``
  while allowing that would protect nothing. A resume that changes one of them is logged
  with a note that the run will no longer equal an uninterrupted one bit for bit. (A
  changed ``fused_adam`` is recorded but has no effect on a resumed agent: torch's
  ``Adam.load_state_dict`` restores the checkpoint's ``fused`` flag with its state.)

Not resumable, although the config groups it with speed: ``overlap_update``. The overlapped
schedule acts with weights one update older than the sequential loop does, so "off" and the
overlapped schedule are different algorithms (whether the overlapped update is forked or
in-process is not in the config and gives the same numbers). Everything else — ``lr``,
``seed``, ``gamma``, the network, the schedules, ``advise``, ``use_masks``, the margin loss —
is the experiment itself.

The settings a run folder records (``run.json``'s ``settings``) are :func:`settings`: env,
env keywords, the rules' sha256 and the config without ``total_steps``. This module knows
config fields only by name, so it serves any agent's config dict.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

from knowfn.runs.folder import RunError

BOOKKEEPING_FIELDS: frozenset[str] = frozenset({
    "total_steps", "log_interval", "checkpoint_replay", "eval_epsilon", "preset",
})
"""Config fields that change what a run records, never what it learns."""
SCHEDULE_FIELDS: frozenset[str] = frozenset({"checkpoint_interval"})
"""Config fields that place work the overlapped schedule finishes early (see above)."""
ARITHMETIC_FIELDS: frozenset[str] = frozenset({
    "update_threads", "fused_adam", "flush_denormal", "channels_last", "precision",
})
"""Config fields that change how the same arithmetic is carried out (float rounding at most)."""
RESUMABLE_FIELDS: frozenset[str] = BOOKKEEPING_FIELDS | SCHEDULE_FIELDS | ARITHMETIC_FIELDS
"""Config fields a resumed run may change (see the module docstring)."""


@dataclass(frozen=True, slots=True)
class Change:
    """A resumable config field whose value differs from the run folder's."""

    field: str
    old: Any
    new: Any

    @property
    def arithmetic(self) -> bool:
        """Whether the change may move float rounding (see :data:`ARITHMETIC_FIELDS`)."""
        return self.field in ARITHMETIC_FIELDS

    @property
    def note(self) -> str:
        """What the change means for the run's numbers, for the resume's log line."""
        if self.arithmetic:
            return " (a speed setting: float rounding may now differ from an uninterrupted run)"
        if self.field in SCHEDULE_FIELDS:
            return (" (unless overlap_update=off, a checkpoint finishes the update in flight "
                    "early: the numbers now differ from an uninterrupted run's)")
        return ""

    def to_json(self) -> dict[str, Any]:
        return {"field": self.field, "from": self.old, "to": self.new}


def settings(env_name: str, env_kwargs: Mapping[str, Any], rules_sha256: str | None,
             config: Mapping[str, Any], env_sha256: str | None = None) -> dict[str, Any]:
    """The settings a run folder records, from a config dict (``DQNConfig.to_dict()``);
    ``env_sha256``: the hash of a file the env reads (an autoscale CSV trace), recorded only
    for such envs, so that a resume on an edited trace is refused like one on edited rules."""
    cfg = dict(config)
    cfg.pop("total_steps", None)
    out = {"env": env_name, "env_kwargs": dict(env_kwargs), "rules_sha256": rules_sha256,
           "config": cfg}
    if env_sha256 is not None:
        out["env_sha256"] = env_sha256
    return out


def with_new_fields(recorded: Mapping[str, Any], defaults: Mapping[str, Any],
                    log: Callable[[str], None]) -> dict[str, Any]:
    """Settings of a run folder written before some config fields existed: those fields take
    their ``defaults`` (which is what the older code did), so the run can still be resumed."""
    out = dict(recorded)
    cfg = out.get("config")
    if isinstance(cfg, dict):
        missing = sorted(set(defaults) - set(cfg) - {"total_steps"})
        if missing:
            log(f"this run folder predates config fields {', '.join(missing)}; "
                f"they take their defaults")
            out["config"] = {**{k: defaults[k] for k in missing}, **cfg}
    return out


def check_resumable(where: str, recorded: Mapping[str, Any],
                    now: Mapping[str, Any]) -> list[Change]:
    """The resumable config fields that changed between the run folder's settings
    (``recorded``) and the settings given ``now``; a :class:`RunError` naming the first
    settings that may not change, when any did (``where``: the folder, for the message)."""
    refused = [(key, recorded.get(key), now.get(key))
               for key in sorted((set(recorded) | set(now)) - {"config"})
               if recorded.get(key) != now.get(key)
               and not (key == "env_sha256" and key not in recorded)]  # (recorded before
    # trace hashes were: not checked)
    changes, config_refused = config_changes(recorded.get("config") or {},
                                             now.get("config") or {})
    refused += config_refused
    if refused:
        rules = ("; the rules are not those it was trained with: give the original file with "
                 "--rules, or, where the run's own copy was used (no --rules), restore that "
                 "copy in the run folder" if any(r[0] == "rules_sha256" for r in refused)
                 else "")
        raise RunError(f"{where} holds a different run ({differences(refused, 'now')}){rules}; "
                       f"use another --out, or --force to overwrite it (only bookkeeping and "
                       f"speed fields such as log_interval or update_threads may change on "
                       f"resume)")
    return changes


def config_changes(old: Mapping[str, Any], new: Mapping[str, Any]
                   ) -> tuple[list[Change], list[tuple[str, Any, Any]]]:
    """The config fields that differ between ``old`` (a run's) and ``new``: those that may
    change on resume (:data:`RESUMABLE_FIELDS`), and the others as ``(field, old, new)``."""
    changes: list[Change] = []
    refused: list[tuple[str, Any, Any]] = []
    for key in sorted(set(old) | set(new)):
        if old.get(key) == new.get(key):
            continue
        if key in RESUMABLE_FIELDS:
            changes.append(Change(key, old.get(key), new.get(key)))
        else:
            refused.append((key, old.get(key), new.get(key)))
    return changes, refused


def differences(refused: list[tuple[str, Any, Any]], here: str) -> str:
    """``field: old there, new <here>; ...`` for a message (the first four)."""
    parts = [f"{k}: {a!r} there, {b!r} {here}" for k, a, b in refused[:4]]
    return "; ".join(parts) + ("; ..." if len(refused) > 4 else "")
