"""`knowfn eval`: play a run's learned policy alone (tau = 0) and print its game scores.

The constrain masks come from the run folder's copy of its rules. A run folder is data that
anyone may have edited, so eval never imports Python because the folder says so: when run.json
names a Python module as the rules (``"rules_file": "python:..."``), or the rules copy imports
modules (``features.import``), eval stops with a message saying so, unless the user names the
rules (``--rules SOURCE``), trusts the folder (``--trust-run-rules``), or evaluates without
masks (``--no-masks``). A copy that is a shipped rule file byte for byte
(``rules/autoscale.yaml`` imports ``envs_autoscale.features``) loads as that shipped file: the
installed package's code. Everything eval writes (eval.json) is checked for writability
before the first episode is played. eval.json is the run's own evaluation, the one ``knowfn
compare`` shows: an evaluation under other settings (another epsilon, ``--sticky``,
``--no-masks`` for a tutored run, another rule file's masks) is printed and not written.

Two options make "the agent beats its tutor" a fair comparison (issue 15): ``--tutor-alone``
plays the run's tutor under the same epsilon and masks as the learned policy (its advised
action, a random allowed action where it advises none); it needs no checkpoint and writes no
eval.json, which stays the learned policy's. ``--sticky P`` evaluates under ALE's sticky
actions (Machado et al. 2018): the paper's Breakout is deterministic, so ten games of a greedy
policy can be one game ten times. It is ALE's ``repeat_action_probability``, so any other env
(CartPole, autoscale) is an error, never a keyword passed on.

``--video out.mp4`` also records the first episode (``--video-episodes N``: the first N, in
one file) with Gymnasium's ``RecordVideo`` (:mod:`knowfn.video`; the ``video`` extra): the
env is made with ``render_mode="rgb_array"``, and the file lands at exactly the path given.
The path and the encoder are checked before anything is loaded or played.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
from collections.abc import Mapping
from typing import Any

from knowfn.commands import _args

HELP = "play the learned policy of a run folder alone (tau = 0; constrain masks still apply)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", metavar="RUN_DIR", type=_args.path,
                        help="a folder written by knowfn train")
    parser.add_argument("--episodes", type=_args.at_least(1), default=10,
                        help="episodes to play (10)")
    parser.add_argument("--epsilon", type=_args.probability, default=None,
                        help="exploration while playing, 0..1 (default: the run's "
                        "eval_epsilon, 0.05 as in the paper)")
    parser.add_argument("--rules", metavar="FILE|MODULE", default=None,
                        help="take the constrain masks from this rule file or module instead "
                        "of the run folder's copy")
    parser.add_argument("--trust-run-rules", action="store_true",
                        help="let the run folder's rules import Python (a module named in "
                        "run.json, features.import in its copy): only for folders you trust")
    parser.add_argument("--no-masks", action="store_true",
                        help="ignore the tutor's constrain masks (the raw learned policy)")
    parser.add_argument("--seed", type=_args.seed, default=None,
                        help="seed of the evaluation episodes (default: the run's seed + 1)")
    parser.add_argument("--threads", type=_args.at_least(1), default=1,
                        help="torch threads (1)")
    parser.add_argument("--sticky", type=_args.repeat_probability, default=None, metavar="P",
                        help="ALE's repeat-action probability for the eval env, 0 <= P < 1 "
                        "(0.25 in Machado et al. 2018; default: the env as the run trained "
                        "on it). Atari envs only: breakout, ALE/...")
    parser.add_argument("--tutor-alone", action="store_true",
                        help="play the run's tutor (or --rules) instead of the learned "
                        "policy: its action where it advises one, else a random allowed "
                        "action, under the same epsilon; masks apply. Writes no eval.json")
    _args.add_video_arguments(parser, "episode")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args: argparse.Namespace) -> int:
    import torch

    from agents import AgentError
    from agents.run import RunFolder, load_agent
    from knowfn import video
    from knowfn.commands._config_file import with_sticky
    from knowfn.commands.train import make_env
    from knowfn.errors import KnowfnError
    from knowfn.runs import EVAL_FILE, RUN_FILE, foreign_evaluation

    torch.set_num_threads(max(1, args.threads))
    if args.tutor_alone and args.no_masks:
        raise KnowfnError("--tutor-alone plays the tutor, whose advice always respects its "
                          "constrain masks: drop --no-masks (or --tutor-alone)")
    if args.no_masks and args.rules:  # (--rules only gives the masks)
        raise KnowfnError(f"--rules {args.rules} gives the constrain masks, and --no-masks "
                          f"plays without them: drop one of them")
    target, video_episodes = video.options(args.video, args.video_episodes, args.episodes)
    recording: Any = None
    try:
        folder = RunFolder(args.run_dir)
        info = folder.info()
        config = folder.config()
        if not isinstance(info.get("env"), str):
            raise KnowfnError(f"{folder.file(RUN_FILE)}: field 'env' is missing")
        where = f"{folder.file(RUN_FILE)} env_kwargs"
        kwargs = with_sticky(info["env"], dict(info.get("env_kwargs") or {}), args.sticky,
                             f"the run's env, {folder.file(RUN_FILE)}")
        tutor, rules_sha256 = tutor_and_rules(args, folder, info, config.seed)
        if args.tutor_alone and tutor is None:
            raise KnowfnError(f"{folder.path} was trained without a tutor: --tutor-alone "
                              f"needs one, name it with --rules FILE")
        eps = config.eval_epsilon if args.epsilon is None else args.epsilon
        # the masks apply as the run trained (config.use_masks), or where --rules names them
        masked = tutor is not None and (bool(args.rules) or bool(config.use_masks))
        # eval.json is written after every episode was played, and only for the run's own
        # settings: where it will be, check that it can be, first
        if not args.tutor_alone and foreign_evaluation(info, config.eval_epsilon, {
                "epsilon": eps, "sticky": args.sticky, "masks": masked,
                "rules_sha256": rules_sha256}, bool(config.use_masks)) is None:
            _args.check_output_file(folder.file(EVAL_FILE), "eval")
        if target is not None:
            kwargs = {**kwargs, **video.render_kwargs(info["env"])}
        env = make_env(info["env"], config.seed + 1, kwargs,
                       "--sticky" if args.sticky is not None else where)
        _warn_if_edited(info)
        if tutor is not None:  # (here, so the error names the rules and the env)
            _args.check_actions(tutor.actions, env, args.rules or "the run's rules",
                                str(info["env"]))
        if target is not None:
            video.check_renders(env, info["env"])
            recording = video.Recording(env, target, video_episodes)
            env = recording.env
        seed = config.seed + 1 if args.seed is None else args.seed
        if args.tutor_alone:
            returns = _play_tutor(tutor, env, args.episodes, eps, seed)
        else:
            agent = load_agent(folder.path, env, tutor)
            returns = agent.evaluate(args.episodes, epsilon=eps, env=env,
                                     use_masks=masked, seed=seed)
        written = recording.finish() if recording is not None else None
    except BaseException as exc:
        if recording is not None:
            recording.discard()
        if isinstance(exc, AgentError):
            raise KnowfnError(str(exc)) from None
        raise
    mean = statistics.fmean(returns)
    std = statistics.stdev(returns) if len(returns) > 1 else 0.0
    result = {"episodes": len(returns), "returns": returns, "mean": mean, "std": std,
              "epsilon": eps, "masks": masked or (args.tutor_alone and tutor is not None),
              "steps_trained": info.get("steps_done"),
              "policy": "tutor" if args.tutor_alone else "learned", "sticky": args.sticky,
              "rules_sha256": rules_sha256}
    if written is not None:
        result["video"] = str(written.path)
    if not all(math.isfinite(r) for r in returns):
        raise KnowfnError(f"the env returned a non-finite episode return ({returns}); "
                          f"nothing was written")
    # eval.json is the run's own evaluation (what compare shows): another setting's result is
    # printed, and the file keeps the evaluation it had
    if not args.tutor_alone:
        foreign = foreign_evaluation(info, config.eval_epsilon, result, bool(config.use_masks))
        if foreign is None:
            _say_replaced(folder, result)
            folder.write_evaluation(result)
        else:
            print(_args.escape_controls(
                f"{folder.file(EVAL_FILE)} not written: this evaluation {foreign}, not under "
                f"the run's own settings (it keeps the run's own evaluation)"), file=sys.stderr)
    if args.json:
        if written is not None:
            print(_args.escape_controls(str(written)), file=sys.stderr)  # (stdout is the JSON)
        print(json.dumps(result))
        return 0
    masks = "with the tutor's constrain masks" if result["masks"] else "no masks"
    steps = info.get("steps_done")
    trained = (f", {steps:,} training steps" if isinstance(steps, int) and not args.tutor_alone
               else "")
    sticky = f", sticky actions {args.sticky:g}" if args.sticky is not None else ""
    who = "the tutor alone (" if args.tutor_alone else "learned policy alone (tau = 0, "
    print(_args.escape_controls(f"{args.run_dir}: {who}epsilon = {eps + 0.0:g}, "  # (-0 → 0)
                                f"{masks}{trained}{sticky})"))
    print("returns: " + " ".join(f"{r:g}" for r in returns))
    from knowfn.stats import t_quantile

    # the project's one default band: 90%, Student t over the games (10 games: t = 1.83)
    if len(returns) > 1:
        ci = t_quantile(len(returns) - 1) * std / math.sqrt(len(returns))
        spread = f"± {ci:.2f} (90% CI), std {std:.2f}"
    else:
        spread = "(no interval from one game: --episodes 10 gives one)"
    print(f"mean {mean:.2f} {spread}, min {min(returns):g}, max {max(returns):g}")
    if written is not None:
        print(_args.escape_controls(str(written)))
    return 0


def _warn_if_edited(info: dict[str, Any]) -> None:
    """Say so when the file the run's env reads (a CSV trace) is not the one it trained on:
    the scores are then the edited trace's (a resume on it is refused outright)."""
    import knowfn.envs

    recorded = (info.get("settings") or {}).get("env_sha256")
    now = knowfn.envs.file_sha256(str(info["env"]))
    if isinstance(recorded, str) and now is not None and now != recorded:
        print(f"knowfn eval: warning: {str(info['env']).partition(':')[2]} has changed since "
              f"the run trained on it (sha256 {recorded[:12]}... then, {now[:12]}... now); "
              f"these scores are on the edited file", file=sys.stderr)


