"""The tutor: a weighted ensemble of guides, masked by the AND of constrains.

``Tutor.advise`` is on the agent's hot path (once per environment step), so everything that
can be decided once — which features exist, their order, which slots each function reads,
the one-hot vote vectors — is decided in ``__init__``; advising a state is then a flat loop
over precompiled callers. Votes are combined as ``Σ_g weight_g · vote_g`` where ``vote_g``
is the guide's normalised vote (it sums to 1, so spreading a vote over several actions
never buys a guide more influence) and ``weight_g`` its effective weight (prior × learned
accuracy factor, see :mod:`knowfn.accuracy`).

Choosing the action: the best *allowed* action with a positive combined weight; ties are
broken by a seeded RNG (deterministic under ``seed``). When every voted action is
forbidden, the advice's action is ``None`` (the agent then acts on its own, within the
mask) rather than an allowed action no guide asked for.
"""

from __future__ import annotations

import math
import operator
import random
import warnings
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from knowfn.accuracy import AccuracyTracker
from knowfn.analysis import FEATURE, VoteLog
from knowfn.core import Feature, Kind, KnowledgeFunction
from knowfn.errors import KnowfnWarning, KnowledgeFault, ResolutionError, Undefined
from knowfn.protocol import ABSTAIN, FAULT, UNDEFINED, Advice
from knowfn.registry import Registry, default_registry
from knowfn.report import AccuracyReport
from knowfn.resolve import build_plan, fast_caller
from knowfn.votes import BadReturn, constrain_forbidden, guide_vote

STATE_VERSION = 2


def _tutor_actions(fns: Sequence[KnowledgeFunction], given: Sequence[str] | None,
                   carried: Sequence[str] | None) -> tuple[str, ...]:
    declared = [(f, f.actions) for f in fns if f.actions is not None]
    if isinstance(given, str):
        raise ResolutionError(f"actions must be a list of names, got the string {given!r}; "
                              f"write actions=[{given!r}, ...]")
    if given is not None:
        actions = tuple(given)
    elif carried is not None:
        actions = tuple(carried)
    elif declared:
        actions = declared[0][1] or ()
    else:
        raise ResolutionError("no function declares its actions; pass actions=[...] to the "
                              "Tutor (e.g. the env's action names)")
    if not actions or len(set(actions)) != len(actions):
        raise ResolutionError(f"actions must be non-empty and unique, got {list(actions)}")
    for f, acts in declared:
        if acts != actions:
            raise ResolutionError(
                f"{f.kind} {f.name!r} ({f.source or '?'}) was written for actions "
                f"{list(acts or ())}, but the tutor's actions are {list(actions)}; "
                f"declare the same actions, in the same order"
            )
    return actions


