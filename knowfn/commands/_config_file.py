"""The reader of ``knowfn train --config FILE`` (``knowfn config show`` prints what it reads).

A config file is a YAML (or JSON: a run's own ``config.json``) mapping of ``DQNConfig``
fields; SB3's names (``learning_rate``, ``exploration_fraction``, ``exploration_final_eps``...)
are read as knowfn's. A file whose top-level keys are env ids is RL Zoo's hyperparams layout
(``CartPole-v1: {...}``, ``atari: {...}``): the section for ``--env`` is read
(:func:`section_names`), and RL Zoo's own keys (``policy``, ``policy_kwargs``,
``gradient_steps``, ``env_wrapper``, ``frame_stack``, ``n_envs``...) are mapped, skipped with
a note, or refused with the fix (:func:`_zoo_keys`; docs/agents.md has the table). Values are
validated with a pydantic model built from the dataclass's fields (``extra="forbid"``), read
by the rule files' position-aware reader (:func:`knowfn.rules.loader.read_text_document`), so
every problem is one ``FILE:LINE:COL`` line that says what was expected, what came and the
fix (``tests/agents/test_config_files.py``, ``tests/agents/test_config_sections.py``).
"""

from __future__ import annotations

import dataclasses
import re
import typing
import warnings
from pathlib import Path
from typing import Any

# --- reading config files -------------------------------------------------------------------
#: RL Zoo's section for every Atari env.
ATARI_SECTION = "atari"
#: knowfn's breakout stacks this many frames unless --env-arg stack=N (envs_breakout.env.STACK,
#: not imported here: that module needs the atari extra).
BREAKOUT_STACK = 4
_ENV_ID = re.compile(r"^(?:[\w.-]+/)?[\w.-]+-v\d+$")
#: RL Zoo's preprocessing wrapper for Atari (its ``atari:`` sections).
_ATARI_WRAPPER = "AtariWrapper"
_NETWORK_POLICIES = ("MlpPolicy", "CnnPolicy")


def is_atari_env(name: str) -> bool:
    """knowfn's ``breakout`` or a Gymnasium ALE id (``ALE/Breakout-v5``): the envs ALE's
    sticky actions and RL Zoo's ``atari`` section apply to."""
    return sticky_key(name) is not None


def sticky_key(name: str) -> str | None:
    """The keyword that sets ALE's sticky actions in env ``name``'s factory:
    ``sticky_actions`` for knowfn's breakout, ``repeat_action_probability`` for Gymnasium's
    ALE ids, None for an env without them (``knowfn.sweep.plan.STICKY_KEYS`` reads both)."""
    if name.startswith("ALE/"):
        return "repeat_action_probability"
    return "sticky_actions" if name.lower() == "breakout" else None


def with_sticky(name: str, kwargs: dict[str, Any], sticky: float | None,
                where: str) -> dict[str, Any]:
    """Env ``name``'s keywords with ``--sticky`` under the name its factory takes
    (:func:`sticky_key`); ``where`` says where ``name`` came from, for the error an env
    without sticky actions gets (``eval``, ``play`` and the ablations share it)."""
    from knowfn.errors import KnowfnError

    if sticky is None:
        return kwargs
    key = sticky_key(name)
    if key is None:
        raise KnowfnError(f"--sticky {sticky:g} is ALE's repeat_action_probability; {name!r} "
                          f"({where}) is not an Atari env (--sticky is for Atari envs only: "
                          f"breakout or an ALE/... id); leave it out")
    return {**kwargs, key: sticky}


#: The sticky-action probability a Breakout ablation uses unless one is given (ALE v5's):
#: knowfn's breakout is deterministic, so without it every seed replays one game.
ABLATE_BREAKOUT_STICKY = 0.25


def ablation_sticky(name: str, kwargs: dict[str, Any]) -> tuple[dict[str, Any], float | None]:
    """The env keywords an ablation plays ``name`` with, and the sticky-action probability
    its report records: the given one, else :data:`ABLATE_BREAKOUT_STICKY` on breakout."""
    key = sticky_key(name)
    if key is None:
        return kwargs, None
    if key in kwargs:
        return kwargs, float(kwargs[key])
    if name.lower() == "breakout" and kwargs.get("preset", "paper") == "paper":
        # (the standard preset's noop starts already make its games differ)
        return {**kwargs, key: ABLATE_BREAKOUT_STICKY}, ABLATE_BREAKOUT_STICKY
    return kwargs, None


