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

Guarantees against misbehaving knowledge functions (docs/security.md states each one and
the test in ``tests/adversarial/test_tutor_guarantees.py`` that checks it):

* **Read-only state**: functions and features see ``obs`` as a read-only view (never a
  copy), ``info`` as a read-only mapping and feature values read-only (arrays as read-only views,
  lists as tuples, dicts as read-only mappings: :mod:`knowfn.guard`);
  a write raises there and is a counted fault. Mistakes, not malice: Python is trusted code.
* **The mask is never empty**: constrains apply in listed order; one that forbids every
  action on its own is a fault; one whose ban would leave nothing allowed after the bans
  before it is skipped there (``overruled``; ``all_forbidden`` per state). List the
  constrain that matters most first.
* **Finite votes**: prior weights are bounded (``knowfn.core.MAX_WEIGHT``), learned ones
  kept finite and >= 0, and a sum that could overflow votes with weights divided by their
  max (same argmax, same ties).
* **Nothing a function does ends training**: every exception, ``SystemExit`` included, is
  a counted fault, except ``KeyboardInterrupt`` and ``GeneratorExit`` (``strict=True``
  raises :class:`~knowfn.errors.KnowledgeFault` instead).
* **Missing values are undefined, mistakes are visible**: a feature that returns a float
  NaN is None (undefined) for everything that reads it — NaN compares False with
  everything, so ``not (x > 0)`` would hold wherever ``x`` is NaN — and a rule reading a
  NaN element of ``obs`` is undefined there (:mod:`knowfn.rules.runtime`). A rule whose
  condition *raises* (``obs[9]`` on a 4-value observation; :class:`knowfn.errors.
  ConditionRaised`) is undefined too, as documented, but warned about once by name with the
  error, and counted apart with its first message in ``report().meta["condition_errors"]``
  (absent when none raised). The cost: a type test per feature and state, and per
  function only where it raises (Undefined included).
* **Slow functions are visible**: calls are timed in the first 64 advised states and in
  one in 16 after that (separate timed callers: the other states pay nothing);
  ``report(timing=True)`` fills ``us_per_call``, and a function (or all together) slower
  than ``slow_call_ms`` (default 5 ms) after 32 timed calls is warned about once, by name.
