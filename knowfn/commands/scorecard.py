"""`knowfn scorecard`: any autoscaling policies on the held-out scenarios, in one table.

The policies: each RUN_DIR's learned policy alone (``knowfn train --env autoscale``; tau = 0,
greedy, within its tutor's constrain masks unless ``--no-masks``), each ``--rules FILE``'s
rules alone, and the baselines by name (``--baselines``, all four by default: ``hpa``,
``hpa-calibrated``, ``static``, ``step``; ``none`` for none). Every policy plays the same
scenarios (``--scenarios``: ``held-out`` = the ``eval-*`` ones by default, ``train``, or
names) for seeds 0..N-1 (``--seeds N``), under the env options the runs were trained with.
The table (:mod:`envs_autoscale.scorecard`): cost, SLO-violation %, scaling actions and
constrain violations per (policy, scenario), a summary row per policy, and each one's cost
relative to the calibrated HPA (whose target is tuned on the ``train-*`` scenarios each time:
about 4 s, never a stale cache).

The masks of a learned policy come from its run folder exactly as ``knowfn eval`` takes them
(the folder's copy of its rules; a copy that imports Python — ``rules/autoscale.yaml``
imports ``envs_autoscale.features`` — only with ``--trust-run-rules``), or from a ``--rules``
file that *is* the run's rules (the same sha256 as run.json's): a file the user names is one
the user trusts.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from knowfn.commands import _args

HELP = ("any autoscaling policies (learned runs, rules alone, HPA and other baselines) on the "
        "held-out scenarios, in one table")
_DEFAULT_BASELINES = "hpa,hpa-calibrated,static,step"
_FORMATS = ("table", "markdown", "json", "csv")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("run_dirs", nargs="*", metavar="RUN_DIR", type=_args.path,
                        help="run folders of knowfn train --env autoscale (their learned "
                        "policies, alone)")
    parser.add_argument("--rules", metavar="FILE", action="append", default=[],
                        type=_args.path, help="a rule file whose rules alone play "
                        "(repeatable); when it is a run's own rules (same sha256) its "
                        "constrain masks apply to that run's learned policy")
    parser.add_argument("--baselines", default=_DEFAULT_BASELINES, metavar="NAME,...",
                        help=f"baselines to score, comma-separated, or none (default "
                        f"{_DEFAULT_BASELINES})")
    parser.add_argument("--scenarios", default="held-out", metavar="held-out|train|NAME,...",
                        help="held-out (the eval-* scenarios, default), train (train-*) or "
                        "scenario names / CSV trace files, comma-separated")
    parser.add_argument("--seeds", type=_args.at_least(1), default=3, metavar="N",
                        help="episodes per scenario, seeds 0..N-1 (3)")
    parser.add_argument("--format", choices=_FORMATS, default="table",
                        help="table (default), markdown, json or csv")
    parser.add_argument("--out", metavar="FILE", type=_args.path,
                        help="write the scorecard to FILE instead of stdout")
    parser.add_argument("--no-masks", action="store_true",
                        help="learned policies without their tutor's constrain masks")
    parser.add_argument("--trust-run-rules", action="store_true",
                        help="let a run folder's rules copy import Python (as knowfn eval "
                        "--trust-run-rules): only for folders you trust")
    parser.add_argument("--env-arg", dest="env_args", action="append", default=[],
                        metavar="KEY=VALUE", help="an env option every policy plays under "
                        "(min_replicas, max_replicas, startup, slo, mu, replica_cost, ...; as "
                        "knowfn train --env-arg takes it; repeatable); with RUN_DIRs, they "
                        "must be the runs' own")
    parser.add_argument("--threads", type=_args.at_least(1), default=1,
                        help="torch threads (1)")


def run(args: argparse.Namespace) -> int:
    from envs_autoscale import scorecard as sc
    from knowfn.errors import KnowfnError

    for flag, on in (("--no-masks", args.no_masks), ("--trust-run-rules", args.trust_run_rules)):
        if on and not args.run_dirs:  # (they apply to the learned policies only)
            raise KnowfnError(f"{flag} applies to the learned policies of RUN_DIRs, and none "
                              f"is given: name run folders, or drop {flag}")
    if args.out:
        _args.check_output_file(args.out, "--out", note_replaced=True)
    scenarios = sc.scenario_names(args.scenarios)
    baselines = sc.baseline_names(args.baselines)
    runs = [_autoscale_run(d) for d in _args.unique_runs(args.run_dirs, "scorecard")]
    options = _with_given(_env_options(runs), args.env_args, bool(runs))
    _check_dt(options, scenarios, baselines)
    # rule files of one name (an edited copy beside the original) are told apart by path,
    # as run folders of one name are
    stems = [Path(src).stem for src in args.rules]
    rules = [sc.rules_policy(src, name=None if stems.count(stem) == 1 else f"rules:{src}")
             for src, stem in zip(args.rules, stems, strict=True)]
    if not runs and not rules and not baselines:
        raise KnowfnError("nothing to score: name a RUN_DIR, --rules FILE or --baselines")
    learned = _learned(args, runs, options, scenarios[0]) if runs else []

    def say(message: str) -> None:
        print(f"scorecard: {message}", file=sys.stderr)

    entries = [*learned, *rules,
               *(sc.baseline(name, env_options=options, log=say) for name in baselines)]
    card = sc.score(entries, scenarios, range(args.seeds), env_options=options, log=say)
    text = card.format(args.format)
    if args.out:
        from knowfn.runs import atomic_write

        atomic_write(Path(args.out), text)
        print(_args.escape_controls(f"scorecard: wrote {args.out}"), file=sys.stderr)
    else:
        sys.stdout.write(_args.escape_controls(text))
    return 0


def _autoscale_run(run_dir: str) -> tuple[str, dict[str, Any]]:
    """(run_dir, run.json) of a knowfn DQN run on the autoscale env; else a clear error."""
    from knowfn.errors import KnowfnError
    from knowfn.runs import CHECKPOINT_FILE, RUN_FILE, RunFolder

    folder = RunFolder(run_dir)
    if not Path(run_dir).is_dir():
        raise KnowfnError(f"{run_dir}: no such run folder")
    info = folder.info()  # (not a run folder: says so, and how to make one)
    algo = info.get("algo")  # (first: knowfn eval, offered below, refuses SB3 runs too)
    if algo not in (None, "dqn"):
        raise KnowfnError(f"{folder.file(RUN_FILE)}: an --algo {algo} run (Stable-Baselines3); "
                          f"knowfn scorecard loads knowfn's DQN runs (agents.DQN.load) only")
    env = str(info.get("env") or "")
    if env.partition(":")[0].lower() != "autoscale":
        raise KnowfnError(f"{folder.file(RUN_FILE)}: trained on {env or 'no env'!r}, not the "
                          f"autoscale env; knowfn scorecard scores autoscaling policies "
                          f"(knowfn eval {run_dir} plays any knowfn DQN run)")
    if not folder.has_checkpoint():
        raise KnowfnError(f"{run_dir}: no {CHECKPOINT_FILE} yet (the run stopped before its "
                          f"first checkpoint); train it further first")
    return run_dir, info


def _env_options(runs: list[tuple[str, dict[str, Any]]]) -> dict[str, Any]:
    """The env options every policy plays under: the runs' env_kwargs (the same for all of
    them; a scenario in them is replaced by the scorecard's)."""
    from knowfn.errors import KnowfnError

    options: dict[str, Any] | None = None
    first = ""
    for run_dir, info in runs:
        kwargs = {k: v for k, v in dict(info.get("env_kwargs") or {}).items()
                  if k not in ("scenario", "seed")}
        if options is None:
            options, first = kwargs, run_dir
        elif kwargs != options:
            raise KnowfnError(f"{run_dir} was trained with env options {kwargs}, {first} with "
                              f"{options}: one scorecard plays one env; score them separately")
    return options or {}


