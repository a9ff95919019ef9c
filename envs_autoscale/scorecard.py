"""One table for any set of autoscaling policies: the scorecard behind ``knowfn scorecard``.

A policy is anything :func:`envs_autoscale.baselines.evaluate_policy` plays — a callable
``policy(obs, info) -> action`` — under a name. :func:`score` plays every policy on every
scenario for the same seeds (one episode each, the same traces for every policy) and returns
a :class:`Scorecard`: one row per (policy, scenario) — replica cost, SLO-violation % of the
intervals, scaling actions and constrain violations (the env's own accounting: actions that
were unsafe scale-downs or went past min/max, each counted once), per episode averaged over
the seeds — a summary row per policy (the mean over the scenarios), and, when the calibrated
HPA is among the policies, each row's cost relative to the calibrated HPA's on the same
scenario (the bar issue 18 sets: RLScale-Bench found a calibrated rule-based autoscaler
beat six deep-RL agents on cost).

This module knows policies by name only where they need no learning code:

* the baselines (:data:`BASELINES`): ``hpa`` (Kubernetes HPA at its default 80% target),
  ``hpa-calibrated`` (its target tuned by :func:`~envs_autoscale.baselines.calibrate_hpa` on
  the ``train-*`` scenarios, seeds :data:`CALIBRATION_SEEDS`, under the same env options;
  computed each time — about 4 s — so it can never be stale), ``static`` (sized for the
  training scenarios' peak at 70% utilisation) and ``step`` (step scaling);
* the rules alone (:func:`rules_policy`): a rule file's tutor, its advice else ``hold``.

A learned policy (a ``knowfn train`` run folder) needs the agent, which an env package never
imports (``tests/test_layers.py``): ``knowfn scorecard`` (:mod:`knowfn.commands.scorecard`)
loads it and passes it here as a plain :class:`Entry`.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from envs_autoscale import ACTIONS, DELTAS, EVAL, SCENARIOS, TRAIN, make_env_defaults
from envs_autoscale import baselines as b
from envs_autoscale.traces import DT, read_csv
from knowfn.errors import KnowfnError
from knowfn.suggest import did_you_mean

BASELINES: tuple[str, ...] = ("hpa", "hpa-calibrated", "static", "step")
"""The baselines :func:`baseline` builds by name."""
REFERENCE = "hpa-calibrated"
"""The policy every cost is compared with, when it is in the scorecard."""
GROUPS: dict[str, tuple[str, ...]] = {"held-out": EVAL, "train": TRAIN}
"""Scenario groups by name: the held-out ``eval-*`` scenarios and the ``train-*`` ones."""
CALIBRATION_SEEDS: tuple[int, ...] = (0, 1)
"""The seeds ``hpa-calibrated`` is tuned on (with the ``train-*`` scenarios), as
``bench/autoscale_baselines.py`` does."""
FORMATS: tuple[str, ...] = ("table", "markdown", "json", "csv")
HOLD = DELTAS.index(0)
_SUMMARY = "all (mean)"


@dataclass(frozen=True)
class Entry:
    """A policy to score: its name in the table, the callable, and one line saying what it is."""

    name: str
    policy: b.Policy
    description: str = ""


def scenario_names(spec: str | Iterable[str]) -> tuple[str, ...]:
    """The scenarios ``spec`` names: ``held-out`` (the ``eval-*`` ones), ``train``, or
    scenario names / CSV trace files, comma-separated (or an iterable of them). An unknown
    name is a :class:`~knowfn.errors.KnowfnError` with the closest known one."""
    items = [s.strip() for s in spec.split(",")] if isinstance(spec, str) else [
        str(s).strip() for s in spec]
    out: list[str] = []
    for item in items:
        if not item:
            continue
        if item in GROUPS:
            out.extend(GROUPS[item])
        elif item in SCENARIOS:
            out.append(item)
        elif item.lower().endswith(".csv"):
            if not Path(item).is_file():
                raise KnowfnError(f"--scenarios {item}: no such CSV trace file")
            read_csv(item)  # (read now, so a bad file is named before any policy plays)
            out.append(item)
        else:
            known = [*GROUPS, *SCENARIOS]
            raise KnowfnError(f"--scenarios: unknown scenario {item!r} (use held-out, train, "
                              f"or names from {', '.join(SCENARIOS)}, or a .csv trace file)"
                              f"{did_you_mean(item, known)}")
    if not out:
        raise KnowfnError("--scenarios: no scenario named; use held-out, train or a "
                          "comma-separated list of scenario names")
    return tuple(dict.fromkeys(out))  # (in order, once each)


def baseline_names(spec: str | Iterable[str]) -> tuple[str, ...]:
    """The baselines ``spec`` names (comma-separated, or ``none``); an unknown one is a
    :class:`~knowfn.errors.KnowfnError` with the closest known name."""
    items = [s.strip() for s in spec.split(",")] if isinstance(spec, str) else [
        str(s).strip() for s in spec]
    items = [s for s in items if s]
    if items == ["none"]:
        return ()
    if "none" in items:
        raise KnowfnError(f"--baselines: 'none' means no baseline and stands alone; got "
                          f"{','.join(items)!r}: drop 'none', or give it alone")
    for item in items:
        if item not in BASELINES:
            raise KnowfnError(f"--baselines: unknown baseline {item!r} (known: "
                              f"{', '.join(BASELINES)}, or none)"
                              f"{did_you_mean(item, BASELINES)}")
    return tuple(dict.fromkeys(items))


def baseline(name: str, *, env_options: Mapping[str, Any] | None = None,
             calibration_seeds: Iterable[int] = CALIBRATION_SEEDS,
             log: Callable[[str], None] | None = None) -> Entry:
    """The baseline ``name`` (one of :data:`BASELINES`) as an :class:`Entry`, built for
    the env options the scorecard plays under (``hpa-calibrated`` is tuned under them)."""
    opts = dict(env_options or {})
    if name == "hpa":
        hpa = b.HPA(window=b.window_for(opts.get("dt", DT)))
        return Entry(name, hpa, f"Kubernetes HPA, default target {hpa.target:.2f} "
                                f"(tolerance {hpa.tolerance:g}, {hpa.window}-interval "
                                f"scale-down stabilisation)")
    if name == "hpa-calibrated":
        seeds = list(calibration_seeds)
        if log is not None:
            log(f"calibrating HPA's target on {', '.join(TRAIN)} ({_seed_text(seeds)})")
        hpa, tables = b.calibrate_hpa(TRAIN, seeds, **opts)
        chosen = next(t for t in tables if t.policy == f"hpa@{hpa.target:.2f}")
        viol = float(np.mean([r.slo_violation_pct for r in chosen.rows]))
        how = (f"the cheapest with <= 1% SLO-violating intervals there ({viol:.2f}%)"
               if viol <= 1.0 else f"no target met <= 1% SLO-violating intervals there; "
                                   f"the one with the fewest ({viol:.2f}%)")
        return Entry(name, hpa, f"Kubernetes HPA, target {hpa.target:.2f} calibrated on "
                                f"train-* ({_seed_text(seeds)}): {how}")
    if name == "static":
        static = static_baseline(opts)
        return Entry(name, static, f"static {static.replicas} replicas (the train-* peak at "
                                   f"70% utilisation)")
    if name == "step":
        step = b.StepScaling()
        return Entry(name, step, f"step scaling on utilisation (up at >= "
                                 f"{min(t for t, _ in step.up):g}, down at <= "
                                 f"{max(t for t, _ in step.down):g}, cooldown "
                                 f"{step.cooldown} intervals)")
    baseline_names([name])  # raises with the closest name
    raise AssertionError(name)  # pragma: no cover - (baseline_names raised)


def static_baseline(env_options: Mapping[str, Any] | None = None) -> b.Static:
    """The static baseline: the training scenarios' peak rate (seed 0's traces, scaled as
    the env options scale them) served at 70% utilisation, within min/max replicas."""
    opts = {**make_env_defaults(), **(env_options or {})}
    peak = max(float(SCENARIOS[s].trace(0).rates.max()) for s in TRAIN) * float(opts["scale"])
    replicas = max(1, math.ceil(peak / (float(opts["mu"]) * 0.7)))
    lo, hi = int(opts["min_replicas"]), int(opts["max_replicas"])
    return b.Static(min(hi, max(lo, replicas)), name="static")


def rules_policy(source: str, *, seed: int = 0, name: str | None = None) -> Entry:
    """The rules alone: the tutor of ``source`` (a rule file, a shipped rule set's name or a
    module of knowledge functions) plays — its advised action, else ``hold`` where every guide
    abstains (the first allowed action if ``hold`` is forbidden). Advice is asked with
    ``record=False`` (an evaluation). The tutor must name the env's actions."""
    from knowfn.sources import load_knowledge

    knowledge = load_knowledge(source, what="--rules")
    tutor = knowledge.tutor(seed=seed)
    if tuple(tutor.actions) != ACTIONS:
        raise KnowfnError(f"--rules {source}: its actions are {', '.join(tutor.actions)}; "
                          f"the autoscale env's are {', '.join(ACTIONS)} (in this order): "
                          f"not autoscaling rules")

    def act(obs: Any, info: Mapping[str, Any]) -> int:
        advice = tutor.advise(obs, info, record=False)
        if advice.action is not None:
            return int(advice.action)
        return HOLD if advice.mask[HOLD] else int(np.flatnonzero(advice.mask)[0])

    label = name or f"rules:{Path(knowledge.name).stem}"
    return Entry(label, act, f"the rules of {knowledge.name} alone (advice, else hold)")


