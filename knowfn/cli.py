"""The ``knowfn`` command line: one sub-command per module in :mod:`knowfn.commands`.

Each command module defines ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int`` and imports nothing heavy at module level, so ``knowfn check`` never
pays for torch. Errors a user can fix (:class:`knowfn.errors.KnowfnError`, a missing file,
a file that cannot be read or written) print one clear line and exit 1 instead of a
traceback; a bad argument prints one line (``knowfn train: error: argument --seed: ...``) and
exits 2. Control characters in messages (a rule named with ANSI escapes) are escaped.

The CLI is knowfn's top floor with :mod:`knowfn.commands` (see its docstring): nothing in
knowfn's core imports it.
"""

from __future__ import annotations

import argparse
import contextlib
import errno
import importlib
import os
import signal
import sys
import threading
import warnings
from collections.abc import Iterator, Sequence
from types import ModuleType
from typing import NoReturn

from knowfn.commands._args import escape_controls
from knowfn.errors import KnowfnError, KnowfnWarning, Terminated
from knowfn.guard import stopped_where

COMMANDS: tuple[str, ...] = (
    "check", "schema", "list", "play", "train", "eval", "report", "compare", "config", "sweep",
    "scorecard",
)


def version() -> str:
    """The installed distribution's version, or the source tree's ``knowfn.__version__``."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as installed

    try:
        return installed("knowfn")
    except PackageNotFoundError:
        import knowfn

        return str(getattr(knowfn, "__version__", "unknown"))


def _module(name: str) -> ModuleType:
    return importlib.import_module(f"knowfn.commands.{name.replace('list', 'list_')}")


class UsageError(Exception):
    """A bad command line; its message is argparse's, and it is printed as one line."""

    def __init__(self, prog: str, message: str) -> None:
        super().__init__(message)
        self.prog = prog


class _Parser(argparse.ArgumentParser):
    """argparse without the usage block on errors: one line, then exit 2 (see ``--help``)."""

    def error(self, message: str) -> NoReturn:
        raise UsageError(self.prog, message)


def _say(command: str, message: str) -> None:
    print(escape_controls(f"knowfn {command}: error: {message}"), file=sys.stderr)


def _warning_format(command: str) -> object:
    """``warnings.formatwarning`` for a command: a KnowfnWarning (a rule's fault, a mask that
    forbade everything; it names the user's file and function itself) is one line
    ``knowfn CMD: warning: ...``, not Python's ``knowfn/playing.py:100: KnowfnWarning: ...``
    and a line of knowfn's own source; so is a warning of the agents package. Only the format
    changes: which warnings show (once each), and tests that record them, are as before."""
    default = warnings.formatwarning

    def formatted(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                  line: str | None = None) -> str:
        # (agents' own warnings, e.g. agents.errors.TransferWarning, by module: importing
        # agents here would load torch for every command)
        if issubclass(category, KnowfnWarning) or category.__module__.startswith("agents."):
            return escape_controls(f"knowfn {command}: warning: {message}") + "\n"
        return default(message, category, filename, lineno, line)

    return formatted


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="knowfn",
        description="Knowledge functions that tutor a reinforcement-learning agent (Tutor4RL).",
    )
    parser.add_argument("--version", action="version", version=f"knowfn {version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        mod = _module(name)
        p = sub.add_parser(name, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; its exit status (141 when the reader of stdout went away)."""
    try:
        return _main(argv)
    except BrokenPipeError:
        # `knowfn list ... | head`: the reader closed the pipe. The Python docs' recipe
        # (library/signal, "Note on SIGPIPE"): point stdout at devnull so the interpreter's
        # final flush does not raise again, and exit as a process killed by SIGPIPE would.
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 141


def _main(argv: Sequence[str] | None) -> int:
    # agents.overrides.RunLengthWarning (matched by its text: importing agents here would
    # load torch for every command): `knowfn train` prints it once as a line of its own, and
    # for eval/report of a finished run it is too late to act on.
    warnings.filterwarnings("ignore", message=r"\w+=[\d,]+ (\(.*\) )?is (not shorter|"
                                              r"longer|not longer) than the (run|warm-up)")
    warnings.filterwarnings("ignore", message=r"target_update_interval=[\d,]+: the first target "
                                              r"copy would come at step")
    try:
        args = build_parser().parse_args(argv)
    except UsageError as exc:
        print(escape_controls(f"{exc.prog}: error: {exc} (see {exc.prog} --help)"),
              file=sys.stderr)
        return 2
    before = warnings.formatwarning
    warnings.formatwarning = _warning_format(args.command)  # type: ignore[assignment]
    try:
        with _sigterm_as_interrupt():
            return int(args._run(args))
    except KnowfnError as exc:
        _say(args.command, str(exc))
        return 1
    except FileNotFoundError as exc:
        _say(args.command, f"{exc.filename or exc}: no such file or folder")
        return 1
    except BrokenPipeError:
        raise  # (stdout's reader went away: main's business, not an error to print)
    except OSError as exc:  # unreadable, unwritable, a folder where a file was expected...
        where = f"{exc.filename}: " if exc.filename else ""
        full = ("; free space on that disk and run the same command again (files are replaced "
                "only once written whole: the earlier version, e.g. a run's last checkpoint, "
                "is kept)") if exc.errno == errno.ENOSPC else ""
        _say(args.command, f"{where}{exc.strerror or exc}{full}")
        return 1
    except KeyboardInterrupt as exc:
        inside = stopped_where(exc)
        hung = ""
        if inside:
            # (a Ctrl-C lands in a function by chance too: only a long call is called hung)
            hung = f" in {inside}"
            if inside.endswith(" s"):
                hung += (": a knowledge function that does not return stops training; give "
                         "what it waits on a time limit")
        if isinstance(exc, Terminated):
            print(f"knowfn {args.command}: stopped by SIGTERM{hung}", file=sys.stderr)
            return 143  # 128 + SIGTERM, as a shell reports a process the signal ended
        print(f"knowfn {args.command}: interrupted{hung}", file=sys.stderr)
        return 130
    finally:
        warnings.formatwarning = before


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM raises :class:`knowfn.errors.Terminated` (a ``KeyboardInterrupt``) while a
    command runs, so ``kill PID`` stops a training the way Ctrl-C does; the handler before
    is put back after. Once: a second SIGTERM while the first is being handled (a process
    group's signal and a sweep's own, milliseconds apart) is ignored, so it cannot cut the
    run's last writes short — whoever means it more sends SIGKILL. Only in the main thread
    (Python's signal handlers live there)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum: int, frame: object) -> None:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        raise Terminated("SIGTERM")

    before = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, before)


if __name__ == "__main__":
    raise SystemExit(main())
