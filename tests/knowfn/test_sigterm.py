"""SIGTERM (``kill``, ``docker stop``, a scheduler's preemption) stops a run as Ctrl-C does: the
run folder says interrupted, its lock is free, the same command resumes; a sweep passes the
signal on to its trainings instead of waiting for them to end."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from knowfn.cli import _sigterm_as_interrupt
from knowfn.errors import Terminated
from knowfn.sweep import runner
from knowfn.sweep.backends import LocalBackend

pytestmark = pytest.mark.skipif(
    sys.platform == "win32", reason="SIGTERM is a POSIX signal: on Windows os.kill(SIGTERM) "
    "ends the process outright, there is no handler to test")

ROOT = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)}


def _wait_for(cond, timeout: float = 120.0) -> None:  # type: ignore[no-untyped-def]
    end = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < end, "timed out"
        time.sleep(0.1)


def test_a_sigterm_training_is_marked_interrupted_and_resumes(tmp_path: Path) -> None:
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "knowfn", "train", "--env", "CartPole-v1", "--rules",
           str(ROOT / "rules" / "cartpole.yaml"), "--steps", "200000", "--out", str(out),
           "--no-progress", "--set", "checkpoint_interval=500", "--set", "learning_starts=100"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=ENV, cwd=ROOT)
    _wait_for(lambda: (out / "checkpoint.pt").exists() or proc.poll() is not None)
    assert proc.poll() is None, proc.communicate()
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 143, err
    assert "knowfn train: stopped by SIGTERM" in err and "Traceback" not in err
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "interrupted" and info["steps_done"] >= 500
    # the lock died with the process: the same command resumes from the checkpoint
    again = subprocess.run([*cmd[:cmd.index("200000")], str(info["steps_done"] + 200),
                            *cmd[cmd.index("200000") + 1:]], capture_output=True, text=True,
                           env=ENV, cwd=ROOT, timeout=300)
    assert again.returncode == 0, again.stderr
    assert "resum" in (again.stdout + again.stderr).lower()
    assert json.loads((out / "run.json").read_text())["status"] == "finished"


def test_sigterm_raises_terminated_only_inside_a_command_and_the_handler_comes_back() -> None:
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(Terminated), _sigterm_as_interrupt():
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(5)  # (the handler raises as soon as the signal lands)
    assert signal.getsignal(signal.SIGTERM) is before
    assert issubclass(Terminated, KeyboardInterrupt)  # every Ctrl-C path handles it


def test_a_second_sigterm_while_the_first_is_handled_is_ignored() -> None:
    """A process group's SIGTERM and a sweep's own arrive milliseconds apart: the second must
    not cut the first one's last writes (the run's status, an SB3 model) short."""
    before = signal.getsignal(signal.SIGTERM)
    cleaned = False
    with _sigterm_as_interrupt():
        try:
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(5)
        except Terminated:
            os.kill(os.getpid(), signal.SIGTERM)  # the second one, during the cleanup
            time.sleep(0.2)
            cleaned = True
    assert cleaned and signal.getsignal(signal.SIGTERM) is before


_PROGRESS = SimpleNamespace(started=lambda j, *a: None, finished=lambda *a: None,
                            failed_job=lambda *a: None)


def _sleeper(tmp_path: Path, started: list[str], seconds: int = 120):  # type: ignore[no-untyped-def]
    def work(j: SimpleNamespace) -> dict[str, object]:
        with open(tmp_path / "log", "a", encoding="utf-8") as log:
            started.append(j.key)
            runner._run((sys.executable, "-c", f"import time; time.sleep({seconds})"), log,
                        "training", j)  # type: ignore[arg-type]
        return {}
    return work


@pytest.mark.parametrize("cpus", [1, 2])
def test_a_terminated_sweep_passes_sigterm_on_and_starts_nothing_more(tmp_path: Path,
                                                                      cpus: int) -> None:
    """cpus=1: the second job is still queued; cpus=2: its worker already waits for the
    slots the first job holds (it must not start once they are free)."""
    started: list[str] = []
    jobs = [SimpleNamespace(key=f"j{i}", cpus=cpus, folder=tmp_path) for i in range(2)]
    threading.Timer(1.5, lambda: os.kill(os.getpid(), signal.SIGTERM)).start()
    t0 = time.monotonic()
    with pytest.raises(Terminated), _sigterm_as_interrupt():
        LocalBackend(slots=2 if cpus == 2 else 1, work=_sleeper(tmp_path, started)).run(
            jobs, _PROGRESS)  # type: ignore[arg-type]
    assert time.monotonic() - t0 < 60  # not the two minutes the job would have run
    assert started == ["j0"] and not runner._LIVE
    assert not runner.stopping()  # the stop ended with that sweep


def test_after_ctrl_c_a_job_waiting_for_its_slots_does_not_start(tmp_path: Path,
                                                                 ctrl_c_raises: None) -> None:
    # (here only this process gets the SIGINT, so the running command finishes its 3 s; in a
    # terminal the whole process group gets it)
    started: list[str] = []
    jobs = [SimpleNamespace(key=f"j{i}", cpus=2, folder=tmp_path) for i in range(2)]
    threading.Timer(1.0, lambda: os.kill(os.getpid(), signal.SIGINT)).start()
    with pytest.raises(KeyboardInterrupt):
        LocalBackend(slots=2, work=_sleeper(tmp_path, started, seconds=3)).run(
            jobs, _PROGRESS)  # type: ignore[arg-type]
    assert started == ["j0"] and not runner.stopping()


def test_a_job_command_is_stopped_when_its_caller_is_interrupted(tmp_path: Path) -> None:
    """In a Ray task ``_run`` runs in the main thread: a cancel or a signal there stops the
    command too instead of leaving it running, or waiting for it."""
    job = SimpleNamespace(key="j0", cpus=1, folder=tmp_path)
    threading.Timer(1.0, lambda: os.kill(os.getpid(), signal.SIGTERM)).start()
    t0 = time.monotonic()
    with pytest.raises(Terminated), _sigterm_as_interrupt(), \
            open(tmp_path / "log", "a", encoding="utf-8") as log:
        runner._run((sys.executable, "-c", "import time; time.sleep(120)"), log, "training",
                    job)  # type: ignore[arg-type]
    assert time.monotonic() - t0 < 60 and not runner._LIVE