"""

from __future__ import annotations

import math
import numbers
import operator
import os
import random
import sys
import time
import warnings
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from collections.abc import Set as AbstractSet
from types import FrameType
from typing import Any

import numpy as np

from knowfn.accuracy import AccuracyTracker
from knowfn.analysis import FEATURE, MAX_ACTIONS, VoteLog
from knowfn.ballot import Ballot, choose, compute_features, vote_weights, without_faulted
from knowfn.ballot import __file__ as _ballot_file
from knowfn.core import Feature, Kind, KnowledgeFunction
from knowfn.errors import (
    ConditionRaised,
    KnowfnWarning,
    KnowledgeFault,
    ResolutionError,
    not_a_bool,
)
from knowfn.guard import (
    STOPPED_INSIDE,
    clean_weight,
    describe_exception,
    readonly,
    readonly_array,
    stopped_where,
)
from knowfn.protocol import Advice
from knowfn.registry import Registry, default_registry
from knowfn.report import AccuracyReport, tutor_report
from knowfn.resolve import (
    Plan,
    build_plan,
    checked_functions,
    feature_caller,
    feature_labels,
    function_caller,
    tutor_actions,
)
from knowfn.timing import CallTimer

STATE_VERSION = 2
#: Kinds of fault (an exception type raised, a malformed return) kept and warned about per
#: function: enough to tell a typo from a crash, bounded for a function that fails anyhow.
FAULT_KINDS = 3


class Tutor:
    """Combine knowledge functions into advice; learn their accuracy from the agent.

    ``functions`` may mix decorated Python functions and rules loaded from YAML (a RuleSet
    brings its actions). ``features`` are Feature objects the functions read (also looked up
    in the functions' carried features, in ``registry`` — the default registry unless given —
    and in the module a Python function was defined in). ``strict=True`` raises
    :class:`KnowledgeFault` instead of counting faults. ``half_life`` (evidence steps) and
    ``prior_strength`` (pseudo-observations) tune the accuracy tracker. ``slow_call_ms``:
    warn once about a function whose mean time per call exceeds it (the tutor cannot know
    the env's step time: 5 ms is a tenth of a slow simulator's step and 100 times a typical
    rule's cost); None never warns. Constrains are applied in the order given: list the
    one that matters most first (see the module docstring). Options of the wrong type
    (``strict="no"``, a float ``seed``, a path as ``functions``) are a TypeError (or
    :class:`~knowfn.errors.ResolutionError`) saying what each one takes.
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
        slow_call_ms: float | None = 5.0,
    ):
        if slow_call_ms is not None and (isinstance(slow_call_ms, bool) or not (
                isinstance(slow_call_ms, int | float) and slow_call_ms > 0)):
            raise ValueError(f"slow_call_ms must be a positive number of milliseconds or None "
                             f"(never warn), got {slow_call_ms!r}")
        _check_options(strict, seed, registry)
        fns = checked_functions(functions)
        self._functions = tuple(fns)
        self._options: dict[str, Any] = dict(
            actions=actions, features=_features_of(features), registry=registry, seed=seed,
            strict=strict, half_life=half_life, prior_strength=prior_strength,
            slow_call_ms=slow_call_ms)
        self._actions = tutor_actions(fns, actions, getattr(functions, "actions", None))
        if len(self._actions) > MAX_ACTIONS:
            raise ResolutionError(f"a tutor takes at most {MAX_ACTIONS:,} actions (its vote "
                                  f"log stores an action per state in 16 bits), got "
                                  f"{len(self._actions):,}")
        self._ballot = Ballot(self._actions)
        reg = registry if registry is not None else default_registry
        plan = build_plan(fns, self._options["features"], reg.features())
        # What a rebuilt copy (unpickling) needs, whatever this process had: the actions and
        # the features the plan found (in a registry or a module that may not be there).
        self._options.update(actions=self._actions, features=_recorded_features(fns, plan))
        self._feature_steps = [(s.name, feature_caller(s)) for s in plan.features]
        # the slots each feature and each function reads (a fault's reach: compute_features)
        self._feature_reads = [s.slots for s in plan.features]
        # where each function and feature is defined, to name the one a Ctrl-C stopped
        self._sources = {f"{f.kind.value} {f.name!r}": f.source for f in fns}
        for st in plan.features:
            if st.feature is not None:
                self._sources.setdefault(f"feature {st.name!r}", st.feature.source)
        self._function_reads = [s.slots for s in plan.functions]
        self._blank = [None] * len(plan.features)
        # Conditions that raised in the state being advised (function position, exception):
        # reported by the callers, folded into the counts once the ballot is cast.
        self._raised_now: list[tuple[int, ConditionRaised]] = []
        self._calls = [(f.name, f.kind is Kind.GUIDE, function_caller(s, self._on_raised(i)))
                       for i, (f, s) in enumerate(zip(fns, plan.functions, strict=True))]
        # Per function: states where its condition raised (a subset of its 'undefined'),
        # and the first message (see knowfn.errors.ConditionRaised).
        self._condition_errors: dict[str, list[Any]] = {}
        # each faulting function's (or "feature:NAME"'s) kinds of fault: kind -> first message
        self._fault_messages: dict[str, dict[str, str]] = {}
        self._fault_warnings: dict[str, int] = {}  # kinds of fault warned about, per key
        self._recording = True  # (advise's record=: an evaluation query keeps no message)
        self._guide_pos = {f.name: i for i, f in enumerate(fns) if f.is_guide}
        self._by_name = {f.name: f for f in fns}
        self._w = [clean_weight(f.weight) if f.is_guide else 0.0 for f in fns]
        self._vw = self._w  # the weights the vote uses (see _refresh_vote_weights)
        self._refresh_vote_weights()
        self.strict = strict
        seed = None if seed is None else operator.index(seed)  # numpy integers too
        self._rng = random.Random(seed)
        self._eval_rng = random.Random(seed)
        self._tracker = AccuracyTracker.for_functions(
            {f.name: f.weight for f in fns if f.is_guide},
            [f.name for f in fns if not f.is_guide],
            n_actions=len(self._actions), half_life=half_life, prior_strength=prior_strength)
        self._feature_names = feature_labels([s.feature for s in plan.features
                                              if s.feature is not None])
        self._log = VoteLog([f.kind.value for f in fns] + [FEATURE] * len(plan.features),
                            n_actions=len(self._actions))
        # constrains' polarity: how often each one forbade each action (recorded states)
        self._forbade = {f.name: [0] * len(self._actions) for f in fns if not f.is_guide}
        self._no_advice = 0
        self._all_forbidden = 0
        self._dropped_q = 0
        self._overruled = [0] * len(fns)
        self._warned: set[str] = set()
        # Timing (process-local, never checkpointed; see knowfn.timing): one slot per
        # function, then per feature, filled by the timed callers on sampled calls only.
        self._timer = CallTimer(len(fns) + len(plan.features), slow_call_ms)
        self._timed_feature_steps = [(name, self._timer.wrap(call, len(fns) + j))
                                     for j, (name, call) in enumerate(self._feature_steps)]
        self._timed_calls = [(name, g, self._timer.wrap(call, i))
                             for i, (name, g, call) in enumerate(self._calls)]

    @classmethod
    def from_registry(cls, registry: Registry, **options: Any) -> Tutor:
        """A Tutor over ``registry``'s functions, with its features visible."""
        return cls(registry.functions(), registry=registry, **options)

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

    @property
    def _timed(self) -> int:
        """How many advise calls were timed (tests check the sampling)."""
        return self._timer.timed

    # -- advising ------------------------------------------------------------------------
    def _warn_once(self, key: str, message: str) -> None:
        """Warn once per ``key``, at the first frame outside the tutor and its ballot (the
        user's advise/feedback call, however deep the path that found the problem)."""
        if key not in self._warned:
            self._warned.add(key)
            stacklevel = 2
            frame: FrameType | None = sys._getframe(1)
            while frame is not None and frame.f_code.co_filename in _OWN_FILES:
                frame, stacklevel = frame.f_back, stacklevel + 1
            warnings.warn(message, KnowfnWarning, stacklevel=stacklevel)

    def _fault(self, name: str, detail: str, exc: BaseException | None) -> None:
        fn = self._by_name[name]
        what = f"{fn.kind} {name!r} ({fn.source or '?'})"
        if self.strict:
            self._raised_now.clear()  # this state is abandoned: nothing of it is counted
            raise KnowledgeFault(f"{what}: {detail}") from exc
        self._fault_kind(name, detail, exc, f"{what}: {detail}. It abstains wherever this "
                                            f"happens, and the report counts it under 'faults'")

    def _feature_fault(self, name: str, exc: BaseException) -> None:
        source = self._sources.get(f"feature {name!r}")
        what = f"feature {name!r}" + (f" ({source})" if source is not None else "")
        if self.strict:
            raise KnowledgeFault(f"{what} {describe_exception(exc)}") from exc
        self._fault_kind("feature:" + name, describe_exception(exc), exc, (
            f"{what} {describe_exception(exc)}; it has no value wherever this happens, and "
            f"every function that reads it (directly or through other features) abstains "
            f"there"))

    def _fault_kind(self, key: str, detail: str, exc: BaseException | None,
                    message: str) -> None:
        """Warn once per function (or feature) and kind of fault — a guide that returns a
        typo in some states and raises in others says both — and keep each kind's first
        message for the report (``meta["fault_messages"]``); at most :data:`FAULT_KINDS`
        kinds each. An evaluation query (``record=False``) warns but keeps nothing."""
        kind = f"{detail.split(' ', 1)[0]} {type(exc).__name__}"
        if self._recording:
            kinds = self._fault_messages.setdefault(key, {})
            if kind not in kinds and len(kinds) < FAULT_KINDS:
                kinds[kind] = detail
        said = f"{key}:{kind}"
        if said in self._warned:
            return
        n = self._fault_warnings.get(key, 0)
        if n >= FAULT_KINDS:
            return
        self._fault_warnings[key] = n + 1
        more = " (warned once for each kind of fault)" if n == 0 else \
            " (another kind of fault of the same function; warned once for each)"
        self._warn_once(said, message + more + ".")

    def _on_raised(self, i: int) -> Any:
        pending = self._raised_now
        return lambda exc: pending.append((i, exc))

    def _conditions_raised(self, record: bool) -> None:
        """Fold the conditions that raised in this state: counted (when recording), the
        first message kept, and each function warned about once — a feature being None is
        a fact of the state, a condition that raises (``obs[9]`` on a 4-value observation)
        is usually a mistake in the rule, and would otherwise only read as 'undefined'."""
        for i, exc in self._raised_now:
            fn = self._functions[i]
            if record:
                entry = self._condition_errors.setdefault(fn.name, [0, str(exc)])
                entry[0] += 1
            self._warn_once("raised:" + fn.name, (
                f"{exc}; the {fn.kind} abstains wherever this happens and is counted under "
                f"'undefined' (the report's meta 'condition_errors' counts these states and "
                f"keeps this first message). A condition that raises in every state is a "
                f"mistake in the rule; fix it, or guard it (warned once)"))
        self._raised_now.clear()

    def _refresh_vote_weights(self) -> None:
        """Keep the vote finite (see :func:`knowfn.ballot.vote_weights`)."""
        self._vw = vote_weights(self._w)

    def _overrule(self, name: str, forb: tuple[int, ...],
                  applied: Mapping[str, tuple[int, ...]]) -> None:
        fn = self._by_name[name]
        self._warn_once("overruled:" + name, (
            f"constrain {name!r} ({fn.source or '?'}) forbids {[self._actions[a] for a in forb]} "
            f"in a state where the constrains listed before it ({sorted(applied)}) already "
            f"forbid every other action; it is overruled there (constrains listed first take "
            f"precedence, so the mask never forbids everything) and counted as 'overruled' in "
            f"the report (warned once). Reorder the constrains, or make them agree"))

    def _check_slow(self) -> None:
        """Warn once about each function (and the whole advise) slower than slow_call_ms."""
        labels = [f"{f.kind} {f.name!r} ({f.source or '?'})" for f in self._functions]
        labels += [f"feature {label!r}" for label in self._feature_names]
        for key, message in self._timer.slow(labels):
            self._warn_once(key, message)

    def _locate_stop(self, exc: BaseException, seconds: float) -> None:
        """Complete the note naming the function a Ctrl-C stopped (:func:`knowfn.guard.
        stopped_inside`) with where it is defined and, past a second, how long this state's
        advice had been running: "guide 'g' (my_rules.py:12), running for 31 s"."""
        where = stopped_where(exc)
        if where is None or where.endswith(("s", ")")):  # (completed by an inner tutor)
            return
        source = self._sources.get(where)
        text = where if source is None else f"{where} ({source})"
        if seconds >= 1.0:
            text += f", running for {seconds:,.0f} s"
        notes = exc.__notes__
        notes[notes.index(STOPPED_INSIDE + where)] = STOPPED_INSIDE + text

    def advise(self, obs: Any, info: Mapping[str, Any] | None = None, *,
               record: bool = True) -> Advice:
        """The combined advice for one state (see the module docstring).

        ``record=False``: an evaluation query — nothing is counted and ties are broken by a
        separate RNG, so the report and the training run are as if it never happened.
        """
        if record is not True and record is not False:
            raise not_a_bool("advise(record=...)", record)
        self._recording = record
        # Read-only state (see the module docstring); an ndarray costs one view, no copy.
        ro_obs = readonly_array(obs) if type(obs) is np.ndarray else readonly(obs)
        ro_info = None if info is None else readonly(info)
        values: list[Any] = [ro_obs, ro_info, *self._blank]
        timing = self._timer.sample()
        started = time.monotonic()  # (~50 ns: how long a stopped function had been running)
        try:
            fstatus, faulted = compute_features(
                self._timed_feature_steps if timing else self._feature_steps, values,
                self._feature_fault, self._feature_reads)
            calls = self._timed_calls if timing else self._calls
            if faulted:  # (rare: only in a state where a feature raised)
                calls = without_faulted(calls, self._function_reads, faulted)
            combined, allowed, votes, forbidden, overruled, status, ties = self._ballot.cast(
                calls, values, self._vw, self._fault, self._overrule)
        except BaseException as exc:  # (Ctrl-C, strict mode: this state is abandoned, all of it)
            self._raised_now.clear()
            self._locate_stop(exc, time.monotonic() - started)
            raise
        if self._raised_now:
            self._conditions_raised(record)
        if timing and self._timer.timed_one():
            self._check_slow()
        if overruled and record:
            self._all_forbidden += 1
            for i in overruled:
                self._overruled[i] += 1
        action = choose(combined, allowed, self._rng if record else self._eval_rng)
        st = tuple(status)
        if record:
            self._no_advice += action is None
            logged = status + fstatus
            for i, code in ties:  # (the log keeps a tied guide's whole set of top actions)
                logged[i] = code
            self._log.append(logged)
            for name, forb in forbidden.items():
                counts = self._forbade[name]
                for a in forb:
                    counts[a] += 1
        return Advice(action, np.array(combined), np.array(allowed), votes, forbidden, st)

    # -- learning ------------------------------------------------------------------------
    def feedback(self, advice: Advice, *, action: int, q_values: Any = None,
                 followed: bool = False, td_advantage: float | None = None) -> None:
        """What the agent knows about the state ``advice`` was for (see TutorProtocol).

        Arguments of the wrong type are a TypeError that says what each one takes (a few
        type tests per call: feedback runs on every step)."""
        if advice.__class__ is not Advice and not isinstance(advice, Advice):
            raise TypeError(f"feedback(advice, ...) takes the Advice that tutor.advise() "
                            f"returned for the state, got {type(advice).__name__} "
                            f"{advice!r:.60}")
        if action.__class__ is not int:
            action = _action_index(action, self._actions)
        if followed is not True and followed is not False and followed.__class__ is not np.bool_:
            raise not_a_bool("feedback(followed=...)", followed,
                             " (whether the agent took the tutor's advice)")
        if td_advantage is not None and td_advantage.__class__ is not float and (
                isinstance(td_advantage, bool) or not isinstance(td_advantage, numbers.Real)):
            raise TypeError(f"feedback(td_advantage=...) takes a number or None, got "
                            f"{type(td_advantage).__name__} {td_advantage!r:.40}")
        q: list[float] | None = None
        if q_values is not None:
            q = _q_array_list(q_values, len(self._actions)) if isinstance(
                q_values, np.ndarray) else _q_list(q_values)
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
        if td_advantage is not None and not math.isfinite(td_advantage):
            td_advantage = None
        if not 0 <= action < len(self._actions):
            raise ValueError(f"feedback action {action} out of range 0..{len(self._actions) - 1}")
        tracker = self._tracker
        if not (advice.votes.keys() <= tracker.guides.keys()
                and advice.forbidden.keys() <= tracker.constrains.keys()):
            # (checked before the tracker counts anything: with q_values=None it would never
            # look the names up, and a KeyError part-way would leave half an update behind)
            unknown = sorted(advice.votes.keys() - tracker.guides.keys()
                             | advice.forbidden.keys() - tracker.constrains.keys())
            raise ValueError(f"feedback got an Advice with votes of {unknown}, which this "
                             f"tutor does not have (an Advice from another Tutor?); give it "
                             f"the Advice this tutor's advise() returned for the state")
        changed = tracker.update(advice.votes, advice.forbidden, advice.mask.tolist(), action, q,
                                 followed, td_advantage)
        for name in changed:
            self._w[self._guide_pos[name]] = clean_weight(self._tracker.effective_weight(name))
        if changed:
            self._refresh_vote_weights()

    def mark_handover(self) -> None:
        """Tell the tutor the agent acts on its own from now on (tau = 0): the report's
        ``own_agreement`` counts from here. Idempotent; saved in :meth:`state_dict`.
        Optional for third-party tutors (agents look it up with ``getattr``)."""
        self._tracker.mark_handover()

    # -- reporting -----------------------------------------------------------------------
    def report(self, *, timing: bool = False) -> AccuracyReport:
        """One row per function (see :mod:`knowfn.report` for the columns).

        ``timing=True`` fills ``us_per_call`` (mean µs per call over every advise of this
        process, evaluation queries included). It is off by default because timings vary
        from run to run, and a report is a reproducible artefact (same seed, same report).
        """
        if type(timing) is not bool:
            raise not_a_bool("report(timing=...)", timing)
        us = self._timer.us_per_call() if timing else [None] * len(self._timer.ns)
        t = self._tracker
        meta: dict[str, Any] = {"advised": len(self._log), "no_advice": self._no_advice,
                                "all_forbidden": self._all_forbidden,
                                "feedback": t.feedback_calls, "evidence_steps": t.step,
                                "dropped_q": self._dropped_q,
                                "handover_feedback": t.handover_at,
                                "informed_min": t.informed_min(),
                                "taken": dict(zip(self._actions, t.taken, strict=False)),
                                "actions": list(self._actions)}
        if self._condition_errors:  # (absent when none raised: reports stay as they were)
            meta["condition_errors"] = {n: {"states": c, "first": m}
                                        for n, (c, m) in self._condition_errors.items()}
        if any(self._fault_messages.values()):  # (absent when nothing faulted)
            meta["fault_messages"] = {n: list(k.values())
                                      for n, k in self._fault_messages.items() if k}
        return tutor_report(self._functions, self._feature_names, self._log.summaries(), t,
                            self.weights(), self._overruled, us, meta,
                            polarity=self._log.polarity(), forbade=self._forbade)

    # -- checkpointing and pickling ------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """JSON-compatible values plus one int16 array (the votes not yet folded)."""
        state = {"version": STATE_VERSION, "functions": [f.name for f in self._functions],
                 "tracker": self._tracker.state_dict(), "votes": self._log.state_dict(),
                 "rng": _rng_state(self._rng), "no_advice": self._no_advice,
                 "all_forbidden": self._all_forbidden, "dropped_q": self._dropped_q,
                 "overruled": list(self._overruled),
                 "forbade": {n: list(c) for n, c in self._forbade.items()}}
        if self._condition_errors:  # optional: a state without it loads as "none raised"
            state["condition_errors"] = {n: list(v) for n, v in self._condition_errors.items()}
        if any(self._fault_messages.values()):  # optional, as condition_errors
            state["fault_messages"] = {n: dict(k) for n, k in self._fault_messages.items() if k}
        state["eval_rng"] = _rng_state(self._eval_rng)  # (evaluation queries' ties)
        return state

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        names = [f.name for f in self._functions]
        if state.get("version") != STATE_VERSION or list(state.get("functions", [])) != names:
            raise ValueError(f"saved tutor state (version {state.get('version')}, functions "
                             f"{state.get('functions')}) does not match this tutor (version "
                             f"{STATE_VERSION}, functions {names}); resume with the same rules")
        self._tracker.load_state_dict(state["tracker"])
        self._log.load_state_dict(state["votes"])
        _set_rng_state(self._rng, state["rng"])
        if "eval_rng" in state:  # (a state saved before it was kept: the stream goes on)
            _set_rng_state(self._eval_rng, state["eval_rng"])
        self._no_advice = int(state["no_advice"])
        self._all_forbidden = int(state["all_forbidden"])
        self._dropped_q = int(state["dropped_q"])
        self._overruled = [int(x) for x in state.get("overruled", [0] * len(names))]
        if len(self._overruled) != len(names):
            raise ValueError(f"saved tutor state has {len(self._overruled)} overruled counts, "
                             f"this tutor has {len(names)} functions; resume with the same rules")
        # (a state saved before constrain polarity existed counts it from here)
        forbade = state.get("forbade", {})
        self._forbade = {n: [int(x) for x in forbade[n]] if len(forbade.get(n, ())) == len(c)
                         else [0] * len(c) for n, c in self._forbade.items()}
        errors = state.get("condition_errors") or {}
        self._condition_errors = {n: [int(errors[n][0]), str(errors[n][1])]
                                  for n in names if n in errors}
        faults = state.get("fault_messages") or {}
        self._fault_messages = {n: {str(k): str(m) for k, m in v.items()}
                                for n, v in faults.items() if isinstance(v, Mapping)}
        for name in self._guide_pos:
            self._w[self._guide_pos[name]] = clean_weight(self._tracker.effective_weight(name))
        self._refresh_vote_weights()

    def __reduce__(self) -> Any:
        return (_rebuild, (self._functions, self._options, self.state_dict()))


