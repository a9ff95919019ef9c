"""`knowfn train`: train a DQN, with or without a tutor, into a run folder (resumable).

A top-floor command: it builds the env, the tutor and the config, and hands them to
:func:`agents.run.train_with` (imported inside :func:`run`, so ``knowfn check`` never pays for
torch). Resuming takes the run folder's own config unless ``--preset`` is given; ``--set``
changes apply on top, and :mod:`knowfn.runs.resume` decides whether the result is still the
same run.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from knowfn.commands import _args
from knowfn.sweep.spec import PRESETS, default_preset, kv_value

if TYPE_CHECKING:
    from agents import DQNConfig
    from agents.run import RunFolder

HELP = "train a DQN with a tutor (or without: --no-tutor) into a run folder; resumes"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", required=True,
                        help="'breakout', 'autoscale[:SCENARIO]' or a Gymnasium id with "
                             "discrete actions (CartPole-v1)")
    who = parser.add_mutually_exclusive_group()
    who.add_argument("--rules", metavar="FILE",
                     help="the tutor's rules: a YAML rule file, a shipped rule set by name "
                          "(breakout, cartpole, mountaincar, autoscale, breakout-follower), a "
                          "Python file of knowledge functions (my_rules.py) or a module path")
    who.add_argument("--no-tutor", action="store_true", help="train the plain DQN")
    parser.add_argument("--steps", type=_count, help="env steps of the run "
                        "(default: the preset's total_steps)")
    parser.add_argument("--out", required=True, metavar="RUN_DIR", type=_args.path,
                        help="run folder")
    parser.add_argument("--seed", type=_args.seed, default=None,
                        help="seed, 0 to 2**32 - 1 (default 0)")
    parser.add_argument("--preset", choices=PRESETS, default=None,
                        help="config preset (default: paper for breakout, autoscale for "
                        "autoscale[:SCENARIO], classic otherwise; cpu = Table 1 scaled to "
                        "--steps)")
    parser.add_argument("--config", metavar="FILE.yaml", type=_args.path,
                        help="hyperparameters from a YAML file of DQNConfig fields (SB3's "
                        "names too; a run's config.json works; an RL Zoo hyperparams file "
                        "keyed by env id: its --env section): on top of the preset, under "
                        "--set (knowfn config show prints one)")
    parser.add_argument("--set", dest="overrides", action="append", default=[],
                        metavar="NAME=VALUE", help="override a DQNConfig field, e.g. "
                        "--set lr=1e-3 --set double_dqn=false (repeatable); adaptive "
                        "tutoring: --set tau_schedule=uncertainty|performance, the DQfD "
                        "margin loss: --set margin_loss=1")
    parser.add_argument("--env-arg", dest="env_args", action="append", default=[],
                        metavar="KEY=VALUE", help="keyword for the env factory, e.g. "
                        "--env-arg preset=standard (repeatable; recorded for eval)")
    parser.add_argument("--label", help="name of this run in `knowfn compare` "
                        "(default: env + rules name)")
    parser.add_argument("--resume", action="store_true",
                        help="require a checkpoint to resume (resuming is automatic anyway)")
    parser.add_argument("--force", action="store_true",
                        help="overwrite whatever run RUN_DIR holds and start over")
    parser.add_argument("--threads", type=_args.at_least(1), default=1,
                        help="torch threads (default 1: fastest for small nets, safe on "
                        "shared machines)")
    parser.add_argument("--ablate", type=_args.at_least(1), default=None, metavar="EPISODES",
                        help="before training, measure each rule's effect on return (knowfn "
                        "play --ablate: EPISODES games per seed, 3 seeds, sticky 0.25 on "
                        "breakout) and keep it in RUN_DIR/ablation.json for knowfn report")
    parser.add_argument("--algo", choices=("dqn", "sb3-dqn", "maskable-ppo"), default="dqn",
                        help="dqn (knowfn's, default) or a Stable-Baselines3 agent through "
                        "knowfn.integrations (the sb3 extra): --set then takes the SB3 "
                        "constructor's keywords; the run folder is the same")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--tensorboard", action="store_true",
                        help="also log to RUN_DIR/tensorboard (needs tensorboard installed)")


def _ablate(args: argparse.Namespace, tutor: Any, env_kwargs: dict[str, Any]) -> Any:
    """``--ablate``: the tutor alone with each rule left out (:func:`knowfn.ablation.ablate`),
    on the run's env, before any training step (a rule that breaks the env fails fast)."""
    import knowfn.envs
    from knowfn.ablation import ablate
    from knowfn.commands._config_file import ablation_sticky
    from knowfn.errors import KnowfnError
    from knowfn.sources import load_knowledge

    if tutor is None or not args.rules:
        raise KnowfnError("--ablate measures the rules' effects: give --rules (not --no-tutor)")
    k = load_knowledge(args.rules)  # the source itself: a rule set brings its features
    kwargs, sticky = ablation_sticky(args.env, dict(env_kwargs))  # breakout: else one game
    import dataclasses

    result = ablate(k.rules if k.rules is not None else list(k.functions),
                    lambda: knowfn.envs.make(args.env, **kwargs), actions=tutor.actions,
                    features=k.features, episodes=args.ablate, env_name=args.env,
                    sticky=sticky, progress=lambda m: print(f"ablate: {m}", file=sys.stderr))
    return dataclasses.replace(result, rules_sha256=k.sha256)


