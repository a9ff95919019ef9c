"""DQfD's pre-training phase (Hester et al. 2018), on the tutor's warm-up.

With ``DQNConfig.pretrain_updates = N > 0`` and a tutor, the loop stops once, at step
``learning_starts`` — when the replay holds the warm-up, which is the tutor's play while tau
starts at 1 — and runs ``N`` gradient updates on it before the agent takes its first action
of its own: the same update as every later one (TD, n-step when on, and the imitation and
margin terms when on), so Q already ranks the tutor's actions first where it was trusted and
values the states its play reached — without the imitation's Q-filter, though: the filter
steps aside where the agent's own Q-values prefer another action, and before the first update
those are a random network's (on CartPole with the classic preset's δ = 0, three seeds of
five balanced 9 steps greedily right after a filtered pre-training; docs/experiment.md).
DQfD's pre-training has no filter either. The target network is copied every
``target_update_interval / train_freq`` updates (the same number of updates between copies
as in the loop) and once at the end. DQfD pre-trains for 750k updates on human play; here N is
a few thousand, on the run's own warm-up, which costs N update times once (docs/transfer.md).
An interrupted pre-training (Ctrl-C in ``learn()``) goes on with the updates it had left at
the next ``learn()`` (``DQN.pretrained`` counts the ones done; it is checkpointed).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from agents.config import DQNConfig
    from agents.learner import Learner
    from agents.replay import ReplayBuffer
    from agents.updaters import Updater


def nothing_to_imitate(config: DQNConfig, replay: ReplayBuffer) -> str | None:
    """Why the supervised terms have nothing to learn from, or None: the tutor advised no
    action in any warm-up state (a tutor of constrains only, or guides that abstain there),
    so imitation, the margin and pre-training's supervision are zero and would stay silent.
    Checked once, when learning starts."""
    labels = getattr(replay, "labels", None)
    n = len(replay)
    if (config.imitation <= 0 and config.margin_loss <= 0) or labels is None or n == 0:
        return None
    if bool((labels[:n] >= 0).any()):
        return None
    on = [f"{k}={v:g}" for k, v in (("imitation", config.imitation),
                                    ("margin_loss", config.margin_loss)) if v > 0]
    pre = (f"; the {config.pretrain_updates:,} pre-training updates are TD only"
           if config.pretrain_updates > 0 else "")
    off = " ".join(f"--set {t.split('=')[0]}=0" for t in
                   [*on, *(["pretrain_updates"] if config.pretrain_updates > 0 else [])])
    return (f"the tutor advised no action in any of the {n:,} warm-up states (a tutor of "
            f"constrains only, or guides that abstain there): {' and '.join(on)} has nothing "
            f"to imitate{pre}; its masks still apply. Add a guide, or turn them off "
            f"({off})")


def short_warm_up(config: DQNConfig, replay: ReplayBuffer, at: int) -> str | None:
    """Why pre-training at step ``at`` will not see the warm-up, or None: the replay holds
    fewer transitions than the steps before it (a run resumed from a checkpoint saved without
    its replay, ``checkpoint_replay=False``)."""
    n, expected = len(replay), min(at, getattr(replay, "capacity", config.buffer_size))
    if config.pretrain_updates <= 0 or n >= expected:
        return None
    what = (f"its {config.pretrain_updates:,} updates are skipped (fewer than a minibatch, "
            f"{config.batch_size})" if n < config.batch_size
            else f"its {config.pretrain_updates:,} updates run on those {n:,} only")
    return (f"pre-training at step {at:,}: the replay holds {n:,} transitions, not the "
            f"warm-up's {expected:,} (a run resumed from a checkpoint saved without its "
            f"replay, checkpoint_replay=False?): {what}. Resume from a checkpoint with the "
            f"replay, or start the run again")


def pretrain(updates: int, *, step: int, config: DQNConfig, updater: Updater,
             learner: Learner, replay: ReplayBuffer, rng: np.random.Generator,
             margin_coef: float, done: int = 0) -> int:
    """Run pre-training's updates ``done + 1 .. updates`` at env step ``step`` (``done``:
    those an interrupted call already ran; none while the replay holds fewer than a
    minibatch); returns how many ran. The target copies fall on the same updates as in an
    uninterrupted call."""
    if len(replay) < config.batch_size or done >= updates:
        return 0
    every = max(1, config.target_update_interval // config.train_freq)
    if done and done % every == 0:  # (an interrupt may have come between its update and
        learner.sync_target()        # its copy; copying again changes nothing otherwise)
    for i in range(done + 1, updates + 1):
        updater.submit(step, replay.sample(config.batch_size, rng), margin_coef,
                       pretraining=True)
        if i % every == 0 or i == updates:
            updater.finish()
            learner.sync_target()
    return updates - done
