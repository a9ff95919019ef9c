"""`knowfn check FILE...`: validate rule files, one ``FILE:LINE:COL: ...`` line per problem.

A Python file of knowledge functions (``my_rules.py``) is imported and its functions
resolved, each on its own and then together: every unknown feature and every disagreement
about the actions, each at its function's ``FILE:LINE``.

Exit 0 when every file loads, 1 otherwise. A folder argument checks every ``*.yaml`` /
``*.yml`` file in it. Problems go to stderr in the ``FILE:LINE:COL`` form editors and CI
annotators understand; never a traceback. Checking a file imports the modules its
``features.import`` / ``functions.import`` name (that runs them); ``--no-imports`` checks a
file from an untrusted source without running anything (``docs/security.md``). Only regular
files are read, and any file under the size cap is checked in well under two seconds.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from knowfn.rules import RuleSet

HELP = ("validate rule files, Python files of knowledge functions and sweep files (exit 1 "
        "with FILE:LINE:COL errors if any is bad)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("files", nargs="+", metavar="FILE",
                        help="rule files, folders of *.yaml / *.yml rule files, Python files "
                             "of knowledge functions (imported), or the name of a shipped rule "
                             "set (breakout, autoscale, ...)")
    parser.add_argument("-q", "--quiet", action="store_true",
                        help="print nothing for valid files")
    parser.add_argument("--no-imports", action="store_true",
                        help="import no Python module: every features.import / "
                             "functions.import entry is an error (for rule files from "
                             "untrusted sources; see docs/security.md)")


def expand(args: list[str]) -> list[tuple[str, str | None]]:
    """(file, problem) pairs: folders expand to their rule files, a shipped rule set's name
    (``breakout``) to its file; missing paths and Python files are problems."""
    from knowfn.sources import shadowing_module, shipped_rules

    shipped = shipped_rules()
    out: list[tuple[str, str | None]] = []
    for a in args:
        p = Path(a)
        local = shadowing_module(a) if a in shipped else None
        if local is not None:  # what --rules NAME loads here: check that, not the shipped
            out.append((a, f"{a}:1:1: --rules {a} loads the Python module {local} here, not "
                           f"the shipped rule set ({shipped[a]}); `knowfn list {local}` loads "
                           f"the module, `knowfn check {shipped[a]}` checks the shipped file"))
        elif a in shipped and p.is_dir() and not any(
                q.suffix in (".yaml", ".yml") for q in p.iterdir()):
            out.append((str(shipped[a]), None))  # a folder (a run folder) shadows nothing
        elif p.is_dir():
            found = sorted(q for q in p.iterdir()
                           if q.suffix in (".yaml", ".yml") and q.is_file())
            if not found:
                out.append((a, f"{a}:1:1: folder holds no *.yaml or *.yml rule files"))
            out.extend((str(q), None) for q in found)
        elif p.suffix == ".py":
            out.append((a, None))  # (a Python file of knowledge functions: _check_python)
        elif not p.exists() and a in shipped:
            out.append((str(shipped[a]), None))  # a shipped name, as --rules takes
        elif not p.exists():
            out.append((a, f"{a}:1:1: no such file"))
        else:
            out.append((a, None))
    return out


def _n(count: int, noun: str) -> str:
    return f"{count} {noun}{'' if count == 1 else 's'}"


def _check_sweep(file: str, quiet: bool, allow_imports: bool) -> int:
    """A sweep file (``knowfn-sweep: 1``): its structure and its rule files, each loaded
    (``knowfn sweep --dry-run`` also checks its ``set:`` entries against the agent's config,
    which needs torch, and the rule files' actions against the env, which it builds)."""
    from knowfn.rules import RuleError
    from knowfn.sweep.spec import load_rule_files, read_sweep

    sweep = None
    try:
        sweep, problems = read_sweep(file)
        if sweep is not None:
            problems += load_rule_files(sweep, allow_imports=allow_imports)[1]
    except RuleError as exc:
        problems = list(exc.problems)
    if problems or sweep is None:
        for p in problems:
            print(p, file=sys.stderr)
        return 1
    if not quiet:
        runs = sum(len(sweep.spec.seed_list(v)) for v in sweep.spec.variants)
        print(f"{file}: ok (sweep: {_n(len(sweep.spec.variants), 'variant')}, "
              f"{_n(runs, 'run')}; its structure and rule files — its set: fields and env "
              f"are checked by `knowfn sweep {file} --dry-run`)")
    return 0


def _check_python(file: str, quiet: bool, allow_imports: bool) -> int:
    """A Python file of knowledge functions: imported (that runs it, as play and train
    will), then each function resolved on its own — so one check names every function that
    reads an unknown feature, not only the first — and then those together (their actions
    must agree). Each problem is one line, ``FILE:LINE: ...`` at the function."""
    from knowfn.errors import KnowfnError
    from knowfn.sources import SourceError, load_knowledge
    from knowfn.tutor import Tutor

    if not allow_imports:
        print(f"{file}:1:1: a Python file of knowledge functions runs when it is checked; "
              f"--no-imports checks YAML rule files only", file=sys.stderr)
        return 1
    try:
        knowledge = load_knowledge(file, what="knowfn check")
    except KnowfnError as exc:
        if isinstance(exc, SourceError):  # (the prefix says where: the detail, once)
            line, col, text = exc.line, exc.col, exc.detail
        else:
            line, col, text = None, None, str(exc)
        print(f"{file}:{line or 1}:{col or 1}: {text}", file=sys.stderr)
        return 1
    fns = knowledge.functions
    declared = [f for f in fns if f.actions is not None]  # (one is enough: the rest use it)
    problems: list[tuple[int, str]] = []  # (line, text): said in file order
    alone = []
    for f in declared[1:]:  # (every function's, resolved or not)
        if f.actions != declared[0].actions:
            first = declared[0]
            problems.append((_line(f), f"{f.source or file}: {f.kind.value} {f.name!r} "
                             f"declares actions {list(f.actions or ())}, {first.kind.value} "
                             f"{first.name!r} ({first.source or '?'}) "
                             f"{list(first.actions or ())}; declare the same actions, in the "
                             f"same order"))
    agreed = declared[0].actions if declared else None
    for f in fns:
        try:
            Tutor([f], actions=agreed if f.actions is None else None)  # (a mismatch: above)
            alone.append(f)
        except KnowfnError as exc:  # (the line prefix says where: not twice)
            text = str(exc).replace(f" ({f.source})", "", 1) if f.source else str(exc)
            problems.append((_line(f), f"{f.source or file}: {text}"))
    try:  # (those that resolve alone, together)
        if alone and not problems:
            Tutor(alone)
    except KnowfnError as exc:
        problems.append((1, f"{file}:1:1: {exc}"))
    for _, text in sorted(problems, key=lambda p: p[0]):
        print(text, file=sys.stderr)
    if not problems and not quiet:
        guides = sum(f.is_guide for f in fns)
        print(f"{file}: ok ({_n(guides, 'guide')}, {_n(len(fns) - guides, 'constrain')}, "
              f"{_n(len(agreed or ()), 'action')}; Python: imported and resolved, its "
              f"return values are checked as it plays)")
    return 1 if problems else 0


def _line(f: Any) -> int:
    """The line a knowledge function is defined at (1 when unknown)."""
    return int(getattr(f.source, "line", None) or 1)


def _unresolved(rules: RuleSet, file: str) -> str | None:
    """Why ``knowfn play`` / ``train`` could not build a tutor from ``rules`` (a function the
    file imports reads a feature nothing defines), or None. The loader checks the file's own
    rules and features; the Python functions it imports are resolved by the Tutor, so check
    builds one, as play and train will."""
    from knowfn.errors import ResolutionError
    from knowfn.tutor import Tutor

    if rules.empty_reason() is not None:
        return None
    try:
        Tutor(rules)
    except ResolutionError as exc:
        return f"{file}: functions.import: {exc}"
    return None


def run(args: argparse.Namespace) -> int:
    from knowfn.rules import RuleError, load_rules
    from knowfn.sweep import is_sweep_file

    status = 0
    for file, problem in expand(args.files):
        if problem is not None:
            print(problem, file=sys.stderr)
            status = 1
            continue
        if file.endswith(".py"):
            status = max(status, _check_python(file, args.quiet, not args.no_imports))
            continue
        if is_sweep_file(file):
            status = max(status, _check_sweep(file, args.quiet, not args.no_imports))
            continue
        try:
            rules = load_rules(file, allow_imports=not args.no_imports)
        except RuleError as exc:
            for p in exc.problems:
                print(p, file=sys.stderr)
            status = 1
            continue
        unresolved = _unresolved(rules, file)
        if unresolved is not None:
            print(unresolved, file=sys.stderr)
            status = 1
            continue
        if not args.quiet:
            extra = f", {len(rules.disabled)} disabled" if rules.disabled else ""
            print(f"{file}: ok ({_n(len(rules), 'rule')}{extra}, "
                  f"{_n(len(rules.features), 'feature')}, {_n(len(rules.actions), 'action')})")
        empty = rules.empty_reason()
        if empty is not None:  # (valid, but knowfn play / train would refuse it)
            print(f"knowfn check: warning: {empty}; knowfn play and train refuse it",
                  file=sys.stderr)
    return status
