"""`knowfn train`: train a DQN, with or without a tutor, into a run folder (resumable)."""

from __future__ import annotations

import argparse
import sys
from typing import Any

HELP = "train a DQN with a tutor (or without: --no-tutor) into a run folder; resumes"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", required=True,
                        help="'breakout' or a Gymnasium id with discrete actions (CartPole-v1)")
    who = parser.add_mutually_exclusive_group()
    who.add_argument("--rules", metavar="FILE",
                     help="YAML rule file (or a Python module path of knowledge functions)")
    who.add_argument("--no-tutor", action="store_true", help="train the plain DQN")
    parser.add_argument("--steps", type=_count, help="env steps of the run "
                        "(default: the preset's total_steps)")
    parser.add_argument("--out", required=True, metavar="RUN_DIR", help="run folder")
    parser.add_argument("--seed", type=int, default=None, help="seed (default 0)")
    parser.add_argument("--preset", choices=("classic", "paper", "cpu", "atari"), default=None,
                        help="config preset (default: paper for breakout, classic otherwise; "
                        "cpu = Table 1 scaled to --steps)")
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
    parser.add_argument("--threads", type=int, default=1,
                        help="torch threads (default 1: fastest for small nets, safe on "
                        "shared machines)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--tensorboard", action="store_true",
                        help="also log to RUN_DIR/tensorboard (needs tensorboard installed)")


def _count(text: str) -> int:
    try:
        value = int(float(text.replace("_", "")))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of steps, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive number of steps, got {text!r}")
    return value


def parse_kv(items: list[str], what: str) -> dict[str, Any]:
    """``KEY=VALUE`` strings → dict; values parsed as JSON scalars when they are."""
    import json

    from knowfn.errors import KnowfnError

    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key:
            raise KnowfnError(f"{what} expects KEY=VALUE, got {item!r}")
        try:
            out[key] = json.loads(raw)
        except ValueError:
            out[key] = raw
    return out


def load_tutor(source: str, *, seed: int, text: str | None = None) -> tuple[Any, Any]:
    """(tutor, RulesInfo) from a YAML file or a module of knowledge functions.

    ``text``: the rules' source to load instead of reading ``source`` (a run folder's copy).
    """
    from agents.run import RulesInfo
    from knowfn.sources import load_knowledge

    k = load_knowledge(source, text=text)
    return k.tutor(seed=seed), RulesInfo(k.name, k.text, k.sha256)


def run(args: argparse.Namespace) -> int:
    import torch

    import knowfn.envs
    from agents import AgentError, DQNConfig
    from agents.run import RULES_COPY, RunFolder, train
    from knowfn.errors import KnowfnError

    torch.set_num_threads(max(1, args.threads))
    try:
        folder = RunFolder(args.out)
        old = folder.info() if folder.exists() and not args.force else None
        preset = args.preset or ("paper" if args.env.lower() == "breakout" else "classic")
        if old is not None and args.preset is None:
            base = folder.config()  # resuming: the run's own config, unless told otherwise
        else:
            scaled = {"total_steps": args.steps} if preset == "cpu" and args.steps else {}
            base = DQNConfig.preset_named(preset, **scaled)
        config = base.with_overrides(args.overrides)
        changes: dict[str, Any] = {}
        if args.steps is not None:
            changes["total_steps"] = args.steps
        if args.seed is not None:
            changes["seed"] = args.seed
        config = config.replace(**changes)
        env_kwargs = parse_kv(args.env_args, "--env-arg")
        if old is not None and not args.env_args:
            env_kwargs = dict(old.get("env_kwargs") or {})

        tutor, rules = None, None
        if args.rules:
            tutor, rules = load_tutor(args.rules, seed=config.seed)
        elif not args.no_tutor:
            if old is not None and old.get("rules_copy"):
                # resuming: the run folder's copy of the rules is the run's truth
                tutor, rules = load_tutor(old.get("rules_file") or RULES_COPY, seed=config.seed,
                                          text=folder.file(RULES_COPY).read_text("utf-8"))
            elif old is None or old.get("tutor"):
                raise KnowfnError("give --rules FILE (a YAML rule file) or --no-tutor to train "
                                  "the plain DQN")
        env = knowfn.envs.make(args.env, seed=config.seed, **env_kwargs)
        agent, result = train(
            args.out, env, config, tutor=tutor, env_name=args.env, env_kwargs=env_kwargs,
            rules=rules, label=args.label, resume=True if args.resume else None,
            force=args.force, progress=not args.no_progress and sys.stderr.isatty(),
            tensorboard=args.tensorboard, log=lambda m: print(m, file=sys.stderr))
    except AgentError as exc:
        raise KnowfnError(str(exc)) from None
    returns = agent.history.episode_returns
    last = returns[-10:]
    mean = sum(last) / len(last) if last else float("nan")
    print(f"trained {args.out}: {agent.step:,} steps, {len(returns)} episodes, mean return "
          f"of the last {len(last)}: {mean:.1f}, {result.sps:.0f} steps/s")
    if tutor is not None:
        print(f"accuracy report: knowfn report {args.out}")
    print(f"learned policy alone: knowfn eval {args.out}")
    return 0
