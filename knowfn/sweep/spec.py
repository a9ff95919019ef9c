"""Sweep files: what ``knowfn sweep SPEC.yaml`` runs, validated as carefully as rule files.

A sweep file is read by the rule files' reader (:func:`knowfn.rules.loader.read_document`:
regular files only, size-capped, duplicate keys, aliases and tags refused, every value's YAML
node kept), then validated by pydantic (``extra="forbid"``); every problem is a
:class:`~knowfn.rules.problems.Problem` printed as ``FILE:LINE:COL: message``, all of them
collected before anything runs. Rule files are named relative to the sweep file's folder
and must exist. Config overrides (``set:``) are checked against :class:`agents.DQNConfig`
by the command (knowfn's core never imports the agent): :func:`override_problems` takes the
check as a function and places its complaints at the offending line.

Format (``knowfn-sweep: 1``)::

    knowfn-sweep: 1
    name: cartpole                  # title of the results
    env: CartPole-v1                # 'breakout', 'autoscale[:SCENARIO]' or a Gymnasium id
    env_args: {}                    # keywords for the env factory, every run
    steps: 3000                     # env steps per run
    seeds: 2                        # 0, 1 (or a list: [0, 3, 7])
    preset: classic                 # default preset of the variants
    set: {log_interval: 500}        # DQNConfig overrides for every variant
    out: ../runs/sweeps/cartpole    # default sweep folder (relative to this file)
    variants:
      - name: plain
        tutor: false
      - name: tutor
        rules: ../rules/cartpole.yaml
        set: {tau_decay_steps: 1000}
        env_args: {}                # this variant's own env keywords (on top of the sweep's)
    evaluation:                     # optional; episodes: 0 turns it off
      episodes: 10
      epsilon: 0.05
      sticky: 0.25                  # also evaluate under sticky actions (ALE envs); a
                                    # variant trained with env_args {sticky_actions: P} is
                                    # still evaluated on the deterministic env as well
      no_masks: true                # also the learned policy without the constrain masks
      tutor_alone: true             # also the tutor alone (same epsilon and masks)
"""

from __future__ import annotations

import copy
import json
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal, get_args

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from knowfn.rules.loader import DataPath, Document, read_document, short_repr
from knowfn.rules.problems import Problem, RuleError
from knowfn.runs.folder import SEED_MAX
from knowfn.sources import shipped_rules
from knowfn.suggest import closest, did_you_mean

FORMAT_KEY = "knowfn-sweep"
FORMAT_VERSION = 1
#: DQNConfig's presets (agents.config.PRESETS; knowfn may not import agents, so the list is
#: here too, for the sweep files and the CLI; tests/sweep/test_spec.py keeps the two equal).
PresetName = Literal["classic", "paper", "cpu", "atari", "autoscale"]
PRESETS: tuple[str, ...] = get_args(PresetName)
NAME_RE = r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$"
#: The sweep folder's own files beside the variants' folders: the spec as last run, the lock
#: a running sweep holds, the published results, bench/experiment.py's acceptance checks.
SPEC_COPY = "sweep.yaml"
LOCK_FILE = "sweep.lock"
PUBLISHED: tuple[str, ...] = ("curves.png", "results.md", "results.json")
ACCEPTANCE: tuple[str, ...] = ("acceptance.md", "acceptance.json")
#: No variant may be named like one of them, in any case (it names a folder beside them).
FOLDER_FILES: tuple[str, ...] = (SPEC_COPY, LOCK_FILE, *PUBLISHED, *ACCEPTANCE)

Scalar = bool | int | float | str | None
Setting = Scalar | list[int]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class Evaluation(_Strict):
    """How each trained run is evaluated (``knowfn eval``: the learned policy alone, tau = 0)."""

    episodes: Annotated[int, Field(ge=0, le=100_000)] = 10
    epsilon: Annotated[float, Field(ge=0.0, le=1.0)] = 0.05
    sticky: Annotated[float, Field(gt=0.0, lt=1.0)] | None = None
    no_masks: bool = True
    tutor_alone: bool = True


