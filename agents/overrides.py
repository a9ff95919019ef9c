"""Checking and reading config values: the fields' checks, the run-length warnings, ``--set``
text and SB3's names for knowfn's fields.

Kept apart from :mod:`agents.config` so the dataclass module holds the fields, their
docstrings and the presets only.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import os
import sys
import types
import typing
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from agents.errors import ConfigError
from agents.schedules import TAU_ONLY
from knowfn.runs.folder import SEED_MAX
from knowfn.suggest import closest

PRECISIONS = ("auto", "bf16", "fp32", "bf16-rounded")
"""``DQNConfig.precision``'s values (``bf16-rounded``: :mod:`agents.rounding`)."""


class RunLengthWarning(UserWarning):
    """A config whose warm-up or schedule is longer than its run (``total_steps``)."""


#: Stable-Baselines3 / RL Zoo hyperparameter names read as knowfn's fields (``--set``,
#: config files, :meth:`DQNConfig.from_dict`).
SB3_ALIASES: dict[str, str] = {
    "learning_rate": "lr", "exploration_fraction": "epsilon_decay_fraction",
    "exploration_initial_eps": "epsilon_start", "exploration_final_eps": "epsilon_end",
    "n_timesteps": "total_steps",
}
#: SB3 names with no knowfn field: what to do instead.
SB3_POINTERS: dict[str, str] = {
    "gradient_steps": "knowfn makes one gradient update every train_freq steps (only "
                      "gradient_steps=1 is accepted); lower train_freq for more updates",
    "tau": "SB3's tau is a soft target update; knowfn copies the target network every "
           "target_update_interval steps (knowfn's tau_* fields are the tutor's probability)",
    "policy": "knowfn picks the network from the observation space (an MLP, or the Nature "
              "CNN for images); drop the key",
    "policy_kwargs": "set the MLP's hidden sizes with mlp_hidden (e.g. mlp_hidden: [256, 256])",
}


def apply_aliases(values: Mapping[str, Any], *, where: str = "") -> dict[str, Any]:
    """``values`` with SB3's names renamed to knowfn's; a ConfigError for an SB3 name knowfn
    has no field for (saying what to do instead) or a name given twice."""
    out: dict[str, Any] = {}
    written: dict[str, str] = {}  # field -> the name it was given under
    for name, value in values.items():
        if name == "gradient_steps" and str(value).strip() in ("1", "1.0"):
            continue  # what knowfn does anyway
        if name in SB3_POINTERS:
            raise ConfigError(f"{where}{name}: {SB3_POINTERS[name]}")
        target = SB3_ALIASES.get(name, name)
        if target in out:
            alias = name if name != target else written[target]
            raise ConfigError(f"{where}{written[target]} and {name} are the same field "
                              f"({alias} is SB3's name for {target}); give it once")
        out[target], written[target] = value, name
    return out


def unknown_fields_message(names: Sequence[str], known: Sequence[str]) -> str:
    """"unknown config field 'lrr' — did you mean 'lr'?; fields are: ..." (SB3's names
    count as known spellings, so ``learning_rat`` suggests ``lr``)."""
    spellings = {**{k: k for k in known}, **SB3_ALIASES}
    parts = []
    for n in names:
        guess = closest(n, list(spellings))
        hint = "" if guess is None else f" — did you mean {guess!r}?" if guess in known else \
            f" — did you mean {guess!r} (SB3's name for {spellings[guess]!r})?"
        if n in SB3_ALIASES:  # (in Python, where only knowfn's names are fields)
            hint = f" — that is SB3's name; knowfn's field is {SB3_ALIASES[n]!r}"
        parts.append(f"{n!r}{hint}")
    return f"unknown config field {', '.join(parts)}; fields are: {', '.join(known)}"


_EXPECTS: dict[str, str] = {
    "bool": "true or false", "int": "an integer (e.g. 1000)", "float": "a float (e.g. 1e-4)",
    "tuple": "integers separated by commas (e.g. 128,128)", "str": "a name",
}


