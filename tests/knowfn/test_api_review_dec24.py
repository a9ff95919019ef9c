"""A review of the Python API (2026-12-24, evening): inputs that were accepted and faulted
later, or whose message sent the user the wrong way."""

from __future__ import annotations

import pickle
from typing import Any

import numpy as np
import pytest

import knowfn
from knowfn.errors import DefinitionError, ResolutionError

A = ["NOOP", "FIRE"]


def test_a_decorated_class_is_refused_at_decoration() -> None:
    with pytest.raises(DefinitionError, match=r"'Chooser' is a class; a knowledge function is "
                                              r"a plain def"):
        @knowfn.guide(actions=A)
        class Chooser:
            def __init__(self, obs: Any) -> None:
                self.obs = obs


def test_a_method_is_refused_at_decoration_with_what_to_do() -> None:
    with pytest.raises(DefinitionError, match=r"'method_rule' takes 'self' first: a method.*"
                                              r"@staticmethod"):
        class Agent:
            @knowfn.guide(actions=A)
            def method_rule(self, obs: Any) -> str:
                return "FIRE"

    class Fine:  # a staticmethod's function takes what any function takes
        @staticmethod
        def rule(obs: Any) -> str:
            return "FIRE"

    assert knowfn.guide(Fine.rule, actions=A).params == ("obs",)


@pytest.mark.parametrize("deco", [knowfn.guide(actions=A), knowfn.constrain(actions=A),
                                  knowfn.feature(name="x")])
def test_calling_a_decorator_with_nothing_says_to_decorate_a_function(deco: Any) -> None:
    with pytest.raises(DefinitionError, match=r"decorates a function: write it above a def"):
        deco()


@pytest.mark.parametrize("actions", [["NOOP", "LEFT\x1b[2J\nRIGHT"], ["a", "b\tc"]])
def test_action_names_with_control_characters_are_refused_as_in_rule_files(
        actions: list[str]) -> None:
    with pytest.raises(DefinitionError, match="action names may not hold control characters"):
        knowfn.guide(lambda obs: actions[0], name="g", actions=actions)


def test_the_same_function_listed_twice_says_so_not_rename_one() -> None:
    @knowfn.guide(actions=A)
    def g(obs: Any) -> str:
        return "FIRE"

    with pytest.raises(ResolutionError, match=r"guide 'g' \(.*\) is listed twice; list it once"):
        knowfn.Tutor([g, g])


@pytest.mark.parametrize("q", ["12", {0: 9.0, 1: 0.0}, {4.0, 3.0}, [True, False],
                               [np.bool_(True), np.bool_(False)]])
def test_q_values_that_are_no_sequence_of_numbers_are_refused(q: object) -> None:
    @knowfn.guide(actions=A)
    def g(obs: Any) -> str:
        return "FIRE"

    tutor = knowfn.Tutor([g], seed=0)
    advice = tutor.advise(np.zeros(2))
    with pytest.raises(TypeError, match=r"takes one number per action"):
        tutor.feedback(advice, action=1, q_values=q, followed=False)
    tutor.feedback(advice, action=1, q_values=(x for x in (0.0, 1.0)), followed=False)
    tutor.feedback(advice, action=1, q_values=[np.float32(0.5), 1], followed=False)


def test_a_list_feature_cannot_be_changed_by_one_function_for_the_next() -> None:
    @knowfn.feature
    def items(obs: Any) -> list[int]:
        return [1, 2, 3]

    @knowfn.guide(actions=A)
    def a_mut(items: Any) -> str:
        items.append(99)
        return "NOOP"

    @knowfn.guide(actions=A)
    def b_read(items: Any) -> str:
        return "FIRE" if len(items) > 3 else "NOOP"

    tutor = knowfn.Tutor([a_mut, b_read], features=[items], seed=0)
    advice = tutor.advise(np.zeros(2))
    assert advice.action == 0  # b_read saw three items
    assert tutor.report().row("a_mut")["faults"] == 1


@knowfn.guide(actions=A)
def both(obs: Any) -> list[str]:
    return ["NOOP", "FIRE"]  # a tie in every state


def test_evaluation_ties_continue_after_pickling() -> None:
    tutor = knowfn.Tutor([both], seed=3)
    for _ in range(7):
        tutor.advise(np.zeros(2), record=False)
    copy = pickle.loads(pickle.dumps(tutor))
    ours = [tutor.advise(np.zeros(2), record=False).action for _ in range(40)]
    theirs = [copy.advise(np.zeros(2), record=False).action for _ in range(40)]
    assert ours == theirs and len(set(ours)) == 2