def _play_tutor(tutor: Any, env: Any, episodes: int, epsilon: float, seed: int) -> list[float]:
    """Each episode's return with the tutor playing: with probability ``epsilon`` a random
    allowed action, else its advised action, else (every guide abstained) a random allowed
    one. The same RNG stream, seeds and draw order as ``DQN.evaluate``, and ``record=False``:
    the tutor's statistics stay those of training."""
    import numpy as np

    from agents.metrics import play
    from agents.tutoring import random_action
    from knowfn.errors import KnowfnError

    n = int(env.action_space.n)
    if len(tutor.actions) != n:
        raise KnowfnError(f"the tutor names {len(tutor.actions)} actions "
                          f"({', '.join(tutor.actions)}), the env has {n}: not this env's "
                          f"rules")
    rng = np.random.default_rng([seed, 0xE7A1])

    def policy(obs: Any, info: Any) -> int:
        advice = tutor.advise(obs, info or {}, record=False)
        if epsilon > 0 and rng.random() < epsilon:
            return random_action(rng, advice.mask, n)
        if advice.action is not None:
            return int(advice.action)
        return random_action(rng, advice.mask, n)

    return play(policy, env, episodes, seed=seed)


def run_tutor(args: argparse.Namespace, folder: Any, info: dict[str, Any], seed: int) -> Any:
    """The tutor whose constrain masks apply while playing (None: no masks). See the module
    docstring for when the run folder's own rules may import Python."""
    return tutor_and_rules(args, folder, info, seed)[0]


