"""The core review of 2026-12-24 (round 8): tutors with two same-named features pickle, the
ablation's empty coalition plays the env's no-op, the functional decorator form keeps its
options, the tutor's own callbacks are never a function's second fault, ``[]`` abstains, a set
is never a positional mask, ``Registry.remove`` picks one namespace, ``features="a.path"`` and
too many actions are clear errors, and the "never tried" finding only for untried actions."""

from __future__ import annotations

import copy
import functools
import pickle
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import knowfn
from knowfn.ablation import ablate
from knowfn.errors import (
    DefinitionError,
    KnowfnWarning,
    KnowledgeFault,
    RegistryError,
    ResolutionError,
)
from knowfn.protocol import ABSTAIN, FAULT

RULES = """\
knowfn: 1
name: {name}
actions: [L, R]
features:
  define:
    vel: obs[0] * {k}
rules:
  - name: {rule}
    when: vel < 0
    prefer: {action}
"""


def test_a_tutor_over_two_files_that_both_define_a_feature_pickles(tmp_path: Path) -> None:
    for name, k, rule, action in (("one", 2, "a", "L"), ("two", -3, "b", "R")):
        (tmp_path / f"{name}.yaml").write_text(RULES.format(name=name, k=k, rule=rule,
                                                            action=action))
    tutor = knowfn.Tutor([*knowfn.load_rules(tmp_path / "one.yaml"),
                          *knowfn.load_rules(tmp_path / "two.yaml")])
    want = tutor.advise(np.array([-1.0])).votes
    assert set(want) == {"a"}                      # one.yaml's vel < 0, two.yaml's > 0
    for other in (pickle.loads(pickle.dumps(tutor)), copy.deepcopy(tutor)):
        assert other.advise(np.array([-1.0])).votes == want   # was: a ResolutionError
        assert other.advise(np.array([1.0])).votes == tutor.advise(np.array([1.0])).votes


class _HoldPays:
    """3 actions; only ``hold`` (index 1) pays: the no-op is not action 0."""

    class action_space:  # noqa: N801 - (the attribute the player reads)
        n = 3

    def reset(self, seed: int | None = None) -> Any:
        self.t = 0
        return np.zeros(1), {}

    def step(self, action: int) -> Any:
        self.t += 1
        return np.zeros(1), 1.0 if action == 1 else 0.0, False, self.t >= 10, {}


def test_a_rule_that_never_votes_has_no_effect_in_an_ablation() -> None:
    @knowfn.guide(actions=["down", "hold", "up"])
    def silent(obs: Any) -> None:
        return None

    result = ablate([silent], _HoldPays, episodes=2, seeds=(0,))
    assert [(r.name, r.effect) for r in result.rows] == [("silent", 0.0)]  # was +10


def test_the_functional_decorator_form_keeps_its_options() -> None:
    def f(obs: Any) -> str:
        return "R"

    g = knowfn.guide(f, actions=["L", "R"], weight=3.0, name="renamed")
    assert (g.name, g.weight, g.actions) == ("renamed", 3.0, ("L", "R"))
    with pytest.raises(DefinitionError, match=r"weight=5\.0 has no effect on a constrain"):
        knowfn.constrain(f, weight=5.0)

    def near(obs: Any, margin: int) -> str:
        return "L"

    assert knowfn.guide(functools.partial(near, margin=5), name="near5").name == "near5"
    assert knowfn.feature(lambda obs: obs[0], name="x0").name == "x0"


def test_the_tutors_own_callbacks_are_not_a_second_fault() -> None:
    actions = ["L", "R", "N"]

    @knowfn.constrain(actions=actions)
    def allbad(obs: Any) -> list[str]:
        return ["L", "R", "N"]

    @knowfn.guide(actions=actions)
    def g(obs: Any) -> str:
        return "L"

    with pytest.raises(KnowledgeFault, match=r"forbade every action \['L', 'R', 'N'\] on its "
                                             r"own") as err:
        knowfn.Tutor([allbad, g], strict=True).advise(np.zeros(1))
    assert "could not be read" not in str(err.value)
    tutor = knowfn.Tutor([allbad, g])
    with warnings.catch_warnings():
        warnings.simplefilter("error", KnowfnWarning)
        with pytest.raises(KnowfnWarning):
            tutor.advise(np.zeros(1))   # the warning, as the user asked: not a fault of allbad
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", KnowfnWarning)
        for _ in range(2):
            assert tutor.advise(np.zeros(1)).status == (FAULT, 0)  # one status per function
    assert tutor.report().row("allbad")["faults"] == 2


