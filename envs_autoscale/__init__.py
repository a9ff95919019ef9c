"""An elastic service for Tutor4RL's real use case: autoscaling with an operator's rules.

``make_env(scenario=..., seed=...)`` builds :class:`envs_autoscale.env.AutoscaleEnv` — a
replicated service behind a load balancer, one step per 30 s control interval, actions
``down2, down1, hold, up1, up2`` — under a named load scenario (:data:`SCENARIOS`: ``train-*``
for learning, held-out ``eval-*`` for evaluation), a :class:`Trace`, or a CSV trace file.
:mod:`envs_autoscale.model` is the fast Erlang-C/fluid queueing model,
:mod:`envs_autoscale.features` the named features rules read, and
:mod:`envs_autoscale.baselines` the policies operators run (Kubernetes HPA, static,
step scaling) with :func:`~envs_autoscale.baselines.evaluate_policy`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from envs_autoscale.checks import real
from envs_autoscale.env import ACTIONS, DELTAS, OBS_NAMES, AutoscaleEnv
from envs_autoscale.traces import DT, EVAL, SCENARIOS, TRAIN, Scenario, Trace, read_csv, scenario


def make_env(scenario: str | Trace | Path = "train-diurnal", seed: int | None = None,
             *, scale: float = 1.0, **options: Any) -> AutoscaleEnv:
    """The autoscaling env under ``scenario``: a name in :data:`SCENARIOS`, a
    :class:`Trace`, or a path to a ``timestamp,requests`` CSV file (scaled by ``scale``).

    With a named scenario each episode draws a fresh trace: ``reset(seed=s)`` replays the
    scenario's trace for seed ``s``, and each unseeded reset after it the trace for a hash of
    ``(s, k)`` (:func:`envs_autoscale.env.episode_seed`; ``seed`` here resets
    once with it, as :func:`envs_breakout.make_env` does). ``options`` go to
    :class:`AutoscaleEnv` (``mu``, ``slo``, ``startup``, ``min_replicas``, ``max_replicas``,
    ``replica_cost``, ``slo_penalty``, ...).
    """
    traces: Any
    _known_options(options)
    scale = real("scale", scale, positive=True, what="the factor every request rate is "
                                                    "multiplied by")
    dt = options.get("dt", DT)
    if isinstance(scenario, Trace):
        traces = scenario.scaled(scale) if scale != 1.0 else scenario
    elif isinstance(scenario, Path) or str(scenario).lower().endswith(".csv"):
        traces = read_csv(scenario, scale=scale, dt=real("dt", dt, positive=True,
                                                          what="seconds per control interval"))
    else:
        sc = _scenario(str(scenario))
        if dt != DT:  # (the generators make 30 s intervals: another dt would replay them
            #            at the wrong speed, the day's peak at the wrong hour)
            raise ValueError(f"dt={dt!r}: the named scenarios are made of {DT:g} s intervals; "
                             f"leave dt at {DT:g} for {sc.name!r}, or replay a CSV trace, "
                             f"which is binned onto any dt")
        traces = sc.trace if scale == 1.0 else (lambda s: sc.trace(s).scaled(scale))
    env = AutoscaleEnv(traces, **options)
    if seed is not None:
        env.reset(seed=int(seed))
    return env


def _scenario(name: str) -> Scenario:
    return scenario(name)


__all__ = ["ACTIONS", "DELTAS", "EVAL", "OBS_NAMES", "SCENARIOS", "TRAIN", "AutoscaleEnv",
           "Scenario", "Trace", "make_env", "make_env_defaults", "read_csv", "scenario"]


def make_env_defaults() -> dict[str, Any]:
    """Every option :func:`make_env` takes, with its default: its own (``scale``) and the
    env's (:func:`envs_autoscale.env.option_defaults`) — what an option left out means."""
    import inspect

    from envs_autoscale.env import option_defaults

    own = {n: p.default for n, p in inspect.signature(make_env).parameters.items()
           if p.kind is inspect.Parameter.KEYWORD_ONLY}
    return {**own, **option_defaults()}


def _known_options(options: dict[str, Any]) -> None:
    """An option the env does not take (``max_replica=20``) is named with the closest one
    and the list, before Python's "unexpected keyword argument" could say it alone."""
    from envs_autoscale.env import option_defaults
    from knowfn.suggest import did_you_mean

    known = list(option_defaults())
    for key in options:
        if key not in known:
            hint = did_you_mean(str(key), known)
            raise TypeError(f"unknown autoscale env option {key!r}{hint}; the options are "
                            f"{', '.join(make_env_defaults())}")
