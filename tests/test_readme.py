"""The README's YAML examples are valid rule files (docs that rot are worse than none)."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from knowfn.cli import main

ROOT = Path(__file__).resolve().parents[1]
BLOCKS = re.findall(r"```yaml\n(knowfn: 1\n.*?)```", (ROOT / "README.md").read_text(), re.S)


def test_the_readme_has_rule_examples() -> None:
    assert len(BLOCKS) >= 2


@pytest.mark.parametrize("block", BLOCKS)
def test_readme_rule_example_checks(block: str, tmp_path: Path, capsys) -> None:
    path = tmp_path / "example.yaml"
    path.write_text(block)
    assert main(["check", str(path)]) == 0, capsys.readouterr().err


def test_shipped_rule_files_check(capsys) -> None:
    files = sorted(str(p) for p in (ROOT / "rules").glob("*.yaml"))
    assert len(files) >= 2
    assert main(["check", *files]) == 0, capsys.readouterr().err