def _keep_ablation(ablation: Any, out: Path) -> None:
    """Training did not finish (refused, failed, interrupted): the ablation, computed before
    it, is written beside the run folder (not into it: the folder may hold another run)."""
    keep = out.parent / f"{out.name}-ablation.json"
    try:
        written = ablation.save(keep)
    except Exception as exc:  # noqa: BLE001 - the training's error is the one to report
        print(f"rule effects (before training) could not be kept: {exc}", file=sys.stderr)
        return
    print(f"rule effects (before training) kept in {written} (training did not finish); "
          f"knowfn report reads them from a run folder's ablation.json", file=sys.stderr)


def _count(text: str) -> int:
    """A positive whole number of steps: ``50000``, ``50_000`` or ``5e4``."""
    try:
        number = float(text.replace("_", ""))
        value = int(number)
    except (ValueError, OverflowError):  # OverflowError: inf
        raise argparse.ArgumentTypeError(f"expected a whole number of steps (e.g. 50000 or "
                                         f"5e4), got {text!r}") from None
    if value != number:
        raise argparse.ArgumentTypeError(f"expected a whole number of steps, got {text!r}")
    if not 0 < value <= _args.STEPS_MAX:
        raise argparse.ArgumentTypeError(f"expected a number of steps from 1 to "
                                         f"{_args.STEPS_MAX:.0e}, got {text!r}")
    return value


def parse_kv(items: list[str], what: str) -> dict[str, Any]:
    """``KEY=VALUE`` strings → dict; values parsed as JSON scalars when they are, and
    true/false/yes/no/on/off/none in any case as bools and None
    (:func:`knowfn.sweep.spec.kv_value`); any other
    text stays a string. ``seed`` is refused: ``--seed`` sets it."""

    from knowfn.errors import KnowfnError

    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise KnowfnError(f"{what} expects KEY=VALUE, got {item!r}")
        if key == "seed":
            raise KnowfnError(f"{what} seed={raw}: the seed is set with --seed (the env's and "
                              f"the agent's together), not {what}")
        out[key] = kv_value(raw)
    return out


def sb3_keywords(items: list[str], algo: str) -> dict[str, Any]:
    """``--set`` for ``--algo sb3-dqn|maskable-ppo``: :func:`parse_kv`, then each value of a
    keyword whose default in the SB3 constructor is a number or a bool read as one, with
    knowfn's own grammar (``1_000``, ``.99``, ``32.0`` for an integer; ``none`` only where
    the default is None), so a value SB3 would only trip over inside learn() is one line
    here, naming the keyword."""
    import inspect

    from agents.overrides import parse_value
    from knowfn.errors import KnowfnError
    from knowfn.integrations.dqn import TutoredDQN

    values = parse_kv(items, "--set")
    model: type = TutoredDQN
    if algo == "maskable-ppo":
        from knowfn.integrations.ppo import TutoredMaskablePPO

        model = TutoredMaskablePPO
    params = {name: p.default for cls in reversed(model.__mro__)
              if "__init__" in vars(cls)
              for name, p in inspect.signature(vars(cls)["__init__"]).parameters.items()}
    kinds = {bool: bool, int: int, float: float}
    raw = dict(item.partition("=")[::2] for item in items)
    for key, value in list(values.items()):
        kind = kinds.get(type(params.get(key)))
        if kind is None or type(value) is kind:
            continue
        try:
            values[key] = parse_value(key, kind, str(raw[key]).strip())
        except Exception as exc:  # noqa: BLE001 - agents' ConfigError: one line either way
            raise KnowfnError(f"--set {key}={raw[key]}: {exc} (SB3's default is "
                              f"{params[key]!r})") from None
    return values


