"""Every code block in the README and docs/ runs (issue 17: docs that rot are worse than none).

A fenced block's language says how it is checked:

* ``python`` — executed as written in a fresh interpreter whose working directory is a
  scratch folder holding links to the repository's ``rules/``, ``docs/``, ``tests/`` and
  ``sweeps/`` (files a block writes land there). A block that reads names defined by an
  earlier block of the same page says so with ``<!-- docs-test: continues -->`` on the line
  before it: the page's blocks up to it run together.
* ``bash`` / ``console`` — every command line (``$ `` prefixed in console blocks) runs:
  ``knowfn ...`` through ``python -m knowfn`` with ``--steps`` cut to :data:`STEPS` and
  ``--episodes`` to 1, in the same scratch folder (``knowfn sweep`` with ``--dry-run``: it
  validates the sweep and lists its runs); ``make TARGET`` is checked with
  ``make -n`` (the targets install, train for minutes, or run this very suite);
  ``python bench/X.py ...`` runs with ``--dry-run``, which parses the arguments and prints
  the plan without training (a benchmark is hours of CPU; its numbers live in
  docs/benchmarks.md). A console block's exit codes must match what it shows: a command
  followed by a ``FILE:LINE:COL:`` line must fail, others must succeed.
* ``yaml`` blocks that start with ``knowfn: 1`` are rule files (tests/test_readme.py checks
  them); other languages (``text``, ``json``, none) are output or formulas, not code.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
STEPS = 600
RUN = ("python", "bash", "console")
_FENCE = re.compile(r"^```(\w*)\n(.*?)^```", re.S | re.M)
_CONTINUES = "<!-- docs-test: continues -->"
_LOCATION = re.compile(r"^\S+:\d+:\d+: ")


@dataclass(frozen=True)
class Block:
    page: Path
    line: int
    lang: str
    text: str
    continues: bool

    @property
    def id(self) -> str:
        return f"{self.page.relative_to(ROOT)}:{self.line}"


def _blocks() -> list[Block]:
    out = []
    for page in PAGES:
        text = page.read_text(encoding="utf-8")
        for m in _FENCE.finditer(text):
            before = text[: m.start()].rstrip("\n").rsplit("\n", 1)[-1].strip()
            out.append(Block(page, text[: m.start()].count("\n") + 1, m.group(1),
                             m.group(2), before == _CONTINUES))
    return out


BLOCKS = [b for b in _blocks() if b.lang in RUN]


def _env() -> dict[str, str]:
    env = dict(os.environ, OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", MPLBACKEND="Agg")
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(ROOT), env.get("PYTHONPATH")]))
    return env


def _scratch(tmp_path: Path) -> Path:
    for name in ("rules", "docs", "tests", "sweeps"):
        (tmp_path / name).symlink_to(ROOT / name)
    return tmp_path


def _run(cmd: list[str], cwd: Path, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(cmd, cwd=cwd, env=_env(), capture_output=True, text=True,
                          timeout=timeout)


def _python_source(block: Block) -> str:
    """The block, and the page's earlier blocks it continues (a chain of ``continues``)."""
    page = [b for b in BLOCKS if b.page == block.page and b.lang == "python"]
    i = page.index(block)
    start = i
    while start > 0 and page[start].continues:
        start -= 1
    return "\n".join(b.text for b in page[start:i + 1])


def _shorten(args: list[str]) -> list[str]:
    """``--steps N`` → :data:`STEPS`, ``--episodes N`` → 1: the command, not its cost."""
    out = list(args)
    for i, a in enumerate(out[:-1]):
        if a == "--steps":
            out[i + 1] = str(min(int(out[i + 1].replace("_", "")), STEPS))
        elif a == "--episodes":
            out[i + 1] = "1"
    return out


def _commands(block: Block) -> list[tuple[list[str], bool | None]]:
    """(argv, should_fail) per command line; should_fail None where the block doesn't say."""
    lines = block.text.replace("\\\n", " ").splitlines()
    cmds: list[tuple[list[str], bool | None]] = []
    for n, raw in enumerate(lines):
        if block.lang == "console":
            if not raw.startswith("$ "):
                continue
            line = raw[2:]
            shown = []
            for nxt in lines[n + 1:]:
                if nxt.startswith("$ "):
                    break
                shown.append(nxt)
            fail: bool | None = any(_LOCATION.match(s) for s in shown)
        else:
            line, fail = raw, None
        line = line.split(" #", 1)[0].strip()
        if line and not line.startswith("#"):
            cmds.append((shlex.split(line), fail))
    return cmds


def _check_command(argv: list[str], fail: bool | None, cwd: Path, where: str) -> None:
    head = argv[0]
    if head == "make":
        proc = _run(["make", "-n", "-C", str(ROOT), *argv[1:]], cwd)
    elif head == "knowfn":
        args = _shorten(argv[1:])
        if args[:1] == ["sweep"] and "--dry-run" not in args:
            args.append("--dry-run")  # a sweep is many trainings: plan and validate it
        proc = _run([sys.executable, "-m", "knowfn", *args], cwd)
    elif head.endswith("python") and len(argv) > 1 and argv[1].startswith("bench/"):
        proc = _run([sys.executable, str(ROOT / argv[1]), *argv[2:], "--dry-run"], cwd)
    else:
        raise AssertionError(f"{where}: the docs test does not know how to run "
                             f"{' '.join(argv)!r}; teach tests/test_docs_blocks.py or write "
                             f"the block as ```text")
    said = f"{where}: `{' '.join(argv)}` exited {proc.returncode}\n{proc.stdout[-2000:]}" \
           f"\n{proc.stderr[-3000:]}"
    if fail:
        assert proc.returncode != 0, said
        assert "Traceback" not in proc.stderr, said
    else:
        assert proc.returncode == 0, said


def test_the_pages_have_runnable_blocks() -> None:
    assert len(BLOCKS) >= 10
    assert any(b.page.name == "README.md" and b.lang == "python" for b in BLOCKS)


@pytest.mark.parametrize("block", BLOCKS, ids=[b.id for b in BLOCKS])
def test_block_runs(block: Block, tmp_path: Path) -> None:
    cwd = _scratch(tmp_path)
    if block.lang == "python":
        script = cwd / "block.py"
        script.write_text(_python_source(block), encoding="utf-8")
        proc = _run([sys.executable, str(script)], cwd)
        assert proc.returncode == 0, (f"{block.id}: the block failed\n{proc.stdout[-2000:]}"
                                      f"\n{proc.stderr[-4000:]}")
        return
    cmds = _commands(block)
    assert cmds, f"{block.id}: a {block.lang} block without a command; write it as ```text"
    for argv, fail in cmds:
        _check_command(argv, fail, cwd, block.id)
