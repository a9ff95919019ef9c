"""Sweep results without training: the handover windows, several sweep folders in one table,
run records, and bench/experiment.py's checks on top (hand-made run folders, milliseconds)."""

from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path
from typing import Any

import pytest

from knowfn.sweep import EVALS_FILE, ResultsError, RunResult, aggregate, collect, summarise
from knowfn.sweep.metrics import after_handover, handover_windows, window_return
from knowfn.sweep.results import results_json
from tests.sweep.conftest import ROOT

STEPS = 1000


def _run(folder: Path, *, label: str, seed: int, returns: list[tuple[int, int, float]],
         evals: dict[str, float], tutor: bool = True, status: str = "finished",
         done: int = STEPS, handover: int = 500, weight: float | None = None) -> Path:
    """A run folder as knowfn train and the sweep leave it (only the files results read)."""
    folder.mkdir(parents=True)
    info = {"env": "CartPole-v1", "seed": seed, "label": label, "status": status,
            "steps_done": done, "total_steps": STEPS, "tutor": tutor, "env_kwargs": {},
            "settings": {"config": {"tau_decay_steps": handover, "total_steps": STEPS}}}
    (folder / "run.json").write_text(json.dumps(info))
    (folder / "metrics.jsonl").write_text("".join(
        json.dumps({"type": "episode", "step": s, "length": n, "return": r}) + "\n"
        for s, n, r in returns))
    (folder / EVALS_FILE).write_text(json.dumps(
        {k: {"mean": v, "returns": [v], "steps_trained": done} for k, v in evals.items()}))
    if weight is not None:
        (folder / "report.json").write_text(json.dumps({"rows": [
            {"name": "push", "kind": "guide", "weight": weight, "prior": 1.0},
            {"name": "x", "kind": "feature", "coverage": 1.0}]}))
    return folder


def _episodes(ret_before: float, ret_after: float) -> list[tuple[int, int, float]]:
    """100-step episodes: ``ret_before`` up to step 500, ``ret_after`` from there on."""
    return [(s, 100, ret_before if s <= 500 else ret_after) for s in range(100, 1001, 100)]


def _sweep(base: Path, runs: dict[str, dict[str, Any]]) -> Path:
    for key, kw in runs.items():
        variant, seed = key.split("/seed")
        _run(base / variant / f"seed{seed}", label=variant, seed=int(seed), **kw)
    return base


def test_window_return_weights_episodes_by_their_steps_inside() -> None:
    eps = [(100, 100, 10.0), (400, 300, 40.0)]  # steps (0, 100] and (100, 400]
    assert window_return(eps, 50, 150) == pytest.approx((50 * 10 + 50 * 40) / 100)
    assert window_return(eps, 0, 400) == pytest.approx((100 * 10 + 300 * 40) / 400)
    assert math.isnan(window_return(eps, 400, 500))  # nothing overlaps
    h = handover_windows(_episodes(5.0, 8.0), 500, STEPS)
    assert (h["before"], h["after"], h["no_dip"]) == (5.0, 8.0, True)
    assert handover_windows(_episodes(5.0, 2.0), 500, STEPS)["no_dip"] is False
    assert after_handover(_episodes(5.0, 8.0), 500, STEPS, bins=5) == [8.0] * 5