@dataclass(frozen=True)
class ScoreRow:
    """One policy on one scenario (or, with scenario ``all (mean)``, its summary)."""

    policy: str
    scenario: str
    cost: float
    """Replica cost per episode."""
    slo_violation_pct: float
    """Percent of intervals whose p95 latency exceeded the SLO."""
    scaling_actions: float
    """Actions that changed the replica count, per episode."""
    constrain_violations: float
    """Actions that were unsafe scale-downs or went past min/max replicas (each counted
    once), per episode."""
    reward: float
    """The env's return per episode: −(replica cost + SLO penalties) × reward_scale."""
    cost_vs_reference_pct: float | None = None
    """(cost − the calibrated HPA's) / the calibrated HPA's, in percent; None without it."""
    slo_vs_reference_pp: float | None = None
    """SLO-violation % − the calibrated HPA's, in percentage points; None without it."""

    @property
    def summary(self) -> bool:
        return self.scenario == _SUMMARY


@dataclass(frozen=True)
class Scorecard:
    """:func:`score`'s result: rows per (policy, scenario), then one summary row per policy."""

    rows: tuple[ScoreRow, ...]
    policies: tuple[Entry, ...]
    scenarios: tuple[str, ...]
    seeds: tuple[int, ...]
    env_options: Mapping[str, Any] = field(default_factory=dict)
    reference: str | None = None

    def row(self, policy: str, scenario: str = _SUMMARY) -> ScoreRow:
        """The row of ``policy`` on ``scenario`` (default: its summary row)."""
        for r in self.rows:
            if r.policy == policy and r.scenario == scenario:
                return r
        raise KeyError(f"no row for policy {policy!r} on {scenario!r}"
                       f"{did_you_mean(policy, [e.name for e in self.policies])}")

    def summaries(self) -> tuple[ScoreRow, ...]:
        return tuple(r for r in self.rows if r.summary)

    def to_records(self) -> list[dict[str, Any]]:
        return [asdict(r) for r in self.rows]

    def to_json(self) -> str:
        return json.dumps({
            "scenarios": list(self.scenarios), "seeds": list(self.seeds),
            "env_options": dict(self.env_options), "reference": self.reference,
            "policies": [{"name": e.name, "description": e.description}
                         for e in self.policies],
            "rows": self.to_records()}, indent=2) + "\n"

    def to_csv(self) -> str:
        out = io.StringIO()
        names = list(ScoreRow.__dataclass_fields__)
        writer = csv.DictWriter(out, fieldnames=names, lineterminator="\n")
        writer.writeheader()
        for rec in self.to_records():
            writer.writerow({k: "" if v is None else v for k, v in rec.items()})
        return out.getvalue()

    def _cells(self) -> tuple[list[str], list[list[str]], list[bool]]:
        head = ["policy", "scenario", "cost", "SLO viol %", "scaling actions",
                "constrain viol"]
        if self.reference is not None:
            head += ["cost vs ref", "SLO viol vs ref"]
        body, right = [], [False, False, True, True, True, True, True, True]
        for r in self.rows:
            cells = [r.policy, r.scenario, f"{r.cost:,.0f}", f"{r.slo_violation_pct:.2f}",
                     f"{r.scaling_actions:.1f}", f"{r.constrain_violations:.1f}"]
            if self.reference is not None:
                rel, pp = r.cost_vs_reference_pct, r.slo_vs_reference_pp
                cells.append("—" if rel is None else f"{rel:+.1f}%")
                cells.append("—" if pp is None else f"{pp:+.2f} pp")
            body.append(cells)
        return head, body, right[:len(head)]

    def _notes(self) -> list[str]:
        seeds = _seed_text(list(self.seeds))
        opts = ", ".join(f"{k}={v!r}" for k, v in sorted(self.env_options.items()))
        lines = [f"per episode, mean over {seeds}; constrain viol = actions that were unsafe "
                 f"scale-downs or past min/max replicas (each once)"
                 + (f"; env options: {opts}" if opts else "")]
        if self.reference is not None:
            lines.append(f"ref = {self.reference}: cost relative to its cost, SLO violations "
                         f"minus its (percentage points), on the same scenario")
        lines += [f"{e.name}: {e.description}" for e in self.policies if e.description]
        return lines

    def to_markdown(self) -> str:
        head, body, right = self._cells()
        lines = ["| " + " | ".join(head) + " |",
                 "|" + "|".join("---:" if r else "---" for r in right) + "|"]
        for cells, r in zip(body, self.rows, strict=True):
            shown = [f"**{c}**" if r.summary and c else c for c in cells]
            lines.append("| " + " | ".join(c.replace("|", "\\|") for c in shown) + " |")
        return "\n".join([*lines, "", *(f"- {n}" for n in self._notes())]) + "\n"

    def to_table(self) -> str:
        head, body, right = self._cells()
        widths = [max(len(row[i]) for row in [head, *body]) for i in range(len(head))]

        def line(cells: Sequence[str]) -> str:
            return "  ".join(c.rjust(w) if r else c.ljust(w)
                             for c, w, r in zip(cells, widths, right, strict=True)).rstrip()

        out = [line(head), line(["-" * w for w in widths])]
        previous = None
        for cells, r in zip(body, self.rows, strict=True):
            if previous is not None and previous.summary != r.summary:
                out.append(line(["-" * w for w in widths]))
            out.append(line(cells))
            previous = r
        return "\n".join([*out, "", *self._notes()]) + "\n"

    def format(self, fmt: str = "table") -> str:
        """The scorecard as ``table`` (aligned text), ``markdown``, ``json`` or ``csv``."""
        writers = {"table": self.to_table, "markdown": self.to_markdown,
                   "json": self.to_json, "csv": self.to_csv}
        if fmt not in writers:
            raise KnowfnError(f"--format: unknown format {fmt!r} (use {', '.join(FORMATS)})"
                              f"{did_you_mean(fmt, writers)}")
        return writers[fmt]()

    __str__ = to_table


