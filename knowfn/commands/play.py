"""`knowfn play`: the tutor alone plays; prints each game's score, their mean and the report.

``--rules`` takes a YAML rule file or, as ``knowfn train`` does, an importable module of
decorated functions (``envs_breakout.knowledge``); ``--only`` keeps the functions with the
given names or tags.

No agent is involved: in every state the tutor's advice is the action. Where the tutor has
no advice (every guide abstains, or every action a guide voted for is forbidden) the player
takes a *fallback* action, always within the constrains' mask: ``noop`` (default) takes the
env's no-op (an action named hold/noop/stay/idle/none, else action 0) if it is allowed and
otherwise the first allowed action; ``random`` takes a uniformly random
allowed action from an RNG seeded by ``--seed``. Either way the game goes on, and the report's
``no_advice`` count says how often it happened. The loop is :func:`knowfn.playing.play_game`.

Every episode is capped at ``--max-steps`` agent steps (27,000 = the ALE benchmark's 108,000
frames at frameskip 4) so that a tutor that never serves, or keeps a rally going forever,
still ends; a capped game says so.

``--ablate`` prints, instead of the games, the effect of each rule on the return
(:func:`knowfn.ablation.ablate`): every rule left out in turn, over ``--episodes`` games for
each of ``--seeds`` seeds (``--seed``, ``--seed``+1, ...), paired, with a 90% interval;
``--shapley N`` samples Shapley values instead (automatic above 10 rules). The paper's
Breakout is deterministic, so there the ablation plays with sticky actions 0.25 unless
``--sticky`` says otherwise (and says so), or every seed would replay one game.

``--video out.mp4`` records the first game (``--video-episodes N``: the first N, in one file)
with Gymnasium's ``RecordVideo``, as ``knowfn eval --video`` does (:mod:`knowfn.video`).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from knowfn import playing as _playing
from knowfn.commands import _args
from knowfn.commands._config_file import ABLATE_BREAKOUT_STICKY, ablation_sticky, with_sticky

HELP = "the tutor alone plays the env: each game's score, their mean, and the tutor's report"

DEFAULT_MAX_STEPS = _playing.DEFAULT_MAX_STEPS
#: Seeds an ablation plays unless --seeds is given.
ABLATE_SEEDS = 3


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--env", required=True,
                        help="'breakout' (the paper's env) or a Gymnasium id such as CartPole-v1")
    parser.add_argument("--rules", required=True, metavar="FILE|MODULE",
                        help="a YAML rule file, or a Python module of knowledge functions "
                             "(e.g. envs_breakout.knowledge)")
    parser.add_argument("--episodes", type=_args.at_least(1), default=10, metavar="N",
                        help="games to play (default 10; with --ablate: per seed)")
    parser.add_argument("--seed", type=_args.seed, default=0,
                        help="seeds the env, tutor and fallback (0 to 2**32 - 1)")
    parser.add_argument("--sticky", type=_args.repeat_probability, default=None, metavar="P",
                        help="sticky-action probability for Atari envs (default: the env's; "
                             f"breakout: 0, or {ABLATE_BREAKOUT_STICKY} with --ablate)")
    parser.add_argument("--preset", choices=("paper", "standard"), default=None,
                        help="breakout only: the env preset (default paper)")
    parser.add_argument("--env-arg", dest="env_args", action="append", default=[],
                        metavar="KEY=VALUE", help="keyword for the env factory, as knowfn "
                        "train takes it, e.g. --env-arg max_replicas=20 (repeatable)")
    parser.add_argument("--max-steps", type=_args.at_least(1), default=DEFAULT_MAX_STEPS,
                        metavar="M",
                        help=f"cap per game in agent steps (default {DEFAULT_MAX_STEPS})")
    parser.add_argument("--fallback", choices=("noop", "random"), default="noop",
                        help="action when the tutor has no advice (default noop: the action "
                        "named hold/noop/stay/idle/none, else action 0)")
    parser.add_argument("--only", default=None, metavar="NAMES",
                        help="play only the rules/functions with these names or tags "
                             "(comma-separated), e.g. --only follow_ball,wall")
    parser.add_argument("--format", choices=("table", "markdown", "json", "csv"),
                        default="table", help="format of the report (default table; with "
                                              "--ablate: table or json). With json or csv, "
                                              "standard output holds the report alone (the "
                                              "games' lines go to standard error)")
    _args.add_video_arguments(parser, "game")
    parser.add_argument("--ablate", action="store_true",
                        help="instead of the games: the effect of each rule on the return "
                             "(each left out in turn, on the same games; 90%% interval over "
                             "seeds x episodes). Breakout is deterministic: its ablation uses "
                             f"--sticky {ABLATE_BREAKOUT_STICKY} unless --sticky is given")
    parser.add_argument("--seeds", type=_args.at_least(1), default=None, metavar="N",
                        help=f"with --ablate: play --episodes games for each of N seeds, "
                             f"--seed to --seed+N-1 (default {ABLATE_SEEDS})")
    parser.add_argument("--shapley", type=_args.at_least(2), default=None, metavar="SAMPLES",
                        help="with --ablate: a sampled Shapley estimate from SAMPLES random "
                             "orders of the rules (automatic above 10 rules, one per game)")
    parser.add_argument("--save", type=_args.path, default=None, metavar="FILE|RUN_DIR",
                        help="with --ablate: also write the ablation as JSON (a folder: "
                             "its ablation.json)")


def _env_options(args: argparse.Namespace) -> dict[str, Any]:
    from knowfn.commands.train import parse_kv
    from knowfn.errors import KnowfnError

    opts: dict[str, Any] = parse_kv(args.env_args, "--env-arg")
    if args.preset is not None:
        if args.env.lower() != "breakout":
            raise KnowfnError(f"--preset is for --env breakout, not {args.env!r}")
        if opts.get("preset", args.preset) != args.preset:
            raise KnowfnError(f"--preset {args.preset} and --env-arg preset={opts['preset']} "
                              f"ask for two presets; give one of them")
        opts["preset"] = args.preset
    return with_sticky(args.env, opts, args.sticky, "--env")


def _make(name: str, opts: dict[str, Any]) -> Any:
    """The env, a keyword it refuses (``--env-arg max_replica=20``) one line naming it."""
    from knowfn.commands.train import make_env

    return make_env(name, None, opts, "--env-arg")


def _load(source: str) -> tuple[list[Any], tuple[str, ...] | None, str]:
    """The knowledge functions of a rule file or a module, a rule file's actions, and the
    source's sha256 (what an ablation records)."""
    from knowfn.sources import load_knowledge

    k = load_knowledge(source)
    return list(k.functions), k.actions, k.sha256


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