def expects(hint: Any) -> str:
    """What a field of type ``hint`` expects, in words: ``a float (e.g. 1e-4)``."""
    text = str(hint)
    kind = getattr(hint, "__name__", "") if hint in (bool, int, float, str) else \
        next((k for k in ("tuple", "float", "int", "bool", "str") if k in text), "str")
    words = _EXPECTS[kind]
    return f"{words} or none" if "None" in text else words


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
        if hint is int or (text.startswith("int |") and "float" not in text):
            number = float(raw.replace("_", ""))
            if number != int(number):
                raise ValueError(raw)
            return int(number)
        if hint is float or "float" in text:
            value = float(raw)
            if math.isnan(value):
                raise ValueError(raw)
            return value
        if "tuple" in text:
            return tuple(int(x) for x in raw.replace("(", "").replace(")", "").split(",") if x)
        return raw
    except (ValueError, OverflowError):
        raise ConfigError(f"{name} expects {expects(hint)}, got {raw!r}") from None


def parse_assignments(assignments: Sequence[str], hints: Mapping[str, Any],
                      known: Sequence[str]) -> dict[str, Any]:
    """``--set name=value`` strings → field values, each parsed by its field's type
    (``hints``); SB3's names read as knowfn's; one error names the field, what it expects
    (with an example) and what came."""
    if isinstance(assignments, str):  # (its letters would be read as assignments)
        raise ConfigError(f"overrides are a list of 'name=value' strings, got the string "
                          f"{assignments!r}; write [{assignments!r}]")
    changes: dict[str, Any] = {}
    given: dict[str, str] = {}  # field -> the name it was set by (an alias counts as it)
    for text in assignments:
        if not isinstance(text, str):
            raise ConfigError(f"overrides are 'name=value' strings, got {text!r}")
        name, sep, raw = text.partition("=")
        name = name.strip()
        if not sep or not name:
            raise ConfigError(f"--set expects name=value, got {text!r} (e.g. lr=1e-3)")
        for field_name, value in apply_aliases({name: raw.strip()}, where="--set ").items():
            if field_name not in hints:
                raise ConfigError(unknown_fields_message([name], known))
            parsed = parse_value(field_name, hints[field_name], value)
            if field_name in given and changes[field_name] != parsed:
                raise ConfigError(f"--set {given[field_name]}=... and --set {name}=... both set "
                                  f"{field_name}, to {changes[field_name]!r} and {parsed!r}; "
                                  f"give it once")
            given[field_name] = name
            changes[field_name] = parsed
    return changes


def caller_level(skip: Sequence[str]) -> int:
    """``warnings.warn``'s stacklevel for the first caller outside the files ``skip`` (a
    config made by a preset or ``replace`` is warned about at the user's line)."""
    frame, level = sys._getframe(2), 2
    while frame is not None and frame.f_code.co_filename in skip:
        frame, level = frame.f_back, level + 1  # type: ignore[assignment]
    return level