def section_names(env: str) -> list[str]:
    """The sections of an RL Zoo hyperparams file that apply to ``--env``, best first: the
    env's own id (as RL Zoo looks it up), the ids of the same game, then ``atari``."""
    base, sep, _arg = env.partition(":")
    if env.lower() == "breakout":
        return ["breakout", "BreakoutNoFrameskip-v4", "ALE/Breakout-v5", ATARI_SECTION]
    if env.startswith("ALE/"):
        game = env.removeprefix("ALE/").rsplit("-v", 1)[0]
        return [env, f"{game}NoFrameskip-v4", ATARI_SECTION]
    if sep and base.lower() == "autoscale":
        return [env, "autoscale"]
    return [env]


def _looks_like_section(key: Any, value: Any) -> bool:
    if not isinstance(key, str) or not isinstance(value, dict):
        return False
    short = key.lower()
    return (bool(_ENV_ID.match(key)) or short in (ATARI_SECTION, "breakout", "autoscale")
            or short.startswith("autoscale:"))


@dataclasses.dataclass(frozen=True)
class ConfigFile:
    """What a config file gives: ``values`` (DQNConfig fields, knowfn's names), ``section``
    (the RL Zoo env section read; None for a flat file) and ``notes`` (``FILE:LINE:COL:``
    lines for keys that were mapped or ignored: the CLI prints them as warnings)."""

    values: dict[str, Any]
    section: str | None = None
    notes: tuple[str, ...] = ()


def read_file(path: str | Path, *, env: str | None = None,
              env_kwargs: dict[str, Any] | None = None) -> dict[str, Any]:
    """The ``DQNConfig`` field values a config file gives (knowfn's names), checked against
    the fields' types and ranges; a :class:`knowfn.rules.problems.RuleError` listing every
    problem as ``FILE:LINE:COL: message`` otherwise. :func:`read` also says what it mapped."""
    return read(path, env=env, env_kwargs=env_kwargs).values


def read(path: str | Path, *, env: str | None = None,
         env_kwargs: dict[str, Any] | None = None) -> ConfigFile:
    """A config file: a flat mapping of DQNConfig fields, or RL Zoo's layout, keyed by env id
    (``CartPole-v1: {...}``, ``atari: {...}``), of which the section for ``env`` is read
    (:func:`section_names`), with RL Zoo's own keys mapped, ignored with a note, or refused
    with the fix (:func:`_zoo_keys`). ``env_kwargs``: the ``--env-arg`` values (a section's
    ``frame_stack`` is checked against ``stack``)."""
    from knowfn.rules.loader import read_text_document
    from knowfn.rules.problems import Problem, RuleError

    file = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise RuleError([Problem(file, 1, 1, f"file is not UTF-8 text (byte {exc.start}: "
                                             f"{exc.reason}); save it as UTF-8")]) from None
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
    section: str | None = None
    notes: list[str] = []
    if any(_looks_like_section(k, v) for k, v in doc.data.items()):
        section = _pick_section(doc, env)
        items, notes, problems = _zoo_keys(doc, section, env or "", env_kwargs or {})
        notes.sort(key=lambda n: [int(x) for x in n[len(file) + 1:].split(":")[:2]])
    else:
        items, problems = [((k,), v) for k, v in doc.data.items()], []
    values: dict[str, Any] = {}
    origin: dict[str, tuple[Any, ...]] = {}
    if not problems:
        values, origin, problems = _rename(doc, items)
    if not problems:
        values, problems = _validate(doc, values, origin)
    if problems:
        raise RuleError(problems)
    return ConfigFile(values, section, tuple(notes))


