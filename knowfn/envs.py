"""Environments by name, for the CLI: ``breakout``, ``autoscale`` or any Gymnasium id.

``autoscale:SCENARIO`` picks one of :data:`envs_autoscale.SCENARIOS` (``autoscale:eval-flash``)
or a CSV trace (``autoscale:traces/mine.csv``); plain ``autoscale`` is ``train-diurnal``.

Imports gymnasium (and the Breakout package) lazily so that the rest of knowfn stays light.
It names env packages (``envs_breakout``), so it belongs to the top floor with
:mod:`knowfn.commands`: knowfn's core never imports it (``tests/test_layers.py``).
"""

from __future__ import annotations

import importlib
import re
from typing import Any

#: Short names → "module:factory". The factory takes ``seed=`` and keyword options.
FACTORIES: dict[str, str] = {"breakout": "envs_breakout:make_env",
                             "autoscale": "envs_autoscale:make_env"}
#: Short names that take an argument after a colon, and the factory keyword it fills.
ARGUMENTS: dict[str, str] = {"autoscale": "scenario"}


def make(name: str, *, seed: int | None = None, **kwargs: Any) -> Any:
    """Build the env called ``name``; unknown Gymnasium ids raise a clear KnowfnError."""
    from knowfn.errors import KnowfnError

    base, sep, arg = name.partition(":")
    if sep and base.lower() in ARGUMENTS and arg:
        key = ARGUMENTS[base.lower()]
        if key in kwargs and kwargs[key] != arg:  # (which one was meant? say so, not guess)
            raise KnowfnError(f"--env {name} names the {key} {arg!r}, and the env's keywords "
                              f"(--env-arg) say {key}={kwargs[key]!r}; give it once: --env "
                              f"{base}:{kwargs[key]}, or drop the keyword")
        kwargs = {**kwargs, key: arg}
        name = base
    target = FACTORIES.get(name.lower())
    if target is not None:
        module, attr = target.split(":")
        try:
            factory = getattr(importlib.import_module(module), attr)
            return factory(seed=seed, **kwargs)  # (env packages import their backends lazily)
        except ImportError as exc:
            raise KnowfnError(_missing(name, exc)) from None
    import gymnasium as gym

    if name.startswith("ALE/"):
        try:
            import ale_py
        except ImportError as exc:
            raise KnowfnError(_missing(name, exc)) from None

        gym.register_envs(ale_py)
    if ":" in name:  # ("my_env:MyEnv-v0": Gymnasium imports my_env, which registers it)
        from knowfn.sources import find_modules_here

        find_modules_here()
    try:
        env = gym.make(name, **kwargs)
    except (gym.error.Error, ModuleNotFoundError) as exc:
        raise KnowfnError(_unknown(name, exc)) from None
    if seed is not None:
        env.reset(seed=seed)
        env.action_space.seed(seed)
    return env


def csv_trace(name: str) -> tuple[str, str] | None:
    """``(base, path)`` of an env named ``autoscale:PATH.csv`` (a CSV trace, the suffix in
    any case), or None for any other env name."""
    base, sep, arg = name.partition(":")
    if sep and base.lower() == "autoscale" and arg.lower().endswith(".csv"):
        return base, arg
    return None


def with_absolute_trace(name: str) -> str:
    """``autoscale:REL.csv`` with the trace's absolute path (any other env name as it is): a
    run records its env by name, and ``knowfn eval`` or ``scorecard`` started from another
    folder must find the same file."""
    from pathlib import Path

    trace = csv_trace(name)
    if trace is None:
        return name
    path = Path(trace[1]).expanduser()
    return name if path.is_absolute() else f"{trace[0]}:{path.resolve()}"


def file_sha256(name: str) -> str | None:
    """The sha256 of the file an env named ``name`` reads (``autoscale:FILE.csv``: the
    trace), or None for an env that reads none. Recorded with a run, so that resuming or
    evaluating it on an edited file is not silent."""
    import hashlib
    from pathlib import Path

    trace = csv_trace(name)
    if trace is None:
        return None
    try:
        return hashlib.sha256(Path(trace[1]).read_bytes()).hexdigest()
    except OSError:
        return None  # (building the env says what is wrong with the path)


def _unknown(name: str, exc: BaseException) -> str:
    """``name`` is no env knowfn or Gymnasium knows: what it took it for, and what to use."""
    known = ", ".join(sorted(FACTORIES))
    base, sep, _arg = name.partition(":")
    if sep and base.lower() in ARGUMENTS:  # (only an empty argument gets here)
        return (f"unknown environment {name!r}: {base.lower()} needs a "
                f"{ARGUMENTS[base.lower()]} after the colon, e.g. autoscale:eval-flash")
    if sep and base.lower() in FACTORIES:
        return (f"unknown environment {name!r}: {base.lower()} takes nothing after a colon; "
                f"its options are keywords (knowfn train --env-arg KEY=VALUE, e.g. "
                f"--env-arg preset=standard; knowfn play --preset)")
    no_module = (sep and isinstance(exc, ModuleNotFoundError)
                 and f"No module named '{base.split('.')[0]}'" in str(exc))
    why = (f"Gymnasium read {base!r} as a module to import and found none: run from the "
           f"folder that holds {base.replace('.', '/')}.py, or put that folder on PYTHONPATH"
           if no_module else str(exc))
    from knowfn.suggest import closest

    try:  # (Gymnasium's own registry: CartPol-v1 → CartPole-v1)
        import gymnasium

        gym_ids = list(gymnasium.registry)
    except ImportError:
        gym_ids = []
    fixed: str | None = None
    if no_module:
        pass
    elif sep:  # module:Env-v1: the id after the colon is what is misspelt
        own = closest(_arg.lower(), FACTORIES)  # (knowfn's envs take no module: bare)
        match = closest(_arg, gym_ids)  # (the module may have registered Env-v0 on import)
        if match is not None and (own is None or re.search(r"-v\d+$|/", _arg)):
            fixed = f"{base}:{match}"  # (an id's shape: Gymnasium's, not knowfn's)
        else:
            fixed = own
    else:
        fixed = closest(name, [*FACTORIES, *gym_ids])
    hint = "" if fixed is None or fixed == name else f" — did you mean {fixed!r}?"
    return (f"unknown environment {name!r} ({why}){hint}; use {known} or "
            f"a Gymnasium id such as CartPole-v1")


#: The extra that brings each env's packages (``pip install 'knowfn[EXTRA]'``).
_EXTRAS = {"ale_py": "atari", "cv2": "atari"}


def _missing(name: str, exc: ImportError) -> str:
    """The env ``name`` needs a package that is not installed: which, and the extra."""
    missing = exc.name or str(exc)
    extra = _EXTRAS.get(missing.split(".")[0])
    fix = f"pip install 'knowfn[{extra}]'" if extra else f"pip install {missing}"
    return f"--env {name}: needs the {missing!r} package, which is not installed; {fix}"


def action_names(env: Any) -> tuple[str, ...]:
    """The env's action names: ALE's meanings where it has them, else "0", "1", ..."""
    from knowfn.protocol import env_action_names

    names = env_action_names(env)
    if names is not None:
        return names
    space: Any = getattr(env, "action_space", None)
    if not hasattr(space, "n"):
        from knowfn.errors import KnowfnError

        raise KnowfnError(f"rules choose among discrete actions (gymnasium.spaces.Discrete), but "
                          f"this env's action space is {space!r}; discretise it (e.g. "
                          f"gymnasium.wrappers.DiscretizeAction) or use an env with discrete "
                          f"actions")
    return tuple(str(i) for i in range(int(space.n)))