def _with_given(options: dict[str, Any], given: list[str], runs: bool) -> dict[str, Any]:
    """The env options with ``--env-arg``'s: without runs, they are what everyone plays
    under; with runs, they must say what the runs were trained with (defaults count as
    said). Checked by building the env once, so a bad option is one line."""
    import numpy as np

    from envs_autoscale import Trace, make_env_defaults
    from envs_autoscale import make_env as autoscale_env
    from knowfn.commands.train import parse_kv
    from knowfn.errors import KnowfnError, keywords_refused

    extra = parse_kv(given, "--env-arg")
    if "scenario" in extra:
        raise KnowfnError("--env-arg scenario=...: the scenarios are --scenarios' (held-out, "
                          "train, names or CSV files)")
    defaults = make_env_defaults()
    merged = {**options, **extra}
    if runs and {**defaults, **merged} != {**defaults, **options}:
        said = ", ".join(f"{k}={v!r}" for k, v in extra.items()
                         if {**defaults, **options}.get(k) != v)
        raise KnowfnError(f"--env-arg {said}: the runs were trained with env options "
                          f"{options or 'the defaults'}, and one scorecard plays one env; "
                          f"drop it, or score the runs' rules and baselines without the runs")
    if extra:  # (checked on a trace of its own: a named scenario would refuse dt != 30,
        #          which a CSV scenario takes)
        try:
            env = autoscale_env(Trace(np.full(4, 1.0), name="check"), **merged)
        except Exception as exc:  # noqa: BLE001 - the env's refusal, as one line
            raise KnowfnError(f"--env-arg: the autoscale env refused "
                              f"{keywords_refused(extra, exc)}") from None
        env.close()
    return merged