def load_tutor(source: str, *, seed: int, text: str | None = None,
               copy: str | Path | None = None, allow_imports: bool = True) -> tuple[Any, Any]:
    """(tutor, RulesInfo) from a YAML file or a module of knowledge functions.

    ``copy`` (or ``text``): a run folder's copy of the rules, loaded instead of ``source``;
    ``allow_imports`` as in :func:`knowfn.sources.load_knowledge`.
    """
    from knowfn.runs import RulesInfo
    from knowfn.sources import load_knowledge

    k = load_knowledge(source, text=text, copy=copy, allow_imports=allow_imports)
    return k.tutor(seed=seed), RulesInfo(k.name, k.text, k.sha256)


def make_env(name: str, seed: int | None, kwargs: dict[str, Any], where: str) -> Any:
    """``knowfn.envs.make`` with the env factory's refusal of a keyword as one clear error
    (``where`` says where the keywords came from: ``--env-arg`` or a run.json). Any failure
    to build the env counts, not only TypeError/ValueError: a value the factory does not
    check fails deeper down (a division, OpenCV's resize), before any training step."""
    import knowfn.envs
    from knowfn.errors import KnowfnError, keywords_refused

    try:
        return knowfn.envs.make(name, seed=seed, **kwargs)
    except KnowfnError:
        raise
    except Exception as exc:  # noqa: BLE001 - one line naming the keywords, not a traceback
        raise KnowfnError(f"{where}: the env {name!r} refused "
                          f"{keywords_refused(kwargs, exc)}") from None


TUTOR_ONLY = frozenset({
    "tau_schedule", "tau_start", "tau_end", "tau_decay_steps", "tau_decay_fraction", "advise",
    "use_masks", "margin_loss", "margin", "imitation", "imitation_weights", "qfilter",
    "pretrain_updates", "handover"})
"""DQNConfig fields that only a tutored run reads (``n_step`` is the TD target's own)."""


def build_config(args: argparse.Namespace, resumed: RunFolder | None) -> DQNConfig:
    """The run's DQNConfig: preset (or the resumed run's own config) < ``--config`` file (its
    section for ``--env`` where it is RL Zoo's layout; its notes printed as warnings) <
    ``--set`` < ``--steps``/``--seed``, applied as one change so no intermediate value is
    checked; decays given as fractions become step counts (the run folder records those).
    Run-length warnings (a warm-up or decay longer than the run) are printed once."""
    import warnings

    from agents import DQNConfig
    from agents.overrides import RunLengthWarning, run_length_problems
    from knowfn.commands import _config_file as config_file
    from knowfn.errors import KnowfnError

    changes: dict[str, Any] = {}
    if args.config:  # a flat file of fields, or RL Zoo's sections keyed by env id
        read = config_file.read(args.config, env=args.env,
                                env_kwargs=parse_kv(args.env_args, "--env-arg"))
        if read.section is not None:
            print(f"knowfn train: --config {args.config}: section {read.section!r} for --env "
                  f"{args.env}", file=sys.stderr)
        for note in read.notes:
            print(f"knowfn train: warning: {note}", file=sys.stderr)
        changes = dict(read.values)
    named = changes.get("preset")  # a config file may name the preset it starts from
    preset = args.preset or (named if named in PRESETS else None)
    overrides = DQNConfig.parse_overrides(args.overrides)
    idle = sorted(set(overrides) & TUTOR_ONLY) if getattr(args, "no_tutor", False) else []
    if idle:  # (accepted, and without a tutor they change nothing: say so)
        print(f"knowfn train: warning: --set {', '.join(idle)}: tutoring settings, with no "
              f"effect on a run without a tutor (--no-tutor)", file=sys.stderr)
    for flag, field, given in (("--steps", "total_steps", args.steps),
                               ("--seed", "seed", args.seed)):
        if given is not None and field in overrides and overrides[field] != given:
            raise KnowfnError(f"{flag} {given} and --set {field}={overrides[field]} ask for "
                              f"two different {field}; give one of them")
    changes.update(overrides)
    if args.steps is not None:
        changes["total_steps"] = args.steps
    if args.seed is not None:
        changes["seed"] = args.seed
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RunLengthWarning)
        if resumed is not None and preset is None:
            base = resumed.config()  # resuming: the run's own config, unless told otherwise
        else:
            preset = preset or default_preset(args.env)
            steps = changes.get("total_steps")
            base = DQNConfig.preset_named(preset, **(
                {"total_steps": steps} if preset == "cpu" and steps else {}))
        asked = base.replace(**changes)
        config = asked.resolved()
    # (on the config as asked: a decay given as a share of the run can say "more --steps")
    for message in run_length_problems(asked, tutored=not getattr(args, "no_tutor", False)):
        print(f"knowfn train: warning: {message}", file=sys.stderr)
    return config