def _pick_section(doc: Any, env: str | None) -> str:
    """The section for ``env``; a RuleError naming the sections the file has otherwise."""
    from knowfn.rules.problems import RuleError

    keys = [str(k) for k in doc.data]
    bad = [doc.problem((k,), f"{k!r} is not an env section: this file's top-level keys are "
                             f"env ids with their hyperparameters (RL Zoo's layout: "
                             f"CartPole-v1: {{learning_rate: ...}}); move {k} into a section, "
                             f"or write a flat file of DQNConfig fields", key=True)
           for k in keys if not isinstance(doc.data[k], dict)]
    if bad:
        raise RuleError(bad)
    listed = ", ".join(f"{k} (line {doc.position((k,), key=True)[0]})" for k in keys)
    if env is None:
        raise RuleError([doc.problem((keys[0],), f"this file has a section per env ({listed}); "
                                                 f"knowfn train --env ENV picks one",
                                     key=True)])
    wanted = section_names(env)
    for name in wanted:
        for key in keys:
            if key == name or (name.lower() in (ATARI_SECTION, "breakout", "autoscale")
                               and key.lower() == name.lower()):
                return key
    looked = " or ".join(repr(n) for n in wanted)
    raise RuleError([doc.problem((keys[0],), f"no section for --env {env} (looked for "
                                             f"{looked}); the file has: {listed}. Add the "
                                             f"section {wanted[0]}: to the file, or train "
                                             f"one of those envs", key=True)])


def _zoo_keys(doc: Any, section: str, env: str, env_kwargs: dict[str, Any]
              ) -> tuple[list[tuple[tuple[Any, ...], Any]], list[str], list[Any]]:
    """RL Zoo's keys of one section: ``(path, value)`` items for :func:`_rename` (a mapped key
    under its knowfn name), notes for keys mapped or ignored, and problems for keys knowfn
    cannot honour. Per key (docs/agents.md has the table):

    * ``n_timesteps`` → ``total_steps`` (``--steps`` still wins);
    * ``policy: MlpPolicy | CnnPolicy`` ignored (knowfn picks the network from the
      observation space, the same choice); any other policy is an error;
    * ``policy_kwargs: "dict(net_arch=[256, 256])"`` → ``mlp_hidden: [256, 256]``; any other
      keyword is an error;
    * ``gradient_steps: G`` with ``train_freq: F`` → ``train_freq: F / G`` where G divides F
      (the same gradient updates per env step: knowfn makes one every ``train_freq`` steps);
      ``-1`` (one per env step collected) → ``train_freq: 1``; otherwise an error;
      ``gradient_steps: 1`` and ``tau: 1.0`` (SB3's hard target update) are what knowfn does;
    * ``env_wrapper: AtariWrapper``, ``frame_stack`` (when it is the stack breakout uses),
      ``n_envs`` and ``optimize_memory_usage`` are ignored with a note: knowfn's breakout
      does the Atari preprocessing itself, and knowfn trains on one env;
    * other wrappers, ``normalize``, ``env_kwargs``, a ``lin_`` learning-rate schedule: an
      error saying what to use.
    """
    data = doc.data[section] or {}
    items: list[tuple[tuple[Any, ...], Any]] = []
    notes: list[str] = []
    problems: list[Any] = []

    def at(key: str) -> str:
        line, col = doc.position((section, key), key=True)
        return f"{doc.file}:{line}:{col}: {key}"

    def refuse(key: str, message: str) -> None:
        problems.append(doc.problem((section, key), f"{key}: {message}", key=True))

    for key, value in data.items():
        path = (section, key)
        if key == "policy":
            if value in _NETWORK_POLICIES:
                notes.append(f"{at(key)}: {value!r} ignored: knowfn picks the network from "
                             f"the observation space (an MLP for vectors, the Nature CNN for "
                             f"images)")
            else:
                refuse(key, f"{value!r}: knowfn has no such policy (it builds an MLP for "
                            f"vector observations, the Nature CNN for images); drop the key")
        elif key == "policy_kwargs":
            hidden, why = _net_arch(value)
            if why is not None:
                refuse(key, why)
            else:
                items.append(((section, key, "mlp_hidden"), hidden))
                notes.append(f"{at(key)}: read as mlp_hidden: {hidden}")
        elif key == "gradient_steps":
            continue  # with train_freq, below
        elif key == "tau" and value in (1, 1.0) and not isinstance(value, bool):
            continue  # SB3's hard target update: what knowfn does
        elif key == "env_wrapper":
            names = _wrapper_names(value)
            if env.lower() == "breakout" and names and all(
                    n.rsplit(".", 1)[-1] == _ATARI_WRAPPER for n in names):
                notes.append(f"{at(key)}: {_ATARI_WRAPPER} ignored: knowfn's breakout does the "
                             f"Atari preprocessing itself (--env-arg preset=standard is "
                             f"DeepMind's: noop starts, max-pooled frame skip, 84x84 grey)")
            else:
                refuse(key, f"{', '.join(names) or value!r}: knowfn applies no env wrapper "
                            f"named in a config file; wrap the env in Python "
                            f"(agents.DQN(MyWrapper(env), config)), use --env breakout for "
                            f"Atari preprocessing, or drop the key")
        elif key == "frame_stack":
            stack = int(env_kwargs.get("stack", BREAKOUT_STACK))
            if env.lower() == "breakout" and value == stack:
                notes.append(f"{at(key)}: ignored: breakout already stacks {stack} frames")
            elif env.lower() == "breakout":
                refuse(key, f"{value!r}, but breakout stacks {stack} frames; pass --env-arg "
                            f"stack={value} (or drop the key)")
            else:
                refuse(key, f"knowfn stacks frames only in its breakout env; for {env!r} "
                            f"drop the key (or stack frames in the env)")
        elif key == "n_envs":
            if value != 1:
                notes.append(f"{at(key)}: {value!r} ignored: knowfn trains on one env "
                             f"(n_timesteps, train_freq and target_update_interval count "
                             f"its steps)")
        elif key == "optimize_memory_usage":
            notes.append(f"{at(key)}: ignored: knowfn's replay buffer already stores each "
                         f"frame once")
        elif key == "normalize":
            if value not in (False, None):
                refuse(key, "knowfn does not normalise observations or rewards "
                            "(VecNormalize); normalise in the env, or drop the key")
        elif key == "env_kwargs":
            shown = " ".join(f"--env-arg {k}={v}" for k, v in (
                value.items() if isinstance(value, dict) else []))
            refuse(key, f"env keywords come from the command line: {shown or '--env-arg '}"
                        f"{'' if shown else 'KEY=VALUE'}")
        elif key == "learning_rate" and isinstance(value, str) and value.startswith("lin_"):
            refuse(key, f"{value!r} is RL Zoo's linear schedule; knowfn's lr is constant: "
                        f"write learning_rate: {value.removeprefix('lin_')}")
        else:
            items.append((path, value))
    if "gradient_steps" in data:
        _gradient_steps(doc, section, data, items, notes, problems, at)
    return items, notes, problems