class Tutor:
    """Combine knowledge functions into advice; learn their accuracy from the agent.

    ``functions`` may mix decorated Python functions and rules loaded from YAML (a RuleSet
    brings its actions). ``features`` are Feature objects the functions read (also looked up
    in the functions' carried features, in ``registry`` — the default registry unless given —
    and in the module a Python function was defined in). ``strict=True`` raises
    :class:`KnowledgeFault` instead of counting faults. ``half_life`` (feedback steps) and
    ``prior_strength`` (pseudo-observations) tune the accuracy tracker.
    """

    def __init__(
        self,
        functions: Iterable[KnowledgeFunction],
        *,
        actions: Sequence[str] | None = None,
        features: Iterable[Feature] = (),
        registry: Registry | None = None,
        seed: int = 0,
        strict: bool = False,
        half_life: float = 50_000.0,
        prior_strength: float = 20.0,
    ):
        fns = list(functions)
        for f in fns:
            if not isinstance(f, KnowledgeFunction):
                raise ResolutionError(f"Tutor takes knowledge functions (decorated with "
                                      f"@knowfn.guide/@knowfn.constrain, or loaded rules), "
                                      f"got {f!r}")
        seen: dict[str, KnowledgeFunction] = {}
        for f in fns:
            if f.name in seen:
                raise ResolutionError(f"two functions are called {f.name!r}: at "
                                      f"{seen[f.name].source or '?'} and at {f.source or '?'}; "
                                      f"rename one")
            seen[f.name] = f
        if not fns:
            raise ResolutionError("a Tutor needs at least one guide or constrain function")
        self._functions = tuple(fns)
        self._options: dict[str, Any] = dict(
            actions=actions, features=tuple(features), registry=registry, seed=seed,
            strict=strict, half_life=half_life, prior_strength=prior_strength)
        self._actions = _tutor_actions(fns, actions, getattr(functions, "actions", None))
        n = len(self._actions)
        self._index = {a: i for i, a in enumerate(self._actions)}
        self._onehot = [tuple(1.0 if j == i else 0.0 for j in range(n)) for i in range(n)]
        reg = registry if registry is not None else default_registry
        plan = build_plan(fns, self._options["features"], reg.features())
        # What a rebuilt copy (unpickling) needs, whatever this process had: the actions and
        # every feature the plan found (in a registry or a module that may not be there).
        self._options.update(actions=self._actions, features=tuple(
            s.feature for s in plan.features if s.feature is not None))
        self._feature_steps = [(s.name, fast_caller(s)) for s in plan.features]
        self._blank = [None] * len(plan.features)
        self._calls = [(f.name, f.kind is Kind.GUIDE, fast_caller(s))
                       for f, s in zip(fns, plan.functions, strict=True)]
        self._guide_pos = {f.name: i for i, f in enumerate(fns) if f.is_guide}
        self._w = [f.weight if f.is_guide else 0.0 for f in fns]
        self.strict = strict
        self._rng = random.Random(seed)
        self._eval_rng = random.Random(seed)
        self._tracker = AccuracyTracker.for_functions(
            {f.name: f.weight for f in fns if f.is_guide},
            [f.name for f in fns if not f.is_guide],
            half_life=half_life, prior_strength=prior_strength)
        self._feature_names = _feature_labels(self._options["features"])
        self._log = VoteLog([f.kind.value for f in fns] + [FEATURE] * len(plan.features))
        self._no_advice = 0
        self._all_forbidden = 0
        self._dropped_q = 0
        self._warned: set[str] = set()

    # -- introspection -------------------------------------------------------------------
    @property
    def actions(self) -> tuple[str, ...]:
        return self._actions

    @property
    def n_actions(self) -> int:
        return len(self._actions)

    @property
    def functions(self) -> tuple[KnowledgeFunction, ...]:
        return self._functions

    def weights(self) -> dict[str, float]:
        """Effective weight of each guide (prior × learned accuracy factor)."""
        return {n: self._w[i] for n, i in self._guide_pos.items()}

    def __repr__(self) -> str:
        return (f"Tutor(actions={list(self._actions)}, functions="
                f"{[f.name for f in self._functions]})")

    # -- advising ------------------------------------------------------------------------
    def _warn_once(self, key: str, message: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            warnings.warn(message, KnowfnWarning, stacklevel=4)

    def _fault(self, name: str, detail: str, exc: BaseException | None) -> None:
        fn = self._functions[[f.name for f in self._functions].index(name)]
        what = f"{fn.kind} {name!r} ({fn.source or '?'})"
        if self.strict:
            raise KnowledgeFault(f"{what}: {detail}") from exc
        self._warn_once(name, f"{what}: {detail}. It abstains wherever this happens, and the "
                              f"report counts it under 'faults' (warned once).")

    def _feature_fault(self, name: str, exc: Exception) -> None:
        if self.strict:
            raise KnowledgeFault(f"feature {name!r} raised {exc!r}") from exc
        self._warn_once("feature:" + name, f"feature {name!r} raised {exc!r}; it is None "
                                           f"wherever this happens (warned once)")

    def advise(self, obs: Any, info: Mapping[str, Any] | None = None, *,
               record: bool = True) -> Advice:
        """The combined advice for one state (see the module docstring).

        ``record=False``: an evaluation query — nothing is counted and ties are broken by a
        separate RNG, so the report and the training run are as if it never happened.
        """
        values: list[Any] = [obs, info, *self._blank]
        fstatus: list[int] = []
        slot = 2
        for name, call in self._feature_steps:
            try:
                value = values[slot] = call(values)
                fstatus.append(UNDEFINED if value is None else 0)
            except Undefined:
                fstatus.append(UNDEFINED)
            except Exception as exc:  # noqa: BLE001 - user code: counted, never fatal
                fstatus.append(FAULT)
                self._feature_fault(name, exc)
            slot += 1
        n = len(self._actions)
        combined = [0.0] * n
        allowed = [True] * n
        votes: dict[str, tuple[float, ...]] = {}
        forbidden: dict[str, tuple[int, ...]] = {}
        status: list[int] = []
        w = self._w
        for i, (name, is_guide, call) in enumerate(self._calls):
            try:
                ret = call(values)
                if is_guide:
                    vote = guide_vote(ret, n, self._index, self._onehot)
                    if vote is None:
                        status.append(ABSTAIN)
                        continue
                    top, v = vote
                    votes[name] = v
                    wi = w[i]
                    for a in range(n):
                        if v[a]:
                            combined[a] += wi * v[a]
                    status.append(top)
                else:
                    forb = constrain_forbidden(ret, n, self._index)
                    if forb is None:
                        status.append(ABSTAIN)
                        continue
                    if forb:
                        forbidden[name] = forb
                        for a in forb:
                            allowed[a] = False
                    status.append(len(forb))
            except Undefined:
                status.append(UNDEFINED)
            except BadReturn as exc:
                status.append(FAULT)
                self._fault(name, f"returned something malformed: {exc}", exc)
            except Exception as exc:  # noqa: BLE001 - user code: counted, never fatal
                status.append(FAULT)
                self._fault(name, f"raised {exc!r}", exc)
        if not any(allowed):
            self._all_forbidden += record
            self._warn_once("__all_forbidden__", f"the constrains {sorted(forbidden)} forbid "
                            f"every action in a state; falling back to allowing all "
                            f"(counted as all_forbidden in the report, warned once)")
            allowed = [True] * n
            forbidden = {}  # the masks were discarded: nothing was forbidden, nor blocked
        action = self._choose(combined, allowed, self._rng if record else self._eval_rng)
        st = tuple(status)
        if record:
            self._no_advice += action is None
            self._log.append(status + fstatus)
        return Advice(action, np.array(combined), np.array(allowed), votes, forbidden, st)

    def _choose(self, combined: list[float], allowed: list[bool],
                rng: random.Random) -> int | None:
        best = 0.0
        for a, ok in enumerate(allowed):
            if ok and combined[a] > best:
                best = combined[a]
        if best <= 0.0:
            return None
        tol = 1e-9 * best
        ties = [a for a, ok in enumerate(allowed) if ok and combined[a] >= best - tol]
        return ties[0] if len(ties) == 1 else rng.choice(ties)

    # -- learning ------------------------------------------------------------------------
    def feedback(self, advice: Advice, *, action: int, q_values: Any = None,
                 followed: bool = False, td_advantage: float | None = None) -> None:
        """What the agent knows about the state ``advice`` was for (see TutorProtocol)."""
        q: list[float] | None = None
        if q_values is not None:
            q = q_values.tolist() if isinstance(q_values, np.ndarray) else [
                float(x) for x in q_values]
            if len(q) != len(self._actions):
                raise ValueError(f"feedback got {len(q)} Q-values, the tutor has "
                                 f"{len(self._actions)} actions {list(self._actions)}")
            if not all(math.isfinite(x) for x in q):
                # A diverging agent's Q says nothing about the rules; never let it poison
                # the learned weights (NaN would stick forever).
                self._dropped_q += 1
                self._warn_once("__nonfinite_q__", f"feedback got non-finite Q-values {q}; "
                                f"they are ignored (counted as dropped_q, warned once)")
                q = None
        action = operator.index(action)
        if td_advantage is not None and not math.isfinite(td_advantage):
            td_advantage = None
        if not 0 <= action < len(self._actions):
            raise ValueError(f"feedback action {action} out of range 0..{len(self._actions) - 1}")
        changed = self._tracker.update(advice.votes, advice.forbidden, advice.mask.tolist(),
                                       action, q, followed, td_advantage)
        for name in changed:
            self._w[self._guide_pos[name]] = self._tracker.effective_weight(name)

    # -- reporting -----------------------------------------------------------------------
    def report(self) -> AccuracyReport:
        """One row per function (see :mod:`knowfn.report` for the columns)."""
        summaries = self._log.summaries()
        rows = []
        t = self._tracker
        for f, s in zip(self._functions, summaries[:len(self._functions)], strict=True):
            row: dict[str, Any] = {"name": f.name, "kind": f.kind.value, "coverage": s.coverage,
                                   "overlaps": s.overlaps, "conflicts": s.conflicts,
                                   "undefined": s.undefined, "faults": s.faults}
            if f.is_guide:
                g = t.guides[f.name]
                row.update(followed=g.followed,
                           policy_agreement=g.agree_sum / g.evidence_n if g.evidence_n else None,
                           advantage=g.adv_sum / g.evidence_n if g.evidence_n else None,
                           weight=self._w[self._guide_pos[f.name]], prior=f.weight,
                           evidence=g.evidence_n)
            else:
                row.update(blocked=t.constrains[f.name])
            rows.append(row)
        for name, s in zip(self._feature_names, summaries[len(self._functions):], strict=True):
            rows.append({"name": name, "kind": FEATURE, "coverage": s.coverage,
                         "undefined": s.undefined, "faults": s.faults})
        meta = {"advised": len(self._log), "no_advice": self._no_advice,
                "all_forbidden": self._all_forbidden, "feedback": t.feedback_calls,
                "evidence_steps": t.step, "dropped_q": self._dropped_q,
                "actions": list(self._actions)}
        return AccuracyReport.from_records(rows, meta)

    # -- checkpointing and pickling ------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """JSON-compatible values plus one int16 array (the votes not yet folded)."""
        version, internal, gauss = self._rng.getstate()
        return {"version": STATE_VERSION, "functions": [f.name for f in self._functions],
                "tracker": self._tracker.state_dict(), "votes": self._log.state_dict(),
                "rng": [version, list(internal), gauss], "no_advice": self._no_advice,
                "all_forbidden": self._all_forbidden, "dropped_q": self._dropped_q}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        names = [f.name for f in self._functions]
        if state.get("version") != STATE_VERSION or list(state.get("functions", [])) != names:
            raise ValueError(f"saved tutor state (version {state.get('version')}, functions "
                             f"{state.get('functions')}) does not match this tutor (version "
                             f"{STATE_VERSION}, functions {names}); resume with the same rules")
        self._tracker.load_state_dict(state["tracker"])
        self._log.load_state_dict(state["votes"])
        v, internal, gauss = state["rng"]
        self._rng.setstate((int(v), tuple(int(x) for x in internal), gauss))
        self._no_advice = int(state["no_advice"])
        self._all_forbidden = int(state["all_forbidden"])
        self._dropped_q = int(state["dropped_q"])
        for name in self._guide_pos:
            self._w[self._guide_pos[name]] = self._tracker.effective_weight(name)

    def __reduce__(self) -> Any:
        return (_rebuild, (self._functions, self._options, self.state_dict()))


def _feature_labels(features: Sequence[Feature]) -> list[str]:
    """Report names of features: the name, plus where it came from when two share it."""
    names = [f.name for f in features]
    return [f"{f.name} ({f.source or '?'})" if names.count(f.name) > 1 else f.name
            for f in features]


def _rebuild(functions: tuple[KnowledgeFunction, ...], options: dict[str, Any],
             state: dict[str, Any]) -> Tutor:
    tutor = Tutor(functions, **options)
    tutor.load_state_dict(state)
    return tutor
