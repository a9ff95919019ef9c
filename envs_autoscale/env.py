"""The autoscaling env: one replicated service behind a load balancer, one step per interval.

Each step is a control interval of ``dt`` = 30 s. The agent picks a scale step; new replicas
start serving after ``startup`` intervals (pods pull images and warm up), removing replicas
cancels starting ones first, then stops ready ones at once. The interval is then served by the
ready replicas under the trace's arrival rate (:mod:`envs_autoscale.model`), and the state
shows what a monitor would have measured over it.

Actions (index: name, replica change): 0 ``down2`` −2, 1 ``down1`` −1, 2 ``hold`` 0, 3 ``up1``
+1, 4 ``up2`` +2. A step past ``min_replicas`` / ``max_replicas`` is clipped to the bound (and
counted as ``out_of_bounds`` in ``info``).

Observation (float32, :data:`OBS_NAMES` in this order):
  0 ``replicas``     ready replicas / max_replicas                     [0, 1]
  1 ``starting``     replicas still starting / max_replicas             [0, 1]
  2 ``utilisation``  CPU utilisation of the ready replicas              [0, 1]
  3 ``load``         request rate / capacity of max_replicas            [0, 4] (clipped)
  4 ``queue``        log10(1 + queued requests) / 6                     [0, 1] (clipped)
  5 ``latency``      p95 latency / SLO                                  [0, 10] (clipped)
  6 ``hour_sin``, 7 ``hour_cos``   the time of day on the unit circle    [-1, 1]
  8 ``calm``         intervals since the last SLO breach / 10           [0, 1] (1: ≥ 10 or never)
  9 ``trend``        the request rate's change over the last interval,
                     (rate − previous rate) / previous rate              [-1, 1] (clipped)

``reset()`` shows the interval before the episode (served by the initial replicas, by default
enough for 70% utilisation at the first rate, clipped to [min_replicas, max_replicas]; an
``initial`` given outside those bounds is refused), and its backlog carries into the first step.
An action is what the ``Discrete(5)`` action space contains (an int or a numpy integer: a
float, even 3.0, a bool or a string is refused rather than truncated); a step after the episode
ended (``truncated``) is refused with ``gymnasium.error.ResetNeeded``: call ``reset()``.

Reward: −``reward_scale`` × (``replica_cost`` × (ready + starting) + ``slo_penalty`` ×
[p95 > SLO]); defaults 0.01 × (1 per replica-interval + 1,000 per SLO-violating interval).
``info`` has the raw ``cost`` and ``penalty``. The penalty prices one violating interval at
1,000 replica-intervals (docs/autoscale.md has the measurements): at 20, HPA's target at 60%
instead of 40% (a third fewer replicas) paid for itself even with 2.7× as many violations, so
a learner optimising that reward learned to violate more than the autoscalers it is compared
with. ``reward_scale`` only rescales what
a learner sees: value estimates of O(10), not O(1000), are what a DQN's default learning rate
and Huber loss are made for.

``info`` holds the raw, named values (rules read these through :mod:`envs_autoscale.features`):
``replicas, starting, total, served, min_replicas, max_replicas, utilisation, request_rate,
queue, latency_p95, latency_mean, slo, violation, breach_age, hour, needed, mu, previous_rate,
hour_rate, cost, penalty, unsafe, out_of_bounds, delta`` (``served``: the ready replicas that
served the last interval, over which ``utilisation`` is measured — ``replicas`` also counts
those whose start-up ended with it, which served nothing yet; ``previous_rate``: the request rate of
the interval before the last one, so a rule can see the rate rising; ``hour_rate``: the
median request rate of the intervals in the last hour, this one included — the load's memory:
well below it, the load is falling from a level it held for most of the hour, as in a crowd's
decay, while a burst shorter than half an hour leaves the median where it was. It is in
``info`` for rules, not in the observation: docs/autoscale.md has what adding it there
did). ``needed`` is the fewest replicas that keep utilisation at or under
``safe_utilisation`` at the last measured rate (what the operator sees, not the future); an
action is ``unsafe`` when it scales down to fewer than ``needed`` replicas in total.
"""

