"""`knowfn train --env autoscale` end to end, with and without a tutor, then `knowfn report`,
`eval`, `compare` and `scorecard` on those runs (issue 18), CI-sized: 2,000 steps per run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from envs_autoscale import baselines as b
from knowfn.cli import main

ROOT = Path(__file__).resolve().parents[2]
RULES = ROOT / "rules" / "autoscale.yaml"
STEPS = "2000"
SMALL = ["--set", "learning_starts=300", "--set", "batch_size=32", "--set", "train_freq=4",
         "--no-progress"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("autoscale-cli")
    tutored, plain = tmp / "tutored", tmp / "plain"
    assert main(["train", "--env", "autoscale:train-flash", "--rules", str(RULES), "--steps",
                 STEPS, "--out", str(tutored), *SMALL]) == 0
    assert main(["train", "--env", "autoscale:train-flash", "--no-tutor", "--steps", STEPS,
                 "--out", str(plain), *SMALL]) == 0
    return tutored, plain


@pytest.mark.slow
def test_train_report_eval_compare(runs: tuple[Path, Path],
                                   capsys: pytest.CaptureFixture[str]) -> None:
    tutored, plain = runs
    for run, tutor in ((tutored, True), (plain, False)):
        info = json.loads((run / "run.json").read_text())
        assert info["status"] == "finished" and info["steps_done"] == int(STEPS)
        assert info["env"] == "autoscale:train-flash" and info["tutor"] is tutor
    assert (tutored / "rules.yaml").read_text() == RULES.read_text()
    capsys.readouterr()
    assert main(["report", str(tutored)]) == 0
    table = capsys.readouterr().out
    assert "breach_scale_up" in table and "down1_over_ceiling" in table
    # the run's copy of rules/autoscale.yaml imports envs_autoscale.features; it is the
    # shipped file byte for byte, so eval loads it as that (no --trust-run-rules needed)
    for run, extra in ((tutored, []), (tutored, ["--trust-run-rules"]), (plain, [])):
        assert main(["eval", str(run), "--episodes", "1", "--json", *extra]) == 0
        result = json.loads(capsys.readouterr().out)
        assert result["masks"] is (run == tutored) and result["episodes"] == 1
        assert result["mean"] < 0  # every interval costs its replicas
    assert main(["compare", str(tutored), str(plain)]) == 0
    text = capsys.readouterr().out
    assert "autoscale:train-flash + autoscale" in text and "(no tutor)" in text


@pytest.mark.slow
def test_scorecard_of_learned_rules_and_baselines(runs: tuple[Path, Path], tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    tutored, plain = runs
    out = tmp_path / "card.json"
    # --rules: the rules alone, and (the same sha256 as the run's) the tutored run's masks
    assert main(["scorecard", str(tutored), str(plain), "--rules", str(RULES), "--baselines",
                 "hpa,hpa-calibrated", "--scenarios", "eval-flash", "--seeds", "1",
                 "--format", "json", "--out", str(out)]) == 0
    card = json.loads(out.read_text())
    rows = {(r["policy"], r["scenario"]): r for r in card["rows"]}
    names = ["learned:tutored", "learned:plain", "rules:autoscale", "hpa", "hpa-calibrated"]
    assert [p["name"] for p in card["policies"]] == names
    assert set(rows) == {(n, s) for n in names for s in ("eval-flash", "all (mean)")}
    assert card["reference"] == "hpa-calibrated"
    assert "constrain masks of " + str(RULES) in card["policies"][0]["description"]
    # the masks hold on the learned policy, and the rules never break a constrain
    assert rows["learned:tutored", "eval-flash"]["constrain_violations"] == 0
    assert rows["rules:autoscale", "eval-flash"]["constrain_violations"] == 0
    ref = rows["hpa-calibrated", "eval-flash"]
    assert ref["cost_vs_reference_pct"] == 0.0
    for name in names:
        r = rows[name, "eval-flash"]
        assert r["cost_vs_reference_pct"] == pytest.approx(100 * (r["cost"] / ref["cost"] - 1))
    hpa = b.evaluate_policy(b.HPA(), ["eval-flash"], [0]).row("eval-flash")
    assert rows["hpa", "eval-flash"]["cost"] == hpa.cost  # the library's own episodes
    assert rows["hpa", "eval-flash"]["slo_violation_pct"] == hpa.slo_violation_pct

    # the same learned policy without its masks is a row of its own, named so
    capsys.readouterr()
    assert main(["scorecard", str(tutored), "--no-masks", "--baselines", "none",
                 "--scenarios", "eval-flash", "--seeds", "1", "--format", "csv"]) == 0
    text = capsys.readouterr().out
    assert text.splitlines()[0].startswith("policy,scenario,cost,")
    assert "learned:tutored (no masks),eval-flash," in text


@pytest.mark.slow
def test_scorecard_refuses_bad_input_clearly(runs: tuple[Path, Path], tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    cartpole = tmp_path / "cartpole"
    cartpole.mkdir()
    (cartpole / "run.json").write_text(json.dumps({"env": "CartPole-v1", "seed": 0}))
    cases = [
        ([str(cartpole)], "not the autoscale env"),
        ([str(tmp_path / "nowhere")], "no such run folder"),
        ([str(tmp_path)], "not a run folder"),
        (["--baselines", "hpa,hpa-calibratd"], "did you mean 'hpa-calibrated'?"),
        (["--scenarios", "eval-flsh"], "did you mean 'eval-flash'?"),
        (["--baselines", "none"], "nothing to score"),
        # --out is checked before anything plays
        (["--baselines", "hpa", "--out", str(tmp_path / "no" / "card.md")], "does not exist"),
    ]
    capsys.readouterr()
    for argv, said in cases:
        assert main(["scorecard", *argv]) == 1, argv
        err = capsys.readouterr().err
        assert err.startswith("knowfn scorecard: error: ") and said in err, err
        assert "Traceback" not in err


@pytest.mark.slow
def test_a_copy_that_is_not_a_shipped_file_needs_trust_to_import(
        runs: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # a run trained with the user's own edit of the rules: its copy imports Python, and a run
    # folder is data, so eval and scorecard refuse to import for it unless trusted
    import hashlib
    import shutil

    tutored, _ = runs
    run = tmp_path / "edited"
    shutil.copytree(tutored, run)
    text = (run / "rules.yaml").read_text() + "# the operator's own edit\n"
    (run / "rules.yaml").write_text(text)
    info = json.loads((run / "run.json").read_text())
    info["rules_sha256"] = hashlib.sha256(text.encode()).hexdigest()
    (run / "run.json").write_text(json.dumps(info))
    capsys.readouterr()
    assert main(["eval", str(run), "--episodes", "1"]) == 1
    assert "--trust-run-rules" in capsys.readouterr().err
    assert main(["scorecard", str(run), "--baselines", "none", "--scenarios", "eval-flash",
                 "--seeds", "1"]) == 1
    assert "--trust-run-rules" in capsys.readouterr().err
    assert main(["eval", str(run), "--episodes", "1", "--json", "--trust-run-rules"]) == 0
    assert json.loads(capsys.readouterr().out)["masks"] is True


def test_a_run_on_a_csv_trace_notices_the_trace_being_edited(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]
                                                             ) -> None:
    trace = tmp_path / "trace.csv"
    trace.write_text("timestamp,requests\n" + "".join(f"{30 * i},{1200 + 30 * (i % 7)}\n"
                                                      for i in range(400)))
    out = tmp_path / "r"
    base = ["train", "--env", f"autoscale:{trace}", "--no-tutor", "--out", str(out), *SMALL]
    assert main([*base, "--steps", "400", "--set", "checkpoint_interval=200"]) == 0
    recorded = json.loads((out / "run.json").read_text())["settings"]["env_sha256"]
    assert len(recorded) == 64
    capsys.readouterr()
    trace.write_text(trace.read_text().replace(",1200\n", ",2400\n"))  # an edited trace
    assert main([*base, "--steps", "600", "--set", "checkpoint_interval=200"]) == 1
    assert "env_sha256" in capsys.readouterr().err  # (resuming on it: refused)
    assert main(["eval", str(out), "--episodes", "1"]) == 0
    assert "trace.csv has changed since the run trained on it" in capsys.readouterr().err


def test_two_rule_files_of_one_name_are_told_apart_by_path(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """An edited copy beside the original: "two policies are both named 'rules:autoscale';
    give each its own name", with no way to name one."""
    edited = tmp_path / "v2" / "autoscale.yaml"
    edited.parent.mkdir()
    edited.write_text(RULES.read_text())
    assert main(["scorecard", "--rules", str(RULES), "--rules", str(edited), "--seeds", "1",
                 "--scenarios", "eval-steady", "--baselines", "none"]) == 0
    out = capsys.readouterr().out
    assert f"rules:{RULES}" in out and f"rules:{edited}" in out


def test_options_that_would_be_ignored_are_refused(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    """Accepted and ignored before: scorecard's run-folder options without a run folder,
    report's text options with --html, eval's --rules with --no-masks; and a misspelt
    --env autoscale:NAME got no suggestion (scorecard --scenarios had one)."""
    for argv, said in (
            (["scorecard", "--no-masks", "--baselines", "hpa"], "--no-masks applies to the "
             "learned policies of RUN_DIRs, and none is given"),
            (["scorecard", "--trust-run-rules", "--baselines", "hpa"], "--trust-run-rules "
             "applies"),
            (["report", str(tmp_path), "--html", "--format", "json"], "--format only changes "
             "the text report, and --html writes the page"),
            (["eval", str(tmp_path), "--no-masks", "--rules", "autoscale"], "--rules autoscale "
             "gives the constrain masks, and --no-masks plays without them"),
            (["play", "--env", "autoscale:eval-flsh", "--rules", "autoscale", "--episodes", "1"],
             "did you mean 'eval-flash'?")):
        assert main(argv) == 1, argv
        err = capsys.readouterr().err
        assert said in err and "Traceback" not in err, err