def _gradient_steps(doc: Any, section: str, data: dict[str, Any],
                    items: list[tuple[tuple[Any, ...], Any]], notes: list[str],
                    problems: list[Any], at: Any) -> None:
    """``gradient_steps`` with ``train_freq`` as knowfn's one update every ``train_freq``."""
    g, freq = data["gradient_steps"], data.get("train_freq")
    where = (section, "gradient_steps")
    if g in (1, 1.0):
        return  # what knowfn does
    if not isinstance(freq, int) or isinstance(freq, bool) or freq < 1:
        problems.append(doc.problem(where, f"gradient_steps: {g!r} needs a train_freq in env "
                                           f"steps beside it (knowfn makes one gradient "
                                           f"update every train_freq steps); give train_freq "
                                           f"and drop gradient_steps", key=True))
        return
    if g == -1:
        new = 1
    elif isinstance(g, int) and not isinstance(g, bool) and g > 1 and freq % g == 0:
        new = freq // g
    else:
        nearest = max(1, round(freq / g)) if isinstance(g, int | float) and g > 0 else 1
        problems.append(doc.problem(where, f"gradient_steps: {g!r} with train_freq: {freq}: "
                                           f"knowfn makes one gradient update every "
                                           f"train_freq env steps; write train_freq: "
                                           f"{nearest} (about the same updates per env step) "
                                           f"and drop gradient_steps", key=True))
        return
    for i, (path, _value) in enumerate(items):
        if path == (section, "train_freq"):
            items[i] = (path, new)
    shown = " (one update per env step collected)" if g == -1 else ""
    notes.append(f"{at('gradient_steps')}: train_freq: {freq}, gradient_steps: {g}{shown} read "
                 f"as train_freq: {new}: knowfn makes one gradient update every train_freq "
                 f"env steps, so the updates per env step are the same")