def tutor_and_rules(args: argparse.Namespace, folder: Any, info: dict[str, Any],
                    seed: int) -> tuple[Any, str | None]:
    """:func:`run_tutor` and the sha256 of the rules its masks come from (None: no masks)."""
    from knowfn.commands.train import load_tutor
    from knowfn.errors import KnowfnError
    from knowfn.runs import RULES_COPY, RUN_FILE
    from knowfn.sources import MODULE_PREFIX, PYFILE_PREFIX, shipped_with_text

    if args.no_masks:
        return None, None
    if args.rules:
        tutor, rules = load_tutor(args.rules, seed=seed)
        if info.get("rules_sha256") and rules.sha256 != info.get("rules_sha256"):
            print(f"note: {args.rules} differs from the rules {folder.path} was trained with "
                  f"(sha256); its masks apply", file=sys.stderr)
        return tutor, rules.sha256
    if not info.get("rules_copy"):
        return None, None
    source = str(info.get("rules_file") or RULES_COPY)
    run_file = folder.file(RUN_FILE)
    copy = folder.file(str(info.get("rules_copy") or RULES_COPY))
    if source.startswith(PYFILE_PREFIX) and not args.trust_run_rules:
        name = source.removeprefix(PYFILE_PREFIX)
        raise KnowfnError(
            f"{run_file}: the run's rules are the Python file {name!r} (its copy: {copy}); "
            f"eval does not run Python only because a run folder holds it. Pass --rules "
            f"{name} (you name it), --trust-run-rules (you trust this folder: its copy is "
            f"loaded) or --no-masks")
    if source.startswith(MODULE_PREFIX) and not args.trust_run_rules:
        module = source.removeprefix(MODULE_PREFIX)
        raise KnowfnError(
            f"{run_file} names the Python module {module!r} as the run's rules; eval does not "
            f"import a module only because a run folder names it. Pass --rules {module} (you "
            f"name it), --trust-run-rules (you trust this folder) or --no-masks")
    if source.startswith(PYFILE_PREFIX):
        tutor, rules = load_tutor(str(copy), seed=seed)
    elif source.startswith(MODULE_PREFIX):
        tutor, rules = load_tutor(source, seed=seed)
    elif (shipped := None if args.trust_run_rules else shipped_with_text(copy)) is not None:
        tutor, rules = load_tutor(str(shipped), seed=seed)  # a shipped file, byte for byte
    else:
        try:
            tutor, rules = load_tutor(source, seed=seed, copy=copy,
                                      allow_imports=args.trust_run_rules)
        except KnowfnError as exc:
            if args.trust_run_rules or not any(
                    w in str(exc) for w in ("imports are off", "imports are disabled")):
                raise
            raise KnowfnError(f"{exc}: the rules copy of a run folder may only import Python "
                              f"with --trust-run-rules (or pass --rules FILE, or "
                              f"--no-masks)") from None
    if info.get("rules_sha256") and rules.sha256 != info["rules_sha256"]:
        raise KnowfnError(f"{copy}: its sha256 differs from run.json's rules_sha256, so it is "
                          f"not the rules the run was trained with (edited?); restore it, or "
                          f"pass --rules FILE or --no-masks")
    return tutor, rules.sha256


def _say_replaced(folder: Any, result: Mapping[str, Any]) -> None:
    """A note when this evaluation replaces one of more games (a quick 1-game check would
    otherwise silently replace the 10-game result that compare shows)."""
    from knowfn.errors import KnowfnError

    try:
        before = folder.evaluation()
    except (KnowfnError, OSError, ValueError):
        return
    if not isinstance(before, Mapping):
        return
    n, mean = before.get("episodes"), before.get("mean")
    if isinstance(n, int) and n > int(result["episodes"]) and isinstance(mean, int | float):
        print(_args.escape_controls(
            f"{folder.file('eval.json')}: replaced an evaluation of {n} games (mean "
            f"{mean:g}) with this one of {result['episodes']}; `knowfn eval "
            f"{folder.path} --episodes {n}` restores a {n}-game result"), file=sys.stderr)