from __future__ import annotations

import bisect
import math
from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np
import numpy.typing as npt
from gymnasium import spaces

from envs_autoscale.checks import count, real
from envs_autoscale.model import step_one
from envs_autoscale.traces import DT, Trace

ACTIONS: tuple[str, ...] = ("down2", "down1", "hold", "up1", "up2")
DELTAS: tuple[int, ...] = (-2, -1, 0, 1, 2)
OBS_NAMES: tuple[str, ...] = ("replicas", "starting", "utilisation", "load", "queue",
                              "latency", "hour_sin", "hour_cos", "calm", "trend")
_HIGH = np.array([1, 1, 1, 4, 1, 10, 1, 1, 1, 1], np.float32)
_LOW = np.array([0, 0, 0, 0, 0, 0, -1, -1, 0, -1], np.float32)
HOUR_S = 3600.0
"""The window of ``hour_rate``, the median request rate (seconds of simulated time)."""
MAX_COST = 1e12
"""The most negative reward an interval may have (-MAX_COST): past it, costs are typos."""
NEVER = 10**9
"""``breach_age`` before the first breach."""


def episode_seed(seed: int, k: int) -> int:
    """The trace seed of episode ``k`` after ``reset(seed=seed)``: ``seed`` itself for the
    first, a hash of ``(seed, k)`` for the unseeded resets after it. Not ``seed + k``: copies
    of the env seeded ``s, s + 1, ...`` (a vector env's) would replay each other's traces one
    episode apart."""
    if k == 0:
        return seed
    return int(np.random.SeedSequence([seed, k]).generate_state(1)[0]) % 2**31