def test_an_empty_list_abstains_and_a_set_is_never_a_positional_mask() -> None:
    actions = ["L", "R"]
    empty = knowfn.guide(actions=actions, name="empty")(lambda obs: [])
    assert knowfn.Tutor([empty]).advise(np.zeros(1)).status == (ABSTAIN,)
    both = knowfn.constrain(actions=actions, name="both")(lambda obs: {0, 1})
    names = knowfn.constrain(actions=actions, name="names")(lambda obs: {"R"})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", KnowfnWarning)
        advice = knowfn.Tutor([both, names]).advise(np.zeros(1))
    assert advice.status[0] == FAULT and list(advice.mask) == [True, False]
    with pytest.raises(KnowledgeFault, match="a set holds forbidden action names"):
        knowfn.Tutor([both], strict=True).advise(np.zeros(1))


def test_registry_remove_takes_one_namespace() -> None:
    reg = knowfn.Registry("r")
    reg.add(knowfn.guide(actions=["L", "R"], name="speed")(lambda obs: "L"))
    reg.add(knowfn.feature(name="speed")(lambda obs: 1.0))
    with pytest.raises(RegistryError, match="has a function and a feature called 'speed'"):
        reg.remove("speed")
    reg.remove("speed", kind="feature")
    assert "speed" in reg and not reg.features()
    reg.remove("speed")
    assert "speed" not in reg


def test_features_as_an_import_path_and_too_many_actions_are_clear_errors() -> None:
    g = knowfn.guide(actions=["L", "R"], name="g")(lambda obs: "L")
    with pytest.raises(TypeError, match=r"importlib.import_module\('envs_autoscale.features'\)"):
        knowfn.Tutor([g], features="envs_autoscale.features")
    many = [f"a{i}" for i in range(40_000)]
    big = knowfn.guide(actions=many, name="big")(lambda obs: 39_000)
    with pytest.raises(ResolutionError, match="at most 32,767 actions"):
        knowfn.Tutor([big])


def test_the_never_tried_finding_names_only_actions_never_tried() -> None:
    from knowfn.report_text import _constrain_findings

    row = {"name": "nonoop", "polarity": {"N": 5}, "untried": 29, "blocked": 0}
    tried = _constrain_findings(row, {"L": 1364, "R": 709, "N": 927}, 100, 3000)
    assert not any("never tried" in f for f in tried)
    assert any("forbade the agent's greedy action in 29 states before" in f for f in tried)
    never = _constrain_findings(row, {"L": 1364, "R": 709, "N": 3}, 100, 3000)
    # (3 tries are not none: "never" was said of them until 2026-12-25)
    assert any("tried too rarely (fewer than the 100 times an action's Q needs): N (taken 3×)"
               in f for f in never)


def test_a_state_abandoned_by_ctrl_c_leaves_no_condition_error_behind(tmp_path: Path) -> None:
    (tmp_path / "r.yaml").write_text("knowfn: 1\nactions: [L, R]\nrules:\n  - name: far\n"
                                     "    when: obs[9] > 0\n    prefer: L\n")
    calls = []

    @knowfn.guide(actions=["L", "R"])
    def stops_once(obs: Any) -> str:
        calls.append(1)
        if len(calls) == 1:
            raise KeyboardInterrupt
        return "R"

    tutor = knowfn.Tutor([*knowfn.load_rules(tmp_path / "r.yaml"), stops_once])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", KnowfnWarning)
        with pytest.raises(KeyboardInterrupt):
            tutor.advise(np.zeros(1))
        tutor.advise(np.zeros(1))
    errors = tutor.report().meta["condition_errors"]
    assert errors["far"]["states"] == 1   # the abandoned state's is not counted in the next
