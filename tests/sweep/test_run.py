"""Sweeps that train: the local pool, the same spec on a local Ray, and a sweep killed mid-run.

Each run is a few hundred CartPole steps; the runs of one uninterrupted local sweep
(module-scoped) are the reference the other backends and the resumed sweep must equal.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from knowfn.runs import METRICS_FILE, REPORT_JSON, RUN_FILE
from knowfn.sweep import EVALS_FILE, LocalBackend, load_sweep, plan, run_sweep
from tests.sweep.conftest import ROOT, TINY, run_command

KEYS = ("plain/seed0", "tutor/seed0", "plain/seed1", "tutor/seed1")


def _numbers(out: Path) -> dict[str, object]:
    """Everything a run learned, per run: metrics lines, the report's rows, eval returns."""
    found: dict[str, object] = {}
    for key in KEYS:
        folder = out / key
        report = folder / REPORT_JSON
        evals = json.loads((folder / EVALS_FILE).read_text())
        found[key] = {
            "metrics": (folder / METRICS_FILE).read_text(),
            "report": json.loads(report.read_text())["rows"] if report.exists() else None,
            "evals": {n: e["returns"] for n, e in evals.items()},
        }
    return found


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    base = tmp_path_factory.mktemp("sweep")
    spec = base / "tiny.yaml"
    spec.write_text(TINY)
    out = base / "out"
    assert run_command(str(spec), "--out", str(out), "--jobs", "2") == 0
    return spec, out


