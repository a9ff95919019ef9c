"""Decorators, KnowledgeFunction/Feature objects, pickling."""

from __future__ import annotations

import dataclasses
import pickle

import pytest

import knowfn
from knowfn.core import Kind
from knowfn.errors import DefinitionError
from tests.knowfn import kf_module


def test_decorator_makes_frozen_callable_object_with_metadata() -> None:
    @knowfn.guide(actions=["a", "b"], weight=0.5, tags=["x"])
    def pick(ball_x, obs):
        """Pick an action.

        Longer text that is not part of the description."""
        return "a" if ball_x else "b"

    assert isinstance(pick, knowfn.KnowledgeFunction)
    assert pick.name == "pick" and pick.kind is Kind.GUIDE and pick.weight == 0.5
    assert pick.actions == ("a", "b") and pick.params == ("ball_x", "obs")
    assert pick.description == "Pick an action." and pick.tags == ("x",)
    assert pick.source is not None and pick.source.file.endswith("test_core.py")
    assert pick.source.line is not None and pick.source.line > 0
    assert pick(ball_x=1, obs=None) == "a" and pick(0, None) == "b"
    with pytest.raises(dataclasses.FrozenInstanceError):
        pick.weight = 3.0  # type: ignore[misc]
    assert "\n" not in repr(pick) and "pick" in repr(pick)


def test_bare_decorator_works_and_uses_tutor_actions() -> None:
    @knowfn.guide
    def always_first(obs):
        return 0

    @knowfn.constrain
    def never_second(obs):
        return [1, 0]  # a 0/1 mask: forbid the second action

    assert always_first.kind is Kind.GUIDE and always_first.actions is None
    assert never_second.kind is Kind.CONSTRAIN
    t = knowfn.Tutor([always_first, never_second], actions=["x", "y"])
    assert t.advise(None).action == 0


def test_feature_decorator_bare_and_with_name() -> None:
    @knowfn.feature
    def speed(obs):
        return obs

    @knowfn.feature(name="velocity", description="d")
    def v(obs):
        return obs

    assert speed.name == "speed" and speed.params == ("obs",) and speed(3) == 3
    assert v.name == "velocity" and v.description == "d"


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda: knowfn.guide("LEFT"), "keyword-only"),
        (lambda: knowfn.guide(actions="LEFT")(kf_module.plain), "list of names"),
        (lambda: knowfn.guide(weight=-1, actions=["a"])(kf_module.angle.fn), "weight"),
        (lambda: knowfn.guide(weight=float("nan"), actions=["a"])(kf_module.angle.fn), "weight"),
        (lambda: knowfn.constrain(weight=1e308, actions=["a"])(kf_module.plain),
         r"constrain 'plain' \(.*kf_module.py:\d+\): weight must be a finite number in "
         r"0\.\.1e\+06 \(knowfn.core.MAX_WEIGHT\), got 1e\+308; .*scale them down"),
        (lambda: knowfn.guide(weight=float("inf"), actions=["a"])(kf_module.plain), "0..1e"),
        (lambda: knowfn.guide(actions=["a", "a"])(kf_module.angle.fn), "unique"),
        (lambda: knowfn.guide(lambda obs: 0), "name="),
        (lambda: knowfn.guide(kf_module.push_under), "already decorated"),
        (lambda: knowfn.feature(lambda obs: 0), "name="),
    ],
)
def test_bad_declarations_are_clear_errors(make, message) -> None:
    with pytest.raises(DefinitionError, match=message):
        make()


def test_varargs_and_reserved_names_are_rejected() -> None:
    def star(*args):
        return None

    def obs(x):
        return x

    with pytest.raises(DefinitionError, match=r"\*args"):
        knowfn.guide(star)
    with pytest.raises(DefinitionError, match="reserved"):
        knowfn.feature(obs)


def test_async_and_generator_functions_are_refused_at_decoration() -> None:
    """They were accepted, then faulted in every state ("got coroutine"), with a
    "coroutine was never awaited" warning on top."""
    async def push(obs):
        return "right"

    def walk(obs):
        yield "left"

    async def stream(obs):
        yield "left"

    for fn, what in ((push, "an async function"), (walk, "a generator function"),
                     (stream, "an async function")):
        with pytest.raises(DefinitionError, match=rf"{fn.__name__}' is {what}.*write a plain "
                                                  r"def that returns"):
            knowfn.guide(actions=["left", "right"])(fn)
        with pytest.raises(DefinitionError, match=what):
            knowfn.constrain(actions=["left", "right"])(fn)


def test_functions_without_actions_are_named_with_the_fix() -> None:
    """A bare @knowfn.guide (no actions) said only "pass actions=[...] to the Tutor", which a
    CLI user cannot do, and named no function."""
    from knowfn.errors import ResolutionError

    @knowfn.guide
    def push(obs):
        return 1

    with pytest.raises(ResolutionError, match=r"no function declares its actions \(guide "
                                              r"'push' \(.*test_core\.py:\d+\)\): write "
                                              r"@knowfn\.guide\(actions=\[\.\.\.\]\)"):
        knowfn.Tutor([push])


def test_module_level_objects_pickle_by_reference() -> None:
    for obj in (kf_module.push_under, kf_module.stay_on_track, kf_module.angle):
        assert pickle.loads(pickle.dumps(obj)) is obj


def test_non_module_objects_pickle_by_value() -> None:
    kf = knowfn.core.make_function(kf_module.plain, Kind.GUIDE, name="copy", actions=["a"])
    back = pickle.loads(pickle.dumps(kf))
    assert back is not kf and back.name == "copy" and back.params == kf.params
    assert back(obs=[0, 0, 7, 0]) == 7


def _plain(obs: object) -> None:
    return None


@pytest.mark.parametrize(("options", "says"), [
    ({"tags": "safety"}, "tags must be a list of names, got the string 'safety'"),  # was letters
    ({"tags": 5}, "tags must be a list of names, got 5"),
    ({"tags": ["a", ""]}, "tags must be non-empty strings"),
    ({"actions": 5}, "actions must be a list of names, got 5"),
    ({"name": 3}, "name= must be a non-empty string, got 3"),
    ({"description": 3}, "description= must be a string, got 3"),
])
def test_decorator_options_of_the_wrong_kind_are_definition_errors(options: dict[str, object],
                                                                    says: str) -> None:
    with pytest.raises(DefinitionError) as err:
        knowfn.guide(**options)(_plain)  # type: ignore[call-overload]
    assert says in str(err.value)


def test_features_and_tutor_take_lists_not_one_object() -> None:
    from knowfn.errors import ResolutionError

    @knowfn.feature
    def speed(obs: object) -> float:
        return 1.0

    with pytest.raises(DefinitionError, match=r"got one; write features=\[speed\]"):
        knowfn.guide(features=speed)(_plain)  # type: ignore[call-overload]
    g = knowfn.guide(actions=["a", "b"])(_plain)
    with pytest.raises(ResolutionError, match=r"got one: write Tutor\(\[_plain\]\)"):
        knowfn.Tutor(g)  # type: ignore[arg-type]
    for actions in ([0, 1], ["", "L"]):
        with pytest.raises(ResolutionError, match="action names must be non-empty strings"):
            knowfn.Tutor([knowfn.guide(_plain)], actions=actions)  # type: ignore[list-item]
    with pytest.raises(ValueError, match="half_life must be a finite number, got 'x'"):
        knowfn.Tutor([g], half_life="x")  # type: ignore[arg-type]