def test_several_sweep_folders_make_one_table(tmp_path: Path) -> None:
    a = _sweep(tmp_path / "a", {
        "tutor/seed1": {"returns": _episodes(10, 12), "evals": {"learned@det": 40},
                        "weight": 1.5},
        "tutor/seed2": {"returns": _episodes(20, 14), "evals": {"learned@det": 60},
                        "weight": 2.5},
        "tutor/seed3": {"returns": _episodes(1, 1), "evals": {}, "status": "running",
                        "done": 300}})
    b = _sweep(tmp_path / "b", {
        "plain/seed0": {"returns": _episodes(1, 2), "evals": {"learned@det": 5},
                        "tutor": False}})
    runs, left_out = collect([a, b])
    assert sorted(r.key for r in runs) == ["plain/seed0", "tutor/seed1", "tutor/seed2"]
    assert left_out == [f"{a}: tutor/seed3: interrupted at 300 of 1,000 steps"]  # no lock held
    summary = summarise(runs)
    tutor = summary["tutor"]
    assert tutor["seeds"] == [1, 2]
    assert tutor["evals"]["learned@det"]["per_seed"] == {"1": 40.0, "2": 60.0}
    assert tutor["evals"]["learned@det"]["mean"][0] == 50.0
    assert tutor["train_25"]["per_seed"] == [10.0, 20.0]
    assert tutor["handover"]["before"][0] == 15.0 and tutor["handover"]["after"][0] == 13.0
    assert tutor["handover"]["no_dip"] is False  # mean after < mean before
    assert tutor["handover"]["no_dip_every_seed"] is False  # seed 2 dips
    assert tutor["rules"]["push"]["weight"][0] == 2.0 and "x" not in tutor["rules"]
    assert summary["plain"]["tutored"] is False

    md = aggregate([a, b], tmp_path / "all", meta={"command": "test"})
    text = md.read_text()
    assert "| tutor | 2 |" in text and "| plain | 1 |" in text
    assert f"left out: {a}: tutor/seed3" in text and "no tutor" in text
    data = json.loads((tmp_path / "all" / "results.json").read_text())
    assert data["summary"]["tutor"]["evals"]["learned@det"]["per_seed"] == {"1": 40.0,
                                                                          "2": 60.0}
    assert len(data["runs"]) == 3
    assert (tmp_path / "all" / "curves.png").read_bytes()[:4] == b"\x89PNG"


def test_a_record_counts_as_one_more_run(tmp_path: Path) -> None:
    a = _sweep(tmp_path / "a", {
        "tutor/seed1": {"returns": _episodes(10, 12), "evals": {"learned@det": 40}}})
    runs, _ = collect([a])
    record = runs[0].to_record()
    again = RunResult.from_record(json.loads(json.dumps({**record, "seed": 7})), "r.json")
    assert again.windows == runs[0].windows and again.handover == runs[0].handover
    # a record keeps the episodes too, so it still draws its curve once the folder is gone
    assert again.episodes == runs[0].episodes and again.n_episodes == len(runs[0].episodes)
    older = RunResult.from_record({k: v for k, v in record.items() if k != "episodes"})
    assert not older.episodes and older.windows == runs[0].windows  # (older records)
    both, _ = collect([a], [again])
    assert summarise(both)["tutor"]["seeds"] == [1, 7]
    with pytest.raises(ResultsError, match=r"tutor/seed1 is in both"):
        collect([a], [RunResult.from_record(record)])
    with pytest.raises(ResultsError, match=r"different lengths"):
        collect([a], [RunResult.from_record({**record, "seed": 8, "steps": 5})])
    with pytest.raises(ResultsError, match=r"not a run record"):
        RunResult.from_record({"seed": 1}, "bad.json")
    with pytest.raises(ResultsError, match=r"bad\.json: not a run record.*episodes"):
        RunResult.from_record({**record, "episodes": [[1, 2]]}, "bad.json")


def test_the_page_says_which_runs_the_curves_draw(tmp_path: Path) -> None:
    a = _sweep(tmp_path / "a", {
        "tutor/seed1": {"returns": _episodes(10, 12), "evals": {"learned@det": 40}}})
    record = collect([a])[0][0].to_record()
    older = RunResult.from_record({**{k: v for k, v in record.items() if k != "episodes"},
                                   "seed": 3}, "old.json")
    text = aggregate([a], tmp_path / "all", records=[older]).read_text()
    assert ("The curves draw only the runs that kept their episodes (records written before "
            "records kept them have none): tutor seed 1 (of 2)." in text)
    assert "curves draw only" not in aggregate([a], tmp_path / "one").read_text()


