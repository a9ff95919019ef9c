"""`knowfn compare` never averages different setups under one label, and clips its bands to
what the env can return (issue 17: two presets labelled alike gave a band reaching 1,300 on
Breakout, whose maximum score is 864)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from knowfn.cli import main
from knowfn.commands import compare
from knowfn.runs import MetricsWriter, RunFolder


def _run(path: Path, *, seed: int, lr: float, env: str = "breakout", label: str = "tutor",
         returns: tuple[float, ...] = (10.0, 20.0, 30.0)) -> Path:
    folder = RunFolder(path)
    path.mkdir(parents=True)
    folder.write_info({"env": env, "label": label, "seed": seed, "total_steps": 3000,
                       "steps_done": 3000, "status": "finished", "tutor": False})
    folder.write_text("config.json", json.dumps({"total_steps": 3000, "lr": lr, "seed": seed}))
    writer = MetricsWriter(folder)
    for e, ret in enumerate(returns, 1):
        writer.write({"type": "episode", "step": 1000 * e, "episode": e, "return": ret,
                      "length": 100, "tutor_share": 0.0})
    writer.close()
    return path


def test_seeds_of_one_setup_share_a_label(tmp_path: Path, capsys: Any) -> None:
    a = _run(tmp_path / "a", seed=0, lr=1e-4)
    b = _run(tmp_path / "b", seed=1, lr=1e-4)
    assert main(["compare", str(a), str(b)]) == 0
    out, err = capsys.readouterr()
    assert "warning" not in err
    row = next(line for line in out.splitlines() if line.startswith("tutor"))
    assert row.split()[1] == "2"  # one group of two runs


def test_one_label_with_two_setups_is_split_with_a_warning(tmp_path: Path,
                                                           capsys: Any) -> None:
    a = _run(tmp_path / "a", seed=0, lr=1e-4)
    b = _run(tmp_path / "b", seed=1, lr=1e-3)
    assert main(["compare", str(a), str(b)]) == 0
    out, err = capsys.readouterr()
    assert "label 'tutor' holds 2 different setups" in err and "--label" in err
    groups = [line.split()[0:3] for line in out.splitlines() if line.startswith("tutor [")]
    assert len(groups) == 2 and all(g[2] == "1" for g in groups)


def test_bands_are_clipped_to_the_envs_possible_returns(tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    runs = [_run(tmp_path / f"s{s}", seed=s, lr=1e-4, returns=r) for s, r in
            enumerate([(850.0, 860.0, 864.0), (100.0, 120.0, 860.0), (864.0, 10.0, 864.0)])]
    seen: dict[str, Any] = {}

    def fake_fill(self: Any, x: Any, lo: Any, hi: Any, **kw: Any) -> None:
        seen["lo"], seen["hi"] = list(lo), list(hi)

    import matplotlib.axes

    monkeypatch.setattr(matplotlib.axes.Axes, "fill_between", fake_fill)
    assert main(["compare", *map(str, runs), "--plot", str(tmp_path / "c.png"),
                 "--window", "1", "--points", "3"]) == 0
    assert max(seen["hi"]) <= 864.0 and min(seen["lo"]) >= 0.0
    assert max(seen["hi"]) == 864.0  # the unclipped band reaches past 864 here


def test_unknown_envs_are_not_clipped() -> None:
    assert compare._bounds([{"env": "MyEnv-v0"}]) is None
    assert compare._bounds([{"env": "breakout"}, {"env": "CartPole-v1"}]) is None
    assert compare._bounds([{"env": "CartPole-v1"}]) == (0.0, 500.0)


def _eval(path: Path, **fields: Any) -> None:
    data = {"episodes": 2, "returns": [5.0, 7.0], "mean": 6.0, "std": 1.4, "epsilon": 0.05,
            "masks": False, "steps_trained": 3000, "policy": "learned", "sticky": None}
    RunFolder(path).write_evaluation({**data, **fields})


def _eval_cell(out: str) -> str:
    return next(line for line in out.splitlines() if line.startswith("tutor")).split()[-1]


def test_an_eval_of_an_earlier_checkpoint_or_another_setting_is_left_out(
        tmp_path: Path, capsys: Any) -> None:
    a = _run(tmp_path / "a", seed=0, lr=1e-4)
    _eval(a)
    assert main(["compare", str(a)]) == 0
    assert _eval_cell(capsys.readouterr().out) == "6.0"
    for fields, why in (({"steps_trained": 1000}, "evaluated at 1,000 steps, the run has 3,000"),
                        ({"epsilon": 1.0}, "played at epsilon 1.0, the run's eval_epsilon is"),
                        ({"sticky": 0.25}, "played under sticky actions 0.25")):
        _eval(a, **fields)
        assert main(["compare", str(a)]) == 0
        out = capsys.readouterr().out
        assert _eval_cell(out) == "-" and f"eval of {a} left out: {why}" in out, out
    info = RunFolder(a).info()  # a tutored run: an eval under another rule file's masks
    RunFolder(a).write_info({**info, "tutor": True, "rules_sha256": "a" * 64})
    for fields, why in (({"rules_sha256": "b" * 64}, "played with the masks of other rules"),
                        ({"masks": False}, "played without the constrain masks")):
        _eval(a, **{"masks": True, **fields})
        assert main(["compare", str(a)]) == 0
        out = capsys.readouterr().out
        assert _eval_cell(out) == "-" and f"eval of {a} left out: {why}" in out, out


def test_the_same_run_named_twice_counts_once(tmp_path: Path, capsys: Any) -> None:
    a = _run(tmp_path / "a", seed=0, lr=1e-4)
    (tmp_path / "link").symlink_to(a)
    assert main(["compare", str(a), f"{a}/", str(tmp_path / "link")]) == 0
    out, err = capsys.readouterr()
    row = next(line for line in out.splitlines() if line.startswith("tutor"))
    assert row.split()[1] == "1" and err.count("counted once") == 2


def test_plots_must_be_pngs(tmp_path: Path, capsys: Any) -> None:
    a = _run(tmp_path / "a", seed=0, lr=1e-4)
    for option in ("--plot", "--weights"):
        assert main(["compare", str(a), option, str(tmp_path / "out.txt")]) == 1
        err = capsys.readouterr().err
        assert "the plot is written as a PNG" in err and "out.png" in err
        assert "Traceback" not in err
