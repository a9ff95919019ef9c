"""What the tutored SB3 algorithms share: the tau schedule and the feedback callback wiring."""

from __future__ import annotations

import numbers
from dataclasses import dataclass
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback

from knowfn.integrations.feedback import TutorFeedback
from knowfn.protocol import TutorProtocol


@dataclass(frozen=True, slots=True)
class TauSchedule:
    """Tutor4RL's tau (the paper's Listing 2): the probability of taking the tutor's action,
    linear from ``start`` to ``end`` over the first ``fraction`` of the run (SB3's
    ``exploration_fraction`` convention), then ``end``; ``decay_steps`` (env steps, as the
    project's ``DQNConfig.tau_decay_steps``) replaces the fraction when given, so a short
    ``learn`` call can be the start of a longer schedule."""

    start: float = 1.0
    end: float = 0.0
    fraction: float = 0.5
    decay_steps: int | None = None

    def __post_init__(self) -> None:
        for name in ("start", "end", "fraction"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, numbers.Real):
                raise ValueError(f"tau_{name} must be a number, got {type(v).__name__} {v!r}")
        if self.decay_steps is not None and (isinstance(self.decay_steps, bool) or
                                             not isinstance(self.decay_steps, numbers.Integral)):
            raise ValueError(f"tau_decay_steps must be a whole number of env steps or None, "
                             f"got {type(self.decay_steps).__name__} {self.decay_steps!r}")
        for name in ("start", "end"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"tau_{name} is a probability: expected 0..1, got {v!r}")
        if not 0.0 <= self.fraction <= 1.0:
            raise ValueError(f"tau_fraction is a share of the run: expected 0..1, got "
                             f"{self.fraction!r}")
        if self.decay_steps is not None and self.decay_steps < 0:
            raise ValueError(f"tau_decay_steps must be >= 0 or None, got {self.decay_steps!r}")

    def __call__(self, progress_remaining: float, num_timesteps: int) -> float:
        """Tau at SB3's ``_current_progress_remaining`` (1 at the start, 0 at the end), or at
        ``num_timesteps`` when ``decay_steps`` is set."""
        if self.decay_steps is not None:
            done, span = float(num_timesteps), float(self.decay_steps)
        else:
            done, span = 1.0 - progress_remaining, self.fraction
        if span <= 0.0 or done >= span:
            return self.end
        return self.start + (self.end - self.start) * done / span


def warn_if_spent(model: Any, total_timesteps: int, reset_num_timesteps: bool) -> None:
    """A ``learn(..., reset_num_timesteps=False)`` that goes on counting the model's own
    timesteps (SB3's resume) where a decaying tau is already at its end: the tutor would
    never lead, and nothing would say so (a schedule given at ``load`` reads as if it
    applied). Warned, with the two ways to have it act."""
    import warnings

    s = model.tau_schedule
    done = int(getattr(model, "num_timesteps", 0))
    if reset_num_timesteps or done <= 0 or s.start <= s.end:
        return
    progress = 1.0 - done / float(done + max(1, int(total_timesteps)))
    if s(progress, done) > s.end:
        return
    counted = (f"tau_decay_steps={s.decay_steps:,} env steps" if s.decay_steps is not None
               else f"tau_fraction={s.fraction:g} of all {done + total_timesteps:,} steps")
    warnings.warn(f"{type(model).__name__}.learn(reset_num_timesteps=False): the model has "
                  f"{done:,} timesteps and its tau schedule ({counted}) is already at "
                  f"tau_end={s.end:g}, so the tutor will not lead; learn(..., "
                  f"reset_num_timesteps=True) restarts the schedule, or give a tau_decay_steps "
                  f"past {done:,} (e.g. load(..., tau_decay_steps={done + total_timesteps}))",
                  UserWarning, stacklevel=3)


def with_feedback(model: Any, tutor: TutorProtocol | None, callback: Any,
                  feedback_starts: int | None) -> tuple[BaseCallback, TutorFeedback]:
    """``callback`` (anything SB3's ``learn`` accepts) with a :class:`TutorFeedback` for
    ``tutor`` in front; a TutorFeedback the caller passed for the same tutor is reused (never
    two feedback calls per step)."""
    if tutor is None:
        raise ValueError(f"{type(model).__name__} has no tutor: pass tutor=knowfn.Tutor(...) "
                         f"when building it (or to {type(model).__name__}.load(..., tutor=...))")
    mine = _feedback_in(callback, tutor)
    if mine is not None:  # (alone, or inside a list or CallbackList: it sends the feedback)
        return (CallbackList(callback) if isinstance(callback, list) else callback), mine
    feedback = TutorFeedback(tutor, feedback_starts=feedback_starts)
    if callback is None:
        return feedback, feedback
    if isinstance(callback, list):
        callback = CallbackList(callback)
    elif not isinstance(callback, BaseCallback):
        callback = ConvertCallback(callback)
    return CallbackList([feedback, callback]), feedback


def _feedback_in(callback: Any, tutor: TutorProtocol) -> TutorFeedback | None:
    """The caller's own TutorFeedback for ``tutor``: ``callback`` itself, or one inside a
    list or CallbackList (nested too); None if there is none."""
    if isinstance(callback, TutorFeedback) and callback.tutor is tutor:
        return callback
    items = callback if isinstance(callback, list) else getattr(callback, "callbacks", None)
    if not isinstance(items, list):
        return None
    for item in items:
        found = _feedback_in(item, tutor)
        if found is not None:
            return found
    return None


TAU_KEYWORDS = {"tau_start": "start", "tau_end": "end", "tau_fraction": "fraction",
                "tau_decay_steps": "decay_steps"}


def after_load(model: Any, kwargs: dict[str, Any]) -> Any:
    """A loaded tutored model as the keywords given to ``load`` ask: SB3's ``load`` sets
    them as plain attributes, so ``tau_start=0`` would leave the saved schedule in charge;
    the schedule is rebuilt from them (the rest as saved), and a tutor given at load is
    checked against the env, as the constructor checks it."""
    from dataclasses import replace

    from knowfn.integrations.vecadvice import check_fits
    from knowfn.suggest import did_you_mean

    for k in kwargs:  # (SB3 sets any keyword as an attribute: a typo would change nothing)
        # (SB3's own tau, the target network's Polyak coefficient, is not a tutoring one)
        if k.startswith(("tau_", "feedback_")) and k not in (*TAU_KEYWORDS, "feedback_starts"):
            hint = did_you_mean(k, [*TAU_KEYWORDS, "feedback_starts"])
            raise TypeError(f"{type(model).__name__}.load: unknown keyword {k!r}{hint}; the "
                            f"tutoring keywords are {', '.join(TAU_KEYWORDS)}, tutor and "
                            f"feedback_starts")
    changes = {TAU_KEYWORDS[k]: v for k, v in kwargs.items() if k in TAU_KEYWORDS}
    if changes:
        model.tau_schedule = replace(model.tau_schedule, **changes)
    if getattr(model, "tutor", None) is not None and model.env is not None:
        check_fits(model.tutor, model.env, f"{type(model).__name__}.load")
    return model
