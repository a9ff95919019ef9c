"""`knowfn config show`: a preset as YAML; and the reader of ``knowfn train --config FILE``.

A config file is a YAML (or JSON: a run's own ``config.json``) mapping of ``DQNConfig``
fields, as RL Zoo's hyperparameter files are; SB3's names (``learning_rate``,
``exploration_fraction``, ``exploration_final_eps``...) are read as knowfn's. It is validated
with a pydantic model built from the dataclass's fields (``extra="forbid"``), read by the rule
files' position-aware reader (:func:`knowfn.rules.loader.read_text_document`), so every
problem is one ``FILE:LINE:COL`` line that says what was expected, what came and the fix.
What ``knowfn config show`` prints loads back unchanged (``tests/agents/test_config_files.py``).
"""

from __future__ import annotations

import argparse
import typing
import warnings
from pathlib import Path
from typing import Any

from knowfn.commands import _args

HELP = "print a config preset as YAML (edit it, then knowfn train --config FILE.yaml)"
PRESETS = ("classic", "paper", "cpu", "atari")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    show = sub.add_parser("show", help="print a preset's fields as YAML",
                          description="print a preset's fields as YAML (knowfn train --config "
                          "reads it back)")
    show.add_argument("--preset", choices=PRESETS, default="classic",
                      help="which preset (default classic)")
    show.add_argument("--steps", type=_args.at_least(1), default=None,
                      help="total_steps (the cpu preset scales its schedules to it)")


def run(args: argparse.Namespace) -> int:
    from agents import DQNConfig

    scaled = {"total_steps": args.steps} if args.steps else {}
    config = DQNConfig.preset_named(args.preset, **scaled)
    steps = f" --steps {args.steps}" if args.steps else ""
    print(to_yaml(config.to_dict(), f"knowfn config show --preset {args.preset}{steps}"), end="")
    return 0


def to_yaml(values: dict[str, Any], origin: str) -> str:
    """``values`` as a YAML mapping in field order, headed by where it came from."""
    import yaml

    head = (f"# {origin}\n# DQNConfig fields (docs: agents/config.py); knowfn train --config "
            f"FILE.yaml reads this back.\n")
    return head + yaml.safe_dump(values, sort_keys=False, default_flow_style=None)


def read_file(path: str | Path) -> dict[str, Any]:
    """The ``DQNConfig`` field values a config file gives (knowfn's names), checked against
    the fields' types and ranges; a :class:`knowfn.rules.problems.RuleError` listing every
    problem as ``FILE:LINE:COL: message`` otherwise."""
    from knowfn.rules.loader import read_text_document
    from knowfn.rules.problems import Problem, RuleError

    file = str(path)
    text = Path(path).read_text(encoding="utf-8-sig")
    if not text.strip():
        raise RuleError([Problem(file, 1, 1, "empty config file; expected a mapping of "
                                             "DQNConfig fields (knowfn config show prints one)")])
    try:
        doc = read_text_document(text, file)
    except RuleError as exc:
        problems = [p if "must be a mapping" not in p.message else Problem(
            p.file, p.line, p.column, "a config file must be a mapping of DQNConfig fields "
            "(lr: 1e-4, ...); knowfn config show prints one") for p in exc.problems]
        raise RuleError(problems) from None
    values, origin, problems = _rename(doc)
    if not problems:
        values, problems = _validate(doc, values, origin)
    if problems:
        raise RuleError(problems)
    return values


def _rename(doc: Any) -> tuple[dict[str, Any], dict[str, str], list[Any]]:
    """SB3's names → knowfn's; ``origin`` maps each field back to the key the file wrote."""
    from agents.errors import ConfigError
    from agents.overrides import apply_aliases

    values: dict[str, Any] = {}
    origin: dict[str, str] = {}
    problems = []
    for key, value in doc.data.items():
        try:
            renamed = apply_aliases({**{k: None for k in values}, str(key): value})
        except ConfigError as exc:
            problems.append(doc.problem((key,), str(exc), key=True))
            continue
        for name in set(renamed) - set(values):
            values[name], origin[name] = renamed[name], str(key)
    return values, origin, problems


def _validate(doc: Any, values: dict[str, Any],
              origin: dict[str, str]) -> tuple[dict[str, Any], list[Any]]:
    """Types (pydantic), then ranges (``DQNConfig``'s own checks, on the classic preset)."""
    from pydantic import ValidationError

    from agents import DQNConfig
    from agents.errors import ConfigError
    from agents.overrides import unknown_fields_message

    try:
        model = _model().model_validate(values)
    except ValidationError as exc:
        problems = []
        for err in exc.errors():
            name = str(err["loc"][0]) if err["loc"] else ""
            key = origin.get(name, name)
            if err["type"] == "extra_forbidden":
                msg = unknown_fields_message([key], DQNConfig.field_names())
                problems.append(doc.problem((key,), msg.split("; fields are")[0] + "; "
                                            "knowfn config show lists the fields", key=True))
            else:
                problems.append(doc.problem((key,), _type_message(name, err)))
        return {}, problems
    checked = {k: getattr(model, k) for k in model.model_fields_set}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # (run-length warnings: said for the final config)
            DQNConfig.classic().replace(**checked)
    except ConfigError as exc:
        field = next((n for n in sorted(checked, key=len, reverse=True)
                      if str(exc).startswith(n) or f" {n} " in str(exc)), None)
        where = (origin.get(field, field),) if field is not None else ()
        return {}, [doc.problem(where, str(exc))]
    return checked, []


def _type_message(name: str, err: Any) -> str:
    from agents import DQNConfig
    from agents.overrides import expects
    from knowfn.rules.loader import short_repr

    hint = typing.get_type_hints(DQNConfig).get(name)
    got = err.get("input")
    shown = "null" if got is None else f"{short_repr(got)} ({type(got).__name__})"
    return f"{name} expects {expects(hint)}, got {shown}"


def _model() -> Any:
    """A pydantic model with one optional field per ``DQNConfig`` field (extra="forbid")."""
    from pydantic import ConfigDict, create_model

    from agents import DQNConfig

    hints = typing.get_type_hints(DQNConfig)
    fields: dict[str, Any] = {name: (hints[name], None) for name in DQNConfig.field_names()}
    return create_model("ConfigFile", __config__=ConfigDict(extra="forbid"), **fields)