def test_records_alone_take_title_and_evaluation_from_the_sweep_file(tmp_path: Path) -> None:
    a = _sweep(tmp_path / "a", {
        "tutor/seed1": {"returns": _episodes(10, 12),
                        "evals": {"tutor-alone@sticky": 9, "learned@sticky": 3,
                                  "no-masks@det": 4, "learned@det": 5}}})
    record = RunResult.from_record(collect([a])[0][0].to_record(), "r.json")
    spec = tmp_path / "s.yaml"
    spec.write_text("knowfn-sweep: 1\nname: the experiment\nenv: breakout\nsteps: 1000\n"
                    "seeds: 1\nvariants: [{name: tutor, rules: r.yaml}]\n"
                    "evaluation: {episodes: 2, sticky: 0.25}\n")
    text = aggregate([], tmp_path / "all", records=[record], spec=spec).read_text()
    assert text.startswith("# the experiment:") and "repeat-action probability 0.25" in text
    # one column order whatever order the run recorded them in: policy, then det before sticky
    assert ("| variant | learned@det | learned@sticky | no-masks@det | tutor-alone@sticky |"
            in text)


def _bench() -> Any:
    spec = importlib.util.spec_from_file_location("experiment", ROOT / "bench" /
                                                  "experiment.py")
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    sys.modules["experiment"] = module
    spec.loader.exec_module(module)
    return module


def test_the_experiment_checks_issue_15_on_combined_sweeps(tmp_path: Path) -> None:
    a = _sweep(tmp_path / "a", {
        "tutor/seed1": {"returns": _episodes(30, 35), "evals": {"learned@det": 40,
                                                                 "tutor-alone@det": 90}},
        "plain/seed1": {"returns": _episodes(2, 3), "evals": {"learned@det": 10},
                        "tutor": False},
        "follower/seed1": {"returns": _episodes(20, 25), "evals": {"learned@det": 30,
                                                                    "tutor-alone@det": 20}},
        "follower-sticky/seed1": {"returns": _episodes(20, 25), "evals": {
            "learned@sticky": 25, "tutor-alone@sticky": 27}},
        "tutor-paper/seed1": {"returns": _episodes(90, 3), "evals": {"learned@det": 4}},
        "tutor-stretch/seed1": {"returns": _episodes(30, 25), "evals": {"learned@det": 44}}})
    b = _sweep(tmp_path / "b", {
        "plain/seed0": {"returns": _episodes(1, 2), "evals": {"learned@det": 8},
                        "tutor": False}})
    old = ROOT / "docs" / "experiment" / "breakout_100k_seed0_2026-12-18.json"  # the first run
    legacy = json.loads(old.read_text())
    assert legacy["evaluations"]["learned@det"]["mean"] == 68.0
    exp = _bench()
    rec = exp.legacy_record(old, "tutor", 0)
    assert rec.steps == 100_000 and rec.windows["train_25"] == 78.75
    assert (rec.handover["handover_step"], rec.handover["before"], rec.handover["after"]) == (
        50_000, 18.94, 16.94)
    # the record is 100k steps, the hand-made runs 1,000: one table refuses them
    assert exp.main(["--from", str(a), "--from", str(b), "--record",
                     f"tutor:0:{old}",
                     "--out", str(tmp_path / "x")]) == 1
    out = tmp_path / "all"
    assert exp.main(["--from", str(a), "--from", str(b), "--out", str(out),
                     "--publish", str(tmp_path / "docs")]) == 0
    rows = {r["check"]: r for r in json.loads((out / "acceptance.json").read_text())}
    assert rows["tutor: learned policy alone ≥ 30 (det)"]["holds"] is True
    same = rows["tutor ≥ 3× plain, learned policy alone, same seeds (det)"]
    assert same["value"] == "40.00 vs 10.00" and same["holds"] is True  # seed 1 only
    assert rows["tutor: training return, first 25% ≥ 10× plain"]["holds"] is True
    assert rows["tutor: no handover dip (10% after ≥ 10% before, mean over seeds)"]["holds"]
    assert rows["tutor: learned policy alone ≥ 30 (sticky)"]["holds"] is None  # not run
    # the follower's training-return rows are shown, not the issue's own points
    assert rows["tutor: training return, first 25% ≥ 10× plain"]["issue"] is True
    follower = [r for c, r in rows.items() if c.startswith("follower: training")]
    assert len(follower) == 2 and not any(r["issue"] for r in follower)
    assert rows["follower: learned policy alone ≥ its tutor alone (det)"]["issue"] is True
    paper = rows["tutor > tutor-paper (the paper's tutoring alone), learned policy alone, "
                 "same seeds (det)"]
    assert (paper["value"], paper["holds"], paper["issue"]) == ("40.00 vs 4.00", True, False)
    sticky = rows["follower-sticky: learned policy alone ≥ its tutor alone (sticky)"]
    assert (sticky["value"], sticky["holds"], sticky["issue"]) == ("25.00 vs 27.00", False, False)
    stretch = rows["tutor-stretch ≥ tutor (the coin handover, linear tau), learned policy alone, "
                   "same seeds "
                   "(det)"]
    assert (stretch["value"], stretch["holds"], stretch["issue"]) == ("44.00 vs 40.00", True,
                                                                      False)
    dip = rows["tutor-stretch: no handover dip (10% after ≥ 10% before, mean over seeds)"]
    assert dip["holds"] is False and dip["issue"] is False
    assert sorted(p.name for p in (tmp_path / "docs").iterdir()) == [
        "acceptance.json", "acceptance.md", "curves.png", "results.json", "results.md"]