def _net_arch(value: Any) -> tuple[list[int], str | None]:
    """``policy_kwargs`` (RL Zoo's string ``"dict(net_arch=[256, 256])"`` or a mapping) →
    the hidden sizes, or why it cannot be read."""
    import ast

    kwargs: dict[str, Any] = {}
    if isinstance(value, dict):
        kwargs = dict(value)
    elif isinstance(value, str):
        try:
            call = ast.parse(value.strip(), mode="eval").body
        except SyntaxError:
            call = None
        if not (isinstance(call, ast.Call) and isinstance(call.func, ast.Name)
                and call.func.id == "dict" and not call.args):
            return [], (f"{value!r}: expected dict(net_arch=[...]) or a mapping "
                        f"{{net_arch: [...]}}; or set mlp_hidden: [256, 256] instead")
        for kw in call.keywords:
            try:
                kwargs[str(kw.arg)] = ast.literal_eval(kw.value)
            except ValueError:
                kwargs[str(kw.arg)] = ast.unparse(kw.value)
    else:
        return [], f"{value!r}: expected dict(net_arch=[...]); or set mlp_hidden instead"
    other = [k for k in kwargs if k != "net_arch"]
    if other:
        return [], (f"knowfn reads only net_arch (as mlp_hidden); {', '.join(other)} has no "
                    f"knowfn setting: drop it")
    arch = kwargs.get("net_arch")
    if not (isinstance(arch, list) and arch and all(
            isinstance(n, int) and not isinstance(n, bool) and n > 0 for n in arch)):
        return [], (f"net_arch {arch!r}: knowfn's Q-network takes one list of hidden sizes "
                    f"(net_arch=[256, 256]); set mlp_hidden: [...]")
    return list(arch), None


def _wrapper_names(value: Any) -> list[str]:
    """RL Zoo's ``env_wrapper``: a name, a list of names, or mappings name → kwargs."""
    entries = value if isinstance(value, list) else [value]
    names: list[str] = []
    for entry in entries:
        if isinstance(entry, str):
            names.append(entry)
        elif isinstance(entry, dict):
            names += [str(k) for k in entry]
    return names


def _rename(doc: Any, items: list[tuple[tuple[Any, ...], Any]]
            ) -> tuple[dict[str, Any], dict[str, tuple[Any, ...]], list[Any]]:
    """SB3's names → knowfn's; ``origin`` maps each field back to the path of the key the
    file wrote (an item whose path ends in a field name beyond the key is that field)."""
    from agents.errors import ConfigError
    from agents.overrides import apply_aliases

    values: dict[str, Any] = {}
    origin: dict[str, tuple[Any, ...]] = {}
    written: dict[str, str] = {}  # field -> the key the file gave it under
    problems = []
    for path, value in items:
        key, where = str(path[-1]), path[:2]  # (a mapped key: the file's key, e.g.
        # (section, "policy_kwargs", "mlp_hidden") is mlp_hidden, written as policy_kwargs)
        try:
            renamed = apply_aliases({key: value})
        except ConfigError as exc:
            problems.append(doc.problem(where, str(exc), key=True))
            continue
        for name, new in renamed.items():
            if name in values:  # (learning_rate, then lr: in either order, one is refused)
                first = written[name]
                problems.append(doc.problem(where, f"{first} and {where[-1]} are the same "
                                                   f"field, {name} (SB3's or RL Zoo's name "
                                                   f"and knowfn's); give it once", key=True))
                continue
            values[name], origin[name], written[name] = new, where, str(where[-1])
    return values, origin, problems


def _validate(doc: Any, values: dict[str, Any],
              origin: dict[str, tuple[Any, ...]]) -> tuple[dict[str, Any], list[Any]]:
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
            where = origin.get(name, (name,))
            if err["type"] == "extra_forbidden":
                msg = unknown_fields_message([str(where[-1])], DQNConfig.field_names())
                problems.append(doc.problem(where, msg.split("; fields are")[0] + "; "
                                            "knowfn config show lists the fields", key=True))
            else:
                problems.append(doc.problem(where, _type_message(name, err)))
        return {}, problems
    checked = {k: getattr(model, k) for k in model.model_fields_set}
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # (run-length warnings: said for the final config)
            DQNConfig.classic().replace(**checked)
    except ConfigError as exc:
        field = next((n for n in sorted(checked, key=len, reverse=True)
                      if str(exc).startswith(n) or f" {n} " in str(exc)), None)
        where = origin.get(field, (field,)) if field is not None else ()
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