def _check_options(strict: Any, seed: Any, registry: Any) -> None:
    """The Tutor's options of fixed types: a truthy string (``strict="no"``) must not turn a
    switch on, nor a float or string seed the tie-breaking, nor a name pose as a registry."""
    if type(strict) is not bool:
        raise not_a_bool("Tutor(strict=...)", strict)
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, numbers.Integral)):
        raise TypeError(f"Tutor(seed=...) takes an integer, got {type(seed).__name__} "
                        f"{seed!r:.40}")
    if registry is not None and not isinstance(registry, Registry):
        raise TypeError(f"Tutor(registry=...) takes a knowfn.Registry (or None: the default "
                        f"one), got {type(registry).__name__} {registry!r:.40}; to use a "
                        f"module's functions, pass them: knowfn.sources.load_knowledge("
                        f"'pkg.mod').tutor()")


def _action_index(action: Any, actions: tuple[str, ...]) -> int:
    """``feedback(action=...)``: the index of the action taken (numpy integers too)."""
    if not isinstance(action, bool):
        try:
            return operator.index(action)
        except TypeError:
            pass
    hint = (f"; for an action name, pass tutor.actions.index({action!r})"
            if isinstance(action, str) and action in actions else "")
    raise TypeError(f"feedback(action=...) takes the index of the action the agent took, an "
                    f"int in 0..{len(actions) - 1} ({', '.join(actions)}), got "
                    f"{type(action).__name__} {action!r:.40}{hint}")