class Variant(_Strict):
    """One setting of the sweep: trained once per seed, in ``SWEEP_OUT/NAME/seedN``."""

    name: Annotated[str, Field(pattern=NAME_RE)]
    rules: Annotated[str, Field(min_length=1)] | None = None
    tutor: bool = True
    preset: PresetName | None = None
    set: dict[str, Setting] = Field(default_factory=dict)
    env_args: dict[str, Scalar] = Field(default_factory=dict)
    seeds: Annotated[int, Field(ge=1, le=1000)] | None = None

    @model_validator(mode="after")
    def _who_tutors(self) -> Variant:
        if self.tutor and self.rules is None:
            raise ValueError("give 'rules: FILE' (a rule file) or 'tutor: false' (the plain DQN)")
        if not self.tutor and self.rules is not None:
            raise ValueError("'tutor: false' and 'rules' contradict each other; keep one")
        return self


class SweepSpec(_Strict):
    """A whole sweep file (see the module docstring for the format)."""

    version: Literal[1] = Field(alias="knowfn-sweep")  # FORMAT_KEY
    name: Annotated[str, Field(min_length=1, max_length=200)]
    env: Annotated[str, Field(min_length=1)]
    env_args: dict[str, Scalar] = Field(default_factory=dict)
    steps: Annotated[int, Field(ge=1, le=10**10)]
    seeds: Annotated[int, Field(ge=1, le=1000)] | Annotated[list[Annotated[int, Field(
        ge=0, lt=SEED_MAX + 1)]], Field(min_length=1)] = 1
    first_seed: Annotated[int, Field(ge=0, lt=SEED_MAX + 1)] = 0
    preset: PresetName | None = None
    set: dict[str, Setting] = Field(default_factory=dict)
    out: str | None = None
    variants: Annotated[list[Variant], Field(min_length=1)]
    evaluation: Evaluation = Field(default_factory=Evaluation)

    model_config = ConfigDict(extra="forbid", strict=True, populate_by_name=True,
                              title="knowfn sweep file")

    @field_validator("first_seed")
    @classmethod
    def _first_seed_counts_seeds(cls, value: int, info: ValidationInfo) -> int:
        seeds = info.data.get("seeds")
        if isinstance(seeds, list):
            raise ValueError(f"first_seed is where a count of seeds starts, and seeds is a "
                             f"list ({seeds}): drop first_seed, or give seeds as a count")
        return value

    def seed_list(self, variant: Variant) -> list[int]:
        """The seeds of ``variant``: the sweep's, or its own first ``seeds`` of them."""
        seeds = (list(self.seeds) if isinstance(self.seeds, list)
                 else [self.first_seed + i for i in range(self.seeds)])
        if variant.seeds is None:
            return seeds
        # more seeds than the sweep's: the next ones after its largest (never one it has:
        # seeds [1, 0] and 3 of them are 1, 0, 2, not 1, 0, 1)
        start = max(seeds, default=-1) + 1
        extra = [start + i for i in range(max(0, variant.seeds - len(seeds)))]
        return (seeds + extra)[:variant.seeds]


@dataclass(frozen=True)
class Sweep:
    """A validated sweep file: the spec, where it came from, and rule files made absolute."""

    spec: SweepSpec
    file: Path
    doc: Document
    rules: dict[str, Path | None]

    def problem(self, path: DataPath, message: str, *, key: bool = False) -> Problem:
        return self.doc.problem(path, message, key=key)

    def default_out(self) -> Path | None:
        out = self.spec.out
        return None if out is None else (self.file.parent / out).resolve()

    def variant_index(self, name: str) -> int:
        return next(i for i, v in enumerate(self.spec.variants) if v.name == name)


_FIELDS: dict[str, list[str]] = {
    "": [FORMAT_KEY, *(n for n in SweepSpec.model_fields if n != "version")],
    "variants": list(Variant.model_fields), "evaluation": list(Evaluation.model_fields),
}


