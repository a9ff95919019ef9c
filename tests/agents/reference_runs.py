"""Short seeded runs whose results were recorded before the agent was split into loop, learner,
updater and tutoring (issue 14): ``test_reference_runs.py`` reruns them and compares exactly.

Each run uses only the agent's public API, so the same file ran against the code before the
change. The record of a run: the episodes (returns, tutor shares), every log window's means,
the update count, the tutor's learned weights (they integrate every feedback call, so they see
the advice/feedback timing) and sha256 digests of the networks, the acting copy and Adam's
state. To record again (only when a change is *meant* to change the numbers):

    OMP_NUM_THREADS=1 python tests/agents/reference_runs.py --write

The numbers hold on the machine kind they were recorded on (CPU model and flags, torch
version: float kernels differ across them), so the record keeps one entry per machine kind
(``--write`` adds or replaces this machine's). On a machine without an entry the test checks
what holds everywhere instead: each seeded run, run again, gives the same numbers, and the
overlapped schedule gives the same numbers forked and in-process.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
RECORD = Path(__file__).with_name("reference_runs.json")


def machine() -> str:
    """What the recorded numbers depend on: the CPU and the torch version."""
    import torch

    from agents import speed

    info = speed.cpu_info()
    text = "|".join([info.model, " ".join(sorted(info.flags)), torch.__version__])
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _digest(tensors: Iterator[Any]) -> str:
    h = hashlib.sha256()
    for t in tensors:
        h.update(t.detach().contiguous().cpu().numpy().tobytes())
    return h.hexdigest()


def _optimizer_tensors(opt: dict[str, Any]) -> Iterator[Any]:
    for k in sorted(opt["state"]):
        for name in sorted(opt["state"][k]):
            yield opt["state"][k][name]


@contextmanager
def _free_cores(value: float | None) -> Iterator[None]:
    """``agents.speed.free_cores_cached`` answering ``value`` (None: untouched)."""
    from agents import speed

    real = speed.free_cores_cached
    if value is not None:
        speed.free_cores_cached = lambda *a, **k: value  # type: ignore[assignment]
    try:
        yield
    finally:
        speed.free_cores_cached = real  # type: ignore[assignment]


def _record(agent: Any, logs: list[dict[str, float]]) -> dict[str, Any]:
    state = agent.state_dict()
    out: dict[str, Any] = {
        "returns": agent.history.episode_returns,
        "tutor_share": agent.history.tutor_share,
        "updates": agent.updates,
        "logs": logs,
        "final": {k: v for k, v in agent.pop_metrics().items() if k != "sps"},
        "q_net": _digest(iter(state["q_net"].values())),
        "target_net": _digest(iter(state["target_net"].values())),
        # the acting weights: a copy while updates overlap, or (a deferred in-process
        # updater, which acts with the online net) the online weights themselves
        "act_net": _digest(iter(state["act_net"].values())) if state["act_net"] is not None
        else _digest(iter(state["q_net"].values())) if agent.overlap else None,
        "optimizer": _digest(_optimizer_tensors(state["optimizer"])),
    }
    tutor = agent.tutor
    if tutor is not None and hasattr(tutor, "weights"):
        out["tutor_weights"] = tutor.weights()
    return out


def _learn(agent: Any, steps: int | None = None) -> list[dict[str, float]]:
    logs: list[dict[str, float]] = []

    def on_log(a: Any, metrics: dict[str, float]) -> None:
        logs.append({k: v for k, v in metrics.items() if k != "sps"})

    agent.learn(steps, on_log=on_log)
    return logs


def _cartpole(**kw: Any) -> dict[str, Any]:
    import gymnasium as gym

    import knowfn
    from agents import DQN, DQNConfig

    cfg = DQNConfig(total_steps=600, learning_starts=200, batch_size=32, train_freq=2,
                    target_update_interval=100, mlp_hidden=(32, 32), tau_decay_steps=400,
                    epsilon_decay_steps=400, seed=3, log_interval=100).replace(**kw)
    tutor = knowfn.Tutor(knowfn.load_rules(ROOT / "rules" / "cartpole.yaml"), seed=3)
    # episodes cut at 60 steps: the truncation path (one extra forward for V(s')) is taken
    agent = DQN(gym.make("CartPole-v1", max_episode_steps=60), cfg, tutor=tutor)
    return _record(agent, _learn(agent))


def _images(free: float | None = None, **kw: Any) -> dict[str, Any]:
    from agents import DQN, DQNConfig
    from tests.agents.envs import StackEnv

    cfg = DQNConfig(total_steps=240, learning_starts=50, batch_size=16, buffer_size=300,
                    target_update_interval=40, train_freq=4, seed=1, log_interval=60,
                    epsilon_start=0.3, epsilon_end=0.05, epsilon_decay_steps=240,
                    precision="fp32", channels_last="off").replace(**kw)
    with _free_cores(free):
        agent = DQN(StackEnv(length=40), cfg)
        logs = _learn(agent)
    return _record(agent, logs)


def _breakout() -> dict[str, Any]:
    import envs_breakout
    import knowfn
    from agents import DQN, DQNConfig

    # (the cpu preset before knowledge transfer: issue 15 turned these on in it)
    transfer_off: dict[str, Any] = dict(imitation=0.0, n_step=1, pretrain_updates=0,
                                        handover="coin")
    cfg = DQNConfig.cpu(400, learning_starts=200, buffer_size=1000, batch_size=16,
                        precision="fp32", channels_last="off", log_interval=100,
                        checkpoint_replay=False, **transfer_off)
    tutor = knowfn.Tutor(knowfn.load_rules(ROOT / "rules" / "breakout.yaml"), seed=0)
    with _free_cores(1.0):  # auto, no free core: the overlapped schedule in-process
        agent = DQN(envs_breakout.make_env(preset="standard", seed=0), cfg, tutor=tutor)
        logs = _learn(agent)
    return _record(agent, logs)


RUNS: dict[str, Callable[[], dict[str, Any]]] = {
    # the sequential loop (an MLP under auto), a tutor with a constrain, truncations
    "cartpole_tutor": lambda: _cartpole(),
    # the margin loss with an adaptive gate's budget; advice only while tau > 0
    "cartpole_performance_margin": lambda: _cartpole(
        tau_schedule="performance", margin_loss=1.0, advise="while_tau", tau_decay_steps=300),
    # the overlapped schedule in the forked update process, with the uncertainty gate
    "cartpole_uncertainty_forked": lambda: _cartpole(
        tau_schedule="uncertainty", margin_loss=0.5, overlap_update="on"),
    # a CNN: forked, sequential, and the overlapped schedule in-process (no free core)
    "images_forked": lambda: _images(overlap_update="on"),
    "images_sequential": lambda: _images(overlap_update="off"),
    "images_lagged_in_process": lambda: _images(free=1.0, overlap_update="auto"),
    # Breakout with the paper's rules
    "breakout_tutor": _breakout,
}


def load_record() -> dict[str, Any]:
    """The record, ``{"machines": {machine(): {"cpu": ..., "runs": {name: record}}}}`` (the
    first format, one machine's ``{"machine", "runs"}``, read as that)."""
    data: dict[str, Any] = json.loads(RECORD.read_text()) if RECORD.exists() else {}
    if "machines" not in data:
        data = {"machines": {data["machine"]: {"runs": data["runs"]}} if data else {}}
    return data


def run_one(name: str) -> dict[str, Any]:
    """One reference run at one torch thread, as JSON would give it back."""
    import torch

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        result: dict[str, Any] = json.loads(json.dumps(RUNS[name]()))
    finally:
        torch.set_num_threads(threads)
    return result


def run_all() -> dict[str, Any]:
    import torch

    torch.set_num_threads(1)
    return {name: json.loads(json.dumps(fn())) for name, fn in RUNS.items()}


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--write", action="store_true", help=f"write {RECORD.name}")
    p.add_argument("--out", type=Path, help="write the record here instead")
    a = p.parse_args()
    import agents

    print(f"agents from {Path(agents.__file__).parent}", file=sys.stderr)
    import platform
    import time

    import torch

    from agents import speed

    record = load_record()
    record["machines"][machine()] = {
        "cpu": speed.cpu_info().model, "flags": speed.cpu_info().short_flags(),
        "torch": torch.__version__, "python": platform.python_version(),
        "recorded": time.strftime("%Y-%m-%d"), "runs": run_all()}
    text = json.dumps(record, indent=1, sort_keys=True) + "\n"
    if a.write or a.out:
        (a.out or RECORD).write_text(text)
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    raise SystemExit(main())
