"""The effect of each rule on the tutor's return, measured by playing without it.

:func:`ablate` plays the tutor alone, exactly as ``knowfn play`` does (its advice is the
action; the fallback, inside the constrains' mask, where it has none; see
:mod:`knowfn.playing`), once with every rule and once with each rule left out in turn,
guides and constrains alike (features are not rules: they stay). The **effect** of a rule
is the mean return with every rule minus the mean return without it: positive means the
rule helps, negative that the tutor does better without it.

Pairing: the games are the pairs (seed, episode) for every seed in ``seeds`` and episode
``0 .. episodes-1``. Game (s, e) resets the env with ``seed = s * 1_000_000 + e``
(:func:`game_seed`), builds a fresh tutor seeded with that number (its tie-breaks) and draws
the ``random`` fallback from ``random.Random`` of it too, for every variant. So each variant
plays the *same* games, and a rule's effect is the mean of per-game differences.

Interval: a two-sided 90% Student t interval (the project's default band, as in ``knowfn
compare``) over those paired differences, across all seeds × episodes: ``mean ± t(n-1) ·
sd / sqrt(n)``. It treats the games as independent draws, which they are when every game
starts from its own random state. On a deterministic env (Breakout's paper preset: no noop
starts, no sticky actions) every seed replays the same game, the differences are all equal
and the interval has zero width without meaning anything: there the caller must make games
differ, with sticky actions (``make_env`` building the env with ``sticky_actions=0.25``;
``knowfn play --ablate`` does this for breakout unless ``--sticky`` is given) or an env
whose ``reset(seed=...)`` draws a random start (every Gymnasium classic-control env).

Shapley: the more rules, the likelier some back each other up, and two rules that cover the
same states both look useless when left out one at a time. Above ten rules (or when
``shapley_samples`` is given) :func:`ablate` therefore estimates Shapley values, which share
that credit. Sample k plays game ``k mod n_games`` for every prefix of a random order of the
rules, from no rule (the fallback alone) to all; a rule's effect is the mean over samples of
the return gained when it joined (its marginal contribution), with the same t interval over
samples. In every sample the contributions add up to ``return(all rules) − return(no
rule)`` on that game, so the effects add up to the baseline minus the fallback alone's mean
over the sampled games (exactly that when the samples are a multiple of the games). The
default, one sample per game, costs about what leaving one out does (R + 1 games per game).

The result, :class:`Ablation`, prints as a table with findings lines and is saved as
``ablation.json`` in a run folder (:data:`ABLATION_FILE`; format in :meth:`Ablation.to_dict`).
This module is knowfn's core floor: it takes an env *factory*, never imports an env package.
"""

from __future__ import annotations

import math
import random
from collections.abc import Callable, Sequence
from numbers import Integral
from typing import Any

from knowfn.ablation.result import ABLATION_FILE, LEAVE_ONE_OUT, SHAPLEY, Ablation, RuleEffect
from knowfn.core import Feature, KnowledgeFunction
from knowfn.errors import KnowfnError
from knowfn.playing import DEFAULT_MAX_STEPS, Advisor, NoRules, check_fallback, play_game
from knowfn.stats import LEVEL, Interval, t_interval, t_quantile

#: Above this many rules, :func:`ablate` estimates Shapley values instead of leaving one out.
MAX_LEAVE_ONE_OUT = 10
#: Episodes per seed are below this, so that :func:`game_seed` never gives two games one seed.
EPISODE_STRIDE = 1_000_000


def game_seed(seed: int, episode: int) -> int:
    """The env (and tutor, and fallback) seed of game (seed, episode): distinct per game."""
    return seed * EPISODE_STRIDE + episode


