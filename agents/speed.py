"""How the update is computed on this machine: detected or measured, never assumed.

Every speed default of :class:`agents.DQN` is decided here, the same way for each (issue 12,
docs/speed.md):

* **precision** (bf16 autocast or fp32, convolutional networks only): bf16 only where the CPU
  computes it natively, i.e. its flags name ``avx512_bf16`` or ``amx_bf16``. Torch cannot tell
  us: ``torch.ops.mkldnn._is_mkldnn_bf16_supported()`` is True on every AVX-512 core, where
  oneDNN *emulates* bf16 (an Intel Xeon without those flags ran a Nature-CNN update 2.1×
  slower in bf16 than in fp32), and ``torch.backends.cpu.get_cpu_capability()`` says
  ``AVX512`` on both families. Where the flags cannot be read (not Linux), a micro-benchmark
  of a few updates each way decides, cached per machine (:func:`measured_choice`).
* **channels_last** (convolutional networks): measured the same way, once per machine,
  network and precision, and cached.
* **the overlapped update** (:mod:`agents.overlap`) needs a second core that nothing else
  uses. :func:`free_cores` measures that at each ``learn()`` start (the CPUs this process may
  use, its cgroup quota, minus what other processes used over a short window); while it runs,
  the update process reports its CPU time per update, and the agent falls back to in-process
  updates when the update process is starved (:class:`StarvationWatch`).
* **threads**: a forked update process always runs one torch thread (a forked child whose
  parent already started OpenMP's thread pool deadlocks in its first parallel region; that
  was the hang of issue 12), and the loop acts with one thread beside it. In-process updates
  use ``update_threads`` when set, else torch's setting capped by the free cores (two threads
  on a core another process holds run 3–10× slower).

Nothing here imports torch at module level: the CPU facts are plain file reads.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

from knowfn.runs.atomic import atomic_write

BF16_FLAGS = ("avx512_bf16", "amx_bf16")
"""CPU flags (``/proc/cpuinfo``) that mean bfloat16 arithmetic runs natively."""
CACHE_ENV = "KNOWFN_CACHE_DIR"
"""Environment variable that moves the cache of measured choices (tests point it at a tmp dir)."""


@dataclass(frozen=True, slots=True)
class CpuInfo:
    """The CPU model and flags, as ``/proc/cpuinfo`` names them (empty flags: unknown)."""

    model: str
    flags: frozenset[str]
    cores: int

    @property
    def flags_known(self) -> bool:
        return bool(self.flags)

    def short_flags(self) -> str:
        """The flags that matter for the update's speed, for benchmark records."""
        keep = [f for f in sorted(self.flags) if f.startswith(("avx512", "amx", "avx2", "fma"))]
        return " ".join(keep) if keep else "(flags unknown)"


@lru_cache(maxsize=1)
def cpu_info() -> CpuInfo:
    """This machine's CPU (read once per process)."""
    model, flags = platform.processor() or platform.machine(), frozenset[str]()
    try:
        text = Path("/proc/cpuinfo").read_text(errors="replace")
    except OSError:
        text = ""
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key == "model name" and value.strip():
            model = value.strip()
        elif key in ("flags", "Features") and not flags:
            flags = frozenset(value.split())
    return CpuInfo(model=model, flags=flags, cores=len(available_cpus()))


