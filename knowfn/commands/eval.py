"""`knowfn eval`: play a run's learned policy alone (tau = 0) and print its game scores.

The constrain masks come from the run folder's copy of its rules. A run folder is data that
anyone may have edited, so eval never imports Python because the folder says so: when run.json
names a Python module as the rules (``"rules_file": "python:..."``), or the rules copy imports
modules (``features.import``), eval stops with a message saying so, unless the user names the
rules (``--rules SOURCE``), trusts the folder (``--trust-run-rules``), or evaluates without
masks (``--no-masks``). Everything eval writes (eval.json) is checked for writability before
the first episode is played.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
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
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args: argparse.Namespace) -> int:
    import torch

    from agents import AgentError
    from agents.run import RunFolder, load_agent
    from knowfn.commands.train import make_env
    from knowfn.errors import KnowfnError
    from knowfn.runs import EVAL_FILE, RUN_FILE

    torch.set_num_threads(max(1, args.threads))
    try:
        folder = RunFolder(args.run_dir)
        info = folder.info()
        config = folder.config()
        # eval.json is written after every episode was played: check that it can be, first
        _args.check_output_file(folder.file(EVAL_FILE), "eval")
        if not isinstance(info.get("env"), str):
            raise KnowfnError(f"{folder.file(RUN_FILE)}: field 'env' is missing")
        tutor = _tutor(args, folder, info, config.seed)
        env = make_env(info["env"], config.seed + 1, dict(info.get("env_kwargs") or {}),
                       f"{folder.file(RUN_FILE)} env_kwargs")
        agent = load_agent(folder.path, env, tutor)
        returns = agent.evaluate(args.episodes, epsilon=args.epsilon, env=env,
                                 use_masks=not args.no_masks, seed=args.seed)
    except AgentError as exc:
        raise KnowfnError(str(exc)) from None
    eps = config.eval_epsilon if args.epsilon is None else args.epsilon
    mean = statistics.fmean(returns)
    std = statistics.stdev(returns) if len(returns) > 1 else 0.0
    result = {"episodes": len(returns), "returns": returns, "mean": mean, "std": std,
              "epsilon": eps, "masks": tutor is not None, "steps_trained": info.get("steps_done")}
    if not all(math.isfinite(r) for r in returns):
        raise KnowfnError(f"the env returned a non-finite episode return ({returns}); "
                          f"nothing was written")
    folder.write_evaluation(result)
    if args.json:
        print(json.dumps(result))
        return 0
    masks = "with the tutor's constrain masks" if tutor is not None else "no masks"
    steps = info.get("steps_done")
    trained = f", {steps:,} training steps" if isinstance(steps, int) else ""
    print(f"{args.run_dir}: learned policy alone (tau = 0, epsilon = {eps:g}, {masks}"
          f"{trained})")
    print("returns: " + " ".join(f"{r:g}" for r in returns))
    ci = 1.96 * std / math.sqrt(len(returns)) if len(returns) > 1 else 0.0
    print(f"mean {mean:.2f} ± {ci:.2f} (95% CI), std {std:.2f}, min {min(returns):g}, "
          f"max {max(returns):g}")
    return 0


def _tutor(args: argparse.Namespace, folder: Any, info: dict[str, Any], seed: int) -> Any:
    """The tutor whose constrain masks apply while playing (None: no masks). See the module
    docstring for when the run folder's own rules may import Python."""
    from knowfn.commands.train import load_tutor
    from knowfn.errors import KnowfnError
    from knowfn.runs import RULES_COPY, RUN_FILE
    from knowfn.sources import MODULE_PREFIX

    if args.no_masks:
        return None
    if args.rules:
        tutor, rules = load_tutor(args.rules, seed=seed)
        if info.get("rules_sha256") and rules.sha256 != info.get("rules_sha256"):
            print(f"note: {args.rules} differs from the rules {folder.path} was trained with "
                  f"(sha256); its masks apply", file=sys.stderr)
        return tutor
    if not info.get("rules_copy"):
        return None
    source = str(info.get("rules_file") or RULES_COPY)
    run_file = folder.file(RUN_FILE)
    if source.startswith(MODULE_PREFIX) and not args.trust_run_rules:
        module = source.removeprefix(MODULE_PREFIX)
        raise KnowfnError(
            f"{run_file} names the Python module {module!r} as the run's rules; eval does not "
            f"import a module only because a run folder names it. Pass --rules {module} (you "
            f"name it), --trust-run-rules (you trust this folder) or --no-masks")
    copy = folder.file(RULES_COPY)
    if source.startswith(MODULE_PREFIX):
        tutor, rules = load_tutor(source, seed=seed)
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
    return tutor