def _walk(data: Any, loc: tuple[Any, ...]) -> DataPath:
    """The longest prefix of pydantic's ``loc`` that exists in the data (union tags skipped)."""
    path: list[str | int] = []
    cur = data
    for part in loc:
        here = (isinstance(cur, dict) and part in cur) or (
            isinstance(cur, list) and isinstance(part, int) and 0 <= part < len(cur))
        if not here:
            continue  # a union member's tag ('list[int]'), not a key
        cur = cur[part]
        path.append(part)
    return tuple(path)


def _one_branch(doc: Document, exc: ValidationError) -> list[dict[str, Any]]:
    """The errors, without a union's "wrong type" branches where another branch of the same
    value says what is wrong with it (``seeds: 0`` is a count below 1, not "expected a
    list"; ``seeds: [-1]`` has a negative seed, not "expected an integer")."""
    details = exc.errors()
    paths = [_walk(doc.data, tuple(e["loc"])) for e in details]
    typed = [e["type"].endswith("_type") for e in details]

    def covered(i: int) -> bool:
        return typed[i] and any(j != i and not typed[j] and paths[j][:len(paths[i])] ==
                                paths[i] for j in range(len(details)))

    return [dict(e) for i, e in enumerate(details) if not covered(i)]


def _message(doc: Document, err: dict[str, Any]) -> Problem:
    path = _walk(doc.data, tuple(err["loc"]))
    kind = err["type"]
    label = ".".join(str(p) if isinstance(p, str) else f"[{p}]" for p in path) or "document"
    label = label.replace(".[", "[")
    if kind == "missing":
        field = str(err["loc"][-1])
        if field in ("version", FORMAT_KEY):
            return doc.problem((), f"missing '{FORMAT_KEY}: 1' (the sweep format's version); "
                                   f"add it as the first line")
        return doc.problem(path, f"{label}: missing required field {field!r}")
    if kind == "extra_forbidden":
        field = str(err["loc"][-1])
        section = "variants" if "variants" in path[:1] and len(path) > 2 else (
            "evaluation" if path[:1] == ("evaluation",) else "")
        allowed = _FIELDS[section]
        return doc.problem(path, f"unknown field {short_repr(field)}"
                                 f"{did_you_mean(field, allowed)} (expected one of: "
                                 f"{', '.join(allowed)})", key=True)
    if path == (FORMAT_KEY,):
        return doc.problem(path, f"unsupported sweep format version "
                                 f"{short_repr(err['input'])}: this knowfn reads "
                                 f"'{FORMAT_KEY}: {FORMAT_VERSION}'")
    if kind == "string_pattern_mismatch":
        return doc.problem(path, f"{label}: {short_repr(err['input'])} is not a usable name: "
                                 f"letters, digits, '_', '.', '-' (it names a folder), at "
                                 f"most 64 characters")
    msg = str(err["msg"]).removeprefix("Value error, ")
    msg = ("expected " + msg[len("Input should be "):]) if msg.startswith("Input should be") \
        else msg[:1].lower() + msg[1:]
    got = "" if kind == "value_error" else f", got {short_repr(err['input'])}"
    return doc.problem(path, f"{label}: {msg}{got}")


