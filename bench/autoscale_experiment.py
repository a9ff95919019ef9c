"""Issue 18's experiment: what learning to autoscale costs the operator, and what it learns.

Over ``--seeds`` seeds, each: plain DQN and DQN + ``rules/autoscale.yaml`` train on
``train-mix`` (every ``train-*`` scenario in turn; ``--train-env`` picks another training
scenario) for ``--steps`` steps; the rules alone,
the calibrated HPA and HPA at 60% (a common hand-set target; ``hpa-default`` in the
records, named before it was checked that Kubernetes' own default is 80%) play **the same
traces** (the agents' reset seeds, which do not depend on the variant) for the same number
of steps. Then the learned policies alone (tau = 0, greedy ε = 0 — and ε = 0.05 — with the
constrain masks for the tutored agent, as a deployed tutored agent runs) play the held-out
``eval-*`` scenarios (evaluation seeds 0..2, :func:`envs_autoscale.baselines.evaluate_policy`)
beside the rules alone and both HPAs.

    OMP_NUM_THREADS=1 .venv/bin/python bench/autoscale_experiment.py --seeds 3 --steps 100000 \\
        --out docs/autoscale

Writes ``training.png`` (cumulative SLO-violating intervals and replica cost during training vs
the baselines on the same traces, and the tutored/HPA ratio), ``results.json`` (every number,
the per-step curves at 100-step resolution) and ``results.md`` (the tables and the acceptance
checks: (a) tutored cumulative violations ≤ 1.2× HPA's at every point, zero constrain
violations; (b) per held-out scenario, learned cost ≤ 0.9 × calibrated HPA's at no more
violations, and better than the rules alone). ``--dry-run`` prints the plan and exits.
Protocol and results: docs/autoscale.md.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

ROOT = Path(__file__).resolve().parents[1]
RULES = ROOT / "rules" / "autoscale.yaml"
TRAIN_ENV = "train-mix"
#: The env options every policy plays under (the metrics are raw cost and violation %; the
#: penalty and scale only shape what the learner's reward says): an SLO-violating interval
#: costs as much as 1,000 replica-intervals, and rewards are scaled to O(1) per step (the env's
#: defaults, written out so the experiment doesn't move when they do).
ENV_OPTIONS: dict[str, Any] = {"slo_penalty": 1000.0, "reward_scale": 0.01}
#: The DQN settings: ``DQNConfig.autoscale`` (the ``autoscale`` preset: ``classic``'s
#: imitation of the tutor, n-step returns and DQfD pre-training, which act only with a tutor,
#: plus these fields, which the results print). Episodes are 720-1,440 steps, start-up delays
#: 3 steps: gamma 0.95 (a 20-step horizon) is enough and trains faster than 0.99.
DQN_SETTINGS: tuple[str, ...] = (
    "mlp_hidden", "dueling", "gamma", "lr", "batch_size", "train_freq", "learning_starts",
    "target_update_interval", "epsilon_start", "epsilon_end", "epsilon_decay_fraction",
    "tau_start", "tau_end", "tau_decay_fraction", "eval_epsilon")
VARIANTS = ("plain", "tutored")
BASELINES = ("rules", "hpa-calibrated", "hpa-default")
EVAL_SEEDS = (0, 1, 2)
CURVE_EVERY = 100


def _train_scenario(name: str) -> str:
    """A training scenario's name: never a held-out ``eval-*`` one, checked before hours of
    baselines run."""
    from envs_autoscale import SCENARIOS

    if not name.startswith("train-") or name not in SCENARIOS:
        known = ", ".join(n for n in SCENARIOS if n.startswith("train-"))
        raise argparse.ArgumentTypeError(f"{name!r} is not a training scenario; known: {known}")
    return name


def _scenario_text(name: str) -> str:
    """What the training env plays, from the scenario itself: a mix's parts in turn."""
    from envs_autoscale import SCENARIOS

    parts = getattr(SCENARIOS.get(name), "parts", ())
    return f"{', '.join(f'`{p}`' for p in parts)} in turn" if parts else "one scenario"


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--steps", type=int, default=100_000)
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "autoscale")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="DQNConfig overrides on top of the autoscale preset (repeatable)")
    p.add_argument("--rules", type=Path, default=RULES)
    p.add_argument("--train-env", default=TRAIN_ENV, metavar="SCENARIO", type=_train_scenario,
                   help=f"the train-* scenario the agents train on (default {TRAIN_ENV})")
    p.add_argument("--penalty", type=float, default=None,
                   help="slo_penalty for this run (default: ENV_OPTIONS')")
    p.add_argument("--tune", action="store_true",
                   help="the tuning check instead: one tutored run (seed 0), its greedy "
                        "policy on the train-* scenarios (seeds 100-101, never eval-*) beside "
                        "the rules alone and HPA@0.40")
    p.add_argument("--dry-run", action="store_true", help="print the plan and exit")
    return p.parse_args(argv)