def run_length_problems(c: Any, *, tutored: bool = False) -> list[str]:
    """Why this config's run would not do what its fields say: a warm-up that outlasts the
    run (no gradient update at all), a target network never copied within it, a decay
    that outlasts it (tau or epsilon never reach their end), or one that ends within the
    warm-up (tau's only for a ``tutored`` run: a config alone does not know). Each names the
    field, its value, total_steps and the fix. ``c``: a DQNConfig."""
    t = c.total_steps
    out = []
    if c.learning_starts >= t:
        fix = (f"--set learning_starts={max(1, t // 20):,} (the cpu preset's warm-up is at "
               f"least 1,000 steps), or more --steps"
               if getattr(c, "preset", None) == "cpu" else
               f"set learning_starts below {t:,} (e.g. {max(1, t // 20):,}), or use a preset "
               f"that fits the run (--preset cpu scales to --steps)")
        out.append(f"learning_starts={c.learning_starts:,} is not shorter than the run "
                   f"(total_steps={t:,}): the agent makes no gradient update; {fix}")
    ready = max(c.learning_starts, c.batch_size)  # (the replay must hold one minibatch)
    first_update = -(-ready // c.train_freq) * c.train_freq
    if c.learning_starts < t < first_update:
        why = (f"batch_size={c.batch_size:,}: the replay holds one minibatch only at step "
               f"{c.batch_size:,}" if c.batch_size >= t else
               f"train_freq={c.train_freq:,}: an update comes every {c.train_freq:,} steps")
        out.append(f"{why}, and the first update would come at step {first_update:,}, not "
                   f"within the run (total_steps={t:,}): the agent makes no gradient update; "
                   f"lower it, or more --steps")
    first = -(-c.learning_starts // c.target_update_interval) * c.target_update_interval
    if c.learning_starts < t <= first:
        out.append(f"target_update_interval={c.target_update_interval:,}: the first target "
                   f"copy would come at step {first:,}, not within the run (total_steps="
                   f"{t:,}), so every TD target would come from the initial random network "
                   f"(pre-training's own copies aside); set target_update_interval to at "
                   f"most {t - c.learning_starts:,} (e.g. "
                   f"{max(1, (t - c.learning_starts) // 4):,}: four copies)")
    for kind, schedule in (("epsilon", c.epsilon_schedule), ("tau", c.tau_schedule)):
        steps = getattr(c, f"{kind}_decay_steps")
        if steps is not None and steps > t and schedule != "constant":
            out.append(f"{kind}_decay_steps={steps:,} is longer than the run (total_steps="
                       f"{t:,}): {kind} never reaches {kind}_end={getattr(c, f'{kind}_end')}; "
                       f"set {kind}_decay_steps=none (a fraction of the run, "
                       f"{kind}_decay_fraction) or at most {t:,}")
        elif kind == "epsilon" or tutored:
            out += decay_in_warm_up(c, kind)
    return out


def decay_in_warm_up(c: Any, kind: str) -> list[str]:
    """A decay that ends within the warm-up (``classic`` decays over half of any run, with a
    1,000-step warm-up: a 1,500-step run): epsilon is at its end, or the tutor has stopped
    leading, before the first gradient update, so an untrained network acts. Not for a
    constant schedule, a tutoring gate (``performance``: no decay) or a warm-up that
    outlasts the run (said apart)."""
    d, ls = c.decay_steps(kind), c.learning_starts
    if getattr(c, f"{kind}_schedule") in ("constant", *TAU_ONLY) or ls >= c.total_steps \
            or d > ls:
        return []
    frac = getattr(c, f"{kind}_decay_fraction")
    given = getattr(c, f"{kind}_decay_steps") is not None
    why = (f"epsilon is at {c.epsilon_end} before the first gradient update, so an untrained "
           f"network acts nearly greedily" if kind == "epsilon" else
           "the tutor stops leading before the first gradient update, so an untrained "
           "network acts")
    if given or frac <= 0:
        fix = f"--set {kind}_decay_steps=N above {ls:,}"
    else:
        need = math.ceil((ls + 1) / frac)
        while int(frac * need) <= ls:  # (decay_steps rounds frac × total_steps down)
            need += 1
        fix = f"more --steps (at least {need:,})"
    return [f"{kind}_decay_steps={d:,}{'' if given else f' ({frac:g} of the run)'} is not "
            f"longer than the warm-up (learning_starts={ls:,}): {why}; {fix}, or --set "
            f"learning_starts=N below {d:,}"]


@functools.cache
def _field_types(cls: Any) -> tuple[tuple[str, Any], ...]:
    hints = typing.get_type_hints(cls)
    return tuple((f.name, hints[f.name]) for f in dataclasses.fields(cls))


def of_type(value: Any, want: Any) -> bool:
    """``value`` is of the annotated type: int (not bool), a finite float (an int will do),
    bool, str, ``X | None``, ``tuple[int, ...]`` (a list will do: JSON has no tuples)."""
    if isinstance(want, types.UnionType):
        return any(of_type(value, t) for t in typing.get_args(want))
    if want is type(None):
        return value is None
    if want is bool:
        return isinstance(value, bool)
    if want is int:
        return isinstance(value, numbers.Integral) and not isinstance(value, bool)
    if want is float:
        return (isinstance(value, numbers.Real) and not isinstance(value, bool)
                and math.isfinite(value))
    if want is str:
        return isinstance(value, str)
    if typing.get_origin(want) is tuple:
        return isinstance(value, (tuple, list)) and all(of_type(v, int) for v in value)
    return True  # (a type this check does not know: the range checks below decide)


def _type_words(want: Any) -> str:
    if isinstance(want, types.UnionType):
        return " or ".join(_type_words(t) for t in typing.get_args(want))
    return {bool: "True or False", int: "an integer", float: "a finite number", str: "a string",
            type(None): "None"}.get(want, "a tuple of integers (e.g. (128, 128))")


def _check_types(c: Any) -> None:
    """The first field whose value is not of its annotated type, as a ConfigError: a string
    for a number (``lr="1e-3"``), a float where a count goes (``buffer_size=5e3``,
    ``train_freq=0.5``), NaN or infinity (``max_grad_norm=nan`` would turn clipping off)."""
    cls: Any = type(c)
    for name, want in _field_types(cls):
        value = getattr(c, name)
        if name == "channels_last" or of_type(value, want):
            continue  # (channels_last: older run folders wrote booleans; normalised below)
        fix = ""
        if want in (int, int | None) and isinstance(value, float) and value.is_integer():
            fix = f"; write {int(value)}"
        elif isinstance(value, str):
            fix = "; pass the value itself, not its text (knowfn train --set parses text)"
        raise ConfigError(f"{name} must be {_type_words(want)}, got {value!r} "
                          f"({type(value).__name__}){fix}")


def _plain_numbers(c: Any) -> None:
    """NumPy scalars (``np.int64(3)``, ``np.float32(1e-3)``: what arrays and sweeps hand
    out) become the Python numbers they hold, so that the checks and config.json take them."""
    for f in dataclasses.fields(c):
        value = getattr(c, f.name)
        if isinstance(value, np.generic) and not isinstance(value, (np.str_, np.bytes_)):
            object.__setattr__(c, f.name, value.item())
        elif isinstance(value, (tuple, list)) and any(isinstance(v, np.generic) for v in value):
            object.__setattr__(c, f.name, type(value)(
                v.item() if isinstance(v, np.generic) else v for v in value))


def check_fields(c: Any) -> None:
    """Raise a ConfigError naming the first field of ``c`` (a ``DQNConfig``; not imported:
    it imports this module) whose value is of the wrong type or out of range."""
    _plain_numbers(c)
    _check_types(c)
    if isinstance(c.mlp_hidden, list):  # (a list from JSON or the caller: the field's tuple)
        object.__setattr__(c, "mlp_hidden", tuple(c.mlp_hidden))
    positive = ("total_steps", "buffer_size", "batch_size", "train_freq",
                "target_update_interval", "checkpoint_interval", "log_interval")
    for name in positive:
        if getattr(c, name) <= 0:
            raise ConfigError(f"{name} must be > 0, got {getattr(c, name)!r}")
    if c.total_steps > 10**12:  # (knowfn train --steps's bound: a typo, not a run)
        raise ConfigError(f"total_steps must be at most 10**12, got {c.total_steps!r}")
    if c.buffer_size > 10**15:  # (no machine holds it; past int64 numpy cannot index it)
        raise ConfigError(f"buffer_size must be at most 10**15 transitions, got "
                          f"{c.buffer_size!r}")
    if not (isinstance(c.seed, int) and 0 <= c.seed <= SEED_MAX):
        raise ConfigError(f"seed is an integer from 0 to {SEED_MAX} (2**32 - 1: what "
                          f"Gymnasium's and NumPy's seeding take), got {c.seed!r}")
    for name in ("learning_starts", "epsilon_decay_steps", "tau_decay_steps"):
        if (getattr(c, name) or 0) < 0:
            raise ConfigError(f"{name} must be >= 0, got {getattr(c, name)!r}")
    for name in ("epsilon_start", "epsilon_end", "tau_start", "tau_end", "eval_epsilon"):
        v = getattr(c, name)
        if not 0.0 <= v <= 1.0:
            raise ConfigError(f"{name} is a probability: expected 0..1, got {v!r}")
    for name in ("epsilon_decay_fraction", "tau_decay_fraction"):
        if not 0.0 <= getattr(c, name) <= 1.0:
            raise ConfigError(f"{name} is a share of total_steps: expected 0..1, got "
                              f"{getattr(c, name)!r} (or give {name[:-9]}_steps instead)")
    if not 0.0 <= c.gamma <= 1.0:
        raise ConfigError(f"gamma must be in 0..1, got {c.gamma!r}")
    if not (c.lr > 0 and math.isfinite(c.lr)):
        raise ConfigError(f"lr must be a positive finite number, got {c.lr!r}")
    if c.loss not in ("huber", "mse"):
        raise ConfigError(f"loss must be 'huber' or 'mse', got {c.loss!r}")
    if c.precision not in PRECISIONS:
        raise ConfigError(f"precision must be one of {', '.join(map(repr, PRECISIONS))}, got "
                          f"{c.precision!r}")
    if c.overlap_update not in ("auto", "on", "off"):
        raise ConfigError(f"overlap_update must be 'auto', 'on' or 'off', got "
                          f"{c.overlap_update!r}")
    raw: Any = c.channels_last  # older run folders and --set write booleans
    known = {"true": "on", "false": "off", "True": "on", "False": "off", "auto": "auto",
             "on": "on", "off": "off"}
    cl = ({True: "on", False: "off"}[raw] if isinstance(raw, bool) else
          known.get(raw) if isinstance(raw, str) else None)
    if cl is None:  # (1 or 0.0 are no booleans: refused, not read as on/off)
        raise ConfigError(f"channels_last must be 'auto', 'on' or 'off' (or True/False), got "
                          f"{raw!r}")
    object.__setattr__(c, "channels_last", cl)
    if not 0 <= c.update_threads <= 1024:
        raise ConfigError(f"update_threads must be from 0 (leave torch's setting) to 1024, "
                          f"got {c.update_threads!r} (this machine has {os.cpu_count()} "
                          f"CPUs)")
    if not (c.margin_loss >= 0.0 and c.margin >= 0.0):
        raise ConfigError(f"margin_loss and margin must be >= 0, got {c.margin_loss!r} "
                          f"and {c.margin!r}")
    if not (c.imitation >= 0.0 and math.isfinite(c.imitation)):
        raise ConfigError(f"imitation must be a finite number >= 0, got {c.imitation!r}")
    if c.qfilter is not None and not c.qfilter >= 0.0:
        raise ConfigError(f"qfilter must be >= 0 or None, got {c.qfilter!r}")
    if c.n_step < 1 or c.pretrain_updates < 0:
        raise ConfigError(f"n_step must be >= 1 and pretrain_updates >= 0, got "
                          f"{c.n_step!r} and {c.pretrain_updates!r}")
    if c.imitation_weights not in ("trust", "uniform"):
        raise ConfigError(f"imitation_weights must be 'trust' or 'uniform', got "
                          f"{c.imitation_weights!r}")
    if c.handover not in ("coin", "stretch"):
        raise ConfigError(f"handover must be 'coin' or 'stretch', got {c.handover!r}")
    if c.advise not in ("always", "while_tau"):
        raise ConfigError(f"advise must be 'always' or 'while_tau', got {c.advise!r}")
    if c.huber_delta <= 0 or c.adam_eps <= 0:
        raise ConfigError(f"huber_delta and adam_eps must be > 0, got {c.huber_delta!r} and "
                          f"{c.adam_eps!r}")
    if any(h <= 0 for h in c.mlp_hidden):
        raise ConfigError(f"mlp_hidden lists layer widths, each > 0, got {c.mlp_hidden!r}")
    if c.max_grad_norm is not None and c.max_grad_norm <= 0:
        raise ConfigError(f"max_grad_norm must be > 0 or None, got {c.max_grad_norm!r}")
    if c.batch_size > c.buffer_size:
        raise ConfigError(f"batch_size ({c.batch_size}) exceeds buffer_size "
                          f"({c.buffer_size})")