def _semantic(doc: Document, spec: SweepSpec, base: Path) -> tuple[list[Problem],
                                                                       dict[str, Path | None]]:
    """Unique variant names, rule files that exist (relative to the sweep file's folder)."""
    problems: list[Problem] = []
    first: dict[str, int] = {}
    rules: dict[str, Path | None] = {}
    for i, v in enumerate(spec.variants):
        if v.name in first:
            line = doc.position(("variants", first[v.name], "name"))[0]
            problems.append(doc.problem(("variants", i, "name"), f"duplicate variant name "
                                        f"{v.name!r} (first at line {line}); each variant "
                                        f"names its own folder: rename one"))
        first.setdefault(v.name, i)
        if v.name.lower() in FOLDER_FILES:
            problems.append(doc.problem(("variants", i, "name"), f"variant name {v.name!r} is "
                                        f"the name of one of the sweep folder's own files "
                                        f"({', '.join(FOLDER_FILES)}); rename the variant"))
        if v.rules is None:
            rules[v.name] = None
            continue
        path = (base / v.rules).resolve()
        rules[v.name] = path
        if not path.is_file():
            shipped = shipped_rules().get(v.rules)
            hint = (f"; {v.rules!r} names a rule file that ships with knowfn (`knowfn train "
                    f"--rules {v.rules}`), and a sweep file names its rule files by path: "
                    f"rules: {shipped}") if shipped is not None else ""
            problems.append(doc.problem(("variants", i, "rules"), f"rule file {v.rules!r} "
                                        f"not found (looked for {path}; rule files are named "
                                        f"relative to the sweep file's folder){hint}"))
    if isinstance(spec.seeds, list) and len(set(spec.seeds)) != len(spec.seeds):
        problems.append(doc.problem(("seeds",), "seeds: a seed is listed twice"))
    top = max((max(spec.seed_list(v)) for v in spec.variants), default=0)
    if top > SEED_MAX:
        problems.append(doc.problem(("first_seed",) if "first_seed" in doc.data else ("seeds",),
                                    f"the seeds reach {top}, above {SEED_MAX} (2**32 - 1, the "
                                    f"largest seed a run takes); lower first_seed"))
    problems += _owned_settings(doc, spec)
    return problems, rules


#: The run settings a sweep sets itself (``steps:`` and the seeds): a ``set:`` entry for one
#: would be overridden without a word, so it is refused.
OWNED = {"total_steps": "steps:", "seed": "seeds: (and first_seed:)"}