def _q_array_list(q: np.ndarray, n: int) -> list[float]:
    """A numpy array of Q-values as floats: one state's, shape (n,) (a batch of one,
    (1, n), is told to pass its row; a non-real dtype is a TypeError, not a crash in the
    arithmetic after)."""
    if q.dtype.kind not in "biuf":
        raise TypeError(f"feedback(q_values=...) takes real numbers, got a {q.dtype} array")
    if q.ndim != 1:
        hint = " (a batch of one state: pass q_values[0])" if q.shape[:1] == (1,) else ""
        raise ValueError(f"feedback(q_values=...) takes one state's {n} Q-values, shape ({n},),"
                         f" got shape {q.shape}{hint}")
    values: list[float] = q.tolist()
    return values


def _rng_state(rng: random.Random) -> list[Any]:
    """``rng``'s state as JSON values (version, the Mersenne Twister's words, gauss)."""
    version, internal, gauss = rng.getstate()
    return [version, list(internal), gauss]


def _set_rng_state(rng: random.Random, state: Sequence[Any]) -> None:
    """Restore what :func:`_rng_state` saved."""
    version, internal, gauss = state
    rng.setstate((int(version), tuple(int(x) for x in internal), gauss))


def _q_list(q_values: Any) -> list[float]:
    """``feedback(q_values=...)`` given as a sequence (an ndarray takes the fast path); a
    string, a mapping or a set is no sequence of Q-values (their items, keys or order would
    be read as the actions' values), nor are booleans."""
    try:
        if isinstance(q_values, (str, bytes, Mapping, AbstractSet)):
            raise TypeError
        items = list(q_values)
        if any(isinstance(x, (bool, np.bool_)) for x in items):
            raise TypeError
        return [float(x) for x in items]
    except (TypeError, ValueError):
        raise TypeError(f"feedback(q_values=...) takes one number per action (a list or "
                        f"array), or None while the agent's Q is untrained, got "
                        f"{type(q_values).__name__} {q_values!r:.60}") from None


