"""Module-level knowledge used by the tests (pickling by reference, module registration)."""

from __future__ import annotations

import knowfn

ACTIONS = ["left", "right"]


@knowfn.feature
def angle(obs):
    """The pole's angle."""
    return obs[2]


@knowfn.feature
def falling(angle, obs):
    """Where the pole is falling: angle plus a little angular velocity."""
    return angle + 0.5 * obs[3]


@knowfn.guide(actions=ACTIONS, weight=2.0)
def push_under(falling):
    """Push the cart under the pole."""
    return "right" if falling > 0 else "left"


@knowfn.constrain(actions=ACTIONS)
def stay_on_track(obs):
    if obs[0] > 2.0:
        return ["right"]
    if obs[0] < -2.0:
        return ["left"]
    return None


def plain(obs):
    """An undecorated function (for decorating in tests)."""
    return obs[2]


@knowfn.guide(actions=["a", "b"])
def uses_registry_feature(knowfn_pickle_test_feature):
    """Reads a feature that only a registry provides."""
    return int(knowfn_pickle_test_feature)