def score(policies: Sequence[Entry], scenarios: Iterable[str], seeds: Iterable[int], *,
          env_options: Mapping[str, Any] | None = None, reference: str = REFERENCE,
          log: Callable[[str], None] | None = None) -> Scorecard:
    """Play every policy on every scenario × seed (one episode each, the same traces for
    every policy): a :class:`Scorecard`. ``reference``: the policy costs are compared with
    (when one of ``policies`` has that name)."""
    scenarios, seeds, opts = tuple(scenarios), tuple(int(s) for s in seeds), dict(
        env_options or {})
    if not policies:
        raise KnowfnError("nothing to score: name a run folder, --rules FILE or --baselines")
    if not seeds:
        raise KnowfnError("--seeds: at least one seed")
    if not scenarios:  # (else every summary row would be the mean of nothing: NaN)
        raise KnowfnError("--scenarios: no scenario to play on; name at least one (held-out, "
                          "train, scenario names or CSV trace files)")
    names = [e.name for e in policies]
    if len(set(names)) != len(names):
        twice = sorted({n for n in names if names.count(n) > 1})
        raise KnowfnError(f"two policies are both named {', '.join(map(repr, twice))}; give "
                          f"each its own name")
    tables = {}
    for e in policies:
        if log is not None:
            log(f"playing {e.name} on {len(scenarios)} scenario(s) x {len(seeds)} seed(s)")
        tables[e.name] = b.evaluate_policy(e.policy, scenarios, seeds, name=e.name, **opts)
    ref = tables.get(reference)
    rows: list[ScoreRow] = []
    for e in policies:
        for r in tables[e.name].rows:
            base = ref.row(r.scenario) if ref is not None else None
            rows.append(_row(e.name, r.scenario, r.cost, r.slo_violation_pct, r.scaling_actions,
                             r.constrain_violations, r.reward, base))
    summary = {name: _mean_row(table.rows) for name, table in tables.items()}
    for e in policies:
        cost, viol, scaled, bad, reward = summary[e.name]
        base = b.Row(_SUMMARY, *summary[ref.policy]) if ref is not None else None
        rows.append(_row(e.name, _SUMMARY, cost, viol, scaled, bad, reward, base))
    return Scorecard(tuple(rows), tuple(policies), scenarios, seeds, opts,
                     reference if ref is not None else None)


