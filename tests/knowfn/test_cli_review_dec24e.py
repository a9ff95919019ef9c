"""A review of eval, report, compare and scorecard (2026-12-24, evening): what they printed,
replaced or accepted without a word."""

from __future__ import annotations

import shutil
import warnings
from pathlib import Path

import pytest

from knowfn.cli import main
from knowfn.commands import _args

pytestmark = pytest.mark.filterwarnings("ignore::agents.overrides.RunLengthWarning")


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 400-step CartPole run (its target_update_interval of 500 is past its end)."""
    out = tmp_path_factory.mktemp("runs") / "r1"
    assert main(["train", "--env", "CartPole-v1", "--rules", "rules/cartpole.yaml", "--steps",
                 "400", "--set", "learning_starts=100", "--out", str(out),
                 "--no-progress"]) == 0
    return out


def test_eval_prints_no_raw_python_warning(run: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    """The run's target_update_interval (500) is past its 400 steps: eval printed that
    RunLengthWarning raw, twice, too late to act on."""
    capsys.readouterr()
    with warnings.catch_warnings():
        warnings.resetwarnings()  # as in a fresh interpreter: only the CLI's own filters
        assert main(["eval", str(run), "--episodes", "1"]) == 0
    err = capsys.readouterr().err
    assert "RunLengthWarning" not in err and "return DQNConfig" not in err, err


def test_eval_and_compare_escape_control_characters_in_paths(
        run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    odd = tmp_path / "esc\x1b[31mred"
    shutil.copytree(run, odd)
    capsys.readouterr()
    assert main(["eval", str(odd), "--episodes", "1"]) == 0
    assert main(["compare", str(odd), "--plot", str(tmp_path / "p.png")]) == 0
    out, err = capsys.readouterr()
    assert "\x1b" not in out + err and "esc\\x1b[31mred" in out


def test_compare_points_are_bounded(run: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["compare", str(run), "--points", "99999999999"]) == 2
    assert "expected an integer <= 10,000" in capsys.readouterr().err


def test_a_run_whose_metrics_were_deleted_is_not_read_as_empty(
        run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    gone = tmp_path / "gone"
    shutil.copytree(run, gone)
    (gone / "metrics.jsonl").unlink()
    capsys.readouterr()
    assert main(["compare", str(gone), str(run)]) == 1
    assert "metrics.jsonl is missing, but run.json records 400 steps done" in \
        capsys.readouterr().err
    folder = tmp_path / "folder"
    shutil.copytree(run, folder)
    (folder / "metrics.jsonl").unlink()
    (folder / "metrics.jsonl").mkdir()
    assert main(["report", str(folder)]) == 0  # (the accuracy report stands without it)
    assert "metrics.jsonl: not a file" in capsys.readouterr().out


def test_the_same_run_named_twice_counts_once(run: Path, capsys: pytest.CaptureFixture[str]
                                             ) -> None:
    assert _args.unique_runs([str(run), f"{run}/", str(run.parent / "." / run.name)],
                             "scorecard") == [str(run)]
    assert capsys.readouterr().err.count("again; counted once") == 2


def test_an_output_file_of_the_users_is_replaced_with_a_note(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    mine = tmp_path / "mine.png"
    _args.check_output_file(mine, "--plot", note_replaced=True)
    assert capsys.readouterr().err == ""
    mine.write_text("user data")
    _args.check_output_file(mine, "--plot", note_replaced=True)
    assert f"note: --plot {mine} exists; it will be replaced" in capsys.readouterr().err


def test_a_bad_csv_scenario_is_named_before_anything_plays(tmp_path: Path) -> None:
    from envs_autoscale.scorecard import scenario_names
    from envs_autoscale.traces import TraceError

    junk = tmp_path / "junk.csv"
    junk.write_text("a,b\nx,y\n")
    with pytest.raises(TraceError, match=r"junk\.csv:1: expected the header row"):
        scenario_names(f"eval-steady,{junk}")


def test_bidi_overrides_are_escaped_too() -> None:
    assert _args.escape_controls("a\u202eb\tc\n") == "a\\u202eb\tc\n"


def test_a_finished_runs_missing_report_is_not_called_not_yet_written(
        run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    gone = tmp_path / "gone"
    shutil.copytree(run, gone)
    (gone / "report.json").unlink()
    assert main(["report", str(gone)]) == 1
    assert "report.json: missing, though the run finished" in capsys.readouterr().err
    (gone / "report.json").mkdir()
    assert main(["report", str(gone)]) == 1
    assert "report.json: not a file" in capsys.readouterr().err


def test_a_png_name_that_is_only_a_suffix_gets_a_usable_example(run: Path,
                                                                capsys: pytest.CaptureFixture[str]
                                                                ) -> None:
    assert main(["compare", str(run), "--plot", ".png"]) == 1
    assert "(e.g. curves.png)" in capsys.readouterr().err
