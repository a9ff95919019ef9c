"""knowfn beside the agents people already use (an optional extra: ``pip install knowfn[sb3]``).

* :class:`TutorAdvice`, :class:`ConstrainMask` — Gymnasium wrappers (any agent): the tutor's
  advice in ``info``, its constrain mask as ``action_masks()`` (sb3-contrib's MaskablePPO).
* :mod:`knowfn.integrations.sb3` (needs stable-baselines3 / sb3-contrib): :class:`TutoredDQN`
  (Listing 2 in SB3's DQN), :class:`TutoredMaskablePPO`, the :class:`TutorFeedback` callback and
  :func:`~knowfn.integrations.sb3.train`, which trains into a knowfn run folder.

Importing this package imports gymnasium only; the SB3 names load SB3 on first use. knowfn's
core never imports this package (``tests/test_layers.py`` checks).
"""

from __future__ import annotations

from typing import Any

from knowfn.integrations.wrappers import KEY, ConstrainMask, TutorAdvice, advice_info

_SB3 = {
    "TutoredDQN": "knowfn.integrations.dqn",
    "MaskedReplayBuffer": "knowfn.integrations.dqn",
    "TutoredMaskablePPO": "knowfn.integrations.ppo",
    "TutoredMaskablePolicy": "knowfn.integrations.ppo",
    "TutorFeedback": "knowfn.integrations.feedback",
    "TauSchedule": "knowfn.integrations.tau",
    "VecAdvice": "knowfn.integrations.vecadvice",
}


def __getattr__(name: str) -> Any:
    module = _SB3.get(name)
    if module is None:
        raise AttributeError(f"module 'knowfn.integrations' has no attribute {name!r}")
    import importlib

    try:
        return getattr(importlib.import_module(module), name)
    except ImportError as exc:
        raise ImportError(f"knowfn.integrations.{name} needs Stable-Baselines3 and sb3-contrib "
                          f"({exc}); install them with `pip install knowfn[sb3]`") from exc


__all__ = ["KEY", "ConstrainMask", "MaskedReplayBuffer", "TauSchedule", "TutorAdvice",
           "TutorFeedback", "TutoredDQN", "TutoredMaskablePPO", "TutoredMaskablePolicy",
           "VecAdvice", "advice_info"]
