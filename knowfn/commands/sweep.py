"""`knowfn sweep SPEC.yaml`: every (variant, seed) of a sweep file, then its results table.

The sweep file (:mod:`knowfn.sweep.spec`) is validated first — its structure, rule files, and
every ``set:`` override against :class:`agents.DQNConfig` — and all problems are printed as
``FILE:LINE:COL`` before any run starts. Then each run not finished yet is trained
(``knowfn train``, resuming an interrupted one) and evaluated, on the local pool or on Ray, and
``results.md`` / ``results.json`` / ``curves.png`` are written into the sweep folder
(``--publish DIR`` copies them, e.g. into docs). Rerunning the command finishes a sweep that
was interrupted and reuses what is done. ``docs/sweep.md`` has the format and the backends.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path
from typing import Any

from knowfn.commands import _args

HELP = "run a sweep file (variants × seeds) on a local pool or Ray; resumable; results table"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("spec", metavar="SPEC.yaml", type=_args.path, help="sweep file")
    parser.add_argument("--out", metavar="SWEEP_DIR", type=_args.path, default=None,
                        help="sweep folder (default: the file's 'out', else runs/sweeps/NAME)")
    parser.add_argument("--backend", choices=("local", "ray"), default="local",
                        help="local: a process pool on this machine (default); ray: one Ray "
                             "task per run (pip install 'knowfn[ray]')")
    parser.add_argument("--address", default=None,
                        help="Ray cluster address (auto, ray://HOST:10001); default: start a "
                             "local Ray")
    parser.add_argument("--jobs", type=_args.at_least(1), default=None,
                        help="cores to use (default: all this process may use); a run that "
                             "may fork an update process counts two")
    parser.add_argument("--retries", type=_args.at_least(0), default=None,
                        help="Ray: times a run whose worker died is retried (it resumes; "
                             "default 3)")
    parser.add_argument("--publish", metavar="DIR", type=_args.path, default=None,
                        help="also copy results.md, results.json and curves.png into DIR")
    parser.add_argument("--dry-run", action="store_true",
                        help="validate and list the runs (done / to do); run nothing")


def config_check(steps: int) -> Any:
    """``check(preset, ["name=value"]) -> message | None`` on :class:`agents.DQNConfig`."""
    from agents import ConfigError, DQNConfig

    def check(preset: str, assignments: list[str]) -> str | None:
        scaled = {"total_steps": steps} if preset == "cpu" else {}
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # run-length advice: knowfn train gives it
                DQNConfig.preset_named(preset, **scaled).with_overrides(assignments)
        except (ConfigError, ValueError, TypeError) as exc:
            return str(exc)
        return None

    return check


def validate(spec: str) -> Any:
    """The sweep, with every problem (overrides, rule files, the env) raised as one
    RuleError, before any run starts."""
    from knowfn.sweep import override_problems
    from knowfn.sweep.spec import raise_if, read_sweep

    sweep, problems = read_sweep(spec)
    if sweep is not None:
        problems += [*override_problems(sweep, config_check(sweep.spec.steps)),
                     *rule_problems(sweep)]
    raise_if(problems)
    return sweep


def rule_problems(sweep: Any) -> list[Any]:
    """Each variant's rule file loads (its own problems, at its own lines), and declares the
    env's actions (as ``knowfn play`` checks them): what each run's ``knowfn train`` would
    refuse, said once here instead of once per run."""
    import knowfn.envs
    from knowfn.commands._config_file import with_sticky
    from knowfn.commands.train import make_env
    from knowfn.errors import KnowfnError
    from knowfn.protocol import actions_problem, env_action_names
    from knowfn.sweep.spec import load_rule_files

    loaded, out = load_rule_files(sweep)
    spec = sweep.spec
    try:  # (as each run's knowfn train builds it: any failure is one KnowfnError)
        env = make_env(spec.env, 0, dict(spec.env_args), "env_args")
    except KnowfnError as exc:
        return [*out, sweep.problem(("env",), f"env {spec.env!r}: {exc}")]
    for i, variant in enumerate(spec.variants):  # a variant's own env keywords, as its runs
        if not variant.env_args:
            continue
        try:
            make_env(spec.env, 0, {**spec.env_args, **variant.env_args}, "env_args").close()
        except KnowfnError as exc:
            out.append(sweep.problem(("variants", i, "env_args"), f"env {spec.env!r}: {exc}"))
    if spec.evaluation.sticky:  # (each run's sticky evaluation would fail after training)
        try:
            with_sticky(spec.env, dict(spec.env_args), spec.evaluation.sticky,
                        f"the sweep's env {spec.env!r}")
        except KnowfnError as exc:
            out.append(sweep.problem(("evaluation", "sticky"), str(exc)))
    try:
        n, names = len(knowfn.envs.action_names(env)), env_action_names(env)
    except KnowfnError as exc:
        return [*out, sweep.problem(("env",), f"env {spec.env!r}: {exc}")]
    finally:
        env.close()
    for i, variant in enumerate(spec.variants):
        rules = loaded.get(sweep.rules.get(variant.name))
        if rules is None:
            continue
        problem = actions_problem(rules.actions, n, names)
        if problem is not None:
            out.append(sweep.problem(("variants", i, "rules"), f"{variant.rules}: {problem}"))
    return out


def _check_publish(where: Path) -> None:
    """``--publish DIR`` must be a folder that exists or can be made, and be writable."""
    from knowfn.errors import KnowfnError
    from knowfn.runs.atomic import unwritable_reason

    if where.exists() and not where.is_dir():
        raise KnowfnError(f"--publish {where}: exists and is not a folder; give a folder (the "
                          f"results are copied into it)")
    existing = next((p for p in (where, *where.parents) if p.exists()), None)
    why = "nothing of its path exists" if existing is None else (
        f"{existing} is not a folder" if not existing.is_dir() else unwritable_reason(existing))
    if why is not None:
        raise KnowfnError(f"--publish {where}: cannot write there ({why}); choose another "
                          f"folder")


def run(args: argparse.Namespace) -> int:
    from knowfn.errors import KnowfnError
    from knowfn.rules import RuleError
    from knowfn.sweep import (
        backend_named,
        busy,
        conflict,
        finished,
        plan,
        publish,
        run_sweep,
    )

    try:
        sweep = validate(args.spec)
    except RuleError as exc:
        for p in exc.problems:
            print(_args.escape_controls(str(p)), file=sys.stderr)
        return 1
    out = Path(args.out) if args.out else (sweep.default_out()
                                           or Path("runs/sweeps") / sweep.spec.name)
    out = out.resolve()
    if out.exists() and not out.is_dir():  # (the dry run too: not only once runs start)
        where = "--out" if args.out else f"{args.spec}: out:"
        raise KnowfnError(f"{where} {out} is a file, not a folder; the sweep writes its run "
                          f"folders and results into a folder: name a new or existing one")
    if args.publish:  # (checked now, not after hours of runs; the dry run says it too)
        _check_publish(Path(args.publish))
    backend = backend_named(args.backend, address=args.address, jobs=args.jobs,
                            max_retries=args.retries)  # (its options refused as the run would)
    if args.dry_run:
        in_use = busy(out)
        if in_use:  # (the real run would be refused until the other sweep finishes)
            print(f"knowfn sweep: {in_use}", file=sys.stderr)
            return 1
        clashes = 0
        for job in plan(sweep, out):
            clash = conflict(job)
            state = "conflict" if clash else "done" if finished(job) else "to do"
            print(f"{job.key:<30} {state:<6} {job.cpus} core(s)  {job.folder}")
            if clash:
                clashes += 1
                print(f"  {clash}", file=sys.stderr)
        return 1 if clashes else 0
    found = [c for c in (conflict(job) for job in plan(sweep, out)) if c is not None]
    if found:  # (before any run starts, not after hours of the others)
        for clash in found:
            print(f"knowfn sweep: {clash}", file=sys.stderr)
        print(f"knowfn sweep: nothing was run ({len(found)} of the runs conflict with what "
              f"{out} holds)", file=sys.stderr)
        return 1
    result = run_sweep(sweep, out, backend, meta={
        "command": "knowfn sweep " + " ".join(sys.argv[2:] or [args.spec])})
    if result["failed"]:
        print(f"knowfn sweep: {len(result['failed'])} of {len(result['jobs'])} runs failed: "
              f"{', '.join(result['failed'])}; fix the cause (see each run's sweep.log) and "
              f"rerun the same command: finished runs are reused, interrupted ones resume",
              file=sys.stderr)
        return 1
    print(result["results"].read_text(encoding="utf-8"))
    print(f"results: {result['results']}, {out / 'curves.png'}")
    if args.publish:
        copied = publish(out, Path(args.publish))
        print("published: " + ", ".join(str(p) for p in copied))
    return 0
