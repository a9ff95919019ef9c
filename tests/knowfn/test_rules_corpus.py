"""Every rejection of the rule loader, through the CLI: exact FILE:LINE:COL, exit 1, no traceback.

Each file in ``rules/bad/`` starts with one ``# expect: LINE:COL text`` comment per problem the
loader must report; the test checks that ``knowfn check`` prints exactly that many lines, each
at the stated position and containing the stated text.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from knowfn.cli import main

HERE = Path(__file__).parent / "rules"
BAD = sorted((HERE / "bad").glob("*.yaml"))
GOOD = sorted((HERE / "good").glob("*.yaml"))
EXPECT = re.compile(r"^# expect: (\d+):(\d+) (.+)$")


def expectations(path: Path) -> list[tuple[int, int, str]]:
    out = []
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        m = EXPECT.match(line)
        if m:
            out.append((int(m[1]), int(m[2]), m[3]))
    return out


def check(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, list[str], str]:
    rc = main(["check", *args])
    out, err = capsys.readouterr()
    assert "Traceback" not in err + out
    return rc, [ln for ln in err.splitlines() if ln], out


def test_corpus_is_big_enough() -> None:
    assert len(BAD) >= 25
    assert all(expectations(p) for p in BAD), "every bad file states what it expects"


@pytest.mark.parametrize("path", BAD, ids=[p.stem for p in BAD])
def test_bad_file(path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, lines, out = check(capsys, str(path))
    assert rc == 1
    assert out == ""
    want = expectations(path)
    assert len(lines) == len(want), "\n".join(lines)
    for (line, col, text), got in zip(want, lines, strict=True):
        prefix = f"{path}:{line}:{col}: "
        assert got.startswith(prefix), f"expected {prefix!r}, got {got!r}"
        assert text in got, f"expected {text!r} in {got!r}"


@pytest.mark.parametrize("path", GOOD, ids=[p.stem for p in GOOD])
def test_good_file(path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, lines, out = check(capsys, str(path))
    assert (rc, lines) == (0, [])
    assert out.startswith(f"{path}: ok (")


def test_several_files_and_folders(capsys: pytest.CaptureFixture[str]) -> None:
    rc, lines, out = check(capsys, str(GOOD[0]), str(HERE / "good"))
    assert rc == 0 and out.count(": ok (") == 1 + len(GOOD)
    rc, lines, out = check(capsys, str(GOOD[0]), str(BAD[0]))
    assert rc == 1 and ": ok (" in out and lines


def test_missing_file_and_empty_folder(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, lines, _ = check(capsys, str(tmp_path / "nope.yaml"), str(tmp_path))
    assert rc == 1
    assert lines == [f"{tmp_path / 'nope.yaml'}:1:1: no such file",
                     f"{tmp_path}:1:1: folder holds no *.yaml or *.yml rule files"]


def test_file_over_size_cap(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    big = tmp_path / "big.yaml"
    big.write_text("knowfn: 1\n" + "#" * (1 << 20) + "\n")
    rc, lines, _ = check(capsys, str(big))
    assert rc == 1 and len(lines) == 1
    assert lines[0].startswith(f"{big}:1:1: file is ") and "limited to 1048576 bytes" in lines[0]


def test_not_utf8(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "latin1.yaml"
    bad.write_bytes(b"knowfn: 1\nname: caf\xe9\n")
    rc, lines, _ = check(capsys, str(bad))
    assert rc == 1 and lines == [f"{bad}:2:10: file is not UTF-8 text"]


def test_alias_bomb_is_refused_fast(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # The classic billion-laughs document: refused at the first anchor, nothing expanded.
    lines = ['a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]']
    for i in range(1, 9):
        prev, cur = chr(ord("a") + i - 1), chr(ord("a") + i)
        lines.append(f"{cur}: &{cur} [" + ",".join([f"*{prev}"] * 9) + "]")
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text("knowfn: 1\n" + "\n".join(lines) + "\n")
    rc, err, _ = check(capsys, str(bomb))
    assert rc == 1 and err == [f"{bomb}:2:4: YAML anchors (&a) are not allowed in rule files; "
                               f"write the value out where it is used"]


def test_deep_nesting(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    deep = tmp_path / "deep.yaml"
    deep.write_text("knowfn: 1\nactions: " + "[" * 5000 + "]" * 5000 + "\n")
    rc, err, _ = check(capsys, str(deep))
    assert rc == 1 and len(err) == 1 and "nested more than" in err[0]
