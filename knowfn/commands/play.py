"""`knowfn play`: the tutor alone plays; prints each game's score, their mean and the report.

``--rules`` takes a YAML rule file or, as ``knowfn train`` does, an importable module of
decorated functions (``envs_breakout.knowledge``); ``--only`` keeps the functions with the
given names or tags.

No agent is involved: in every state the tutor's advice is the action. Where the tutor has
no advice (every guide abstains, or every action a guide voted for is forbidden) the player
takes a *fallback* action, always within the constrains' mask: ``noop`` (default) takes action
0 if it is allowed and otherwise the first allowed action; ``random`` takes a uniformly random
allowed action from an RNG seeded by ``--seed``. Either way the game goes on, and the report's
``no_advice`` count says how often it happened.

Every episode is capped at ``--max-steps`` agent steps (27,000 = the ALE benchmark's 108,000
frames at frameskip 4) so that a tutor that never serves, or keeps a rally going forever,
still ends; a capped game says so.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from knowfn.commands import _args

HELP = "the tutor alone plays the env: each game's score, their mean, and the tutor's report"

DEFAULT_MAX_STEPS = 27_000


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", required=True,
                        help="'breakout' (the paper's env) or a Gymnasium id such as CartPole-v1")
    parser.add_argument("--rules", required=True, metavar="FILE|MODULE",
                        help="a YAML rule file, or a Python module of knowledge functions "
                             "(e.g. envs_breakout.knowledge)")
    parser.add_argument("--episodes", type=_args.at_least(1), default=10, metavar="N",
                        help="games to play (default 10)")
    parser.add_argument("--seed", type=_args.seed, default=0,
                        help="seeds the env, tutor and fallback (0 to 2**32 - 1)")
    parser.add_argument("--sticky", type=float, default=None, metavar="P",
                        help="sticky-action probability for Atari envs (default: the env's; "
                             "breakout: 0)")
    parser.add_argument("--preset", choices=("paper", "standard"), default=None,
                        help="breakout only: the env preset (default paper)")
    parser.add_argument("--max-steps", type=_args.at_least(1), default=DEFAULT_MAX_STEPS,
                        metavar="M",
                        help=f"cap per game in agent steps (default {DEFAULT_MAX_STEPS})")
    parser.add_argument("--fallback", choices=("noop", "random"), default="noop",
                        help="action when the tutor has no advice (default noop)")
    parser.add_argument("--only", default=None, metavar="NAMES",
                        help="play only the rules/functions with these names or tags "
                             "(comma-separated), e.g. --only follow_ball,wall")
    parser.add_argument("--format", choices=("table", "markdown", "json", "csv"),
                        default="table", help="format of the report (default table)")


def _env_options(args: argparse.Namespace) -> dict[str, Any]:
    from knowfn.errors import KnowfnError

    is_breakout = args.env.lower() == "breakout"
    opts: dict[str, Any] = {}
    if args.preset is not None:
        if not is_breakout:
            raise KnowfnError(f"--preset is for --env breakout, not {args.env!r}")
        opts["preset"] = args.preset
    if args.sticky is not None:
        if not 0.0 <= args.sticky < 1.0:
            raise KnowfnError(f"--sticky is a probability in [0, 1), got {args.sticky}")
        if is_breakout:
            opts["sticky_actions"] = args.sticky
        elif args.env.startswith("ALE/"):
            opts["repeat_action_probability"] = args.sticky
        else:
            raise KnowfnError(f"--sticky applies to Atari envs (breakout, ALE/...), not "
                              f"{args.env!r}")
    return opts


def _check_actions(tutor_actions: tuple[str, ...], env_actions: tuple[str, ...],
                   rules: str, env: str) -> None:
    """The rule file's actions must be the env's: by name where the env names them."""
    from knowfn.errors import KnowfnError

    numbered = env_actions == tuple(str(i) for i in range(len(env_actions)))
    if len(tutor_actions) != len(env_actions) or (not numbered and tutor_actions != env_actions):
        raise KnowfnError(
            f"{rules} declares actions {list(tutor_actions)}, but {env} has "
            f"{list(env_actions)}; write `actions: [{', '.join(env_actions)}]` (same order) "
            f"in the rule file")


def _load(source: str) -> tuple[list[Any], tuple[str, ...] | None]:
    """The knowledge functions of a rule file or a module, and a rule file's actions."""
    from knowfn.sources import load_knowledge

    k = load_knowledge(source)
    return list(k.functions), k.actions


def _select(rules: list[Any], only: str | None, path: str) -> list[Any]:
    """The functions named (or tagged) in ``--only``; all of them without it."""
    from knowfn.errors import KnowfnError

    if only is None:
        return list(rules)
    wanted = [w.strip() for w in only.split(",") if w.strip()]
    known = {f.name for f in rules} | {t for f in rules for t in f.tags}
    unknown = [w for w in wanted if w not in known]
    if unknown or not wanted:
        raise KnowfnError(f"--only {only!r}: {path} has no rule or tag {unknown or only!r}; "
                          f"it has {sorted(known)}")
    return [f for f in rules if f.name in wanted or set(f.tags) & set(wanted)]


def _format(report: Any, fmt: str) -> str:
    if fmt == "table":
        return str(report)
    return str(getattr(report, f"to_{fmt}")())


def run(args: argparse.Namespace) -> int:
    import random

    import numpy as np

    import knowfn
    from knowfn import envs
    from knowfn.errors import KnowfnError

    if args.episodes < 1:
        raise KnowfnError(f"--episodes must be at least 1, got {args.episodes}")
    if args.max_steps < 1:
        raise KnowfnError(f"--max-steps must be at least 1, got {args.max_steps}")
    functions, actions = _load(args.rules)
    tutor = knowfn.Tutor(_select(functions, args.only, args.rules), actions=actions,
                         seed=args.seed)
    env = envs.make(args.env, seed=None, **_env_options(args))
    _check_actions(tutor.actions, envs.action_names(env), args.rules, args.env)
    rng = random.Random(args.seed)
    scores: list[float] = []
    try:
        for game in range(args.episodes):
            obs, info = env.reset(seed=args.seed if game == 0 else None)
            score, steps, done = 0.0, 0, False
            while not done and steps < args.max_steps:
                advice = tutor.advise(obs, info)
                action = advice.action
                if action is None:
                    allowed = np.flatnonzero(advice.mask).tolist()
                    if args.fallback == "random":
                        action = rng.choice(allowed)
                    else:
                        action = 0 if advice.mask[0] else allowed[0]
                tutor.feedback(advice, action=action, followed=advice.action is not None)
                obs, reward, terminated, truncated, info = env.step(action)
                score += float(reward)
                steps += 1
                done = bool(terminated or truncated)
            capped = "" if done else f", capped at --max-steps {args.max_steps}"
            print(f"game {game + 1}: score {score:g} ({steps} steps{capped})", flush=True)
            scores.append(score)
    finally:
        env.close()
    mean = sum(scores) / len(scores)
    print(f"mean score over {len(scores)} games: {mean:.2f} "
          f"(min {min(scores):g}, max {max(scores):g})")
    print()
    print(_args.escape_controls(_format(tutor.report(), args.format)))
    sys.stdout.flush()
    return 0
