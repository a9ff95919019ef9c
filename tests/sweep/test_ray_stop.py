"""The Ray backend stopped by Ctrl-C or SIGTERM, on a fake ``ray`` (no Ray needed): every
task is cancelled, the tasks get their commands' grace to stop before Ray is shut down, and a
SIGTERM stays a SIGTERM (exit 143) through ``ray.wait``."""

from __future__ import annotations

import signal
from types import SimpleNamespace
from typing import Any

import pytest

from knowfn.errors import Terminated
from knowfn.sweep import RayBackend
from knowfn.sweep.runner import STOP_GRACE


class FakeRay:
    """``ray.remote(fn).options(...).remote(job)`` gives a ref; the first ``wait`` is where
    the interrupt lands (as a plain KeyboardInterrupt: what ray.wait makes of a handler's
    exception)."""

    def __init__(self) -> None:
        self.calls: list[tuple[Any, ...]] = []
        self.interrupted = False

    def remote(self, fn: Any) -> Any:
        class Task:
            def options(self, **kw: Any) -> Task:
                return self

            def remote(self, job: Any) -> str:
                return f"ref:{job.key}"
        return Task()

    def wait(self, refs: list[str], num_returns: int = 1, timeout: float | None = None
             ) -> tuple[list[str], list[str]]:
        self.calls.append(("wait", sorted(refs), num_returns, timeout))
        if not self.interrupted:
            self.interrupted = True
            raise KeyboardInterrupt
        return refs, []

    def cancel(self, ref: str) -> None:
        self.calls.append(("cancel", ref))


def _stop(ray: FakeRay) -> None:
    jobs = [SimpleNamespace(key=k, cpus=1) for k in ("tutor/seed0", "plain/seed0")]
    progress = SimpleNamespace(started=lambda *a: None)
    RayBackend()._run(ray, jobs, progress)  # type: ignore[arg-type]


def test_a_stopped_ray_sweep_cancels_every_task_and_waits_for_them() -> None:
    ray = FakeRay()
    with pytest.raises(KeyboardInterrupt) as info:
        _stop(ray)
    assert not isinstance(info.value, Terminated)  # Ctrl-C stays Ctrl-C (exit 130)
    refs = ["ref:plain/seed0", "ref:tutor/seed0"]
    assert ray.calls[1:] == [("cancel", "ref:tutor/seed0"), ("cancel", "ref:plain/seed0"),
                             ("wait", refs, 2, STOP_GRACE + 5)]  # then ray.shutdown()


def test_a_sigterm_stays_a_sigterm_through_ray_wait() -> None:
    ray = FakeRay()
    before = signal.signal(signal.SIGTERM, signal.SIG_IGN)  # as knowfn.cli's handler leaves it
    try:
        with pytest.raises(Terminated):
            _stop(ray)
    finally:
        signal.signal(signal.SIGTERM, before)
    assert [c[0] for c in ray.calls] == ["wait", "cancel", "cancel", "wait"]


def test_a_job_command_sees_an_interrupt_set_without_a_signal(ctrl_c_raises: None) -> None:
    # Ray's cancel of a running task sets the interrupt flag (as _thread.interrupt_main does)
    # and sends no signal: a wait with no timeout slept through it until the training ended
    import _thread
    import subprocess
    import sys
    import threading
    import time

    from knowfn.sweep.runner import _wait_for

    proc = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"],
                            stdout=subprocess.PIPE, text=True)
    timer = threading.Timer(0.2, _thread.interrupt_main)
    timer.start()
    t0 = time.monotonic()
    try:
        with pytest.raises(KeyboardInterrupt):
            _wait_for(proc)
        # seen while the command still ran (its 60 s sleep), not when it ended
        assert time.monotonic() - t0 < 30 and proc.poll() is None
    finally:
        timer.cancel()
        proc.kill()
        proc.wait()
