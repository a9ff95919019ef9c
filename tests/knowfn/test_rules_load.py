"""Loading rule files: the RuleSet and its functions, pickling, isolation, and the CLI tools."""

from __future__ import annotations

import json
import pickle
import tempfile
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import knowfn
from knowfn.cli import main
from knowfn.core import Feature, Kind, KnowledgeFunction
from knowfn.errors import Undefined
from knowfn.rules import RuleError, RuleSet, load_rules, rule_schema

HERE = Path(__file__).parent / "rules"
GOOD = HERE / "good" / "breakout_like.yaml"


def write(tmp_path: Path, text: str, name: str = "r.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


def test_rule_set_shape() -> None:
    rs = load_rules(GOOD)
    assert isinstance(rs, RuleSet) and isinstance(rs, list)
    assert rs.actions == ("NOOP", "FIRE", "RIGHT", "LEFT")
    assert rs.name == "breakout-like" and rs.path == str(GOOD)
    assert rs.source_text == GOOD.read_text() and len(rs.sha256) == 64
    assert [f.name for f in rs] == ["serve", "chase_left", "chase_right", "centred",
                                    "wall_left", "wall_right"]
    assert [f.name for f in rs.disabled] == ["experimental"]
    assert [f.name for f in rs.features] == ["ball_x", "paddle_left", "paddle_right",
                                             "paddle_width", "paddle_center"]
    assert all(isinstance(f, Feature) for f in rs.features)
    assert [f.name for f in rs.guides] == ["serve", "chase_left", "chase_right", "centred"]
    assert rs.get("wall_left") is rs[4] and rs.get("nope") is None


def test_function_fields() -> None:
    rs = load_rules(GOOD)
    serve, left, right, centred, wall_left, wall_right = rs
    assert isinstance(serve, KnowledgeFunction) and serve.kind is Kind.GUIDE
    assert serve.params == ("ball_x",) and serve.actions == rs.actions
    assert serve.source is not None and (serve.source.line, serve.source.column) == (13, 5)
    assert serve.source.file == str(GOOD)
    assert left.description == "the ball is left of the paddle" and left.tags == ("movement",)
    assert right.weight == 2.0 and centred.weight == 0.5
    # every feature it reads, transitively, dependencies first, in the file's feature order
    assert [f.name for f in centred.features] == ["ball_x", "paddle_left", "paddle_right",
                                                  "paddle_width", "paddle_center"]
    assert list(centred.features) == [f for f in rs.features if f in centred.features]
    assert wall_left.kind is Kind.CONSTRAIN and wall_right.params == ("obs",)
    assert wall_right.features == ()
    # callable like a plain function, by position or by name
    assert serve(None) == "FIRE" and serve(ball_x=3) is None
    assert left(ball_x=1, paddle_left=5) == "LEFT"
    assert right(9, 5) == {"RIGHT": 2.0, "NOOP": 0.5}
    assert centred(10, 10, 8) == {"NOOP": 1.0, "FIRE": 1.0}
    assert wall_left(0) == ["LEFT"] and wall_left(3) is None
    assert wall_right([0, 0, 150]) == ["NOOP", "FIRE", "LEFT"]
    with pytest.raises(Undefined, match="chase_left"):
        left(None, 3)
    center = rs.features[-1]
    assert center.params == ("paddle_left", "paddle_right")
    assert center(2, 4) == 3.0 and center(None, 4) is None


def test_pickle_round_trip() -> None:
    rs = load_rules(GOOD)
    back = pickle.loads(pickle.dumps(rs))
    assert isinstance(back, RuleSet) and back.actions == rs.actions
    assert back.sha256 == rs.sha256 and [f.name for f in back.disabled] == ["experimental"]
    for a, b in zip(rs, back, strict=True):
        assert (a.name, a.kind, a.params, a.weight, a.source) == (b.name, b.kind, b.params,
                                                                  b.weight, b.source)
        assert [f.name for f in a.features] == [f.name for f in b.features]
    assert back[1](1, 5) == "LEFT" and back[4](0) == ["LEFT"]
    assert back.features[-1](2, 4) == 3.0
    assert pickle.loads(pickle.dumps(rs[0].fn))(None) == "FIRE"


def test_files_are_isolated(tmp_path: Path) -> None:
    text = ("knowfn: 1\nactions: [A, B]\nfeatures:\n  define:\n    vel: obs[0] {op} 1\n"
            "rules:\n  - name: a\n    when: vel > 0\n    prefer: A\n")
    one = load_rules(write(tmp_path, text.format(op="+"), "one.yaml"))
    two = load_rules(write(tmp_path, text.format(op="-"), "two.yaml"))
    assert one.features[0](obs=[0]) == 1 and two.features[0](obs=[0]) == -1
    assert one[0].features[0] is not two[0].features[0]
    assert knowfn.default_registry.features() == [] or all(
        f.name != "vel" for f in knowfn.default_registry.features())


def test_tutor_accepts_rule_sets_and_plain_lists(tmp_path: Path) -> None:
    rs = load_rules(GOOD)
    for functions in (rs, list(rs)):
        tutor = knowfn.Tutor(functions)
        assert tutor.actions == rs.actions
        advice = tutor.advise([-1.0, 10.0, 30.0])
        assert advice.action == 1 and list(advice.mask) == [True] * 4
        advice = tutor.advise([5.0, 0.0, 20.0])
        assert advice.action is None or advice.mask[advice.action]
        assert not advice.mask[3]  # wall_left


def test_functions_import(tmp_path: Path) -> None:
    p = write(tmp_path, "knowfn: 1\nactions: [NOOP, FIRE, RIGHT, LEFT]\nfunctions:\n"
                        "  import: [tests.knowfn.rules.pyknowledge]\nrules:\n"
                        "  - name: extra\n    prefer: NOOP\n    weight: 0.1\n")
    rs = load_rules(p)
    assert [f.name for f in rs] == ["serve", "chase_left", "chase_right", "centred",
                                    "wall_left", "wall_right", "extra"]
    tutor = knowfn.Tutor(rs)
    assert tutor.advise([-1.0, 10.0, 30.0]).action == 1


def test_functions_import_clash_with_rule(tmp_path: Path) -> None:
    p = write(tmp_path, "knowfn: 1\nactions: [NOOP, FIRE, RIGHT, LEFT]\nfunctions:\n"
                        "  import: ['tests.knowfn.rules.pyknowledge:serve']\nrules:\n"
                        "  - name: serve\n    prefer: NOOP\n")
    with pytest.raises(RuleError) as info:
        load_rules(p)
    assert [str(x) for x in info.value.problems] == [
        f"{p}:6:11: rule 'serve': duplicate rule name 'serve' (also at line 4); rule names "
        f"must be unique"]


def test_functions_import_wrong_actions(tmp_path: Path) -> None:
    p = write(tmp_path, "knowfn: 1\nactions: [A, B]\nfunctions:\n"
                        "  import: ['tests.knowfn.rules.pyknowledge:serve']\n")
    with pytest.raises(RuleError, match=r"r.yaml:4:12: guide 'serve' .* declares actions"):
        load_rules(p)


def test_imported_feature_reads_something_undefined(tmp_path: Path) -> None:
    p = write(tmp_path, "knowfn: 1\nactions: [A, B]\nfeatures:\n  import:\n"
                        "    - tests.knowfn.rules.test_helpers_orphan:orphan\n")
    (tmp_path / "test_helpers_orphan.py").write_text(
        "import knowfn\n\n@knowfn.feature\ndef orphan(missing):\n    return missing\n")
    # the module lives next to the rule file, under the given dotted name it does not exist
    with pytest.raises(RuleError, match="cannot import module"):
        load_rules(p)
    p2 = write(tmp_path, "knowfn: 1\nactions: [A, B]\nfeatures:\n  import:\n"
                         "    - test_helpers_orphan:orphan\n", "r2.yaml")
    with pytest.raises(RuleError) as info:
        load_rules(p2)
    assert str(info.value) == (f"{p2}:5:7: imported feature 'orphan' reads 'missing', which no "
                               f"imported or inline feature defines")


def test_rule_error_pickles_and_lists_problems(tmp_path: Path) -> None:
    p = write(tmp_path, "knowfn: 1\nactions: [A, A]\nrules:\n  - name: r\n    prefer: C\n")
    with pytest.raises(RuleError) as info:
        load_rules(p)
    err = info.value
    assert isinstance(err, knowfn.KnowfnError) and len(err.problems) == 2
    assert [(x.line, x.column, x.rule) for x in err.problems] == [(2, 14, None), (5, 13, "r")]
    back = pickle.loads(pickle.dumps(err))
    assert str(back) == str(err)


def test_yaml_core_schema(tmp_path: Path) -> None:
    # 'on', 'no', 'yes' and 010 stay what they look like: names and decimal numbers.
    p = write(tmp_path, "knowfn: 1\nactions: [on, no, yes, 'off']\nrules:\n"
                        "  - name: r\n    prefer: {on: 010}\n")
    rs = load_rules(p)
    assert rs.actions == ("on", "no", "yes", "off")
    assert rs[0]() == {"on": 10.0}


def test_when_true_and_block_scalars(tmp_path: Path) -> None:
    p = write(tmp_path, "knowfn: 1\nactions: [A, B]\nrules:\n  - name: r\n    when: true\n"
                        "    prefer: A\n  - name: s\n    when: >\n      obs[0] > 1\n"
                        "      and obs[1] < 2\n    forbid: [B]\n")
    r, s = load_rules(p)
    assert r() == "A" and r.params == ()
    assert s([2, 1]) == ["B"] and s([0, 1]) is None


def test_schema_command(capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    assert main(["schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    assert schema == rule_schema()
    assert schema["required"] == ["knowfn", "actions"]
    assert schema["additionalProperties"] is False
    rule = schema["$defs"]["RuleSpec"]
    assert {"prefer", "forbid", "allow", "when", "weight"} <= set(rule["properties"])
    assert rule["oneOf"] == [{"required": ["prefer"]}, {"required": ["forbid"]},
                             {"required": ["allow"]}]
    assert "import" in schema["$defs"]["FeaturesSpec"]["properties"]
    out = tmp_path / "s.json"
    assert main(["schema", "-o", str(out)]) == 0 and json.loads(out.read_text()) == schema


def test_list_command(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["list", str(GOOD), "tests.knowfn.rules.pyknowledge"]) == 0
    out = capsys.readouterr().out
    assert "breakout-like; actions: NOOP, FIRE, RIGHT, LEFT; 1 disabled" in out
    assert "tests.knowfn.rules.pyknowledge (module)" in out
    lines = out.splitlines()
    serve = next(ln for ln in lines if ln.split()[:1] == ["serve"])
    assert "guide" in serve and f"{GOOD}:13" in serve and "prefer FIRE when ball_x is None" in serve
    assert any(ln.split()[:2] == ["wall_right", "constrain"] for ln in lines)
    assert any(ln.split()[:2] == ["paddle_center", "feature"] for ln in lines)


def test_list_command_errors(capsys: pytest.CaptureFixture[str]) -> None:
    bad = HERE / "bad" / "unknown_action.yaml"
    assert main(["list", str(bad), "no_such_module_xyz"]) == 1
    err = capsys.readouterr().err
    assert f"{bad}:6:13: rule 'a': unknown action 'LFET'" in err
    assert ("knowfn list no_such_module_xyz: no such file, and not an importable module "
            "(No module named 'no_such_module_xyz')") in err
    assert "Traceback" not in err


_fragments = st.sampled_from([
    "knowfn: 1\n", "knowfn: 2\n", "actions: [A, B]\n", "actions: [A, A]\n", "rules:\n",
    "  - name: r\n", "  - name: s\n", "    when: obs[0] > 1\n", "    when: x < \n",
    "    prefer: A\n", "    prefer: C\n", "    forbid: [B]\n", "    allow: [A, B]\n",
    "    weight: -1\n", "    weight: 2\n", "features:\n", "  define:\n", "    x: obs[0]\n",
    "    y: x + y\n", "  import: [no.such]\n", "&a [1]\n", "*a\n", "!!python/name:os\n",
    "---\n", "key: {a: [1, 2}\n", "\t- tab\n", "  bad indent: 1\n", ": x\n", "{}\n", "[]\n",
    "null\n", "'quoted\n", "\"esc \\x\"\n", "é: ü\n",
])


@settings(max_examples=120, deadline=None, database=None)
@given(st.lists(_fragments, max_size=14))
def test_fuzz_documents(parts: list[str]) -> None:
    """Any document either loads or raises RuleError with positioned problems; nothing else."""
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "f.yaml"
        p.write_text("".join(parts), encoding="utf-8")
        try:
            rs = load_rules(p)
        except RuleError as exc:
            assert exc.problems
            for prob in exc.problems:
                assert prob.line >= 1 and prob.column >= 1 and prob.message
                assert str(prob).startswith(f"{p}:{prob.line}:{prob.column}: ")
        else:
            assert isinstance(rs, RuleSet)