def available_cpus() -> set[int]:
    """The CPUs this process may run on (its affinity mask)."""
    try:
        return set(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return set(range(os.cpu_count() or 1))


def native_bf16(info: CpuInfo | None = None) -> bool | None:
    """True/False when the CPU flags say whether bf16 is native; None when they can't be read."""
    info = info or cpu_info()
    if not info.flags_known:
        return None
    return any(f in info.flags for f in BF16_FLAGS)


def cgroup_cpu_limit() -> float | None:
    """The cgroup v2 CPU quota in cores (``cpu.max``), or None when unlimited or unknown."""
    try:
        quota, period = Path("/sys/fs/cgroup/cpu.max").read_text().split()[:2]
    except (OSError, ValueError):
        return None
    if quota == "max":
        return None
    try:
        return float(quota) / float(period)
    except (ValueError, ZeroDivisionError):
        return None


def _busy_and_total() -> tuple[float, float] | None:
    try:
        first = Path("/proc/stat").read_text().splitlines()[0].split()
    except (OSError, IndexError):
        return None
    if first[0] != "cpu":
        return None
    ticks = [float(x) for x in first[1:]]
    idle = ticks[3] + (ticks[4] if len(ticks) > 4 else 0.0)  # idle + iowait
    return sum(ticks) - idle, sum(ticks)


def _own_cpu_seconds() -> float:
    t = os.times()
    return t.user + t.system


def free_cores(window: float = 0.3) -> float:
    """How many cores this process can count on now: its CPUs (affinity, cgroup quota) minus
    the cores other processes kept busy over ``window`` seconds (``/proc/stat``; this process
    sleeps meanwhile, and its own CPU time is subtracted). Without ``/proc/stat`` (not Linux)
    only the affinity and quota count."""
    cores = float(len(available_cpus()))
    limit = cgroup_cpu_limit()
    if limit is not None:
        cores = min(cores, limit)
    before, own = _busy_and_total(), _own_cpu_seconds()
    if before is None:
        return cores
    start = time.perf_counter()
    time.sleep(window)
    after, own_after = _busy_and_total(), _own_cpu_seconds()
    wall = time.perf_counter() - start
    if after is None:
        return cores
    hz = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
    busy = (after[0] - before[0]) / hz - (own_after - own)
    return max(0.0, cores - max(0.0, busy / wall))


CORES_FOR_OVERLAP = 1.75
"""Free cores the overlapped update needs (one for the loop, one for the update process; a
little slack for the measurement's noise)."""
_FREE: list[tuple[float, float]] = []


def free_cores_cached(max_age: float = 10.0) -> float:
    """:func:`free_cores`, measured at most every ``max_age`` seconds (``learn()`` asks at
    every call; tests and benchmarks call it often)."""
    now = time.monotonic()
    if _FREE and now - _FREE[0][0] < max_age:
        return _FREE[0][1]
    value = free_cores()
    _FREE[:] = [(now, value)]
    return value


def update_probe(net: Any, obs_shape: tuple[int, ...], dtype: Any, batch: int, *,
                 bf16: bool, channels_last: bool, rounded: bool = False) -> Callable[[], None]:
    """One training step of a copy of ``net`` on a random batch, as the update computes it
    (forward with grad, a no-grad forward, backward, Adam): what :func:`measured_choice`
    times for precision and memory layout. ``rounded``: in bf16's rounding on fp32 kernels
    (:mod:`agents.rounding`) instead of bf16 autocast."""
    import contextlib
    import copy

    import numpy as np
    import torch

    from agents.rounding import Bf16Rounding

    probe = copy.deepcopy(net)
    if channels_last:
        probe.to(memory_format=torch.channels_last)
    opt = torch.optim.Adam(probe.parameters(), lr=1e-9)
    np_dtype = np.dtype(dtype)
    if np_dtype.kind in "ui":
        x = torch.from_numpy(np.random.default_rng(0).integers(
            0, 255, (batch, *obs_shape)).astype(np_dtype))
    else:
        x = torch.from_numpy(np.random.default_rng(0).random((batch, *obs_shape)).astype(
            np_dtype))

    def step() -> None:
        with torch.autocast("cpu", torch.bfloat16, enabled=bf16), \
                (Bf16Rounding() if rounded else contextlib.nullcontext()):
            q = probe(x).float()
            with torch.no_grad():
                nxt = probe(x).float()
        loss = (q - nxt.max(1, keepdim=True).values).square().mean()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    return step


def cache_path() -> Path:
    base = os.environ.get(CACHE_ENV)
    if base:
        return Path(base) / "speed-choices.json"
    xdg = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(xdg) / "knowfn" / "speed-choices.json"


def _read_cache() -> dict[str, Any]:
    try:
        data = json.loads(cache_path().read_text())
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _write_cache(data: Mapping[str, Any]) -> None:
    path = cache_path()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, json.dumps(data, indent=1, sort_keys=True), unique=True,
                     fsync=False)
    except OSError:
        pass  # a read-only home: measure again next time, never fail a run over a cache


