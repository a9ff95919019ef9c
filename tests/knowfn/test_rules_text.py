"""Rules given as text (``load_rules(text=..., name=...)``) load exactly as the file would."""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest

import knowfn
from knowfn.rules import RuleError, load_rules

HERE = Path(__file__).parent / "rules"
BAD = sorted((HERE / "bad").glob("*.yaml"))
GOOD = sorted((HERE / "good").glob("*.yaml"))
HEAD = "knowfn: 1\nactions: [A, B]\n"


def _problems(**how: object) -> str:
    try:
        load_rules(**how)  # type: ignore[arg-type]
    except RuleError as exc:
        return str(exc)
    return "loaded"


def _text(path: Path) -> str | None:
    try:
        return path.read_bytes().decode("utf-8-sig")
    except UnicodeDecodeError:
        return None  # a file that is not UTF-8 has no text to give


#: Bad files that have text to give (a non-UTF-8 file's error is tested on bytes, below).
BAD_TEXT = [p for p in BAD if _text(p) is not None]


@pytest.mark.parametrize("path", BAD_TEXT, ids=[p.stem for p in BAD_TEXT])
def test_bad_text_gives_the_files_problems(path: Path) -> None:
    text = _text(path)
    assert text is not None
    want = _problems(path=path)
    assert want != "loaded"
    assert _problems(text=text, name=str(path)) == want


@pytest.mark.parametrize("path", GOOD, ids=[p.stem for p in GOOD])
def test_good_text_gives_the_files_rules(path: Path) -> None:
    text = path.read_text(encoding="utf-8")
    a, b = load_rules(path), load_rules(text=text, name=str(path))
    assert [f.name for f in a] == [f.name for f in b]
    assert [f.source for f in a] == [f.source for f in b]
    assert (a.actions, a.name, a.path, a.sha256) == (b.actions, b.name, b.path, b.sha256)
    assert [f.name for f in a.features] == [f.name for f in b.features]
    assert [f.name for f in a.disabled] == [f.name for f in b.disabled]


def test_text_is_named_by_name_and_needs_no_file(tmp_path: Path) -> None:
    text = HEAD + "rules:\n  - {name: r, when: bal_x > 1, prefer: A}\n"
    with pytest.raises(RuleError) as err:
        knowfn.load_rules(text=text, name="run/rules.yaml")
    assert str(err.value).startswith("run/rules.yaml:4:21: rule 'r': unknown feature 'bal_x'")
    rs = knowfn.load_rules(text=HEAD + "rules:\n  - {name: r, prefer: B}\n",
                           name="run/rules.yaml")
    assert rs.path == "run/rules.yaml" and rs.name == "rules"
    assert rs[0].source is not None and rs[0].source.file == "run/rules.yaml"
    assert knowfn.Tutor(rs).advise([0.0]).action == 1
    assert pickle.loads(pickle.dumps(rs[0]))() == "B"
    unnamed = load_rules(text=HEAD + "rules:\n  - {name: r, prefer: B}\n")
    assert unnamed.path == "<rules>"
    assert list(tmp_path.iterdir()) == []


def test_text_is_bounded_like_a_file() -> None:
    with pytest.raises(RuleError, match=r"^big\.yaml:1:1: file is \d+ bytes; rule files are "
                                        r"limited to 1048576 bytes"):
        load_rules(text="#" * (1 << 20) + "\n", name="big.yaml")
    with pytest.raises(RuleError, match=r"^s\.yaml:2:3: file is not UTF-8 text"):
        load_rules(text="knowfn: 1\n# \udc80\n", name="s.yaml")
    bom = load_rules(text="\ufeff" + HEAD + "rules:\n  - {name: r, prefer: A}\n")
    assert bom.source_text.startswith("knowfn: 1")


def test_text_imports_are_refused_when_imports_are_off() -> None:
    text = HEAD + "features:\n  import: [os]\nrules:\n  - {name: r, prefer: A}\n"
    with pytest.raises(RuleError, match=r"^t\.yaml:4:12: imports are disabled"):
        load_rules(text=text, name="t.yaml", allow_imports=False)


def test_path_or_text_exactly_one() -> None:
    with pytest.raises(TypeError, match="exactly one"):
        load_rules()
    with pytest.raises(TypeError, match="exactly one"):
        load_rules(HERE / "good" / "breakout_like.yaml", text=HEAD)
    with pytest.raises(TypeError, match="display name"):
        load_rules(HERE / "good" / "breakout_like.yaml", name="x")
    with pytest.raises(TypeError, match="decode bytes first"):
        load_rules(text=b"knowfn: 1")  # type: ignore[arg-type]