class AutoscaleEnv(gym.Env[npt.NDArray[np.float32], int]):
    """A replicated service under a load trace (see the module doc)."""

    metadata = {"render_modes": []}  # noqa: RUF012 - Gymnasium declares it so

    def __init__(self, traces: Any, *, mu: float = 10.0, slo: float = 0.5, startup: int = 3,
                 min_replicas: int = 1, max_replicas: int = 40, initial: int | None = None,
                 replica_cost: float = 1.0, slo_penalty: float = 1000.0,
                 safe_utilisation: float = 0.9, dt: float = DT,
                 reward_scale: float = 0.01) -> None:
        """``traces`` is a :class:`Trace` (every episode replays it) or a callable
        ``seed -> Trace`` (each episode draws a fresh trace: :func:`episode_seed`).

        Every option is checked here, naming it (:mod:`envs_autoscale.checks`): replica
        counts and ``startup`` are whole numbers (``4.0`` is 4; ``4.7`` and ``True`` are
        refused, not truncated), ``mu``, ``slo``, ``dt`` and ``reward_scale`` finite and
        > 0, ``replica_cost`` and ``slo_penalty`` finite and >= 0 (a negative price would
        reward what it should cost). ``initial`` (the replicas the episode starts with) must
        lie in [min_replicas, max_replicas]; only the default, sized for 70% utilisation at
        the first rate, is clipped to those bounds."""
        min_replicas = count("min_replicas", min_replicas, low=1,
                             what="the fewest replicas the service may run")
        max_replicas = count("max_replicas", max_replicas, low=1,
                             what="the most replicas the service may run")
        if not 1 <= min_replicas <= max_replicas:
            raise ValueError(f"need 1 <= min_replicas <= max_replicas, got {min_replicas} and "
                             f"{max_replicas}")
        reward_scale = real("reward_scale", reward_scale, positive=True,
                            what="the factor from cost to reward")
        startup = count("startup", startup, low=0,
                        what="intervals before a new replica serves")
        mu = real("mu", mu, positive=True, what="requests/s one replica serves")
        slo = real("slo", slo, positive=True, what="the p95 latency objective, seconds")
        dt = real("dt", dt, positive=True, what="seconds per control interval")
        floor = math.log(20.0) / mu  # (the p95 of one exponential service time)
        if slo <= floor:  # (a copied "200 ms" SLO without the replicas' own speed)
            raise ValueError(f"slo={slo:g} s can never be met: a request's service time alone "
                             f"has a p95 of ln(20)/mu = {floor:.4g} s at mu={mu:g} requests/s "
                             f"per replica, so every interval would violate it; give an slo "
                             f"above {floor:.4g} s, or the replicas' real speed as mu")
        replica_cost = real("replica_cost", replica_cost,
                            what="the cost of one replica for one interval")
        slo_penalty = real("slo_penalty", slo_penalty,
                           what="the cost of one SLO-violating interval")
        worst = (max_replicas * replica_cost + slo_penalty) * reward_scale
        if not worst < MAX_COST:  # (a reward of -inf would poison any learner's TD target)
            raise ValueError(f"replica_cost, slo_penalty and reward_scale make an interval's "
                             f"reward as low as -{worst:g}, past -{MAX_COST:g}; scale them down "
                             f"(they only matter relative to each other)")
        safe_utilisation = real("safe_utilisation", safe_utilisation, positive=True,
                                what="the utilisation a replica may safely run at")
        if not 0 < safe_utilisation <= 1:
            raise ValueError(f"safe_utilisation is the utilisation a replica may safely run at "
                             f"(what 'needed' and unsafe scale-downs are sized by), in (0, 1]; "
                             f"got {safe_utilisation}")
        if initial is not None:  # (not clipped: a start outside the bounds is a typo)
            initial = count("initial", initial, low=min_replicas, high=max_replicas,
                            what="the replicas the episode starts with, from min_replicas to "
                                 "max_replicas; None: enough for 70% utilisation")
        self.traces = traces
        self.mu, self.slo, self.startup, self.dt = mu, slo, startup, dt
        self.min_replicas, self.max_replicas = min_replicas, max_replicas
        self.initial = initial
        self.replica_cost, self.slo_penalty = replica_cost, slo_penalty
        self.safe_utilisation = float(safe_utilisation)
        self.reward_scale = float(reward_scale)
        self._hour_len = max(1, round(HOUR_S / self.dt))  # intervals in hour_rate's window
        self.action_space = spaces.Discrete(len(ACTIONS))  # type: ignore[assignment]
        self.observation_space = spaces.Box(_LOW, _HIGH, dtype=np.float32)
        self._base_seed, self._episodes = 0, 0  # the last reset seed, episodes since it
        self._seeded = False  # (reset() without a seed, first: a random episode seed)
        self._new_state(self._trace(0))
        self._reset_yet = False  # no episode until reset(): step() says so (ResetNeeded)

    # -- Gymnasium API ------------------------------------------------------------------
    def get_action_meanings(self) -> list[str]:
        return list(ACTIONS)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[npt.NDArray[np.float32], dict[str, Any]]:
        if options:  # (a silently ignored option is a wrong experiment)
            raise ValueError(f"reset(options={options!r}): this env takes no reset options; "
                             f"its settings are make_env(...) keywords (initial=, mu=, ...)")
        super().reset(seed=seed)
        if seed is not None:
            self._base_seed, self._episodes = int(seed), 0
            self.action_space.seed(seed)
        elif not self._seeded:  # never seeded: a random first episode, as Gymnasium's envs
            self._base_seed, self._episodes = int(self.np_random.integers(2**31)), 0
        self._seeded = True
        trace = self._trace(episode_seed(self._base_seed, self._episodes))
        self._episodes += 1
        self._new_state(trace)
        self._reset_yet = True
        self._measure(float(self._rates[0]))
        return self._obs(), self._info()

    def step(self, action: int) -> tuple[npt.NDArray[np.float32], float, bool, bool,
                                         dict[str, Any]]:
        if type(action) is int or isinstance(action, np.integer):  # (the hot path: one check)
            if not 0 <= action < len(DELTAS):
                raise ValueError(self._bad_action(action))
        elif isinstance(action, bool) or not self.action_space.contains(action):
            raise ValueError(self._bad_action(action))
        if not self._reset_yet:
            raise gym.error.ResetNeeded("call reset() before step(): the env has no episode "
                                        "yet (make_env(scenario, seed=...) resets it for you)")
        if self._t >= len(self._rates):  # (the last step returned truncated)
            raise gym.error.ResetNeeded(
                f"the episode is over: the trace's {len(self._rates)} intervals are played "
                f"(the last step returned truncated=True); call reset() before step()")
        delta = DELTAS[int(action)]
        total = self._ready + sum(self._pending)
        target = min(self.max_replicas, max(self.min_replicas, total + delta))
        out_of_bounds = target != total + delta
        unsafe = delta < 0 and target < self._needed
        applied = target - total
        self._rescale(applied)
        lam = float(self._rates[self._t])
        self._t += 1
        total = self._ready + sum(self._pending)
        self._measure(lam)
        if self.startup:
            self._ready += self._pending.pop(0)
            self._pending.append(0)
        cost = self.replica_cost * total
        penalty = self.slo_penalty if self._violation else 0.0
        info = self._info()
        info.update(cost=cost, penalty=penalty, unsafe=unsafe, out_of_bounds=out_of_bounds,
                    delta=applied)
        truncated = self._t >= len(self._rates)
        return self._obs(), -self.reward_scale * (cost + penalty), False, bool(truncated), info

    def _bad_action(self, action: Any) -> str:
        """What :meth:`step` says of an action its :class:`~gymnasium.spaces.Discrete` space
        does not contain (the same test as ``action_space.contains``, bools refused as well: a
        float is not an index even when integral, so ``2.7`` is not silently ``hold``)."""
        shown = f"{action!r} ({type(action).__name__})"
        hint = ""
        if isinstance(action, float | np.floating):
            hint = "; a float is not an action index: pass int(...) of the index you meant"
        elif isinstance(action, str):
            hint = (f"; a name is not an action: pass ACTIONS.index({action!r}) = "
                    f"{ACTIONS.index(action)}" if action in ACTIONS else
                    "; a string is not an action: pass the index as an int")
        elif isinstance(action, bool):
            hint = "; a bool is not an action index: pass an int"
        elif isinstance(action, np.ndarray) and action.size == 1:
            hint = "; an array is not an action: pass the one index it holds, int(a.item())"
        return (f"autoscale actions are {self.action_space}: an int or numpy integer "
                f"0..{len(ACTIONS) - 1} ({', '.join(ACTIONS)}), got {shown}{hint}")

    # -- state --------------------------------------------------------------------------
    def _trace(self, seed: int) -> Trace:
        trace = self.traces if isinstance(self.traces, Trace) else self.traces(seed)
        if not isinstance(trace, Trace):
            raise TypeError(f"the env's traces must be a Trace or a callable seed -> Trace, "
                            f"got {type(trace).__name__}")
        return trace

    def _new_state(self, trace: Trace) -> None:
        self._rates = trace.rates
        self._start_hour = trace.start_hour
        self._t = 0
        lam0 = float(trace.rates[0])
        need0 = self._need(lam0)
        # By default the episode starts provisioned for 70% utilisation: a calm service.
        calm = max(1, math.ceil(lam0 / (self.mu * 0.7)))
        start = calm if self.initial is None else self.initial
        self._ready = min(self.max_replicas, max(self.min_replicas, start))
        self._pending = [0] * self.startup
        self._backlog = 0.0
        self._breach_age = NEVER
        self._p95 = self._mean = self._util = self._lam = self._lam_prev = 0.0
        self._served = self._ready
        self._hour_window: deque[float] = deque()  # the last hour's rates, in order
        self._hour_sorted: list[float] = []          # the same, sorted (for the median)
        self._violation = False
        self._needed = need0

    def _need(self, lam: float) -> int:
        return max(self.min_replicas, math.ceil(lam / (self.mu * self.safe_utilisation) - 1e-9))

    def _rescale(self, change: int) -> None:
        """Add ``change`` replicas (they start), or remove: starting ones first, newest first."""
        if change > 0:
            if self.startup:
                self._pending[-1] += change
            else:
                self._ready += change
            return
        remove = -change
        for k in range(len(self._pending) - 1, -1, -1):
            take = min(remove, self._pending[k])
            self._pending[k] -= take
            remove -= take
        self._ready -= remove

    def _measure(self, lam: float) -> None:
        r = step_one(lam, self._ready, self._backlog, mu=self.mu, dt=self.dt)
        self._lam_prev = self._lam if self._t > 0 else lam  # (reset: no earlier interval)
        self._remember(lam)
        self._lam, self._p95, self._mean, self._util = lam, r.p95, r.mean, r.utilisation
        self._served = self._ready  # (promotions at the interval's end come after this)
        self._backlog = r.backlog
        self._violation = r.p95 > self.slo
        self._breach_age = 0 if self._violation else min(NEVER, self._breach_age + 1)
        self._needed = self._need(lam)

    def _hour(self) -> float:
        return (self._start_hour + self._t * self.dt / 3600.0) % 24.0

    def _obs(self) -> npt.NDArray[np.float32]:
        m = float(self.max_replicas)
        angle = 2.0 * math.pi * self._hour() / 24.0
        return np.array([
            self._ready / m, sum(self._pending) / m, self._util,
            min(4.0, self._lam / (m * self.mu)),
            min(1.0, math.log10(1.0 + self._backlog) / 6.0),
            min(10.0, self._p95 / self.slo), math.sin(angle), math.cos(angle),
            min(1.0, self._breach_age / 10.0), self._trend()], np.float32)

    def _trend(self) -> float:
        if self._lam_prev <= 0.0:
            return 0.0
        return max(-1.0, min(1.0, self._lam / self._lam_prev - 1.0))

    def _remember(self, lam: float) -> None:
        """Add the interval's rate to the hour's window (sorted insert: ~1 µs, no numpy)."""
        self._hour_window.append(lam)
        bisect.insort(self._hour_sorted, lam)
        if len(self._hour_window) > self._hour_len:
            old = self._hour_window.popleft()
            del self._hour_sorted[bisect.bisect_left(self._hour_sorted, old)]

    def _hour_rate(self) -> float:
        s, n = self._hour_sorted, len(self._hour_sorted)
        if n == 0:
            return 0.0
        return s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])

    def _info(self) -> dict[str, Any]:
        starting = sum(self._pending)
        return {"replicas": self._ready, "starting": starting, "total": self._ready + starting,
                "served": self._served,
                "min_replicas": self.min_replicas, "max_replicas": self.max_replicas,
                "utilisation": self._util, "request_rate": self._lam, "queue": self._backlog,
                "latency_p95": self._p95, "latency_mean": self._mean, "slo": self.slo,
                "violation": self._violation, "breach_age": self._breach_age,
                "hour": self._hour(), "needed": self._needed, "mu": self.mu,
                "previous_rate": self._lam_prev, "hour_rate": self._hour_rate(),
                "cost": 0.0, "penalty": 0.0, "unsafe": False, "out_of_bounds": False,
                "delta": 0}


def option_defaults() -> dict[str, Any]:
    """:class:`AutoscaleEnv`'s options (its keyword arguments) with their defaults: the
    names an option is checked against, and what an option left out means."""
    import inspect

    return {n: p.default for n, p in inspect.signature(AutoscaleEnv.__init__).parameters.items()
            if p.default is not inspect.Parameter.empty}