def machine_key(*parts: object) -> str:
    """A cache key: the CPU model and flags, the torch version, and ``parts``."""
    import torch

    info = cpu_info()
    text = "|".join([info.model, " ".join(sorted(info.flags)), torch.__version__,
                     *map(str, parts)])
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def measured_choice(key: str, candidates: Mapping[str, Callable[[], None]], *,
                    repeats: int = 5, margin: float = 0.03) -> tuple[str, dict[str, float], bool]:
    """Time the candidates in alternating rounds (one warm-up call each, then ``repeats``
    rounds of one call each, so drift in the machine's speed hits all alike) and keep the
    fastest by its best round; the first candidate (the default) stays unless another is more
    than ``margin`` faster. Cached under ``key``. Returns (choice, seconds, from_cache).

    The clock is this process's CPU time when torch runs one thread (a sweep's runs, the
    forked update): a choice cached for the machine must not depend on what else ran while
    it was measured, and wall time on a shared core is mostly the other process's (two
    concurrent runs here once measured 135 vs 116 ms and 119 vs 158 ms for the same pair).
    With more threads the wall clock is what the threads save, so it is used then; the best
    round, not the median, because interference only ever adds time."""
    cache = _read_cache()
    hit = cache.get(key)
    if isinstance(hit, dict) and hit.get("choice") in candidates:
        return str(hit["choice"]), dict(hit.get("seconds", {})), True
    import torch

    clock = time.process_time if _torch_threads() == 1 else time.perf_counter
    times: dict[str, list[float]] = {name: [] for name in candidates}
    # torch's global RNG as it was: a network that draws in its forward (Dropout, noisy
    # layers) would otherwise start its run from a state that depends on a cache miss
    with torch.random.fork_rng(devices=[]):
        for fn in candidates.values():
            fn()
        for _ in range(repeats):
            for name, fn in candidates.items():
                start = clock()
                fn()
                times[name].append(clock() - start)
    seconds = {name: min(t) for name, t in times.items()}
    default = next(iter(candidates))
    best = min(seconds, key=seconds.__getitem__)
    choice = best if seconds[best] < seconds[default] * (1.0 - margin) else default
    cache[key] = {"choice": choice, "seconds": seconds, "cpu": cpu_info().model,
                  "clock": "cpu" if clock is time.process_time else "wall",
                  "measured": time.strftime("%Y-%m-%d %H:%M:%S")}
    _write_cache(cache)
    return choice, seconds, False


def _torch_threads() -> int:
    import torch

    return int(torch.get_num_threads())


@dataclass(slots=True)
class StarvationWatch:
    """Whether the update process gets a core of its own: the CPU time it spends per update
    over the wall time the update takes. Far below 1 means another process (or the loop)
    holds its core, and in-process updates are then at least as fast."""

    every: int = 32
    """Updates per verdict."""
    threshold: float = 0.6
    """CPU/wall ratio below which a window counts as starved."""
    patience: int = 3
    """Starved windows in a row before the verdict is "starved" (a blip is not a trend)."""
    cpu: float = 0.0
    wall: float = 0.0
    n: int = 0
    streak: int = 0
    ratios: list[float] = field(default_factory=list)

    def add(self, cpu_s: float, wall_s: float) -> bool | None:
        """Account one update; every ``every`` updates a verdict: True once ``patience``
        windows in a row were starved (None between verdicts)."""
        self.cpu += cpu_s
        self.wall += wall_s
        self.n += 1
        if self.n < self.every:
            return None
        ratio = self.cpu / self.wall if self.wall > 0 else 1.0
        self.ratios.append(ratio)
        self.cpu = self.wall = 0.0
        self.n = 0
        self.streak = self.streak + 1 if ratio < self.threshold else 0
        return self.streak >= self.patience


@dataclass(slots=True)
class CoreMonitor:
    """Free cores between two calls, without waiting: :func:`free_cores` over the time since
    the previous :meth:`free` (this process's own CPU time subtracted). Used while updates
    run in-process because of contention, to fork again once a core is free."""

    last: tuple[float, float, float] | None = None

    def free(self) -> float | None:
        """Free cores since the previous call (None at the first call or without /proc)."""
        now = _busy_and_total()
        if now is None:
            return None
        sample = (now[0], _own_cpu_seconds(), time.perf_counter())
        prev, self.last = self.last, sample
        if prev is None or sample[2] - prev[2] <= 0.05:
            return None
        hz = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100
        others = (sample[0] - prev[0]) / hz - (sample[1] - prev[1])
        cores = float(len(available_cpus()))
        limit = cgroup_cpu_limit()
        if limit is not None:
            cores = min(cores, limit)
        return max(0.0, cores - max(0.0, others / (sample[2] - prev[2])))


@dataclass(slots=True)
class SpeedPlan:
    """What the agent chose for its update, and why (one line: :meth:`describe`)."""

    precision: str = "fp32"
    precision_why: str = ""
    channels_last: bool = False
    channels_last_why: str = ""
    update: str = "in-process"
    """``forked`` (the overlapped update process) or ``in-process``."""
    update_why: str = ""
    loop_threads: int = 1
    update_threads: int = 1
    cpu: str = field(default_factory=lambda: cpu_info().model)

    def describe(self) -> str:
        parts = [f"{self.precision} ({self.precision_why})"]
        if self.channels_last_why:
            cl = "channels_last" if self.channels_last else "NCHW"
            parts.append(f"{cl} ({self.channels_last_why})")
        parts.append(f"{self.update} update ({self.update_why})")
        parts.append(f"threads: loop {self.loop_threads}, update {self.update_threads}")
        return f"speed on {self.cpu}: " + "; ".join(parts)
