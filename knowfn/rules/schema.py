"""The rule file format as pydantic v2 models, and pydantic errors mapped back to YAML positions.

The models are the single source of truth for the format: :func:`rule_schema` derives the
JSON Schema from them (``knowfn schema``, for editor validation and completion), and the
loader validates every document with them. They are strict (no ``"1"`` → 1 coercion) and
``extra="forbid"`` (a misspelt ``wieght:`` is an error, not a silently ignored key). Checks
that need more than types — known actions, known features, expressions — happen after
validation, in :mod:`knowfn.rules.graph` and :mod:`knowfn.rules.compile`.
"""

from __future__ import annotations

import re
from collections import defaultdict
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, field_validator
from pydantic.json_schema import SkipJsonSchema

from knowfn.core import MAX_WEIGHT, NAME_CONTROLS
from knowfn.rules.loader import DataPath, Document, rule_at, short_repr
from knowfn.rules.problems import Problem
from knowfn.suggest import did_you_mean

FORMAT_VERSION = 1

def _printable(name: str) -> str:
    """A name shows in tables, files and command lines: no control characters in it."""
    if NAME_CONTROLS.search(name):
        raise ValueError(f"a name may not hold control characters (it names the rule in "
                         f"reports and command lines), got {name!r}")
    return name


Name = Annotated[str, Field(min_length=1, max_length=100), AfterValidator(_printable)]
Weight = Annotated[float, Field(ge=0, le=MAX_WEIGHT, allow_inf_nan=False)]
"""Weights are bounded (``knowfn.core.MAX_WEIGHT``) so no sum of weighted votes can overflow."""
Expression = Annotated[str, Field(min_length=1, description="An expression (see the docs)")]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, populate_by_name=True,
                              frozen=True)


class FeaturesSpec(_Strict):
    """Where the features a file's expressions read come from."""

    import_: list[Name] = Field(
        default_factory=list, alias="import",
        description="Modules whose module-level knowfn.Feature objects become visible "
                    "('pkg.mod'), or one feature ('pkg.mod:name').")
    define: dict[Name, Expression | int | float] = Field(
        default_factory=dict,
        description="Inline features: name → expression over obs and other features.")


class FunctionsSpec(_Strict):
    """Python knowledge functions to include in the rule set."""

    import_: list[Name] = Field(
        default_factory=list, alias="import",
        description="Modules whose module-level KnowledgeFunction objects join the rule set "
                    "('pkg.mod'), or one function ('pkg.mod:name').")


class RuleSpec(_Strict):
    """One rule: a guide (``prefer``) or a constrain (``forbid`` / ``allow``)."""

    model_config = ConfigDict(json_schema_extra={"oneOf": [
        {"required": ["prefer"]}, {"required": ["forbid"]}, {"required": ["allow"]}]})

    name: Name = Field(description="Unique within the file; names the rule in reports.")
    # None is only the default (no 'when' key: always); an explicit empty 'when:' is refused
    # at its line (knowfn.rules.compile), so the schema does not offer null.
    when: Expression | bool | SkipJsonSchema[None] = Field(
        default=None, description="Condition; the rule applies only where it holds. "
                                  "Omitted: always.")
    prefer: Name | list[Name] | dict[Name, Weight] | None = Field(
        default=None, description="Guide: an action, a list of actions (equal weights) or "
                                  "{action: weight}.")
    forbid: list[Name] | None = Field(default=None,
                                      description="Constrain: actions forbidden when 'when' "
                                                  "holds.")
    allow: list[Name] | None = Field(default=None,
                                     description="Constrain: only these actions are allowed "
                                                 "when 'when' holds.")
    weight: Weight = Field(default=1.0, description="Prior weight of a guide in the "
                                                    "ensemble (a constrain has none).")
    description: str = ""
    tags: list[Name] = Field(default_factory=list)
    enabled: bool = Field(default=True, description="false: validated but left out.")


class RuleFile(_Strict):
    """A knowfn rule file (version 1)."""

    model_config = ConfigDict(title="knowfn rule file")

    knowfn: Literal[1] = Field(description="Version of the rule format; must be 1.")
    name: Name | None = Field(default=None, description="Defaults to the file's stem.")
    description: str = ""
    actions: Annotated[list[Name], Field(min_length=1)] = Field(
        description="Action names; an action's index is its position.")
    features: FeaturesSpec = Field(default_factory=FeaturesSpec)
    functions: FunctionsSpec = Field(default_factory=FunctionsSpec)
    rules: list[RuleSpec] = Field(default_factory=list)

    @field_validator("knowfn", mode="before")
    @classmethod
    def _exact_int(cls, value: Any) -> Any:
        # Literal[1] alone accepts True and 1.0 (they compare equal to 1).
        if type(value) is not int:
            raise ValueError("the version is the integer 1")
        return value