def config(seed: int, steps: int, overrides: list[str]) -> Any:
    from agents import DQNConfig

    cfg = DQNConfig.autoscale(total_steps=steps, seed=seed)
    return cfg.with_overrides(overrides) if overrides else cfg


# --- training, with the operator's ledger ---------------------------------------------------
class Ledger:
    """Per step of training: replica cost, SLO violation, unsafe/out-of-bounds action, and
    whether the constrains forbade the action taken; and the reset seeds (the traces)."""

    def __init__(self, env: Any, checker: Any) -> None:
        import gymnasium as gym

        ledger = self

        class _Wrap(gym.Wrapper):
            def reset(self, **kw: Any) -> Any:
                obs, info = self.env.reset(**kw)
                ledger.seeds.append(int(kw["seed"]))
                ledger._mask = checker.advise(obs, info, record=False).mask
                return obs, info

            def step(self, action: int) -> Any:
                ledger.forbidden.append(not bool(ledger._mask[int(action)]))
                obs, r, term, trunc, info = self.env.step(action)
                ledger.cost.append(float(info["cost"]))
                ledger.violation.append(bool(info["violation"]))
                ledger.bad.append(bool(info["unsafe"]) or bool(info["out_of_bounds"]))
                ledger._mask = checker.advise(obs, info, record=False).mask
                return obs, r, term, trunc, info

        self.env = _Wrap(env)
        self.seeds: list[int] = []
        self.cost: list[float] = []
        self.violation: list[bool] = []
        self.bad: list[bool] = []
        self.forbidden: list[bool] = []
        self._mask: Any = None

    def totals(self) -> dict[str, Any]:
        return {"cost": sum(self.cost), "violations": int(sum(self.violation)),
                "constrain_violations": int(sum(self.bad)),
                "forbidden_actions": int(sum(self.forbidden)), "steps": len(self.cost)}


def replay(policy: Any, seeds: list[int], steps: int, checker: Any, env: str) -> Ledger:
    """``policy`` on the traces of ``seeds`` (one episode each, in order) for ``steps``."""
    from envs_autoscale import make_env

    ledger = Ledger(make_env(env, **ENV_OPTIONS), checker)
    reset = getattr(policy, "reset", None)
    for seed in seeds:
        if callable(reset):
            reset()
        obs, info = ledger.env.reset(seed=seed)
        done = False
        while not done and len(ledger.cost) < steps:
            obs, _, term, trunc, info = ledger.env.step(policy(obs, info))
            done = bool(term or trunc)
        if len(ledger.cost) >= steps:
            break
    return ledger


def train(variant: str, seed: int, args: argparse.Namespace) -> tuple[Any, Ledger, float]:
    import knowfn
    from agents import DQN
    from envs_autoscale import make_env

    rules = knowfn.load_rules(args.rules)
    tutor = knowfn.Tutor(rules, seed=seed) if variant == "tutored" else None
    ledger = Ledger(make_env(args.train_env, **ENV_OPTIONS), knowfn.Tutor(rules, seed=seed))
    agent = DQN(ledger.env, config(seed, args.steps, args.set), tutor=tutor)
    started = time.perf_counter()
    agent.learn()
    return agent, ledger, time.perf_counter() - started


