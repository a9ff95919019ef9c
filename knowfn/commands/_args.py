"""Argument types and output checks shared by the commands (light: no torch).

Every value a user types is checked where argparse reads it, so a bad one is one line
(``knowfn train: error: argument --seed: ...``) instead of a traceback later, and every path a
command writes is checked *before* the work that produces it (an evaluation must not play all
its episodes and then fail to save them).

Writability is tested by creating (and removing) a file, not only with ``os.access``
(:func:`knowfn.runs.unwritable_reason`): root ignores permission bits, and read-only mounts or
a path under a regular file are caught either way.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

from knowfn.errors import KnowfnError
from knowfn.runs.atomic import unwritable_reason
from knowfn.runs.folder import SEED_MAX  # (re-exported: the --seed types' bound)

#: A bound far above any run (a 10M-step Atari run is 1e7) that keeps step counts int64.
STEPS_MAX = 10**12

_CONTROL = re.compile(r"[\x00-\x08\x0b-\x1f\x7f-\x9f\u202a-\u202e\u2066-\u2069]")
"""Control characters, and the bidirectional overrides that reorder what a terminal shows."""


def escape_controls(text: str) -> str:
    """``text`` with control characters (ANSI escapes, carriage returns, bells...) shown as
    ``\\x1b`` etc., so a rule name or label cannot repaint the terminal; newlines and tabs
    are kept."""
    return _CONTROL.sub(lambda m: f"\\x{ord(m.group()):02x}" if ord(m.group()) < 256
                        else f"\\u{ord(m.group()):04x}", text)


def seed(text: str) -> int:
    """``--seed``: an integer from 0 to 2**32 - 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer seed, got {text!r}") from None
    if not 0 <= value <= SEED_MAX:
        raise argparse.ArgumentTypeError(
            f"a seed is an integer from 0 to {SEED_MAX} (2**32 - 1), got {text}")
    return value


def probability(text: str) -> float:
    """A probability: a finite number from 0 to 1."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a probability (0..1), got {text!r}"
                                         ) from None
    if not (math.isfinite(value) and 0.0 <= value <= 1.0):
        raise argparse.ArgumentTypeError(f"expected a probability from 0 to 1, got {text}")
    return value


def repeat_probability(text: str) -> float:
    """``--sticky``: ALE's repeat-action probability, 0 <= P < 1 (ALE refuses 1)."""
    value = probability(text)
    if value >= 1.0:
        raise argparse.ArgumentTypeError(f"a repeat-action probability is below 1 (1 would "
                                         f"repeat the first action forever), got {text}")
    return value


def at_least(minimum: int, maximum: int | None = None) -> Callable[[str], int]:
    """An integer type that must be >= ``minimum`` (and <= ``maximum`` when given)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text}")
        if maximum is not None and value > maximum:
            raise argparse.ArgumentTypeError(f"expected an integer <= {maximum:,}, got {text}")
        return value

    parse.__name__ = f"integer >= {minimum}"
    return parse


def path(text: str) -> str:
    """A path that is not empty (``--out ''`` would mean the current folder)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a path, got an empty string")
    if "\x00" in text:
        raise argparse.ArgumentTypeError(f"a path cannot contain NUL, got {text!r}")
    return text


def check_output_file(file: str | Path, what: str, *, note_replaced: bool = False) -> None:
    """Raise a KnowfnError unless ``file`` can be written (its folder accepts a new file; an
    existing ``file`` is a regular file, or a character device such as /dev/null).
    ``note_replaced``: an existing file of the user's (a --plot or --out they named) is said
    on stderr before the command runs, so replacing it is never silent."""
    p = Path(file)
    if p.is_dir():
        raise KnowfnError(f"{what} {p}: is a folder; give a file name")
    folder = p.parent
    if not folder.is_dir():
        raise KnowfnError(f"{what} {p}: the folder {folder} does not exist (or is not a "
                          f"folder)")
    if p.exists() and not p.is_file():
        if p.is_char_device() and os.access(p, os.W_OK):
            return  # /dev/null, /dev/stdout: writable streams, nothing to replace
        raise KnowfnError(f"{what} {p}: not a regular file")
    why = unwritable_reason(folder)
    if why is None and p.exists() and not os.access(p, os.W_OK):
        why = "the file is read-only"
    if why is not None:
        raise KnowfnError(f"{what} {p}: cannot write there ({why}); choose another place")
    if note_replaced and p.is_file():
        print(escape_controls(f"note: {what} {p} exists; it will be replaced"), file=sys.stderr)


def add_video_arguments(parser: argparse.ArgumentParser, unit: str) -> None:
    """``--video FILE.mp4`` and ``--video-episodes N`` (``knowfn eval`` and ``play``; ``unit``:
    what the help calls one episode)."""
    parser.add_argument("--video", metavar="FILE.mp4", type=path, default=None,
                        help=f"also record the first {unit} into this MP4 file (Gymnasium's "
                        "RecordVideo; needs pip install 'knowfn[video]')")
    parser.add_argument("--video-episodes", type=at_least(1), default=None, metavar="N",
                        help=f"with --video: record the first N {unit}s, one after the other "
                        "in the one file (default 1; at most --episodes)")


def check_actions(tutor_actions: tuple[str, ...] | list[str], env: Any, rules: str,
                  env_name: str) -> None:
    """The rules' actions must fit the env's (:func:`knowfn.protocol.actions_problem`); the
    error names both: ``RULES, for ENV: ...``."""
    from knowfn import envs
    from knowfn.protocol import actions_problem, env_action_names

    n = len(envs.action_names(env))  # (refuses an env without discrete actions)
    problem = actions_problem(tuple(tutor_actions), n, env_action_names(env))
    if problem is not None:
        raise KnowfnError(f"{rules}, for {env_name}: {problem}")


def unique_runs(run_dirs: list[str], command: str) -> list[str]:
    """Each run folder once, in order: the same folder named twice (``runs/a``, ``./runs/a/``,
    a symlink to it) would count twice (two seeds of one run in compare, two policies in
    scorecard); a repeat is said on stderr and dropped."""
    seen: dict[str, str] = {}
    out: list[str] = []
    for d in run_dirs:
        key = os.path.realpath(d)
        if key in seen:
            print(escape_controls(f"knowfn {command}: {d} is {seen[key]} again; counted once"),
                  file=sys.stderr)
            continue
        seen[key] = d
        out.append(d)
    return out
