"""Python rule files and shipped rule names on the command line (issue 17, item 3):
``--rules my_rules.py`` loads that file (not as YAML), ``--rules my_rules`` finds a module in
the current folder without ``PYTHONPATH=.``, and ``--rules cartpole`` names a shipped file."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from knowfn.errors import KnowfnError
from knowfn.runs import rules_copy_name
from knowfn.sources import PYFILE_PREFIX, load_knowledge, shipped_rules

RULES = '''import knowfn

@knowfn.guide(actions=["left", "right"])
def {name}(obs):
    return "right" if obs[2] > 0 else "left"
'''


@pytest.fixture
def here(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])
    yield tmp_path
    for name in ("kf_file_rules", "kf_here_rules", "kf_broken_rules"):
        sys.modules.pop(name, None)


def test_a_python_file_loads_as_python_not_yaml(here: Path) -> None:
    (here / "kf_file_rules.py").write_text(RULES.format(name="lean"))
    k = load_knowledge("kf_file_rules.py")
    assert [f.name for f in k.functions] == ["lean"]
    assert k.name == PYFILE_PREFIX + "kf_file_rules.py"
    assert "def lean" in k.text
    assert rules_copy_name(k.name) == "kf_file_rules.py"


def test_a_module_in_the_current_folder_needs_no_pythonpath(here: Path) -> None:
    (here / "kf_here_rules.py").write_text(RULES.format(name="tilt"))
    k = load_knowledge("kf_here_rules")
    assert [f.name for f in k.functions] == ["tilt"]
    assert rules_copy_name(k.name) == "kf_here_rules.py"  # never rules.yaml for Python


def test_a_broken_python_file_is_one_clear_error(here: Path) -> None:
    (here / "kf_broken_rules.py").write_text("raise RuntimeError('boom')\n")
    with pytest.raises(KnowfnError, match=r"kf_broken_rules.py:1: running the file failed "
                                          r"\(RuntimeError: boom\)"):
        load_knowledge("kf_broken_rules.py")
    with pytest.raises(KnowfnError, match="no such Python file"):
        load_knowledge("missing_rules.py")
    with pytest.raises(KnowfnError, match="imports are off"):
        load_knowledge("kf_broken_rules.py", allow_imports=False)


def test_shipped_rule_files_are_found_by_name(here: Path) -> None:
    assert {"breakout", "cartpole", "mountaincar"} <= set(shipped_rules())
    k = load_knowledge("cartpole")
    assert k.rules is not None and k.rules.name == "cartpole-hints"


def test_a_local_module_wins_over_a_shipped_name(here: Path) -> None:
    (here / "cartpole.py").write_text(RULES.format(name="mine"))
    try:
        assert [f.name for f in load_knowledge("cartpole").functions] == ["mine"]
    finally:
        sys.modules.pop("cartpole", None)


def test_the_wheel_ships_the_rule_files() -> None:
    root = Path(__file__).resolve().parents[2]
    text = (root / "pyproject.toml").read_text()
    assert '"shipped_rules/*.yaml"' in text
    assert (root / "rules").resolve() == (root / "knowfn" / "shipped_rules").resolve()