def _check_dt(options: dict[str, Any], scenarios: Sequence[str], baselines: Sequence[str]) -> None:
    """A run trained with another control interval (``--env-arg dt=60`` on a CSV trace) can
    only play CSV traces, which are binned onto any dt: the named scenarios and the HPA's
    calibration on them are made of 30 s intervals."""
    from envs_autoscale import DT
    from knowfn.errors import KnowfnError

    dt = options.get("dt", DT)
    if dt == DT:
        return
    named = [s for s in scenarios if not str(s).lower().endswith(".csv")]
    calibrated = [b for b in baselines if b == "hpa-calibrated"]
    if named or calibrated:
        what = ", ".join([*(f"scenario {s!r}" for s in named),
                          *(f"baseline {b!r}" for b in calibrated)])
        raise KnowfnError(f"the runs were trained with dt={dt:g} s intervals, and {what} "
                          f"{'is' if len(named) + len(calibrated) == 1 else 'are'} made of "
                          f"{DT:g} s ones: score them on CSV traces (--scenarios FILE.csv, "
                          f"binned onto any dt) with --baselines hpa,static,step")


def _learned(args: argparse.Namespace, runs: list[tuple[str, dict[str, Any]]],
             options: dict[str, Any], scenario: str) -> list[Any]:
    """Each run's learned policy alone (tau = 0, greedy: ``DQN.predict(deterministic=True)``),
    within its tutor's masks unless ``--no-masks``."""
    import torch

    from agents import DQN, AgentError
    from envs_autoscale import make_env
    from envs_autoscale.scorecard import Entry
    from knowfn.commands.train import load_tutor
    from knowfn.errors import KnowfnError

    torch.set_num_threads(max(1, args.threads))
    shas: dict[str, str] = {}
    for src in args.rules:
        _, rules = load_tutor(src, seed=0)
        shas.setdefault(rules.sha256, src)
    names = [Path(d).name or d for d, _ in runs]
    entries = []
    for (run_dir, info), name in zip(runs, names, strict=True):
        tutor, masks = _masks(args, run_dir, info, shas)
        label = f"learned:{name if names.count(name) == 1 else run_dir}"
        if args.no_masks and info.get("tutor"):
            label += " (no masks)"
        env = make_env(scenario, **options)
        try:
            agent = DQN.load(run_dir, env=env, tutor=tutor)
        except AgentError as exc:
            raise KnowfnError(f"{run_dir}: {exc}") from None

        def policy(obs: Any, info: Any, agent: Any = agent) -> int:
            return int(agent.predict(obs, info, deterministic=True))

        steps = info.get("steps_done")
        trained = (f"tutored by {info.get('rules_file')}" if info.get("tutor")
                   else "plain DQN")
        entries.append(Entry(label, policy, (
            f"{run_dir}: learned policy alone (tau = 0, greedy), "
            f"{steps:,} steps, {trained}; {masks}" if isinstance(steps, int) else
            f"{run_dir}: learned policy alone (tau = 0, greedy), {trained}; {masks}")))
    return entries


def _masks(args: argparse.Namespace, run_dir: str, info: dict[str, Any],
           shas: dict[str, str]) -> tuple[Any, str]:
    """(the tutor whose constrain masks apply, what the table says of them)."""
    from knowfn.commands import eval as eval_command
    from knowfn.errors import KnowfnError
    from knowfn.runs import RunFolder

    if args.no_masks:
        return None, "no masks (--no-masks)"
    seed = int(info.get("seed") or 0)
    named = shas.get(str(info.get("rules_sha256") or ""))
    # knowfn eval's rules for masks: a --rules file the user named, else the folder's copy
    # under eval's trust rules (a copy that imports Python needs --trust-run-rules)
    how = argparse.Namespace(rules=named, no_masks=False, trust_run_rules=args.trust_run_rules)
    try:
        tutor = eval_command.run_tutor(how, RunFolder(run_dir), info, seed)
    except KnowfnError as exc:
        hint = ""
        if "--trust-run-rules" in str(exc) and info.get("rules_file"):
            hint = (f"; or name the rule file it was trained with, --rules PATH/TO/"
                    f"{Path(str(info['rules_file'])).name} (also scored alone): its masks "
                    f"apply when its sha256 is the run's")
        raise KnowfnError(f"{run_dir}: {exc}{hint}") from None
    if tutor is None:
        return None, "no masks (a run without rules)"
    where = named or f"{run_dir}'s copy of {info.get('rules_file')}"
    return tutor, f"constrain masks of {where}"
