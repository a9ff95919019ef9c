"""Issue 13, items 4-6: checkpoints that cannot rot silently, run folders that never lose data.

Each case is the hostile input (a flipped byte, a folder where a file was, a kill -9 at a random
moment, an edited run folder) and its clean outcome: a CheckpointError / RunError naming the
file, nothing deleted, and a resumed run byte-identical to one that never stopped.
"""

from __future__ import annotations

import json
import os
import random
import signal
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch

import knowfn
from agents import DQN, CheckpointError, DQNConfig, checkpoint
from agents.run import RunError, RunFolder, train
from knowfn.cli import main
from tests.agents.fakes import CARTPOLE_RULES as RULES

CFG = DQNConfig(total_steps=700, learning_starts=100, batch_size=16, train_freq=2,
                target_update_interval=100, mlp_hidden=(16, 16), tau_decay_steps=500,
                epsilon_decay_steps=500, checkpoint_interval=150, log_interval=100,
                buffer_size=1000, seed=3)



@knowfn.guide(actions=["left", "right"])
def lean(obs: np.ndarray) -> str:
    return "right" if obs[2] + 0.5 * obs[3] > 0 else "left"


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir()) if p.is_file()}


def _one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines()
             if line.strip() and not line.startswith("knowfn train: warning:")]
    assert len(lines) == 1, lines
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture(scope="module")
def small_checkpoint(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real checkpoint (networks, optimizer, replay, tutor state) of a few KB."""
    agent = DQN(gym.make("CartPole-v1"), CFG.replace(buffer_size=200),
                tutor=knowfn.Tutor([lean], seed=0))
    agent.learn(250)
    path = tmp_path_factory.mktemp("ckpt") / "checkpoint.pt"
    checkpoint.save(path, agent.state_dict())
    return path


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished run folder, trained through the CLI (with a tutor)."""
    tmp = tmp_path_factory.mktemp("run")
    rules = tmp / "cartpole.yaml"
    rules.write_text(RULES)
    out = tmp / "run"
    assert main(["train", "--env", "CartPole-v1", "--rules", str(rules), "--steps", "500",
                 "--out", str(out), "--no-progress", "--set", "learning_starts=100",
                 "--set", "checkpoint_interval=200", "--set", "mlp_hidden=16,16"]) == 0
    return out


def _copy(src: Path, dst: Path) -> Path:
    dst.mkdir()
    for name, data in _snapshot(src).items():
        (dst / name).write_bytes(data)
    return dst


# --- item 4: every damaged byte is detected ----------------------------------------------
def test_every_single_byte_flip_in_a_checkpoint_is_detected(small_checkpoint: Path,
                                                            tmp_path: Path) -> None:
    data = small_checkpoint.read_bytes()
    assert checkpoint.load(small_checkpoint)["meta"]["step"] == 250  # intact: loads
    n = len(data)
    # 200 offsets over the whole file, plus the zip's local header, its central directory
    # and end record (the last ~200 bytes before the trailer) and the trailer itself
    offsets = sorted({*np.linspace(0, n - 1, 200).astype(int).tolist(), *range(0, 40),
                      *range(n - 300, n)})
    damaged = tmp_path / "checkpoint.pt"
    for i, off in enumerate(offsets):
        flipped = bytearray(data)
        flipped[off] ^= (0x01, 0x80, 0xFF)[i % 3]  # a low bit, a high (exponent) bit, a byte
        damaged.write_bytes(bytes(flipped))
        with pytest.raises(CheckpointError) as info:
            checkpoint.load(damaged)
        message = str(info.value)
        assert str(damaged) in message and "damaged" in message, (off, message)
        assert "\n" not in message


def test_a_checkpoint_without_its_checksum_is_refused(small_checkpoint: Path,
                                                      tmp_path: Path) -> None:
    cut = tmp_path / "checkpoint.pt"
    cut.write_bytes(small_checkpoint.read_bytes()[:-checkpoint.TRAILER_LEN])  # a valid zip
    with pytest.raises(CheckpointError, match="sha256 trailer is missing"):
        checkpoint.load(cut)
    assert checkpoint.verify(small_checkpoint) is True


def test_eval_and_resume_on_a_damaged_checkpoint(run_dir: Path, tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    folder = _copy(run_dir, tmp_path / "run")
    ckpt = folder / "checkpoint.pt"
    data = bytearray(ckpt.read_bytes())
    state = checkpoint.load(ckpt)
    # flip the exponent of one weight: torch would load this silently
    weight = state["q_net"]["net.0.weight"] if "net.0.weight" in state["q_net"] else next(
        iter(state["q_net"].values()))
    raw = weight.numpy().tobytes()
    at = bytes(data).find(raw[:16])
    assert at > 0
    data[at + 3] ^= 0x40
    ckpt.write_bytes(bytes(data))
    before = _snapshot(folder)
    capsys.readouterr()
    assert main(["eval", str(folder), "--episodes", "2"]) == 1
    line = _one_error_line(capsys.readouterr().err)
    assert str(ckpt) in line and "damaged" in line and "earlier copy" in line
    assert not (folder / "eval.json").exists() or "eval.json" in before
    # resuming it: the same clear error, no "lower lr", and nothing touched
    assert main(["train", "--env", "CartPole-v1", "--out", str(folder), "--steps", "800",
                 "--no-progress"]) == 1
    line = _one_error_line(capsys.readouterr().err)
    assert "damaged" in line and "lower lr" not in line
    after = _snapshot(folder)
    after.pop("train.lock", None)
    before.pop("train.lock", None)
    assert after == before


# --- item 5: no data loss ----------------------------------------------------------------
def test_a_folder_named_checkpoint_pt_deletes_nothing(run_dir: Path, tmp_path: Path,
                                                      capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    folder = _copy(run_dir, tmp_path / "run")
    (folder / "checkpoint.pt").unlink()
    (folder / "checkpoint.pt").mkdir()
    (folder / "checkpoint.pt" / "mine.txt").write_text("the user's")
    before = _snapshot(folder)
    for extra in ([], ["--force"]):
        capsys.readouterr()
        assert main(["train", "--env", "CartPole-v1", "--out", str(folder), "--steps", "600",
                     "--no-progress", "--rules", str(run_dir.parent / "cartpole.yaml"),
                     *extra]) == 1
        line = _one_error_line(capsys.readouterr().err)
        assert "checkpoint.pt" in line and "not a regular file" in line
        after = _snapshot(folder)
        after.pop("train.lock", None)
        assert after == {k: v for k, v in before.items() if k != "train.lock"}
    assert (folder / "checkpoint.pt" / "mine.txt").read_text() == "the user's"


def test_an_unwritable_run_folder_deletes_nothing(run_dir: Path, tmp_path: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """A folder that refuses new files (simulated for root too: mkstemp fails there)."""
    import tempfile

    folder = _copy(run_dir, tmp_path / "run")
    before = _snapshot(folder)
    real = tempfile.mkstemp

    def refuse(*a: Any, **kw: Any) -> Any:
        if Path(str(kw.get("dir", ""))) == folder:
            raise PermissionError(13, "Permission denied")
        return real(*a, **kw)

    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    with pytest.raises(RunError, match=r"cannot write into .*nothing was changed"):
        train(folder, gym.make("CartPole-v1"), CFG, tutor=None, env_name="CartPole-v1",
              force=True, progress=False, log=lambda m: None)
    after = _snapshot(folder)
    after.pop("train.lock", None)
    before.pop("train.lock", None)
    assert after == before


def test_the_train_record_at_a_checkpoint_step_is_never_lost(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A checkpoint due at an episode end on a logging step waits for that step's train
    record (it used to be written after the checkpoint: a kill between the two lost it for
    good, and the checkpoint held a window that was about to be reported)."""
    import agents.run

    cfg = CFG.replace(log_interval=5, checkpoint_interval=60, total_steps=600)
    real_save = checkpoint.save
    saved: list[tuple[int, list[int]]] = []

    def save(path: Path, state: dict[str, Any]) -> None:
        trains = [json.loads(line)["step"] for line in (path.parent / "metrics.jsonl")
                  .read_text().splitlines() if '"train"' in line]
        saved.append((state["meta"]["step"], trains))
        real_save(path, state)

    monkeypatch.setattr(agents.run.checkpoint, "save", save)

    def run(out: Path, **kw: Any) -> Path:
        train(out, gym.make("CartPole-v1"), cfg, tutor=knowfn.Tutor([lean], seed=1),
              env_name="CartPole-v1", progress=False, log=lambda m: None, **kw)
        return out

    full = run(tmp_path / "full")
    on_log_steps = [step for step, _ in saved if step % cfg.log_interval == 0]
    assert on_log_steps, "no checkpoint fell on a logging step: change the seed"
    for step, trains in saved:  # a checkpoint never covers a record not yet written
        assert trains[-1] == step - step % cfg.log_interval, (step, trains[-3:])
    # killed right after such a checkpoint (stop_after), then resumed: identical files
    cut = run(tmp_path / "cut", stop_after=on_log_steps[0])
    assert RunFolder(cut).info()["steps_done"] == on_log_steps[0]
    run(cut)
    for name in ("metrics.jsonl", "report.json"):
        assert (cut / name).read_bytes() == (full / name).read_bytes(), name


@knowfn.constrain(actions=["left", "right"])
def no_right_far_right(obs: np.ndarray) -> list[str] | None:
    return ["right"] if obs[0] > 0.5 else None


KILL_CFG = DQNConfig(total_steps=600, learning_starts=100, batch_size=16, train_freq=4,
                     target_update_interval=100, mlp_hidden=(16, 16), tau_decay_steps=500,
                     epsilon_decay_steps=500, checkpoint_interval=50, log_interval=5,
                     seed=7)


def _trainer(out: Path) -> None:
    """The child: a whole `train` call, as `knowfn train` makes it (killed at any point)."""
    torch.set_num_threads(1)
    train(out, gym.make("CartPole-v1"), KILL_CFG,
          tutor=knowfn.Tutor([lean, no_right_far_right], seed=7), env_name="CartPole-v1",
          progress=False, log=lambda m: None)


def _start(out: Path) -> Any:
    """A forked trainer (torch is already imported here: no seconds of interpreter start)."""
    import multiprocessing

    proc = multiprocessing.get_context("fork").Process(target=_trainer, args=(out,))
    proc.start()
    return proc


def _weights(path: Path) -> list[bytes]:
    state = checkpoint.load(path)
    return [t.numpy().tobytes() for k in ("q_net", "target_net")
            for t in state[k].values()]


def test_resume_after_kill_9_at_random_points_is_byte_identical(tmp_path: Path) -> None:
    torch.optim.Adam(torch.nn.Linear(1, 1).parameters())  # its lazy imports: before forking
    full = tmp_path / "full"
    started = time.perf_counter()
    proc = _start(full)
    proc.join(60)
    assert proc.exitcode == 0
    duration = time.perf_counter() - started
    rng = random.Random(13)
    kills = 0
    for run in range(3):
        out = tmp_path / f"killed{run}"
        for attempt in range(4):  # kill, resume (killed again), then let it finish
            proc = _start(out)
            if attempt < 2:
                time.sleep(rng.uniform(0.05, 0.7) * duration)
                if proc.is_alive():
                    os.kill(proc.pid, signal.SIGKILL)
                    proc.join(30)
                    kills += 1
                    if (out / "run.json").is_file():  # read before any resume
                        status = RunFolder(out).info()["status"]
                        assert status in ("interrupted", "finished"), status
                        if status == "finished":
                            break
                    continue
            proc.join(60)
            assert proc.exitcode == 0
            break
        assert RunFolder(out).info()["status"] == "finished"
        for name in ("metrics.jsonl", "report.json", "report.md"):
            assert (out / name).read_bytes() == (full / name).read_bytes(), (run, name)
        assert _weights(out / "checkpoint.pt") == _weights(full / "checkpoint.pt")
    assert kills >= 3  # the kills did land mid-run (each run's first one, at least)


def test_kill_9_reads_as_interrupted_and_a_stale_lock_file_blocks_nobody(
        tmp_path: Path) -> None:
    train(tmp_path / "r", gym.make("CartPole-v1"), CFG, tutor=None, env_name="CartPole-v1",
          progress=False, log=lambda m: None, stop_after=300)
    folder = RunFolder(tmp_path / "r")
    info = json.loads(folder.file("run.json").read_text())
    info["status"] = "running"  # what a kill -9 leaves on disk
    folder.file("run.json").write_text(json.dumps(info))
    folder.file("train.lock").write_text(str(os.getppid()))  # an old PID lock, live PID
    assert folder.info()["status"] == "interrupted" and not folder.is_locked()
    agent, _ = train(tmp_path / "r", gym.make("CartPole-v1"), CFG, tutor=None,
                     env_name="CartPole-v1", progress=False, log=lambda m: None)
    assert agent.step == CFG.total_steps and folder.info()["status"] == "finished"


def test_a_kill_after_the_last_checkpoint_is_completed_on_resume(tmp_path: Path) -> None:
    cfg = CFG.replace(total_steps=300)
    kw: dict[str, Any] = {"env_name": "CartPole-v1", "progress": False, "log": lambda m: None}
    train(tmp_path / "r", gym.make("CartPole-v1"), cfg, tutor=knowfn.Tutor([lean], seed=0),
          **kw)
    folder = RunFolder(tmp_path / "r")
    files = {n: folder.file(n).read_bytes() for n in ("metrics.jsonl", "report.json")}
    info = folder.info()
    info["status"] = "running"  # killed between the final checkpoint and "finished"
    folder.write_info(info)
    folder.file("report.json").unlink()
    train(tmp_path / "r", gym.make("CartPole-v1"), cfg, tutor=knowfn.Tutor([lean], seed=0),
          **kw)
    assert folder.info()["status"] == "finished"
    assert {n: folder.file(n).read_bytes() for n in files} == files
    with pytest.raises(RunError, match="finished run"):  # and now it is finished
        train(tmp_path / "r", gym.make("CartPole-v1"), cfg,
              tutor=knowfn.Tutor([lean], seed=0), **kw)


def test_metrics_window_is_in_the_checkpoint() -> None:
    a = DQN(gym.make("CartPole-v1"), CFG)
    a.learn(230)  # 30 steps into a log window
    state = a.state_dict()
    b = DQN(gym.make("CartPole-v1"), CFG)
    b.load_state_dict(state)
    assert b.pop_metrics() == a.pop_metrics()


# --- item 6: damaged run folders are one clear line ----------------------------------------
@pytest.mark.parametrize(("file", "edit", "expected"), [
    ("config.json", lambda d: {**d, "batch_size": "64"}, "field 'batch_size' must be int"),
    ("config.json", lambda d: {**d, "batch_size": [64]}, "field 'batch_size' must be int"),
    ("config.json", lambda d: [d], "expected a JSON object"),
    ("run.json", lambda d: [d], "damaged (expected a JSON object, got list)"),
    ("run.json", lambda d: {**d, "steps_done": "many"}, "field 'steps_done' must be an integer"),
])
def test_damaged_run_files_are_one_line_naming_file_and_field(
        run_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], file: str,
        edit: Any, expected: str) -> None:
    folder = _copy(run_dir, tmp_path / "run")
    path = folder / file
    path.write_text(json.dumps(edit(json.loads(path.read_text()))))
    before = _snapshot(folder)
    for argv in (["eval", str(folder), "--episodes", "1"],
                 ["train", "--env", "CartPole-v1", "--out", str(folder), "--steps", "800",
                  "--no-progress"]):
        capsys.readouterr()
        assert main(argv) == 1
        line = _one_error_line(capsys.readouterr().err)
        assert str(path) in line and expected in line, line
    after = _snapshot(folder)
    assert {k: v for k, v in after.items() if k != "train.lock"} == {
        k: v for k, v in before.items() if k != "train.lock"}


def test_a_metrics_line_with_a_bad_step_names_file_line_and_field(
        run_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = _copy(run_dir, tmp_path / "run")
    metrics = folder / "metrics.jsonl"
    first = metrics.read_text().splitlines()[0]
    rec = json.loads(first)
    lines = [first, json.dumps({**rec, "step": "abc"}), json.dumps({**rec, "step": 900})]
    metrics.write_text("\n".join(lines) + "\n")
    with pytest.raises(RunError, match=r"metrics.jsonl:2: field 'step' must be an integer"):
        RunFolder(folder).metrics()
    assert main(["compare", str(folder)]) == 1
    line = _one_error_line(capsys.readouterr().err)
    assert f"{metrics}:2: field 'step'" in line
    # a last line cut short by a kill is not damage
    metrics.write_text("\n".join(lines[:1]) + "\n" + lines[2][:10])
    assert len(RunFolder(folder).metrics()) == 1


def test_a_renamed_rule_with_a_matching_sha256_is_one_line(
        run_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import hashlib

    folder = _copy(run_dir, tmp_path / "run")
    text = (folder / "rules.yaml").read_text().replace("push_right", "push_rite")
    (folder / "rules.yaml").write_text(text)
    info = json.loads((folder / "run.json").read_text())
    sha = hashlib.sha256(text.encode()).hexdigest()
    info["rules_sha256"] = info["settings"]["rules_sha256"] = sha
    (folder / "run.json").write_text(json.dumps(info))
    assert main(["train", "--env", "CartPole-v1", "--out", str(folder), "--steps", "800",
                 "--no-progress"]) == 1
    line = _one_error_line(capsys.readouterr().err)
    assert "checkpoint.pt" in line and "does not fit the run's rules" in line


def test_a_broken_rules_copy_names_the_copy(run_dir: Path, tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    folder = _copy(run_dir, tmp_path / "run")
    (folder / "rules.yaml").write_text(RULES.replace("prefer: right", "prefer: rihgt"))
    for argv in (["eval", str(folder), "--episodes", "1"],
                 ["train", "--env", "CartPole-v1", "--out", str(folder), "--steps", "800",
                  "--no-progress"]):
        capsys.readouterr()
        assert main(argv) == 1
        err = capsys.readouterr().err
        assert str(folder / "rules.yaml") in err and "Traceback" not in err
        assert "/tmp/tmp" not in err  # no temp file that no longer exists
