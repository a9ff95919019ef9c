"""A small tutor implementing knowfn.protocol, for agent tests that need no knowfn core."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from knowfn.protocol import Advice


class FakeTutor:
    """``policy(obs) -> action | None`` and ``forbid(obs) -> list of forbidden actions``.

    Records every feedback call, and keeps a tiny checkpointable state (a counter).
    """

    def __init__(self, policy: Callable[[Any], int | None] | None = None,
                 forbid: Callable[[Any], list[int]] | None = None,
                 actions: tuple[str, ...] = ("left", "right")) -> None:
        self._actions = actions
        self.policy, self.forbid = policy, forbid
        self.feedback_calls: list[dict[str, Any]] = []
        self.advised = 0

    @property
    def actions(self) -> tuple[str, ...]:
        return self._actions

    def advise(self, obs: Any, info: Mapping[str, Any] | None = None, *,
               record: bool = True) -> Advice:
        self.advised += record
        n = len(self._actions)
        mask = np.ones(n, bool)
        forbidden: dict[str, tuple[int, ...]] = {}
        if self.forbid is not None:
            bad = self.forbid(obs)
            if bad:
                mask[list(bad)] = False
                forbidden["forbid"] = tuple(bad)
        action = self.policy(obs) if self.policy is not None else None
        if action is not None and not mask[action]:
            action = None
        weights = np.zeros(n)
        votes: dict[str, tuple[float, ...]] = {}
        if action is not None:
            weights[action] = 1.0
            votes["policy"] = tuple(weights.tolist())
        return Advice(action, weights, mask, votes, forbidden, ())

    def feedback(self, advice: Advice, *, action: int, q_values: Any = None,
                 followed: bool = False, td_advantage: float | None = None) -> None:
        self.feedback_calls.append({"action": action, "q": q_values, "followed": followed,
                                    "adv": td_advantage, "advice": advice})

    def report(self) -> Any:
        raise NotImplementedError

    def state_dict(self) -> dict[str, Any]:
        return {"advised": self.advised, "arr": np.arange(3)}

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.advised = int(state["advised"])


def good_cartpole(obs: Any) -> int:
    """Push in the direction the pole is falling (scores ~200+)."""
    return 1 if obs[2] + 0.5 * obs[3] > 0 else 0


#: The CartPole rule file the CLI and run-folder tests train with (two guides, a constrain).
CARTPOLE_RULES = """\
knowfn: 1
name: cartpole-basics
actions: [left, right]
rules:
  - name: push_right
    when: obs[2] + 0.5*obs[3] > 0
    prefer: right
  - name: push_left
    when: obs[2] + 0.5*obs[3] <= 0
    prefer: left
  - name: not_right_when_fast
    when: obs[1] > 1.5
    forbid: [right]
"""


def train_cartpole_run(tmp: Any, steps: int) -> Any:
    """A small finished CartPole run folder with CARTPOLE_RULES as its tutor, trained through
    the CLI (``tmp``: a folder; returns ``tmp / "run"``)."""
    from knowfn.cli import main

    rules = tmp / "cartpole.yaml"
    rules.write_text(CARTPOLE_RULES)
    out = tmp / "run"
    assert main(["train", "--env", "CartPole-v1", "--rules", str(rules), "--steps", str(steps),
                 "--set", "learning_starts=100", "--set", "mlp_hidden=16",
                 "--set", "batch_size=16", "--out", str(out), "--no-progress"]) == 0
    return out