def _owned_settings(doc: Document, spec: SweepSpec) -> list[Problem]:
    places: list[tuple[DataPath, str]] = [(("set", k), k) for k in spec.set]
    for i, v in enumerate(spec.variants):
        places += [(("variants", i, "set", k), k) for k in v.set]
    return [doc.problem(path, f"set.{key}: each run's {key} comes from the sweep's "
                              f"{OWNED[key]}, which would override this; remove it from set: "
                              f"and change {OWNED[key].split(' ')[0]} instead", key=True)
            for path, key in places if key in OWNED]


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep file; raise :class:`RuleError` listing every problem."""
    sweep, problems = read_sweep(path)
    raise_if(problems)
    assert sweep is not None  # (read_sweep gives a sweep or problems)
    return sweep


def read_sweep(path: str | Path) -> tuple[Sweep | None, list[Problem]]:
    """The sweep file and its problems, without raising for those found after its structure
    parsed: a caller that checks more (``knowfn sweep``: the ``set:`` entries, the rule
    files) reports everything at once — also after an unknown key or a value out of range,
    checked further without them (:func:`_without`). The sweep is None when the structure
    itself is wrong (a missing field, a wrong type); a file that cannot be read still
    raises."""
    doc = read_document(path, ("sweep file", "'knowfn-sweep: 1', 'name', 'env', 'steps' and "
                                             "'variants'", "knowfn-sweep: 1, name: ..., "
                                             "env: ..., steps: N, variants: [...]"))
    first: list[Problem] = []
    try:
        spec = SweepSpec.model_validate(doc.data)
    except ValidationError as exc:
        errors = _one_branch(doc, exc)
        first = [_message(doc, e) for e in errors]
        rest = _without(doc, errors)
        if rest is None:
            return None, first
        spec = rest
    folder = Path(path).resolve().parent
    spec = _trace_beside(spec, folder)
    problems, rules = _semantic(doc, spec, folder)
    return Sweep(spec, Path(path).resolve(), doc, rules), [*first, *problems]


#: Errors of one value that leave the file's structure whole: an unknown key, a value out of
#: range or not of the allowed names. The checks after the structure's (the rule files,
#: ``set:``) still run on the file without those values, so every problem is said at once.
_SOFT = frozenset({"extra_forbidden", "greater_than", "greater_than_equal", "less_than",
                   "less_than_equal", "too_short", "too_long", "string_pattern_mismatch",
                   "string_too_short", "string_too_long", "literal_error"})


def _without(doc: Document, errors: list[dict[str, Any]]) -> SweepSpec | None:
    """The sweep without the values of ``errors`` (defaults in their place), if they are all
    :data:`_SOFT` and it then validates; else None (the structure itself is wrong)."""
    if not errors or any(e["type"] not in _SOFT for e in errors):
        return None
    data = copy.deepcopy(doc.data)
    for path in sorted({_walk(doc.data, tuple(e["loc"])) for e in errors}, reverse=True):
        if not path:
            return None
        parent = data
        for part in path[:-1]:
            parent = parent[part]
        if not isinstance(parent, dict):  # (an item of a list: no default to fall back on)
            return None
        parent.pop(path[-1], None)
    try:
        return SweepSpec.model_validate(data)
    except ValidationError:
        return None


def _trace_beside(spec: SweepSpec, folder: Path) -> SweepSpec:
    """``env: autoscale:TRACE.csv`` with a relative path names the trace beside the sweep
    file, as its rule paths do (not in whatever folder the sweep is started from); the runs
    get, and record, its absolute path."""
    base, sep, arg = spec.env.partition(":")
    if not (sep and base.lower() == "autoscale" and arg.lower().endswith(".csv")
            and not Path(arg).expanduser().is_absolute()):
        return spec
    return spec.model_copy(update={"env": f"{base}:{folder / arg}"})


def load_rule_files(sweep: Sweep, *, allow_imports: bool = True
                    ) -> tuple[dict[Path, Any], list[Problem]]:
    """Each rule file the variants name, loaded once (a missing one is already a problem of
    the sweep file's): the rule sets by path — for a Python file of knowledge functions
    (``mine.py``, imported: that runs it), the tutor its runs would build — and their own
    ``FILE:LINE:COL`` problems. Each has ``.actions``."""
    from knowfn.errors import KnowfnError
    from knowfn.rules import load_rules
    from knowfn.sources import load_knowledge

    loaded: dict[Path, Any] = {}
    problems: list[Problem] = []
    for path in dict.fromkeys(p for p in sweep.rules.values() if p is not None and p.is_file()):
        if path.suffix == ".py":
            if not allow_imports:
                problems.append(Problem(str(path), 1, 1, "a Python file of knowledge "
                                        "functions runs when it is loaded; --no-imports "
                                        "checks YAML rule files only"))
                continue
            try:
                loaded[path] = load_knowledge(str(path), what="rules:").tutor()
            except KnowfnError as exc:
                problems.append(Problem(str(path), 1, 1, str(exc)))
            continue
        try:
            loaded[path] = load_rules(path, allow_imports=allow_imports)
        except RuleError as exc:
            problems += exc.problems
    return loaded, problems


def is_sweep_file(path: str | Path) -> bool:
    """Whether a YAML file is meant as a sweep file, read cheaply for ``knowfn check``, which
    validates sweep and rule files alike: it declares itself one (``knowfn-sweep:`` at its
    top, or a misspelling of it such as ``knowfn_sweep:``), or it has a sweep's
    ``variants:`` and no rule file's ``rules:`` — so a typo in the version line is reported
    as a sweep file's error, not as a rule file missing all of its fields."""
    try:
        if not Path(path).is_file():  # never open a FIFO or a device: it could block
            return False
        with open(path, encoding="utf-8", errors="replace") as fh:
            head = fh.read(4096)
    except OSError:
        return False
    keys = set(re.findall(r"^([A-Za-z_][\w-]*)\s*:", head, re.MULTILINE))
    if FORMAT_KEY in keys:
        return True
    if keys & {"rules", "actions"}:  # a rule file's own fields: a rule file, typos and all
        return False
    if "variants" in keys:
        return True
    near = [k for k in keys - {"knowfn"} if k.lower().startswith("knowfn")]
    return any(closest(k.lower(), [FORMAT_KEY, "knowfn"]) == FORMAT_KEY for k in near)


KV_WORDS = {"true": True, "yes": True, "on": True, "false": False, "no": False, "off": False,
            "none": None, "null": None}
"""Values that are not JSON but mean a bool or None (``False`` as Python writes it): as a
string they would be truthy, the opposite of what was typed."""


def kv_value(raw: str) -> Any:
    """The value of a ``KEY=VALUE`` option (``knowfn train --env-arg``) as it is read: a JSON
    scalar when it is one, a word of :data:`KV_WORDS` in any case as a bool or None, any
    other text a string."""
    try:
        return json.loads(raw)
    except ValueError:
        return KV_WORDS.get(raw.strip().lower(), raw)


def setting_text(value: Setting) -> str:
    """A ``set:`` value as the text ``knowfn train --set NAME=VALUE`` reads."""
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return ",".join(str(v) for v in value)
    return str(value)


def override_problems(sweep: Sweep, check: Any) -> list[Problem]:
    """Each variant's settings — the sweep's ``set:`` under its own — checked together, as
    its runs get them, by ``check(preset, ["name=value", ...]) -> str | None`` (the command
    passes one built on :class:`agents.DQNConfig`): ``buffer_size: 50`` with ``batch_size:
    32`` is fine, a sweep-level ``batch_size`` larger than a variant's ``buffer_size`` is
    not. A complaint is placed at the entry it names (the variant's first), each once."""
    spec = sweep.spec
    out: list[Problem] = []
    seen: set[tuple[DataPath, str]] = set()
    for i, variant in enumerate(spec.variants):
        entries: dict[str, tuple[DataPath, Setting]] = {
            k: (("set", k), v) for k, v in spec.set.items() if k not in OWNED}
        entries.update({k: (("variants", i, "set", k), v) for k, v in variant.set.items()
                        if k not in OWNED})
        preset = preset_of(spec, variant)
        alone = {k: check(preset, [_assign(k, v)]) for k, (_p, v) in entries.items()}
        ok = {k: e for k, e in entries.items() if not alone[k]}
        good = [_assign(k, v) for k, (_p, v) in ok.items()]
        for key, (path, value) in entries.items():
            if alone[key]:  # bad alone: still bad beside the good ones (else a pair that fits)?
                _complain(sweep, out, seen, path, key, check(preset, [*good, _assign(key,
                                                                                     value)]))
        why = check(preset, good)
        if why:  # each fine alone, not together: placed at the entry the message names
            named = [k for k in sorted(ok, key=lambda k: len(ok[k][0]), reverse=True)
                     if re.search(rf"\b{re.escape(k)}\b", why)]
            key = named[0] if named else next(iter(ok))
            _complain(sweep, out, seen, ok[key][0], key, why)
    return out


def _assign(key: str, value: Setting) -> str:
    return f"{key}={setting_text(value)}"


def _complain(sweep: Sweep, out: list[Problem], seen: set[tuple[DataPath, str]],
              path: DataPath, key: str, why: str | None) -> None:
    if why and (path, why) not in seen:
        seen.add((path, why))
        out.append(sweep.problem(path, f"set.{key}: {why}", key=True))


def default_preset(env: str) -> str:
    """The preset an env gets without ``--preset`` (``knowfn train`` and sweeps alike): the
    paper's for Breakout, ``autoscale`` for ``autoscale[:SCENARIO]``, else ``classic``."""
    name = env.lower()
    if name == "breakout":
        return "paper"
    return "autoscale" if name.split(":", 1)[0] == "autoscale" else "classic"


def preset_of(spec: SweepSpec, variant: Variant) -> str:
    return variant.preset or spec.preset or default_preset(spec.env)


def raise_if(problems: list[Problem]) -> None:
    if problems:
        raise RuleError(problems)