# -- playing the variants ---------------------------------------------------------------
class _Player:
    """Plays game g with a subset of the rules, once: every return is cached, so Shapley's
    orders share the games they have in common (no rule, every rule)."""

    def __init__(self, env: Any, functions: Sequence[KnowledgeFunction],
                 actions: tuple[str, ...], features: tuple[Feature, ...], max_steps: int,
                 fallback: str) -> None:
        self.env, self.functions, self.actions, self.features = env, functions, actions, features
        self.max_steps, self.fallback = max_steps, fallback
        self._cache: dict[tuple[frozenset[int], int], float] = {}

    def score(self, members: frozenset[int], seed: int) -> float:
        key = (members, seed)
        if key not in self._cache:
            self._cache[key] = self._play(members, seed)
        return self._cache[key]

    def _play(self, members: frozenset[int], seed: int) -> float:
        from knowfn.tutor import Tutor

        tutor: Advisor = NoRules(self.actions)
        if members:
            tutor = Tutor([f for i, f in enumerate(self.functions) if i in members],
                          actions=self.actions, features=self.features, seed=seed,
                          slow_call_ms=None)
        game = play_game(tutor, self.env, seed=seed, max_steps=self.max_steps,
                         fallback=self.fallback, rng=random.Random(seed))
        if not math.isfinite(game.score):
            raise KnowfnError(f"game with env seed {seed} returned {game.score}: an ablation "
                              f"needs finite returns")
        return game.score


def _leave_one_out(player: _Player, games: list[int],
                   progress: Callable[[str], None] | None) -> tuple[list[float], list[list[float]]]:
    everyone = frozenset(range(len(player.functions)))
    base = [player.score(everyone, g) for g in games]
    diffs: list[list[float]] = []
    for i, f in enumerate(player.functions):
        if progress is not None:
            progress(f"without {f.name!r} ({i + 1}/{len(player.functions)}, "
                     f"{len(games)} games)")
        diffs.append([b - player.score(everyone - {i}, g) for b, g in zip(base, games,
                                                                          strict=True)])
    return base, diffs


def _shapley(player: _Player, games: list[int], samples: int, order_seed: str,
             progress: Callable[[str], None] | None) -> tuple[list[float], list[list[float]]]:
    n = len(player.functions)
    rng = random.Random(order_seed)
    contributions: list[list[float]] = [[] for _ in range(n)]
    for k in range(samples):
        if progress is not None:
            progress(f"Shapley sample {k + 1}/{samples}")
        g = games[k % len(games)]
        order = list(range(n))
        rng.shuffle(order)
        members: frozenset[int] = frozenset()
        before = player.score(members, g)
        for i in order:
            members = members | {i}
            after = player.score(members, g)
            contributions[i].append(after - before)
            before = after
    everyone = frozenset(range(n))
    return [player.score(everyone, g) for g in games], contributions

# -- the API ----------------------------------------------------------------------------
def _actions_of(functions: Sequence[KnowledgeFunction], given: Sequence[str] | None
                ) -> tuple[str, ...]:
    from knowfn.resolve import tutor_actions

    return tutor_actions(list(functions), given, getattr(functions, "actions", None))


def _check_env(env: Any, actions: tuple[str, ...]) -> None:
    n = getattr(getattr(env, "action_space", None), "n", None)
    if n is not None and int(n) != len(actions):
        raise KnowfnError(f"the rules have {len(actions)} actions {list(actions)}, the env has "
                          f"{int(n)}; give rules written for this env")


def _env_name(env: Any) -> str:
    spec = getattr(env, "spec", None)
    return str(getattr(spec, "id", None) or type(getattr(env, "unwrapped", env)).__name__)


def _count(x: Any) -> bool:
    """A whole number (numpy's too), not a bool (True episodes would be written as true)."""
    return isinstance(x, Integral) and not isinstance(x, bool)


def _check_games(episodes: int, seeds: tuple[int, ...], max_steps: int) -> None:
    if not _count(episodes) or not 1 <= episodes < EPISODE_STRIDE:
        raise KnowfnError(f"episodes must be an integer from 1 to {EPISODE_STRIDE - 1}, got "
                          f"{episodes!r}")
    if not seeds or any(not isinstance(s, Integral) or isinstance(s, bool) or s < 0
                        for s in seeds):
        raise KnowfnError(f"seeds must be a non-empty list of integers >= 0, got "
                          f"{list(seeds)}")
    if len(set(seeds)) != len(seeds):
        raise KnowfnError(f"seeds must differ (a repeated seed replays the same games), got "
                          f"{list(seeds)}")
    if episodes * len(seeds) < 2:
        raise KnowfnError("an interval needs at least 2 games: play more episodes or seeds")
    if not _count(max_steps) or max_steps < 1:
        raise KnowfnError(f"max_steps must be an integer >= 1, got {max_steps!r}")


