"""Registry: unique names, default registry, module registration, listing."""

from __future__ import annotations

import pytest

import knowfn
from knowfn.errors import RegistryError
from tests.knowfn import kf_module


def test_duplicate_name_names_both_definitions() -> None:
    reg = knowfn.Registry("mine")
    reg.add(kf_module.push_under)
    reg.add(kf_module.push_under)  # the same object again is fine (re-import)

    @knowfn.guide(actions=kf_module.ACTIONS)
    def push_under(obs):
        return 0

    with pytest.raises(RegistryError) as err:
        reg.add(push_under)
    msg = str(err.value)
    assert "push_under" in msg and "kf_module.py" in msg and "test_registry.py" in msg


def test_register_module_collects_module_level_objects() -> None:
    reg = knowfn.Registry()
    added = reg.register("tests.knowfn.kf_module")
    assert {o.name for o in added} == {"angle", "falling", "push_under", "stay_on_track",
                                       "uses_registry_feature"}
    assert [f.name for f in reg.functions()] == ["push_under", "stay_on_track",
                                                 "uses_registry_feature"]
    assert [f.name for f in reg.features()] == ["angle", "falling"]
    assert "angle" in reg and len(reg) == 5 and reg.get("push_under") is kf_module.push_under
    reg.remove("uses_registry_feature")
    t = knowfn.Tutor.from_registry(reg)
    assert t.advise([0.0, 0.0, 0.1, 0.0]).action == 1


def test_registry_errors_are_clear() -> None:
    reg = knowfn.Registry()
    with pytest.raises(RegistryError, match=r"cannot import module 'no\.such\.mod'"):
        reg.register("no.such.mod")
    with pytest.raises(RegistryError, match="nothing called 'x'"):
        reg.get("x")
    with pytest.raises(RegistryError, match="decorate it"):
        reg.add(print)  # type: ignore[arg-type]


def test_registry_decorators_register() -> None:
    reg = knowfn.Registry()

    @reg.feature
    def x(obs):
        return obs

    @reg.guide(actions=["a", "b"])
    def g(x):
        return int(x > 0)

    assert reg.get("g") is g and reg.get("x") is x
    assert knowfn.Tutor.from_registry(reg).advise(5).action == 1


def test_default_registry_features_are_visible_to_tutors() -> None:
    @knowfn.feature
    def knowfn_test_only_feature(obs):
        return obs

    @knowfn.guide(actions=["a", "b"])
    def reads_it(knowfn_test_only_feature):
        return knowfn_test_only_feature

    # Not in the module globals, not passed: unknown until registered.
    reads_it_fn = reads_it
    knowfn.register(knowfn_test_only_feature)
    try:
        assert knowfn.Tutor([reads_it_fn]).advise(1).action == 1
    finally:
        knowfn.default_registry.remove("knowfn_test_only_feature")
