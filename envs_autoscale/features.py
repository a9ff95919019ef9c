"""Named features of the autoscaling state, for knowledge functions and YAML rules.

Every feature reads the env's ``info`` (raw values: replica counts, utilisation 0..1, latency
in seconds), not the normalised observation, so a rule says ``utilisation > 0.75`` and
``p95_ratio > 1`` in the operator's own units. See :class:`envs_autoscale.env.AutoscaleEnv`
for what each ``info`` key means.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import knowfn


def _get(info: Mapping[str, Any] | None, key: str) -> Any:
    if info is None or key not in info:
        raise KeyError(f"autoscale features read info[{key!r}], but the info mapping has "
                       f"{sorted(info) if info is not None else None}; build the env with "
                       f"envs_autoscale.make_env()")
    return info[key]


@knowfn.feature
def replicas(info: Mapping[str, Any]) -> int:
    """Ready replicas (serving)."""
    return int(_get(info, "replicas"))


@knowfn.feature
def starting(info: Mapping[str, Any]) -> int:
    """Replicas still starting (not serving yet)."""
    return int(_get(info, "starting"))


@knowfn.feature
def total(replicas: int, starting: int) -> int:
    """Ready + starting: what the deployment is scaled to (and what is paid for)."""
    return replicas + starting


@knowfn.feature
def min_replicas(info: Mapping[str, Any]) -> int:
    """The deployment's lower bound."""
    return int(_get(info, "min_replicas"))


@knowfn.feature
def max_replicas(info: Mapping[str, Any]) -> int:
    """The deployment's upper bound."""
    return int(_get(info, "max_replicas"))


@knowfn.feature
def utilisation(info: Mapping[str, Any]) -> float:
    """CPU utilisation over the last interval, 0..1, of the replicas that served it
    (``info["served"]``: ready through the interval, not those whose start-up ended with it)."""
    return float(_get(info, "utilisation"))


@knowfn.feature
def request_rate(info: Mapping[str, Any]) -> float:
    """Requests/s over the last interval."""
    return float(_get(info, "request_rate"))


@knowfn.feature
def queue(info: Mapping[str, Any]) -> float:
    """Requests queued at the balancer at the end of the last interval."""
    return float(_get(info, "queue"))


@knowfn.feature
def p95_ratio(info: Mapping[str, Any]) -> float:
    """p95 latency / SLO over the last interval (> 1 is a breach)."""
    return float(_get(info, "latency_p95")) / float(_get(info, "slo"))


@knowfn.feature
def breach_age(info: Mapping[str, Any]) -> int:
    """Intervals since the last SLO breach (0: the last interval breached; huge: never)."""
    return int(_get(info, "breach_age"))


@knowfn.feature
def previous_rate(info: Mapping[str, Any]) -> float:
    """Requests/s over the interval before the last one."""
    return float(_get(info, "previous_rate"))


@knowfn.feature
def rate_growth(request_rate: float, previous_rate: float) -> float:
    """How much the request rate grew over the last interval: rate / previous rate − 1
    (0 when there was no traffic before)."""
    return request_rate / previous_rate - 1.0 if previous_rate > 0 else 0.0


@knowfn.feature
def hour_rate(info: Mapping[str, Any]) -> float:
    """The median request rate over the last hour (120 intervals of 30 s, this one
    included)."""
    return float(_get(info, "hour_rate"))


@knowfn.feature
def rate_vs_hour(request_rate: float, hour_rate: float) -> float:
    """The request rate against the last hour's median: below 1 the load is falling from a
    level it held for a while (a crowd's decay); about 1 after a short burst, which a median
    ignores (1 with no traffic)."""
    return request_rate / hour_rate if hour_rate > 0 else 1.0


@knowfn.feature
def capacity_util(request_rate: float, total: int, info: Mapping[str, Any]) -> float:
    """The utilisation the last interval's load would give once every replica asked for
    (ready + starting) serves: request rate / (total × per-replica capacity ``mu``). Unlike
    ``utilisation`` it does not saturate at 1 and counts capacity already on its way."""
    return request_rate / (max(1, total) * float(_get(info, "mu")))


def _after(util: float, info: Mapping[str, Any], remove: int) -> float | None:
    """The same load on ``remove`` ready replicas fewer. The load is what the replicas that
    served the last interval carried (``served``: a replica whose start-up ended with the
    interval counts in ``replicas`` but carried none of it)."""
    ready = int(_get(info, "replicas"))
    served = int(info.get("served", ready))  # (an info of before 2026-12-24: the ready ones)
    left = ready - remove
    return None if left <= 0 else util * served / left


@knowfn.feature
def util_after_down1(utilisation: float, info: Mapping[str, Any]) -> float | None:
    """Utilisation with one ready replica fewer, at the same load (None if none would be
    left). Utilisation saturates at 1, so this underestimates an overloaded service."""
    return _after(utilisation, info, 1)


@knowfn.feature
def util_after_down2(utilisation: float, info: Mapping[str, Any]) -> float | None:
    """Utilisation with two ready replicas fewer, at the same load (None if none left)."""
    return _after(utilisation, info, 2)


#: Every feature of this module.
FEATURES: tuple[knowfn.Feature, ...] = (replicas, starting, total, min_replicas, max_replicas,
                                        utilisation, request_rate, queue, p95_ratio,
                                        breach_age, previous_rate, rate_growth, hour_rate,
                                        rate_vs_hour, capacity_util,
                                        util_after_down1, util_after_down2)