def _mean_row(rows: Sequence[b.Row]) -> tuple[float, float, float, float, float]:
    """The mean over scenarios of (cost, violation %, scaling actions, constrain violations,
    reward)."""
    return (float(np.mean([r.cost for r in rows])),
            float(np.mean([r.slo_violation_pct for r in rows])),
            float(np.mean([r.scaling_actions for r in rows])),
            float(np.mean([r.constrain_violations for r in rows])),
            float(np.mean([r.reward for r in rows])))


def _row(policy: str, scenario: str, cost: float, viol: float, scaled: float, bad: float,
         reward: float, base: b.Row | None) -> ScoreRow:
    rel = pp = None
    if base is not None:
        pp = viol - base.slo_violation_pct
        rel = 100.0 * (cost - base.cost) / base.cost if base.cost > 0 else None
    return ScoreRow(policy, scenario, cost, viol, scaled, bad, reward, rel, pp)


def _seed_text(seeds: Sequence[int]) -> str:
    """``seed 0``, ``seeds 0, 1``, ``seeds 0–4``."""
    if len(seeds) > 2 and list(seeds) == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"seeds {seeds[0]}–{seeds[-1]}"
    return ("seed " if len(seeds) == 1 else "seeds ") + ", ".join(str(s) for s in seeds)


__all__ = ["BASELINES", "CALIBRATION_SEEDS", "FORMATS", "GROUPS", "REFERENCE", "Entry",
           "ScoreRow", "Scorecard", "baseline", "baseline_names", "rules_policy",
           "scenario_names", "score", "static_baseline"]