def _check_ablate_options(args: argparse.Namespace) -> None:
    from knowfn.errors import KnowfnError

    if args.episodes < 1:
        raise KnowfnError(f"--episodes must be at least 1, got {args.episodes}")
    if args.max_steps < 1:
        raise KnowfnError(f"--max-steps must be at least 1, got {args.max_steps}")
    if not args.ablate:
        given = [f"--{n}" for n in ("seeds", "shapley", "save") if getattr(args, n) is not None]
        if given:
            raise KnowfnError(f"{', '.join(given)}: only with --ablate")
        return
    if args.format not in ("table", "json"):
        raise KnowfnError(f"--format {args.format}: --ablate prints a table or json")
    last = args.seed + (args.seeds or ABLATE_SEEDS) - 1
    if last > _args.SEED_MAX:
        raise KnowfnError(f"--seed {args.seed} with --seeds {args.seeds or ABLATE_SEEDS} "
                          f"reaches seed {last}, above {_args.SEED_MAX}; lower --seed")
    if args.save is not None:
        from knowfn.ablation.result import save_target

        _args.check_output_file(save_target(args.save), "--save")


def _ablate(args: argparse.Namespace, functions: list[Any], actions: tuple[str, ...], *,
            subset: bool, sha: str) -> int:
    """``--ablate``: the effect of each rule on the return, as a table or JSON."""
    import dataclasses

    from knowfn.ablation import ablate
    from knowfn.ablation.result import save_refusal, save_target
    from knowfn.errors import KnowfnError

    only = tuple(w.strip() for w in args.only.split(",") if w.strip()) \
        if subset and args.only is not None else None
    if args.save is not None:  # (before the games: an ablation can take hours)
        file = save_target(args.save)
        refused = save_refusal(file, args.env, sha, only)
        if refused is not None:
            raise KnowfnError(f"--save {args.save}: {refused}; nothing was played")

    opts, sticky = ablation_sticky(args.env, _env_options(args))
    if args.sticky is None and sticky is not None:
        print(f"ablate: breakout's paper preset is deterministic; playing with sticky "
              f"actions {sticky} (--sticky P to choose) so that games differ",
              file=sys.stderr, flush=True)
    env = _make(args.env, opts)
    try:
        _args.check_actions(actions, env, args.rules, args.env)
    except BaseException:
        env.close()
        raise
    n_seeds = args.seeds or ABLATE_SEEDS
    result = ablate(functions, lambda: env, actions=actions, episodes=args.episodes,
                    seeds=range(args.seed, args.seed + n_seeds), max_steps=args.max_steps,
                    fallback=args.fallback, shapley_samples=args.shapley, env_name=args.env,
                    sticky=sticky, progress=lambda line: print(f"ablate: {line}",
                                                               file=sys.stderr, flush=True))
    result = dataclasses.replace(result, rules_sha256=sha, only=only)
    text = result.to_json() if args.format == "json" else str(result)
    print(_args.escape_controls(text))
    if args.save is not None:
        print(_args.escape_controls(f"ablation written to {result.save(args.save)}"),
              file=sys.stderr)
    sys.stdout.flush()
    return 0


