"""`knowfn eval`: play a run's learned policy alone (tau = 0) and print its game scores."""

from __future__ import annotations

import argparse
import json
import math
import statistics

HELP = "play the learned policy of a run folder alone (tau = 0; constrain masks still apply)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dir", metavar="RUN_DIR", help="a folder written by knowfn train")
    parser.add_argument("--episodes", type=int, default=10, help="episodes to play (10)")
    parser.add_argument("--epsilon", type=float, default=None,
                        help="exploration while playing (default: the run's eval_epsilon, "
                        "0.05 as in the paper)")
    parser.add_argument("--no-masks", action="store_true",
                        help="ignore the tutor's constrain masks (the raw learned policy)")
    parser.add_argument("--seed", type=int, default=None,
                        help="seed of the evaluation episodes (default: the run's seed + 1)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (1)")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def run(args: argparse.Namespace) -> int:
    import torch

    import knowfn.envs
    from agents import AgentError
    from agents.run import EVAL_FILE, RULES_COPY, RunFolder, load_agent
    from knowfn.commands.train import load_tutor
    from knowfn.errors import KnowfnError

    torch.set_num_threads(max(1, args.threads))
    if args.episodes <= 0:
        raise KnowfnError(f"--episodes must be positive, got {args.episodes}")
    try:
        folder = RunFolder(args.run_dir)
        info = folder.info()
        config = folder.config()
        tutor = None
        if info.get("rules_copy") and not args.no_masks:
            tutor, _ = load_tutor(info.get("rules_file") or RULES_COPY, seed=config.seed,
                                  text=folder.file(RULES_COPY).read_text("utf-8"))
        env = knowfn.envs.make(info["env"], seed=config.seed + 1,
                               **dict(info.get("env_kwargs") or {}))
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
    tmp = folder.file(EVAL_FILE + ".tmp")
    tmp.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    tmp.replace(folder.file(EVAL_FILE))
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