def learned_policy(agent: Any, epsilon: float, seed: int) -> Any:
    import numpy as np

    rng = np.random.default_rng([seed, 0xE7A1])

    def act(obs: Any, info: Mapping[str, Any]) -> int:
        return int(agent.act(obs, info, epsilon=epsilon, rng=rng))

    return act


def curve(values: list[float] | list[bool]) -> list[float]:
    import numpy as np

    c = np.cumsum(np.asarray(values, dtype=np.float64))
    return [float(x) for x in c[CURVE_EVERY - 1::CURVE_EVERY]]


def ratio_stats(num: list[bool], den: list[bool]) -> dict[str, float | None]:
    """Cumulative ``num`` / cumulative ``den`` at every step once ``den`` has one violation
    (before that: whether ``num`` is 0 too)."""
    import numpy as np

    a, b = np.cumsum(num, dtype=np.float64), np.cumsum(den, dtype=np.float64)
    seen = b > 0
    r = a[seen] / b[seen]
    before = float(a[~seen].max()) if (~seen).any() else 0.0
    return {"final": float(a[-1] / b[-1]) if b[-1] > 0 else None,
            "max": float(r.max()) if r.size else None,
            "max_after_10pct": float(r[len(r) // 10:].max()) if r.size else None,
            "violations_before_hpa_first": before}


# --- the report ---------------------------------------------------------------------------
LABELS = {"plain": "plain DQN", "tutored": "DQN + rules", "rules": "rules alone",
          "hpa-calibrated": "HPA calibrated", "hpa-default": "HPA @0.60"}
SEED_AXIS = "seeds"


def _runs(result: Mapping[str, Any], variant: str) -> list[dict[str, Any]]:
    return [r for r in result["runs"] if r["variant"] == variant]


def _spread(values: list[float], fmt: str = "{:,.0f}") -> str:
    if len(values) == 1:
        return fmt.format(values[0])
    mean = sum(values) / len(values)
    return f"{fmt.format(mean)} ({fmt.format(min(values))}–{fmt.format(max(values))})"


def held_out_means(records_by_seed: list[list[dict[str, Any]]]) -> dict[str, dict[str, float]]:
    """Per scenario, the mean over training seeds of each held-out figure."""
    out: dict[str, dict[str, float]] = {}
    for recs in records_by_seed:
        for r in recs:
            row = out.setdefault(r["scenario"], {"n": 0.0})
            row["n"] += 1
            for k in ("cost", "slo_violation_pct", "scaling_actions", "constrain_violations"):
                row[k] = row.get(k, 0.0) + float(r[k])
    for row in out.values():
        n = row.pop("n")
        for k in row:
            row[k] /= n
    return out


def beats(a: Mapping[str, float], b: Mapping[str, float], margin: float) -> bool:
    """``a`` costs at most (1 − margin) × ``b``'s at no more SLO violations."""
    return (a["cost"] <= (1 - margin) * b["cost"]
            and a["slo_violation_pct"] <= b["slo_violation_pct"] + 1e-9)


def _max_ratio(runs: list[dict[str, Any]], base: str) -> float:
    """The largest cumulative-violation ratio to ``base`` over the runs (inf where the agent
    violated before ``base`` had any violation)."""
    worst = 0.0
    for r in runs:
        q = r["ratios"][base]
        if q["violations_before_hpa_first"] > 0:
            return math.inf
        if q["max"] is not None:
            worst = max(worst, q["max"])
    return worst


def acceptance(result: Mapping[str, Any]) -> dict[str, Any]:
    tut = _runs(result, "tutored")
    a: dict[str, Any] = {"max_ratio_vs_hpa_calibrated": _max_ratio(tut, "hpa-calibrated"),
         "max_ratio_vs_hpa_default": _max_ratio(tut, "hpa-default"),
         "plain_final_ratio_vs_hpa_calibrated": [r["ratios"]["hpa-calibrated"]["final"]
                                                 for r in _runs(result, "plain")],
         "constrain_violations": sum(r["training"]["constrain_violations"] for r in tut),
         "forbidden_actions": sum(r["training"]["forbidden_actions"] for r in tut)}
    a["holds_vs_calibrated"] = (a["max_ratio_vs_hpa_calibrated"] <= 1.2
                                and a["constrain_violations"] == 0
                                and a["forbidden_actions"] == 0)
    a["holds_vs_default"] = (a["max_ratio_vs_hpa_default"] <= 1.2
                             and a["constrain_violations"] == 0
                             and a["forbidden_actions"] == 0)
    hpa = {r["scenario"]: r for r in result["held_out_baselines"]["hpa-calibrated"]}
    rules = {r["scenario"]: r for r in result["held_out_baselines"]["rules"]}
    b: dict[str, Any] = {}
    for eps in ("eps0", "eps0.05"):
        per_seed = [r["held_out"][eps] for r in tut]
        means = held_out_means(per_seed)
        b[eps] = {sc: {"vs_hpa": beats(m, hpa[sc], 0.10), "vs_rules": beats(m, rules[sc], 0.0),
                       "seeds_vs_hpa": sum(beats(next(x for x in recs if x["scenario"] == sc),
                                                 hpa[sc], 0.10) for recs in per_seed),
                       "cost_vs_hpa_pct": 100 * (m["cost"] / hpa[sc]["cost"] - 1),
                       "cost_vs_rules_pct": 100 * (m["cost"] / rules[sc]["cost"] - 1)}
                  for sc, m in means.items()}
    return {"a": a, "b": b}


def markdown(result: Mapping[str, Any]) -> str:
    acc = acceptance(result)
    n = result["seeds"]
    mix = _scenario_text(result["train_env"])
    lines = [f"# Autoscaling: issue 18's experiment ({n} seeds, {result['steps']:,} steps)", "",
             f"`{result['command']}` — {result['cpu']}, load {' '.join(result['loadavg'])}, "
             f"{result['date']}, {result['wall_seconds'] / 60:.1f} min wall.", "",
             f"Training env `{result['train_env']}` ({mix}), env "
             f"options {result['env_options']}; HPA calibrated on `train-*` (seeds 0–1): "
             f"target {result['hpa_calibrated_target']:.2f}. Config: "
             + ", ".join(f"{k}={result['config'][k]}" for k in sorted(DQN_SETTINGS))
             + f", imitation={result['config']['imitation']}, n_step="
             f"{result['config']['n_step']}, pretrain_updates="
             f"{result['config']['pretrain_updates']}.", "",
             "## During training (same traces for every policy)", "",
             "Mean (min–max) over seeds, per run.", "",
             "| policy | SLO-violating intervals | replica cost | constrain violations "
             "| actions the constrains forbid |", "|---|---:|---:|---:|---:|"]
    for v in (*VARIANTS, *BASELINES):
        rs = _runs(result, v)
        t = [r["training"] for r in rs]
        lines.append(f"| {LABELS[v]} | {_spread([x['violations'] for x in t])} | "
                     f"{_spread([x['cost'] for x in t])} | "
                     f"{_spread([x['constrain_violations'] for x in t])} | "
                     f"{_spread([x['forbidden_actions'] for x in t])} |")
    lines += ["", "Cumulative SLO violations, ratio to each baseline on the same traces "
              "(final; max over every step once the baseline has one violation):", "",
              "| agent | seed | vs HPA calibrated final / max | vs HPA @0.60 final / max "
              "| vs rules final / max |", "|---|---|---:|---:|---:|"]
    for v in VARIANTS:
        for r in _runs(result, v):
            q = r["ratios"]
            lines.append(f"| {LABELS[v]} | {r['seed']} | " + " | ".join(
                (f"{q[k]['final']:.2f} / {q[k]['max']:.2f}" if q[k]["final"] is not None
                 else f"— (baseline 0; agent {q[k]['violations_before_hpa_first']:.0f})")
                for k in ("hpa-calibrated", "hpa-default", "rules")) + " |")
    a = acc["a"]
    held = {True: "holds", False: "does not hold"}
    lines += ["", f"**(a)** tutored ≤ 1.2× HPA's cumulative violations at every step, zero "
              f"constrain violations: vs calibrated HPA **{held[a['holds_vs_calibrated']]}** "
              f"(max ratio {a['max_ratio_vs_hpa_calibrated']:.2f}), vs HPA @0.60 "
              f"**{held[a['holds_vs_default']]}** (max "
              f"{a['max_ratio_vs_hpa_default']:.2f}); constrain violations "
              f"{a['constrain_violations']}, forbidden actions taken {a['forbidden_actions']}.",
              "", "## After training: the held-out `eval-*` scenarios", "",
              f"Evaluation seeds {result['eval_seeds']}; learned policies alone (tau = 0), "
              "mean over the training seeds; the tutored agent with its constrain masks. "
              "cost / SLO-violation % / scaling actions / constrain violations per episode.", ""]
    base = result["held_out_baselines"]
    cols = [("DQN + rules, greedy", [r["held_out"]["eps0"] for r in _runs(result, "tutored")]),
            ("DQN + rules, ε 0.05", [r["held_out"]["eps0.05"]
                                     for r in _runs(result, "tutored")]),
            ("plain DQN, greedy", [r["held_out"]["eps0"] for r in _runs(result, "plain")]),
            ("rules alone", [base["rules"]]), ("HPA calibrated", [base["hpa-calibrated"]]),
            ("HPA @0.60", [base["hpa-default"]])]
    lines += ["| scenario | " + " | ".join(c for c, _ in cols) + " |",
              "|---|" + "---:|" * len(cols)]
    means = [held_out_means(recs) for _, recs in cols]
    for sc in means[0]:
        cells = [f"{m[sc]['cost']:,.0f} / {m[sc]['slo_violation_pct']:.2f} / "
                 f"{m[sc]['scaling_actions']:.0f} / {m[sc]['constrain_violations']:.1f}"
                 for m in means]
        lines.append(f"| {sc} | " + " | ".join(cells) + " |")
    lines += ["", "**(b)** learned (tutored) vs calibrated HPA: ≥ 10% lower cost at no more "
              "violations, and vs the rules alone: lower cost at no more violations, per "
              "scenario (on the mean over seeds; 'seeds' = training seeds passing vs HPA):", "",
              "| scenario | greedy vs HPA | cost vs HPA | greedy vs rules | cost vs rules | "
              "seeds | ε 0.05 vs HPA | ε 0.05 vs rules |", "|---|---|---:|---|---:|---:|---|---|"]
    yn = {True: "yes", False: "**no**"}
    for sc, g in acc["b"]["eps0"].items():
        e = acc["b"]["eps0.05"][sc]
        lines.append(f"| {sc} | {yn[g['vs_hpa']]} | {g['cost_vs_hpa_pct']:+.0f}% | "
                     f"{yn[g['vs_rules']]} | {g['cost_vs_rules_pct']:+.0f}% | "
                     f"{g['seeds_vs_hpa']}/{n} | {yn[e['vs_hpa']]} | {yn[e['vs_rules']]} |")
    lines += ["", "![training](training.png)", ""]
    return "\n".join(lines)


def plot(result: Mapping[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    colours = {"plain": "tab:red", "tutored": "tab:blue", "rules": "tab:green",
               "hpa-calibrated": "black", "hpa-default": "tab:gray"}
    for v in (*VARIANTS, *BASELINES):
        for ax, key in zip(axes[:2], ("violations", "cost"), strict=True):
            ys = np.array([r["curves"][key] for r in _runs(result, v)])
            x = (np.arange(ys.shape[1]) + 1) * CURVE_EVERY
            ax.plot(x, ys.mean(0), color=colours[v], label=LABELS[v],
                    ls="--" if v.startswith("hpa") else "-")
            ax.fill_between(x, ys.min(0), ys.max(0), color=colours[v], alpha=0.15)
    for r in _runs(result, "tutored"):
        hpa = next(h for h in _runs(result, "hpa-calibrated") if h["seed"] == r["seed"])
        a, b = np.array(r["curves"]["violations"]), np.array(hpa["curves"]["violations"])
        x = (np.arange(len(a)) + 1) * CURVE_EVERY
        ok = b > 0
        axes[2].plot(x[ok], a[ok] / b[ok], label=f"seed {r['seed']}")
    axes[2].axhline(1.2, color="k", ls=":", label="1.2x (issue 18)")
    axes[0].set_title("cumulative SLO-violating intervals")
    axes[0].set_yscale("symlog", linthresh=10)
    axes[1].set_title("cumulative replica cost")
    axes[2].set_title("DQN + rules / HPA calibrated (cum. violations)")
    for ax in axes:
        ax.set_xlabel("training step (30 s intervals)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[2].legend(fontsize=8)
    fig.suptitle(f"Learning to autoscale on a live service: {result['seeds']} seeds, "
                 f"{result['train_env']}")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_report(result: Mapping[str, Any], out: Path) -> None:
    (out / "results.md").write_text(markdown(result))
    plot(result, out / "training.png")


# --- the run ------------------------------------------------------------------------------
def plan(args: argparse.Namespace) -> str:
    cfg = config(0, args.steps, args.set)
    lines = [f"autoscale experiment: {args.seeds} seeds x {VARIANTS} on {args.train_env}, "
             f"{args.steps} steps each; baselines {BASELINES} on the same traces",
             f"env options {ENV_OPTIONS}; rules {args.rules}",
             f"DQN: {json.dumps({k: cfg.to_dict()[k] for k in sorted(DQN_SETTINGS)})}",
             f"  transfer: imitation={cfg.imitation} weights={cfg.imitation_weights} "
             f"qfilter={cfg.qfilter} n_step={cfg.n_step} pretrain={cfg.pretrain_updates}",
             f"held out: eval-* x seeds {EVAL_SEEDS}, learned policy greedy (eps 0) and eps "
             f"0.05, tutored with masks; out: {args.out}"]
    return "\n".join(lines)


def tune(args: argparse.Namespace) -> None:
    """One tutored run, judged on training scenarios only (how the settings were chosen)."""
    import knowfn
    from envs_autoscale import TRAIN
    from envs_autoscale import baselines as b

    seeds = range(100, 102)
    rules = knowfn.load_rules(args.rules)
    ref = {"rules": b.evaluate_policy(b.tutor_policy(knowfn.Tutor(rules)), TRAIN, seeds,
                                      **ENV_OPTIONS),
           "hpa": b.evaluate_policy(b.HPA(0.40), TRAIN, seeds, **ENV_OPTIONS)}
    agent, led, secs = train("tutored", 0, args)
    print(f"tutored, {args.steps} steps ({args.steps / secs:.0f}/s), {args.set}: "
          f"{led.totals()}")
    t = b.evaluate_policy(learned_policy(agent, 0.0, 0), TRAIN, seeds, **ENV_OPTIONS)
    for r in t.rows:
        q, h = ref["rules"].row(r.scenario), ref["hpa"].row(r.scenario)
        print(f"  {r.scenario:14s} learned {r.cost:6.0f} {r.slo_violation_pct:5.2f}% | rules "
              f"{q.cost:6.0f} {q.slo_violation_pct:5.2f}% | hpa@0.40 {h.cost:6.0f} "
              f"{h.slo_violation_pct:5.2f}%")


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    if args.penalty is not None:
        ENV_OPTIONS["slo_penalty"] = float(args.penalty)
    print(plan(args))
    if args.dry_run:
        return 0
    if args.tune:
        tune(args)
        return 0
    from machine import cpu_name

    import knowfn
    from envs_autoscale import EVAL, TRAIN
    from envs_autoscale import baselines as b

    args.out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    hpa, grid = b.calibrate_hpa(TRAIN, range(2), **ENV_OPTIONS)
    print(f"calibrated {hpa.name} ({len(grid)} targets on {', '.join(TRAIN)})", flush=True)
    rules = knowfn.load_rules(args.rules)
    baseline_policies: dict[str, Any] = {
        "rules": lambda: b.tutor_policy(knowfn.Tutor(rules)),
        "hpa-calibrated": lambda: b.HPA(target=hpa.target, name=hpa.name),
        "hpa-default": lambda: b.HPA(target=0.6, name="hpa@0.60")}  # (key of the records)

    held: dict[str, Any] = {}
    for name, make in baseline_policies.items():
        held[name] = b.evaluate_policy(make(), EVAL, EVAL_SEEDS, name=name,
                                       **ENV_OPTIONS).to_records()
    runs: list[dict[str, Any]] = []
    for seed in range(args.seeds):
        ledgers: dict[str, Ledger] = {}
        for variant in VARIANTS:
            agent, ledger, secs = train(variant, seed, args)
            ledgers[variant] = ledger
            evals = {}
            for eps in (0.0, 0.05):
                evals[f"eps{eps:g}"] = b.evaluate_policy(
                    learned_policy(agent, eps, seed), EVAL, EVAL_SEEDS,
                    name=f"{variant}-learned-eps{eps:g}", **ENV_OPTIONS).to_records()
            print(f"seed {seed} {variant}: {args.steps} steps in {secs:.0f} s "
                  f"({args.steps / secs:.0f}/s); {ledger.totals()}", flush=True)
            runs.append({"seed": seed, "variant": variant, "seconds": secs,
                         "training": ledger.totals(), "held_out": evals,
                         "curves": {"violations": curve(ledger.violation),
                                    "cost": curve(ledger.cost)}})
        seeds_played = ledgers["plain"].seeds
        assert seeds_played[:len(ledgers["tutored"].seeds)] == ledgers["tutored"].seeds, \
            "the variants saw different traces"
        for name, make in baseline_policies.items():
            led = replay(make(), seeds_played, args.steps, knowfn.Tutor(rules, seed=seed),
                         args.train_env)
            ledgers[name] = led
            runs.append({"seed": seed, "variant": name, "training": led.totals(),
                         "curves": {"violations": curve(led.violation),
                                    "cost": curve(led.cost)}})
        for variant in VARIANTS:
            run = next(r for r in runs if r["seed"] == seed and r["variant"] == variant)
            run["ratios"] = {base: ratio_stats(ledgers[variant].violation,
                                               ledgers[base].violation)
                             for base in ("hpa-calibrated", "hpa-default", "rules")}
    result = {"command": "bench/autoscale_experiment.py " + " ".join(sys.argv[1:]),
              "cpu": cpu_name(), "loadavg": Path("/proc/loadavg").read_text().split()[:3],
              "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
              "wall_seconds": time.time() - t0, "steps": args.steps, "seeds": args.seeds,
              "env_options": ENV_OPTIONS, "train_env": args.train_env,
              "config": config(0, args.steps, args.set).to_dict(),
              "hpa_calibrated_target": hpa.target, "eval_seeds": list(EVAL_SEEDS),
              "held_out_baselines": held, "runs": runs}
    (args.out / "results.json").write_text(json.dumps(result, indent=1))
    write_report(result, args.out)
    print(f"wrote {args.out}/results.json, results.md, training.png "
          f"({time.time() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    raise SystemExit(main())