def _train_sb3(args: argparse.Namespace) -> int:
    """``--algo sb3-dqn|maskable-ppo``: :func:`knowfn.integrations.sb3.train` into the same
    run folder layout, so report, compare and the HTML report read it."""
    from knowfn.errors import KnowfnError

    for flag, given in (("--preset", args.preset), ("--config", args.config),
                        ("--ablate", args.ablate), ("--resume", args.resume or None),
                        ("--tensorboard", args.tensorboard or None)):
        if given is not None:
            raise KnowfnError(f"{flag} is for --algo dqn; with --algo {args.algo} give SB3's "
                              f"keywords with --set NAME=VALUE (e.g. --set learning_rate=1e-3)")
    if not args.rules and not args.no_tutor:
        raise KnowfnError("give --rules FILE or --no-tutor")
    try:
        from knowfn.integrations import sb3
        if args.algo == "maskable-ppo":
            import sb3_contrib  # noqa: F401 - MaskablePPO's package, asked for here once
    except ImportError as exc:
        raise KnowfnError(f"--algo {args.algo} needs Stable-Baselines3 and sb3-contrib "
                          f"({exc}); pip install 'knowfn[sb3]'") from None
    seed = args.seed or 0
    env_kwargs = parse_kv(args.env_args, "--env-arg")

    def make() -> Any:  # (a refusal is one line; the folder it would have made is removed)
        return make_env(args.env, seed, env_kwargs, "--env-arg")

    make.__name__ = args.env  # the run folder records the env by this name
    try:
        sb3.train(args.out, make, algo=args.algo, rules=args.rules, seed=seed,
                  steps=args.steps or 20_000, algo_kwargs=sb3_keywords(args.overrides, args.algo),
                  env_kwargs=env_kwargs, label=args.label, force=args.force,
                  log=lambda m: print(m, file=sys.stderr))
    except sb3.ModelError as exc:
        if not exc.keywords:
            raise KnowfnError(str(exc)) from None
        model = "MaskablePPO" if args.algo == "maskable-ppo" else "DQN"
        raise KnowfnError(f"--set: {exc}; with --algo {args.algo}, --set takes the keywords "
                          f"of SB3's {model} constructor (e.g. --set learning_rate=1e-3) and "
                          f"knowfn's tau_start/tau_end/tau_fraction") from None
    print(f"trained {args.out} with {args.algo}: knowfn report {args.out}")
    return 0


