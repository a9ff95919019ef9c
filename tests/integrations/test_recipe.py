"""SB3 runs in knowfn run folders (report / compare read them), and the README's lines."""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

import pytest

from knowfn import runs
from knowfn.cli import main
from knowfn.integrations import sb3

from .common import RULES

ROOT = Path(__file__).resolve().parents[2]
SMALL_DQN = dict(learning_starts=200, buffer_size=5_000, train_freq=4,
                 target_update_interval=250, tau_start=0.5)


def _train(tmp: Path, name: str, **kw: Any) -> Path:
    out = tmp / name
    sb3.train(out, "CartPole-v1", steps=600, seed=0, log_interval=200, log=lambda _: None, **kw)
    return out


def test_an_sb3_run_folder_reads_like_a_knowfn_one(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    tutored = _train(tmp_path, "dqn", algo="sb3-dqn", rules=RULES, algo_kwargs=SMALL_DQN)
    folder = runs.RunFolder(tutored)
    info = folder.info()
    assert info["status"] == "finished" and info["steps_done"] == 600 and info["tutor"]
    assert folder.file(runs.RULES_COPY).read_text() == RULES.read_text()
    episodes = folder.metrics("episode")
    assert episodes and all(0.0 <= e["tutor_share"] <= 1.0 for e in episodes)
    assert sum(e["length"] for e in episodes) <= 600
    train = folder.metrics("train")
    assert train and set(train[-1]["weights"]) == {"push_under_right", "push_under_left"}
    rows = {r["name"]: r for r in json.loads(folder.file(runs.REPORT_JSON).read_text())["rows"]}
    assert rows["push_under_left"]["policy_agreement"] is not None
    assert rows["push_under_left"]["weight"] is not None
    assert main(["report", str(tutored), "--format", "csv"]) == 0
    report = capsys.readouterr().out
    assert "push_under_left" in report and "policy_agreement" in report
    plain = _train(tmp_path, "plain", algo="sb3-dqn", algo_kwargs={
        k: v for k, v in SMALL_DQN.items() if k != "tau_start"})
    assert main(["compare", str(tutored), str(plain)]) == 0
    table = capsys.readouterr().out
    assert "CartPole-v1 sb3-dqn + cartpole_lean" in table and "(no tutor)" in table
    with pytest.raises(runs.RunError, match="force=True"):
        _train(tmp_path, "plain", algo="sb3-dqn")


def test_python_rules_are_copied_under_their_own_name(tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """The SB3 route wrote a Python module's source into rules.yaml (and named that copy in
    run.json), so knowfn eval --trust-run-rules read Python as YAML."""
    import sys

    source = ('# -*- coding: latin-1 -*-\nimport knowfn\n\n\n@knowfn.guide(actions=["left", '
              '"right"], name="\xe0_droite")\ndef push(obs):\n    return "right"\n'
              ).encode("latin-1")
    monkeypatch.chdir(tmp_path)
    (tmp_path / "kf_sb3_rules.py").write_bytes(source)
    try:
        out = _train(tmp_path, "py", algo="sb3-dqn", rules="kf_sb3_rules.py",
                     algo_kwargs=SMALL_DQN)
    finally:
        sys.modules.pop("kf_sb3_rules", None)
    info = runs.RunFolder(out).info()
    assert info["rules_copy"] == "kf_sb3_rules.py" and info["rules_file"] == (
        "pyfile:kf_sb3_rules.py")
    assert (out / "kf_sb3_rules.py").read_bytes() == source
    assert not (out / runs.RULES_COPY).exists()


def test_a_run_leaves_no_sb3_folder_in_the_temp_dir(tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch) -> None:
    """SB3's learn() made an empty /tmp/SB3-<date> folder on every knowfn run."""
    import tempfile

    temp = tmp_path / "temp"
    temp.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(temp))
    monkeypatch.delenv("SB3_LOGDIR", raising=False)  # (tests/conftest.py sets it)
    out = _train(tmp_path, "t", algo="sb3-dqn", algo_kwargs={
        k: v for k, v in SMALL_DQN.items() if k != "tau_start"})  # (no tutor)
    assert runs.RunFolder(out).info()["status"] == "finished"
    assert [p.name for p in temp.iterdir() if p.name.startswith("SB3-")] == []


def test_unknown_algo_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="sb3-dqn, maskable-ppo"):
        sb3.train(tmp_path / "x", "CartPole-v1", algo="a2c", steps=10)


@pytest.mark.slow
def test_the_readme_lines_run_as_written(monkeypatch: pytest.MonkeyPatch,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    text = (ROOT / "docs" / "integrations.md").read_text(encoding="utf-8")
    block = re.search(r"<!-- readme-sb3:[^\n]*-->\n```python\n(.*?)```", text, re.S)
    assert block is not None
    monkeypatch.chdir(ROOT)
    exec(compile(block.group(1), "docs/integrations.md", "exec"), {})
    out = capsys.readouterr().out
    assert "push_under" in out and "agree%" in out


def test_a_model_that_cannot_be_built_leaves_the_previous_run_untouched(tmp_path: Path
                                                                         ) -> None:
    out = _train(tmp_path, "r", algo="sb3-dqn", algo_kwargs=SMALL_DQN, rules=RULES)
    before = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    with pytest.raises(sb3.ModelError, match=r"could not be built with .*nosuch=1"):
        _train(tmp_path, "r", algo="sb3-dqn", algo_kwargs={"nosuch": 1}, force=True)
    after = {p.name: p.read_bytes() for p in out.iterdir() if p.is_file()}
    assert after == before  # (--force discards the old run only once the new model exists)


class _StopAt:
    """An env factory whose env raises KeyboardInterrupt (a Ctrl-C) at step ``at``."""

    __name__ = "CartPole-v1"

    def __init__(self, at: int) -> None:
        self.at, self.steps = at, 0

    def __call__(self) -> Any:
        import gymnasium as gym

        outer = self

        class Stop(gym.Wrapper[Any, Any, Any, Any]):
            def step(self, action: Any) -> Any:
                outer.steps += 1
                if outer.steps == outer.at:
                    raise KeyboardInterrupt
                return self.env.step(action)

        return Stop(gym.make("CartPole-v1"))


def test_an_interrupted_sb3_run_keeps_its_model_and_report(tmp_path: Path) -> None:
    out = tmp_path / "r"
    with pytest.raises(KeyboardInterrupt):
        sb3.train(out, _StopAt(450), rules=RULES, steps=600, algo_kwargs=SMALL_DQN,
                  log=lambda _: None)
    info = runs.RunFolder(out).info()
    assert info["status"] == "interrupted" and info["steps_done"] >= 400
    assert info["kept"] == ["the tutor's report", sb3.MODEL_FILE]
    assert (out / sb3.MODEL_FILE).is_file() and (out / runs.REPORT_JSON).is_file()
    model = sb3.TutoredDQN.load(str(out / sb3.MODEL_FILE))
    assert model.num_timesteps == info["steps_done"]


def test_a_folder_of_files_but_no_run_json_is_not_overwritten(tmp_path: Path) -> None:
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "config.json").write_text('{"mine": 1}')
    with pytest.raises(runs.RunError, match=r"holds config.json but no run.json"):
        _train(tmp_path, "r", algo="sb3-dqn")
    assert (tmp_path / "r" / "config.json").read_text() == '{"mine": 1}'
