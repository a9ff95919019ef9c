"""The report, eval and compare commands after the review of 2026-12-24 (evening)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from knowfn.runs import foreign_evaluation


def test_a_plain_runs_evaluation_with_a_rule_files_masks_is_not_its_own() -> None:
    plain = {"tutor": False, "rules_sha256": None}
    own = {"epsilon": 0.05, "sticky": None, "masks": False, "rules_sha256": None}
    assert foreign_evaluation(plain, 0.05, own, False) is None
    masked = {**own, "masks": True, "rules_sha256": "ab" * 32}
    said = foreign_evaluation(plain, 0.05, masked, False)
    assert said is not None and "plain run trained without" in said
    tutored = {"tutor": True, "rules_sha256": "ab" * 32}
    assert foreign_evaluation(tutored, 0.05, masked, True) is None


def test_names_with_dollar_signs_are_text_in_the_plots(tmp_path: Path) -> None:
    from knowfn.commands.compare import plot_weights
    from knowfn.sweep.curves import plot_curves

    odd = r"cost $\sqrt{x$"
    plot_curves({odd: [[(100 * i, float(i)) for i in range(1, 30)]]}, tmp_path / "c.png")
    plot_weights({odd: [[(100, {odd: 1.0}), (200, {odd: 1.5})]]}, tmp_path / "w.png")
    assert (tmp_path / "c.png").stat().st_size > 0 and (tmp_path / "w.png").stat().st_size > 0


def _report(folder: Path, rows: list[dict], meta: dict | None = None) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "report.json"
    path.write_text(json.dumps({"rows": rows, "meta": meta or {}}))
    return path


def test_a_damaged_report_is_one_line_naming_it(tmp_path: Path) -> None:
    from knowfn.errors import KnowfnError
    from knowfn.report import AccuracyReport

    path = tmp_path / "report.json"
    path.write_bytes(b"\xff\xfe{")
    with pytest.raises(KnowfnError, match=r"report.json: damaged, not UTF-8 text"):
        AccuracyReport.load(path)
    row = {"name": "g", "kind": "guide", "faults": 2.5}
    with pytest.raises(KnowfnError, match=r"'faults' counts states: a whole number or null, "
                                          r"got 2.5"):
        AccuracyReport.load(_report(tmp_path / "a", [row]))
    AccuracyReport.load(_report(tmp_path / "b", [{**row, "faults": 3.0}]))  # JSON's 3.0: fine
    with pytest.raises(KnowfnError, match=r"meta.taken must map action names to whole "
                                          r"numbers"):
        AccuracyReport.load(_report(tmp_path / "c", [], {"taken": {"right": "x"}}))


def test_compare_refuses_one_file_for_both_plots(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    from knowfn.cli import main

    (tmp_path / "sub").mkdir()
    assert main(["compare", str(tmp_path), "--plot", str(tmp_path / "same.png"),
                 "--weights", str(tmp_path / "sub" / ".." / "same.png")]) != 0
    assert "--plot and --weights both name" in capsys.readouterr().err


def test_an_odd_ablation_file_is_a_note_not_a_traceback_or_a_wrong_interval(
        tmp_path: Path) -> None:
    from knowfn.report import AccuracyReport, load_effects

    report = AccuracyReport.load(_report(tmp_path, [{"name": "g", "kind": "guide"},
                                                   {"name": "h", "kind": "guide"}]))

    def note(rules: list, **extra: object) -> tuple[AccuracyReport, str | None]:
        (tmp_path / "ablation.json").write_text(json.dumps(
            {"kind": "knowfn-ablation", "rules": rules, **extra}))
        return load_effects(report, tmp_path)

    out, said = note([{"name": 5}, {"name": ["a"]}, {"name": "g", "effect": 1.0,
                                                     "lo": 0.5, "hi": 1.5}])
    assert said is None and {r["name"]: r["effect"] for r in out.rows}["g"] == 1.0
    out, said = note([{"name": "g", "effect": 5.0, "lo": 9.0, "hi": 1.0}])
    assert said is not None and "no numbers for g (damaged rows" in said
    assert {r["name"]: r["effect"] for r in out.rows}["g"] is None
    _, said = note([{"name": "g", "effect": 1.0}], only="g")
    assert said is not None and "a subset of the rules (--only g)" in said
    _, said = note([], kind="other")
    assert said is not None and said.count(str(tmp_path / "ablation.json")) == 1


def test_names_with_control_characters_are_refused() -> None:
    import knowfn
    from knowfn.errors import DefinitionError
    from knowfn.rules import RuleError, load_rules

    with pytest.raises(RuleError, match=r"<rules>:4:11: rule 'a\\nb': name: a name may not "
                                        r"hold control characters"):
        load_rules(text='knowfn: 1\nactions: [L, R]\nrules:\n  - name: "a\\nb"\n'
                        '    when: obs[0] > 0\n    prefer: L\n')
    with pytest.raises(DefinitionError, match="name may not hold control characters"):
        knowfn.guide(lambda obs: "a", actions=["a", "b"], name="x\x1b[31m")
    assert knowfn.guide(lambda obs: "a", actions=["a", "b"], name="é ü: fine").name == \
        "é ü: fine"


def _train_700(tmp_path: Path, *, log_interval: int) -> Path:
    """A 700-step tutored CartPole run (400 updates) into ``tmp_path/run``."""
    from knowfn.cli import main
    from tests.sweep.conftest import ROOT

    out = tmp_path / "run"
    assert main(["train", "--env", "CartPole-v1", "--rules",
                 str(ROOT / "rules" / "cartpole.yaml"), "--steps", "700",
                 "--set", "learning_starts=300", "--set", "target_update_interval=100",
                 "--set", f"log_interval={log_interval}", "--out", str(out),
                 "--no-progress", "--threads", "1"]) == 0
    return out


def test_a_run_without_a_train_record_says_why_nothing_was_recorded(tmp_path: Path) -> None:
    from knowfn.html_report import render_html
    from knowfn.runs import RunFolder
    from knowfn.runs.transfer import summary

    out = _train_700(tmp_path, log_interval=1000)
    folder = RunFolder(out)
    assert folder.metrics("train") == []  # 700 steps: no record at 1000
    page = render_html(out)
    assert "learned weight of each guide" not in page  # (no records: the note instead)
    lines = summary({"imitation": 1.0}, [{"step": 200, "updates": 0}])
    assert "no train record after the first update" in lines[-1]
    lines = summary({"imitation": 1.0}, [{"step": 200, "updates": 5}])
    assert "no update had a labelled state" in lines[-1]


def test_the_weights_plot_ends_with_the_reports_weights() -> None:
    from knowfn.html_report import Series, with_final_weights

    series: list[Series] = [("g", [(1000.0, 1.0)]), ("h", [(1000.0, 2.0)])]
    rows: list[dict[str, Any]] = [{"name": "g", "kind": "guide", "weight": 1.5},
                                  {"name": "c", "kind": "constrain"}]
    assert with_final_weights(series, rows, 1500) == [("g", [(1000.0, 1.0), (1500.0, 1.5)]),
                                                      ("h", [(1000.0, 2.0), (1500.0, None)])]
    assert with_final_weights(series, rows, 1000) == series  # it ended on a record
    assert with_final_weights([], rows, 1500) == []


def test_the_rendered_page_plots_the_reports_weights_after_the_last_record(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import knowfn.html_report as page

    out = _train_700(tmp_path, log_interval=500)
    plotted: list = []
    real = page.svg_plot

    def spy(series: list, **kw: Any) -> str:
        plotted.append(series)
        return real(series, **kw)

    monkeypatch.setattr(page, "svg_plot", spy)
    page.render_html(out)
    weights = plotted[0]  # (the weights plot comes first)
    assert weights and all(pts[-1][0] == 700.0 and pts[-2][0] == 500.0 for _, pts in weights)


def test_plotting_leaves_the_callers_matplotlib_settings_alone(tmp_path: Path) -> None:
    import matplotlib

    from knowfn.sweep.curves import plot_curves

    before = matplotlib.rcParams["text.parse_math"]
    plot_curves({"a $x": [[(100 * i, float(i)) for i in range(1, 30)]]}, tmp_path / "c.png")
    assert matplotlib.rcParams["text.parse_math"] == before


def test_a_subset_ablation_does_not_replace_a_whole_set_one(tmp_path: Path) -> None:
    from knowfn.ablation.result import save_refusal

    file = tmp_path / "ablation.json"
    assert save_refusal(file, "CartPole-v1", "ab" * 32, ("edge_right",)) is None  # (no file)
    file.write_text(json.dumps({"kind": "knowfn-ablation", "rules": [{"name": "g"}]}))
    said = save_refusal(file, "CartPole-v1", "ab" * 32, ("edge_right",))
    assert said is not None and "would replace the ablation of every rule" in said
    assert save_refusal(file, "CartPole-v1", "ab" * 32, None) is None  # whole set: fine
    (tmp_path / "run.json").write_text(json.dumps({"env": "CartPole-v1",
                                                   "rules_sha256": "cd" * 32}))
    said = save_refusal(file, "CartPole-v1", "ab" * 32, None)
    assert said is not None and "it measured other rules than the run" in said


def test_knowfn_list_keeps_each_feature_on_one_line(capsys: pytest.CaptureFixture[str]) -> None:
    from knowfn.cli import main
    from tests.sweep.conftest import ROOT

    assert main(["list", str(ROOT / "rules" / "autoscale.yaml")]) == 0
    header, *rows = [ln for ln in capsys.readouterr().out.splitlines() if ln.strip()]
    assert header.startswith(str(ROOT / "rules" / "autoscale.yaml")) or "autoscale.yaml" in header
    assert any("capacity_util" in ln for ln in rows)
    assert all(ln.startswith("  ") for ln in rows), [ln for ln in rows if ln[:2] != "  "]