def test_the_curves_bands_are_clipped_to_the_envs_possible_returns(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # two CartPole seeds far apart: a band past 500 says nothing more than 500 itself
    import knowfn.sweep.results as results

    seen: list[Any] = []
    monkeypatch.setattr(results, "plot_curves", lambda *a, **kw: seen.append(kw["bounds"]))
    a = _sweep(tmp_path / "a", {
        "tutor/seed0": {"returns": _episodes(10, 500), "evals": {}},
        "tutor/seed1": {"returns": _episodes(10, 20), "evals": {}}})
    runs, _ = collect([a])
    for env, bounds in (("CartPole-v1", (0.0, 500.0)), ("breakout", (0.0, 864.0)),
                        ("MyEnv-v0", None), (None, None)):
        results.report(runs, tmp_path / "out", {}, title="t", steps=STEPS, env=env)
        assert seen.pop() == bounds


def test_the_y_axis_fits_the_curves_not_a_two_seed_band(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import matplotlib.figure

    from knowfn.sweep.curves import plot_curves

    limits: list[tuple[float, float]] = []
    monkeypatch.setattr(matplotlib.figure.Figure, "savefig",
                        lambda fig, *a, **kw: limits.append(fig.axes[0].get_ylim()))
    far_apart = [[(s, 0.0) for s in range(100, 1001, 100)],
                 [(s, 40.0) for s in range(100, 1001, 100)]]   # mean 20, 90% band ±126
    plot_curves({"tutor": far_apart}, tmp_path / "c.png", window=1, bounds=(0.0, 864.0))
    assert limits.pop() == (0.0, 30.0)                          # 1.5× the highest mean
    close = [[(s, 19.0) for s in range(100, 1001, 100)],
             [(s, 21.0) for s in range(100, 1001, 100)]]
    plot_curves({"tutor": close}, tmp_path / "c.png", window=1)
    assert 21.0 < limits.pop()[1] < 30.0                        # matplotlib's own fit


def test_one_seed_gives_no_interval_rather_than_plus_or_minus_zero() -> None:
    from knowfn.sweep.curves import mean_ci
    from knowfn.sweep.results import _fmt

    mean, half = mean_ci([40.0])
    assert mean == 40.0 and math.isnan(half)
    assert _fmt((mean, half)) == "40.00 (one seed)"
    assert _fmt(mean_ci([40.0, 60.0])).startswith("50.00 ± ")


def _tutor_and_plain(tmp_path: Path, plain_seed: int) -> list[RunResult]:
    """Two finished runs (tutor seed 1, plain ``plain_seed``), read back."""
    a = _sweep(tmp_path / "a", {
        "tutor/seed1": {"returns": _episodes(10, 12), "evals": {"learned@det": 40}},
        f"plain/seed{plain_seed}": {"returns": _episodes(1, 2), "evals": {"learned@det": 8},
                                    "tutor": False}})
    return collect([a])[0]


def test_a_record_file_that_names_its_run_needs_no_variant_and_seed(tmp_path: Path) -> None:
    runs = _tutor_and_plain(tmp_path, plain_seed=4)
    files = []
    for r in runs:
        files.append(tmp_path / f"{r.variant}{r.seed}.json")
        files[-1].write_text(json.dumps(r.to_record()))
    exp = _bench()
    args = [a for f in files for a in ("--record", str(f))]
    assert exp.main([*args, "--out", str(tmp_path / "all")]) == 0
    data = json.loads((tmp_path / "all" / "results.json").read_text())
    assert {(r["variant"], r["seed"]) for r in data["runs"]} == {("tutor", 1), ("plain", 4)}
    # a record that does not say which run it is: the message asks for VARIANT:SEED:FILE
    legacy = tmp_path / "old.json"
    legacy.write_text(json.dumps({"evaluations": {}, "training_return": {}}))
    with pytest.raises(SystemExit, match=r"old\.json: the file does not name its variant.*"
                                         r"VARIANT:SEED:"):
        exp.main(["--record", str(legacy), "--out", str(tmp_path / "x")])
    with pytest.raises(SystemExit, match=r"--record expects VARIANT:SEED:FILE or the FILE"):
        exp.main(["--record", str(tmp_path / "missing.json"), "--out", str(tmp_path / "y")])


def test_combined_rows_follow_the_sweep_files_variant_order(tmp_path: Path) -> None:
    a = _sweep(tmp_path / "a", {
        "tutor/seed1": {"returns": _episodes(10, 12), "evals": {"learned@det": 40}},
        "plain/seed2": {"returns": _episodes(1, 2), "evals": {"learned@det": 8},
                        "tutor": False},
        "plain/seed0": {"returns": _episodes(1, 2), "evals": {"learned@det": 9},
                        "tutor": False}})
    runs, _ = collect([a])
    spec = tmp_path / "s.yaml"
    spec.write_text("knowfn-sweep: 1\nname: t\nenv: CartPole-v1\nsteps: 1000\n"
                    "variants:\n  - name: plain\n    tutor: false\n  - name: tutor\n")
    for order in (runs, runs[::-1]):
        out = tmp_path / f"all{len(list(tmp_path.iterdir()))}"
        aggregate([], out, records=order, spec=spec)
        data = json.loads((out / "results.json").read_text())
        assert list(data["summary"]) == ["plain", "tutor"]
        assert [(r["variant"], r["seed"]) for r in data["runs"]] == [
            ("plain", 0), ("plain", 2), ("tutor", 1)]


def test_results_json_is_json_with_one_line_per_run(tmp_path: Path) -> None:
    runs = _tutor_and_plain(tmp_path, plain_seed=2)
    text = results_json({"x": 1}, {"tutor": {"seeds": [1]}}, runs)
    data = json.loads(text)
    assert data["meta"] == {"x": 1} and data["summary"] == {"tutor": {"seeds": [1]}}
    assert [RunResult.from_record(r).episodes for r in data["runs"]] == [
        r.episodes for r in runs]
    run_lines = [line for line in text.splitlines() if '"episodes": [[' in line]
    assert len(run_lines) == 2
    assert results_json({}, {}, []) and json.loads(results_json({}, {}, []))["runs"] == []


def test_a_jobs_result_has_only_the_evaluations_its_sweep_asks_for_now(tmp_path: Path) -> None:
    """Review 2026-12-24: an evaluation the sweep file no longer asks for, or one played on
    the shorter run before the file's steps grew, stayed in the table."""
    from knowfn.sweep.plan import Job

    folder = _run(tmp_path / "tutor" / "seed0", label="tutor", seed=0,
                  returns=_episodes(10.0, 20.0),
                  evals={"learned@det": 50.0, "no-masks@det": 30.0})
    cmd = ("python", "-m", "knowfn", "eval", str(folder))
    job = Job("tutor", 0, folder, STEPS, ("train",), evals=(("learned@det", cmd),))
    assert set(RunResult.from_folder(folder).evals) == {"learned@det", "no-masks@det"}
    assert set(RunResult.from_job(job).evals) == {"learned@det"}  # no_masks: false now
    # the file's steps grew past the run's evaluation: not yet this sweep's number
    evals = json.loads((folder / EVALS_FILE).read_text())
    evals["learned@det"]["steps_trained"] = STEPS // 2
    (folder / EVALS_FILE).write_text(json.dumps(evals))
    assert RunResult.from_job(job).evals == {}


def test_a_run_on_an_edited_rule_file_is_a_conflict_before_anything_runs(
        tmp_path: Path) -> None:
    """Review 2026-12-24: the dry run said "to do" and the sweep then failed in knowfn train,
    whose refusal was only in the run's sweep.log."""
    import shutil

    from knowfn.sources import load_knowledge
    from knowfn.sweep.plan import Job, conflict

    rules = tmp_path / "cartpole.yaml"
    shutil.copy(ROOT / "rules" / "cartpole.yaml", rules)
    folder = _run(tmp_path / "tutor" / "seed0", label="tutor", seed=0,
                  returns=_episodes(10.0, 20.0), evals={})
    info = json.loads((folder / "run.json").read_text())
    job = Job("tutor", 0, folder, STEPS, ("python", "-m", "knowfn", "train", "--rules",
                                          str(rules)))
    (folder / "run.json").write_text(json.dumps({**info, "rules_sha256":
                                                 load_knowledge(str(rules)).sha256}))
    assert conflict(job) is None  # the same rules
    (folder / "run.json").write_text(json.dumps({**info, "rules_sha256": "0" * 64}))
    said = conflict(job)
    assert said is not None and "trained on other rules" in said and "tutor/seed0" in said


def test_a_failed_commands_own_error_line_is_in_the_sweeps_message(tmp_path: Path) -> None:
    from knowfn.sweep.runner import _last_error

    log = tmp_path / "sweep.log"
    log.write_text("$ python -m knowfn train ...\nsome progress\nknowfn train: error: out "
                   "holds a different run (epsilon_decay_steps: 200 there, 300 now); use "
                   "another --out\n")
    assert _last_error(log).startswith("knowfn train: error: out holds a different run")
    assert _last_error(tmp_path / "missing.log") == ""


def test_a_failed_commands_error_line_is_its_own_not_an_earlier_attempts(
        tmp_path: Path) -> None:
    from knowfn.sweep.runner import _last_error

    log = tmp_path / "sweep.log"
    log.write_text("$ knowfn train ...\nknowfn train: error: --rules x.yaml: no such file\n"
                   "$ knowfn train ...\n")
    start = log.stat().st_size
    with open(log, "a") as f:
        f.write("Traceback (most recent call last):\nMemoryError\n")
    assert _last_error(log, start) == ""
    assert "no such file" in _last_error(log)


def test_the_checks_say_how_far_the_seeds_let_a_comparison_be_read() -> None:
    exp = _bench()

    def row(**evals: dict[str, float]) -> dict[str, Any]:
        return {"evals": {name: {"mean": [sum(v.values()) / len(v)], "per_seed": v}
                          for name, v in evals.items()}}

    summary = {"tutor": row(**{"learned@det": {"0": 50.0, "1": 54.0, "2": 52.0}}),
               "follower": row(**{"learned@det": {"0": 40.0, "1": 41.0, "2": 39.0},
                                  "tutor-alone@det": {"0": 29.0, "1": 30.0, "2": 28.0},
                                  "learned@sticky": {"0": 25.0, "1": 32.0, "2": 24.0},
                                  "tutor-alone@sticky": {"0": 21.0, "1": 30.0, "2": 29.0}})}
    rows = {r["check"]: r for r in exp.acceptance(summary)}
    # 52 ± 1.15 over the bar of 30: clearly above it
    assert rows["tutor: learned policy alone ≥ 30 (det)"]["value"] == (
        "52.00 (difference +22.00 ± 1.15, standard error over 3 seeds: above)")
    # the differences 4, 2, -5: +0.33 on the means ("holds"), within noise of 0
    sticky = rows["follower: learned policy alone ≥ its tutor alone (sticky)"]
    assert sticky["holds"] is True
    assert sticky["value"] == ("27.00 vs 26.67 (difference +0.33 ± 2.73, standard error over "
                               "3 seeds: level)")
    det = rows["follower: learned policy alone ≥ its tutor alone (det)"]
    assert det["value"].endswith("(difference +11.00 ± 0.00, standard error over 3 seeds: "
                                 "above)")
    assert (exp.reading(-3.0, 1.0), exp.reading(1.0, 1.0), exp.reading(1.0, math.nan)) == (
        "below", "level", "")