def ablate(functions: Sequence[KnowledgeFunction], make_env: Callable[[], Any], *,
           actions: Sequence[str] | None = None, episodes: int = 10,
           seeds: Sequence[int] = (0, 1, 2), max_steps: int = DEFAULT_MAX_STEPS,
           fallback: str = "noop", shapley_samples: int | None = None,
           method: str = "auto", features: Sequence[Feature] = (),
           env_name: str | None = None, sticky: float | None = None,
           progress: Callable[[str], None] | None = None) -> Ablation:
    """Play the tutor with every rule and without each one; the effect of each rule.

    ``functions``: the rules (a RuleSet brings its actions; otherwise ``actions`` or the
    functions' declared ones). ``make_env()`` is called once for an env that every game
    resets with its own seed (:func:`game_seed`), and closed at the end. ``episodes`` per
    seed, each capped at ``max_steps``; ``fallback`` as in ``knowfn play``.
    ``method``: ``auto`` (leave-one-out up to :data:`MAX_LEAVE_ONE_OUT` rules, Shapley
    above, or when ``shapley_samples`` is given), ``leave-one-out`` or ``shapley``
    (``shapley_samples`` random orders, default one per game). ``env_name`` and
    ``sticky`` are recorded (default: the env's Gymnasium id; None). ``progress`` gets
    a line before each variant (or sample). See the module docstring for the pairing, the
    interval and why a deterministic env needs sticky actions.
    """
    fns = list(functions)
    if not fns:
        raise KnowfnError("ablate needs at least one rule")
    seeds = tuple(int(s) if isinstance(s, Integral) else s for s in seeds)
    _check_games(episodes, seeds, max_steps)
    episodes, max_steps = int(episodes), int(max_steps)  # (numpy's: plain ints for the JSON)
    check_fallback(fallback)
    if method not in ("auto", LEAVE_ONE_OUT, SHAPLEY):
        raise KnowfnError(f"method must be 'auto', {LEAVE_ONE_OUT!r} or {SHAPLEY!r}, got "
                          f"{method!r}")
    if shapley_samples is not None and (isinstance(shapley_samples, bool)
                                        or not isinstance(shapley_samples, int)
                                        or shapley_samples < 2):
        raise KnowfnError(f"shapley_samples must be an integer >= 2, got {shapley_samples!r}")
    if method == "auto":
        method = SHAPLEY if shapley_samples is not None or len(fns) > MAX_LEAVE_ONE_OUT \
            else LEAVE_ONE_OUT
    names = [f.name for f in fns]
    if len(set(names)) != len(names):
        raise KnowfnError(f"rule names must be unique, got {names}")
    acts = _actions_of(functions, actions)
    games = [game_seed(s, e) for s in seeds for e in range(episodes)]
    env = make_env()
    try:
        _check_env(env, acts)
        player = _Player(env, fns, acts, tuple(features), max_steps, fallback)
        if method == SHAPLEY:
            samples = shapley_samples if shapley_samples is not None else len(games)
            base, diffs = _shapley(player, games, samples, f"knowfn-shapley:{seeds}", progress)
        else:
            base, diffs = _leave_one_out(player, games, progress)
        name = env_name if env_name is not None else _env_name(env)
    finally:
        close = getattr(env, "close", None)
        if callable(close):
            close()
    rows = tuple(RuleEffect(f.name, f.kind.value, *t_interval(d), len(d))
                 for f, d in zip(fns, diffs, strict=True))
    return Ablation(t_interval(base), rows, method, episodes, seeds, name, sticky)


__all__ = [
    "ABLATION_FILE", "LEAVE_ONE_OUT", "LEVEL", "MAX_LEAVE_ONE_OUT", "SHAPLEY", "Ablation",
    "Interval", "RuleEffect", "ablate", "game_seed", "t_interval", "t_quantile",
]
