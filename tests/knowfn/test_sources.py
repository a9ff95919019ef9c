"""One loader for a --rules source: a YAML rule file or a module of decorated functions."""

from __future__ import annotations

from pathlib import Path

import pytest

from knowfn.errors import KnowfnError
from knowfn.sources import load_knowledge

ROOT = Path(__file__).resolve().parents[2]


def test_rule_file_and_its_run_folder_copy_agree() -> None:
    path = ROOT / "rules" / "cartpole.yaml"
    k = load_knowledge(str(path))
    assert k.rules is not None and k.actions == ("left", "right") and k.name == "cartpole.yaml"
    copy = load_knowledge("cartpole.yaml", text=path.read_text())
    assert copy.sha256 == k.sha256 and [f.name for f in copy.functions] == [
        f.name for f in k.functions]
    assert k.tutor(seed=0).advise([0.0, 0.0, 0.1, 0.0]).action == 1


def test_module_source() -> None:
    k = load_knowledge("tests.knowfn.kf_module")
    assert k.rules is None and k.actions is None and k.name == "python:tests.knowfn.kf_module"
    assert {f.name for f in k.functions} >= {"push_under", "stay_on_track"}
    assert {f.name for f in k.features} == {"angle", "falling"} and len(k.sha256) == 64
    assert load_knowledge(k.name).name == k.name  # the prefix a run folder records


@pytest.mark.parametrize(("source", "message"), [
    ("no.such.module", "no such file, and not an importable module"),
    ("knowfn.errors", "defines no knowledge functions"),
])
def test_bad_sources_are_one_clear_error(source: str, message: str) -> None:
    with pytest.raises(KnowfnError, match=message):
        load_knowledge(source)