def run(args: argparse.Namespace) -> int:
    import warnings

    if args.resume and args.force:
        from knowfn.errors import KnowfnError

        raise KnowfnError("--resume (continue the run in RUN_DIR) and --force (discard it and "
                          "start over) contradict each other; give one of them")
    from knowfn.envs import with_absolute_trace
    from knowfn.runs import RUN_FILE

    if not (Path(args.out) / RUN_FILE).is_file():  # (a run resumed keeps the name it recorded)
        args.env = with_absolute_trace(args.env)
    if args.algo != "dqn":
        return _train_sb3(args)

    from agents.overrides import RunLengthWarning

    with warnings.catch_warnings():  # (build_config says them once; configs made later don't)
        warnings.simplefilter("ignore", RunLengthWarning)
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    import torch

    import knowfn.envs
    from agents import AgentError
    from agents.run import RunFolder, TrainSpec, train_with
    from knowfn.errors import KnowfnError
    from knowfn.runs import RULES_COPY, RUN_FILE
    from knowfn.sources import MODULE_PREFIX, PYFILE_PREFIX

    torch.set_num_threads(max(1, args.threads))
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise KnowfnError(f"--out {out}: exists and is not a folder; give a new folder or a "
                          f"run folder")
    try:
        folder = RunFolder(args.out)
        old = folder.info() if folder.exists() and not args.force else None
        config = build_config(args, folder if old is not None else None)
        env_kwargs = parse_kv(args.env_args, "--env-arg")
        if old is not None and not args.env_args:
            env_kwargs = dict(old.get("env_kwargs") or {})

        tutor, rules = None, None
        if args.rules:
            tutor, rules = load_tutor(args.rules, seed=config.seed)
        elif not args.no_tutor:
            source = str(old.get("rules_file") or RULES_COPY) if old is not None else ""
            if old is not None and old.get("rules_copy") and source.startswith(
                    (MODULE_PREFIX, PYFILE_PREFIX)):
                module = source.removeprefix(MODULE_PREFIX).removeprefix(PYFILE_PREFIX)
                raise KnowfnError(
                    f"{folder.file(RUN_FILE)} names the Python rules {module!r} as the run's "
                    f"rules; resuming would import (run) them, so name them yourself: "
                    f"--rules {module}")
            if old is not None and old.get("rules_copy"):
                # resuming: the run folder's copy of the rules is the run's truth
                if not folder.file(RULES_COPY).is_file():
                    named = old.get("rules_file") or "its name is not recorded"
                    raise KnowfnError(
                        f"{folder.file(RULES_COPY)}: the run's copy of its rules is missing "
                        f"(deleted or moved?); put it back, or give the run's rules file "
                        f"with --rules FILE ({named}; a resume checks that it is the same "
                        f"text)")
                tutor, rules = load_tutor(source, seed=config.seed,
                                          copy=folder.file(RULES_COPY))
            elif old is None or old.get("tutor"):
                raise KnowfnError("give --rules FILE (a YAML rule file) or --no-tutor to train "
                                  "the plain DQN")
        where = "--env-arg" if args.env_args else f"{folder.file(RUN_FILE)} env_kwargs"
        env = make_env(args.env, config.seed, env_kwargs, where)
        if tutor is not None:  # (here, so the error names the rules and the env)
            _args.check_actions(tutor.actions, env, args.rules or str(folder.file(RULES_COPY)),
                                args.env)
        spec = TrainSpec(
            env, config, args.env, tutor, env_kwargs=env_kwargs, rules=rules,
            env_sha256=knowfn.envs.file_sha256(args.env), label=args.label,
            resume=True if args.resume else None, force=args.force,
            progress=not args.no_progress and sys.stderr.isatty(),
            tensorboard=args.tensorboard, log=lambda m: print(m, file=sys.stderr))
        ablation = _ablate(args, tutor, env_kwargs) if args.ablate else None
        try:
            agent, result = train_with(args.out, spec)
        except BaseException:
            if ablation is not None:  # (minutes of play: not lost to a refused or cut run)
                _keep_ablation(ablation, out)
            raise
    except AgentError as exc:
        raise KnowfnError(str(exc)) from None
    if ablation is not None:
        print(f"rule effects (before training): {ablation.save(args.out)}", file=sys.stderr)
    returns = agent.history.episode_returns
    last = returns[-10:]
    recent = (f"mean return of the last {len(last)}: {sum(last) / len(last):.1f}" if last
              else "no episode finished yet")
    updates = int(getattr(agent, "updates", 0))
    none = (" — no gradient update (the warm-up, learning_starts, or the first minibatch "
            "and train_freq came after the end of the run), so the network is untrained and "
            "what scored was the tutor and the random actions" if updates == 0 else "")
    print(f"trained {args.out}: {agent.step:,} steps, {len(returns)} episodes, {recent}, "
          f"{result.sps:.0f} steps/s, {updates:,} gradient updates{none}")
    if tutor is not None:
        print(f"accuracy report: knowfn report {args.out}")
    print(f"learned policy alone: knowfn eval {args.out}")
    return 0