def rule_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of the rule file format, from the models."""
    schema = RuleFile.model_json_schema(by_alias=True)
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            "$id": "https://knowfn.dev/schema/rules-v1.json", **schema}


# -- pydantic errors → positioned problems --------------------------------------------------------

_MODEL_AT: dict[str, type[BaseModel]] = {"": RuleFile, "features": FeaturesSpec,
                                          "functions": FunctionsSpec, "rules": RuleSpec}
_MAPPING_OF = {
    "RuleSpec": "a mapping (name: ..., when: ..., prefer/forbid/allow: ...)",
    "FeaturesSpec": "a mapping (import: [...], define: {...})",
    "FunctionsSpec": "a mapping (import: [...])",
    "RuleFile": "a mapping",
}
_UNION_EXPECTED = {
    "prefer": "an action name, a list of action names, or a mapping {action: weight}",
    "when": "an expression (text such as 'ball_x < paddle_left')",
    "define": "an expression (text) or a number",
}


def _model_at(path: DataPath) -> type[BaseModel] | None:
    if not path:
        return RuleFile
    if len(path) == 1 and isinstance(path[0], str) and path[0] in ("features", "functions"):
        return _MODEL_AT[path[0]]
    if len(path) == 2 and path[0] == "rules" and isinstance(path[1], int):
        return RuleSpec
    return None


def _fields(model: type[BaseModel]) -> list[str]:
    return [f.alias or n for n, f in model.model_fields.items()]


_KeyNames = dict[int, dict[str, Any]]


def _key_names(cur: dict[Any, Any], cache: _KeyNames | None) -> dict[str, Any]:
    """``str(key) → key`` for the non-string keys of ``cur``, built once per mapping (once
    per error, a mapping with thousands of bad keys made mapping errors quadratic)."""
    names = cache.get(id(cur)) if cache is not None else None
    if names is None:
        names = {}
        for k in cur:
            if not isinstance(k, str):
                names.setdefault(str(k) if type(k) is not int or k.bit_length() < 4000
                                 else short_repr(k), k)
        if cache is not None:
            cache[id(cur)] = names
    return names


def _walk(loc: tuple[str | int, ...], data: Any, missing: bool = False,
          cache: _KeyNames | None = None) -> tuple[DataPath, bool, int | None]:
    """The part of ``loc`` that exists in ``data``; whether it ends at a mapping key; and
    the index in ``loc`` of the first union-branch tag skipped (None: no union involved)."""
    path: list[str | int] = []
    cur = data
    union_at: int | None = None
    is_key = False
    for i, part in enumerate(loc):
        if part == "[key]":
            is_key = True
            break
        in_dict = isinstance(cur, dict) and part in cur
        if not in_dict and isinstance(cur, dict) and isinstance(part, str):
            # pydantic names a non-string key (null, 1) by its str(): find the real key.
            names = _key_names(cur, cache)
            if part in names:
                part, in_dict = names[part], True
        if in_dict or (isinstance(cur, list) and isinstance(part, int) and 0 <= part < len(cur)):
            cur = cur[part]
            path.append(part)
        elif union_at is None and not (missing and i == len(loc) - 1):
            union_at = len(path)  # a union member tag like 'str' or 'list[str]'
        else:
            break
    return tuple(path), is_key, union_at


def _label(path: DataPath, rule: bool) -> str:
    parts = path[2:] if rule else path
    out = ""
    for p in parts:
        text = str(p) if len(str(p)) <= 60 else str(p)[:57] + "..."  # a key can be huge
        out += f"[{text}]" if isinstance(p, int) else (f".{text}" if out else text)
    return out


def _got(value: Any) -> str:
    # short_repr: repr() of an integer of more than 4,300 digits raises ValueError.
    text = short_repr(value)
    return f"{text} ({type(value).__name__})" if value is not None else "null"


def rule_name(doc: Document, path: DataPath) -> str | None:
    """The name of the rule that ``path`` is inside, or None outside rules."""
    return rule_at(doc.data, path)


def _one(doc: Document, err: dict[str, Any], cache: _KeyNames | None = None) -> Problem:
    loc = tuple(err["loc"])
    path, is_key, _ = _walk(loc, doc.data, err["type"] == "missing", cache)
    rule = rule_name(doc, path)
    in_rule = rule is not None
    kind = err["type"]
    if kind == "missing":
        field = str(loc[-1])
        parent = path
        if field == "knowfn" and not parent:
            return doc.problem((), "missing 'knowfn: 1' (the version of the rule format); add "
                                   "it as the first line", rule=rule)
        what = {"name": " (every rule needs a unique name)",
                "actions": " (the action names, e.g. actions: [NOOP, FIRE, RIGHT, LEFT])"}
        return doc.problem(parent, f"missing required field {field!r}{what.get(field, '')}",
                           rule=rule)
    if kind == "extra_forbidden":
        field = str(loc[-1])
        model = _model_at(path[:-1])
        allowed = _fields(model) if model else []
        hint = did_you_mean(field, allowed)
        return doc.problem(path, f"unknown field {short_repr(field)}{hint} (expected one of: "
                                 f"{', '.join(allowed)})", key=True, rule=rule)
    if kind == "invalid_key":
        owner = _label(path[:-1], in_rule) or ("rule" if in_rule else "document")
        return doc.problem(path, f"{owner}: key {_got(err['input'])}: keys must be names "
                                 f"(strings)", key=True, rule=rule)
    if kind in ("literal_error", "value_error") and path == ("knowfn",):
        return doc.problem(path, f"unsupported format version {_got(err['input'])}: this "
                                 f"knowfn reads version {FORMAT_VERSION} files (knowfn: 1)")
    label = _label(path, in_rule) or ("rule" if in_rule else "document")
    if kind == "less_than_equal" and path and (path[-1] == "weight" or "prefer" in path):
        return doc.problem(path, f"{label}: {_got(err['input'])} is above the largest weight, "
                                 f"{MAX_WEIGHT:g} (knowfn.core.MAX_WEIGHT); weights only "
                                 f"matter relative to each other, so scale them down (e.g. "
                                 f"1 and 3 rather than 1e300 and 3e300)", rule=rule)
    if kind == "too_short":
        n = err.get("ctx", {}).get("min_length", 1)
        return doc.problem(path, f"{label}: expected at least {n} item(s), got an empty list",
                           rule=rule)
    msg = str(err["msg"])
    if kind == "value_error":  # (a validator of ours: its message is the whole sentence)
        return doc.problem(path, f"{label}: {msg.removeprefix('Value error, ')}", rule=rule)
    msg = ("expected " + msg[len("Input should be "):]) if msg.startswith("Input should be") \
        else msg[:1].lower() + msg[1:]
    msg = re.sub(r"a valid dictionary or instance of (\w+)",
                 lambda m: _MAPPING_OF.get(m[1], "a mapping"), msg)
    if is_key:
        if kind == "string_type":
            msg = "keys must be names (strings)"
        owner = _label(path[:-1], in_rule) or ("rule" if in_rule else "document")
        return doc.problem(path, f"{owner}: key {_got(err['input'])}: {msg}", key=True,
                           rule=rule)
    if kind == "string_type" and len(path) == 2 and path[0] == "actions":
        msg += (" (actions are named, in the env's order, e.g. actions: [left, right]; "
                "rules then prefer and forbid them by name)")
    return doc.problem(path, f"{label}: {msg}, got {_got(err['input'])}", rule=rule)


def validation_problems(doc: Document, error: ValidationError) -> list[Problem]:
    """One positioned problem per pydantic error; union alternatives collapse into one."""
    groups: dict[DataPath, list[dict[str, Any]]] = defaultdict(list)
    singles: list[dict[str, Any]] = []
    cache: _KeyNames = {}
    for err in error.errors():
        path, _, union_at = _walk(tuple(err["loc"]), doc.data, err["type"] == "missing", cache)
        if union_at is None:
            singles.append(dict(err))
        else:
            groups[path[:union_at]].append(dict(err))
    out = [_one(doc, e, cache) for e in singles]
    for field_path, errs in groups.items():
        deepest = max(errs, key=lambda e: len(_walk(tuple(e["loc"]), doc.data, cache=cache)[0]))
        if (len(_walk(tuple(deepest["loc"]), doc.data, cache=cache)[0]) > len(field_path)
                or len(errs) == 1):
            out.append(_one(doc, deepest, cache))
            continue
        rule = rule_name(doc, field_path)
        if len(field_path) >= 2 and field_path[-2] == "define":
            expected = _UNION_EXPECTED["define"]
        else:
            expected = _UNION_EXPECTED.get(str(field_path[-1]), "a value of another type")
        label = _label(field_path, rule is not None)
        value = doc.data
        for p in field_path:
            value = value[p]
        out.append(doc.problem(field_path, f"{label}: expected {expected}, got {_got(value)}",
                               rule=rule))
    return out