def _features_of(features: Any) -> tuple[Feature, ...]:
    """``features=``: Feature objects, or a module that defines them (``envs_breakout.features``
    — every Feature in it); anything else is a clear TypeError, not numpy's or Python's."""
    import types

    if isinstance(features, str | os.PathLike):  # (a string iterates as its letters)
        raise TypeError(f"features= takes Feature objects or a module object, got "
                        f"{type(features).__name__} {features!r}; for an import path pass "
                        f"importlib.import_module({os.fspath(features)!r}), or register it "
                        f"with knowfn.register({os.fspath(features)!r})")
    if isinstance(features, types.ModuleType):
        found = tuple({id(v): v for v in vars(features).values()
                       if isinstance(v, Feature)}.values())
        if not found:
            raise TypeError(f"features={features.__name__}: that module defines no features "
                            f"(@knowfn.feature); pass Feature objects or a module of them")
        return found
    if isinstance(features, Feature):
        return (features,)
    try:
        items = tuple(features)
    except TypeError:
        raise TypeError(f"features= takes Feature objects (a list, or a module of them), got "
                        f"{type(features).__name__} {features!r}") from None
    wrong = [f for f in items if not isinstance(f, Feature)]
    if wrong:
        raise TypeError(f"features= takes Feature objects (@knowfn.feature), got "
                        f"{type(wrong[0]).__name__} {wrong[0]!r}")
    return items


#: The files whose frames a warning skips to name the user's call (knowfn.tutor, knowfn.ballot).
_OWN_FILES = frozenset({__file__, _ballot_file})

def _recorded_features(fns: Sequence[KnowledgeFunction], plan: Plan) -> tuple[Feature, ...]:
    """The plan's features a rebuilt copy is given as ``features=``: not those a function
    carries (they travel with it: two rule files may each define ``vel``), nor two different
    ones of one name (a ``features=`` list cannot hold both; each is found again where the
    plan found it, next to its function); every other one, found in a registry or a module
    the other process may not have."""
    carried = {id(f) for kf in fns for f in kf.features}
    found = [s.feature for s in plan.features
             if s.feature is not None and id(s.feature) not in carried]
    names = Counter(f.name for f in found)
    return tuple(f for f in found if names[f.name] == 1)


def _rebuild(functions: tuple[KnowledgeFunction, ...], options: dict[str, Any],
             state: dict[str, Any]) -> Tutor:
    tutor = Tutor(functions, **options)
    tutor.load_state_dict(state)
    return tutor