def test_local_sweep_writes_run_folders_and_results(reference: tuple[Path, Path]) -> None:
    _, out = reference
    for key in KEYS:
        info = json.loads((out / key / RUN_FILE).read_text())
        assert info["status"] == "finished" and info["steps_done"] == 600
        assert info["label"] == key.split("/")[0]  # knowfn compare groups by variant
    result = json.loads((out / "results.json").read_text())
    summary = result["summary"]
    assert list(summary) == ["plain", "tutor"]
    assert summary["tutor"]["seeds"] == [0, 1]
    assert set(summary["tutor"]["rules"]) == {"push_under", "push_under_left", "edge_right"}
    learned = summary["plain"]["evals"]["learned@det"]["per_seed"]
    for seed in ("0", "1"):
        ev = json.loads((out / f"plain/seed{seed}" / EVALS_FILE).read_text())
        assert learned[seed] == ev["learned@det"]["mean"]
    md = (out / "results.md").read_text()
    assert "| tutor | 2 |" in md and "push_under" in md
    assert (out / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_rerun_reuses_finished_runs(reference: tuple[Path, Path], tmp_path: Path) -> None:
    spec, out = reference
    before = _numbers(out)
    t0 = time.perf_counter()
    result = run_sweep(load_sweep(spec), out, LocalBackend(2))
    assert all(o["skipped"] for o in result["outcomes"].values())
    assert time.perf_counter() - t0 < 20  # nothing trained, nothing evaluated
    assert _numbers(out) == before
    assert run_command(str(spec), "--out", str(out), "--publish", str(tmp_path / "docs")) == 0
    assert sorted(p.name for p in (tmp_path / "docs").iterdir()) == [
        "curves.png", "results.json", "results.md"]


@pytest.mark.slow
def test_killed_sweep_resumes_to_identical_results(reference: tuple[Path, Path],
                                                   tmp_path: Path) -> None:
    spec, ref = reference
    out = tmp_path / "out"
    code = ("import sys; from tests.sweep.conftest import run_command; "
            f"sys.exit(run_command({str(spec)!r}, '--out', {str(out)!r}, '--jobs', '2'))")
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    target = out / "plain" / "seed0"
    deadline = time.monotonic() + 120
    while not (target / "checkpoint.pt").exists():  # a checkpoint, then kill mid-run
        assert proc.poll() is None and time.monotonic() < deadline, "no checkpoint came"
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the sweep and every run it started
    proc.wait()
    info = json.loads((target / RUN_FILE).read_text())
    assert info["status"] == "running" and info["steps_done"] < 600  # really cut short
    assert run_command(str(spec), "--out", str(out), "--jobs", "2") == 0
    assert _numbers(out) == _numbers(ref)


# Ray is an optional extra for users, but the dev extra (make test, CI) brings it: these
# tests fail, not skip, without it.


@pytest.mark.slow
def test_local_ray_gives_the_same_metrics(reference: tuple[Path, Path], tmp_path: Path) -> None:
    from knowfn.sweep import RayBackend

    spec, ref = reference
    out = tmp_path / "ray"
    result = run_sweep(load_sweep(spec), out, RayBackend(num_cpus=2))
    assert not result["failed"], result["outcomes"]
    assert _numbers(out) == _numbers(ref)
    assert json.loads((out / "results.json").read_text())["summary"] == json.loads(
        (ref / "results.json").read_text())["summary"]


def _kill_parent_of_train(folder: Path) -> int | None:
    """SIGKILL the process that started ``knowfn train --out FOLDER`` (the Ray worker)."""
    for pid in filter(str.isdigit, os.listdir("/proc")):
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
            stat = Path(f"/proc/{pid}/stat").read_text()
        except OSError:
            continue
        if "knowfn train" in cmd and f"--out {folder} " in cmd:
            parent = int(stat.rsplit(")", 1)[1].split()[1])
            os.kill(parent, signal.SIGKILL)
            return parent
    return None


@pytest.mark.slow
@pytest.mark.skipif(sys.platform != "linux", reason="finds the Ray worker's process in /proc")
def test_a_dead_ray_worker_is_retried_and_resumes(reference: tuple[Path, Path],
                                                  tmp_path: Path) -> None:
    import threading

    from knowfn.sweep import RayBackend

    spec, ref = reference
    out = tmp_path / "ray"
    target = out / "plain" / "seed0"
    killed: list[int | None] = []

    def kill_once() -> None:
        deadline = time.monotonic() + 150
        while not (target / "checkpoint.pt").exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        killed.append(_kill_parent_of_train(target))

    watcher = threading.Thread(target=kill_once, daemon=True)
    watcher.start()
    result = run_sweep(load_sweep(spec), out, RayBackend(num_cpus=2, max_retries=2))
    watcher.join()
    assert killed and killed[0] is not None, "no worker was killed"
    assert not result["failed"], result["outcomes"]
    assert "resuming" in (target / "sweep.log").read_text()
    assert _numbers(out) == _numbers(ref)


def test_without_ray_the_backend_says_how_to_install(monkeypatch: pytest.MonkeyPatch,
                                                     tiny_spec: Path, tmp_path: Path) -> None:
    from knowfn.errors import KnowfnError

    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(KnowfnError, match=r"pip install 'knowfn\[ray\]'"):
        run_command(str(tiny_spec), "--out", str(tmp_path / "o"), "--backend", "ray")
    assert not (tmp_path / "o" / "plain").exists()


def test_dry_run_lists_the_plan(tiny_spec: Path, tmp_path: Path,
                                capsys: pytest.CaptureFixture[str]) -> None:
    assert run_command(str(tiny_spec), "--out", str(tmp_path / "o"), "--dry-run") == 0
    lines = capsys.readouterr().out.splitlines()
    assert [ln.split()[0] for ln in lines] == list(KEYS)
    assert all("to do" in ln for ln in lines)
    assert plan(load_sweep(tiny_spec), tmp_path)[0].cpus == 1


def test_an_edited_evaluation_or_rule_file_is_not_reported_as_done(
        reference: tuple[Path, Path], tmp_path: Path) -> None:
    from knowfn.sweep.plan import JOB_FILE, evals_todo, finished, needs_training

    spec, out = reference  # (its files are put back as they were at the end)
    jobs = plan(load_sweep(spec), out)
    assert all(finished(j) for j in jobs)
    more = tmp_path / "more.yaml"  # the same sweep, its evaluation: edited
    more.write_text(spec.read_text().replace("  episodes: 1\n", "  episodes: 2\n"))
    edited = plan(load_sweep(more), out)
    assert all(not needs_training(j) and evals_todo(j) for j in edited)
    tutored = next(j for j in jobs if j.variant == "tutor")
    plain = next(j for j in jobs if j.variant == "plain")
    run_json, job_file = tutored.folder / "run.json", plain.folder / JOB_FILE
    kept = run_json.read_bytes(), job_file.read_bytes()
    try:
        info = json.loads(kept[0])
        info["rules_sha256"] = "0" * 64  # as if the rule file had been edited since
        run_json.write_text(json.dumps(info))
        assert needs_training(tutored)  # (knowfn train then refuses the changed experiment)
        job_file.unlink()  # a sweep killed right after training: adopted, not stuck
        assert not needs_training(plain)
    finally:
        run_json.write_bytes(kept[0])
        job_file.write_bytes(kept[1])
    assert all(finished(j) for j in jobs)


def test_a_second_sweep_into_the_same_folder_is_refused_before_it_writes(
        tiny_spec: Path, tmp_path: Path) -> None:
    """Two sweeps into one folder: the second used to fail on the first's run locks, append to
    its logs and overwrite its sweep.yaml; now it is refused at once and the first runs on."""
    import filelock

    from knowfn.sweep import SweepBusy

    out = tmp_path / "o"
    out.mkdir()
    (out / "sweep.yaml").write_text("the first sweep's copy\n")
    holder = filelock.FileLock(str(out / "sweep.lock"))  # what a running sweep holds
    holder.acquire()
    try:
        class Never:
            def run(self, jobs: object, progress: object) -> dict[str, object]:
                raise AssertionError("a refused sweep must not start its jobs")

        with pytest.raises(SweepBusy, match=r"in use by another knowfn sweep.*sweep\.lock.*"
                                            r"another folder"):
            run_sweep(load_sweep(tiny_spec), out, Never())  # type: ignore[arg-type]
        assert (out / "sweep.yaml").read_text() == "the first sweep's copy\n"
        assert sorted(p.name for p in out.iterdir()) == ["sweep.lock", "sweep.yaml"]
    finally:
        holder.release()


def test_an_address_where_no_ray_answers_is_refused_at_once(tiny_spec: Path,
                                                            tmp_path: Path) -> None:
    """ray.init retries such an address for minutes, printing only warnings."""
    import socket

    from knowfn.errors import KnowfnError
    from knowfn.sweep.backends import unreachable

    with socket.socket() as s:  # a port nobody listens on: bound, then closed
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    assert unreachable("auto") is None and unreachable("localhost") is None
    assert unreachable(f"127.0.0.1:{port}") is not None
    assert unreachable(f"ray://127.0.0.1:{port}") is not None
    t0 = time.perf_counter()
    with pytest.raises(KnowfnError, match=rf"--address 127\.0\.0\.1:{port}: no Ray cluster "
                                          r"answers there .*ray start --head"):
        run_command(str(tiny_spec), "--out", str(tmp_path / "o"), "--backend", "ray",
                    "--address", f"127.0.0.1:{port}")
    assert time.perf_counter() - t0 < 30
    assert not (tmp_path / "o" / "plain").exists()
    with socket.socket() as srv:  # something listening: not refused by the probe
        srv.bind(("127.0.0.1", 0))
        srv.listen()
        assert unreachable(f"127.0.0.1:{srv.getsockname()[1]}") is None


def test_a_finished_sweep_reads_as_done_whatever_its_key_order_or_folder(
        reference: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
        ) -> None:
    import shutil

    from knowfn.sweep.plan import JOB_FILE, conflict, finished

    spec, out = reference
    text = spec.read_text()
    # the same sweep, its set: keys in another order, and its folder moved (a path with a
    # space and a non-ASCII letter): the same experiment, nothing to train
    swapped = tmp_path / "swapped.yaml"
    swapped.write_text(text.replace("  learning_starts: 200\n  log_interval: 100\n",
                                    "  log_interval: 100\n  learning_starts: 200\n"))
    moved = tmp_path / "moved dir ü"
    shutil.copytree(out, moved)
    for job in plan(load_sweep(swapped), moved):
        assert finished(job) and conflict(job) is None, job.key
    # a job file written by an older knowfn (the command itself, a list) reads the same
    job = plan(load_sweep(spec), moved)[0]
    argv = list(job.train)
    i = argv.index("--steps")
    (job.folder / JOB_FILE).write_text(json.dumps({"train": argv[3:i] + argv[i + 2:]}))
    assert finished(job)
    # fewer steps than the runs hold, or another setting: a conflict, said before any run
    shorter = tmp_path / "shorter.yaml"
    shorter.write_text(text.replace("steps: 600", "steps: 300"))
    other = tmp_path / "other.yaml"
    other.write_text(text.replace("  buffer_size: 1000\n", "  buffer_size: 900\n"))
    for edited, says in ((shorter, "holds a finished run of 600 steps, and the sweep asks "
                                   "for 300"),
                         (other, "holds a finished run made with other settings (--set "
                                 "buffer_size: 1000 there, 900 now)")):
        before = _numbers(moved)
        assert run_command(str(edited), "--out", str(moved), "--dry-run") == 1
        assert says in capsys.readouterr().err
        assert run_command(str(edited), "--out", str(moved)) == 1
        err = capsys.readouterr().err
        assert says in err and "nothing was run (4 of the runs conflict" in err
        assert _numbers(moved) == before