def run(args: argparse.Namespace) -> int:
    import random

    import knowfn
    from knowfn import video
    from knowfn.errors import KnowfnError

    _check_ablate_options(args)
    if args.ablate and (args.video is not None or args.video_episodes is not None):
        raise KnowfnError("--video records games played, and --ablate plays many variants "
                          "of them: drop one of the two")
    target, video_episodes = video.options(args.video, args.video_episodes, args.episodes)
    functions, actions, sha = _load(args.rules)
    selected = _select(functions, args.only, args.rules)
    tutor = knowfn.Tutor(selected, actions=actions, seed=args.seed)
    if args.ablate:  # (an --only that keeps every rule measures the whole set)
        return _ablate(args, selected, tutor.actions, subset=len(selected) < len(functions),
                       sha=sha)
    render = video.render_kwargs(args.env) if target is not None else {}
    env = _make(args.env, {**_env_options(args), **render})
    recording: Any = None
    try:
        _args.check_actions(tutor.actions, env, args.rules, args.env)
        if target is not None:
            video.check_renders(env, args.env)
            recording = video.Recording(env, target, video_episodes)
            env = recording.env
    except BaseException:
        env.close()
        raise
    if (args.env.lower() == "breakout" and not args.sticky and args.fallback == "noop"
            and (args.preset or "paper") == "paper"):  # (standard: noop starts differ)
        print("note: the paper's Breakout is deterministic: games (and --seed) differ only "
              "where the tutor breaks a tie, often nowhere; --sticky 0.25 (or --fallback "
              "random) makes games differ", file=sys.stderr)
    rng = random.Random(args.seed)
    scores: list[float] = []
    written = None
    # json/csv: standard output holds the report alone, so it can be piped to a parser;
    # the games' lines go to standard error.
    out = sys.stdout if args.format in ("table", "markdown") else sys.stderr
    try:
        for game in range(args.episodes):
            played = _playing.play_game(tutor, env, seed=args.seed if game == 0 else None,
                                        max_steps=args.max_steps, fallback=args.fallback,
                                        rng=rng)
            capped = f", capped at --max-steps {args.max_steps}" if played.capped else ""
            print(f"game {game + 1}: score {played.score:g} ({played.steps} steps{capped})",
                  file=out, flush=True)
            scores.append(played.score)
        if recording is not None:
            written = recording.finish()
    except BaseException:
        if recording is not None:
            recording.discard()
        raise
    finally:
        if recording is None:
            env.close()
    mean = sum(scores) / len(scores)
    print(f"mean score over {len(scores)} games: {mean:.2f} "
          f"(min {min(scores):g}, max {max(scores):g})", file=out)
    if written is not None:
        print(_args.escape_controls(str(written)), file=out)
    if out is sys.stdout:
        print()
    print(_args.escape_controls(_format(tutor.report(), args.format)))
    sys.stdout.flush()
    return 0
