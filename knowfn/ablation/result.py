"""The result of an ablation: :class:`Ablation`, its table, findings and ``ablation.json``."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

from knowfn.errors import KnowfnError
from knowfn.stats import LEVEL, Interval

#: The file an ablation is saved as in a run folder.
ABLATION_FILE = "ablation.json"
LEAVE_ONE_OUT, SHAPLEY = "leave-one-out", "shapley"


class RuleEffect(NamedTuple):
    """One rule's effect on the return (see :mod:`knowfn.ablation`) and its interval."""

    name: str
    kind: str
    """``guide`` or ``constrain``."""
    effect: float
    lo: float
    hi: float
    n: int
    """How many paired differences (leave-one-out: games) or samples (Shapley) it rests on."""


def _num(x: float, half: float, sign: str = "") -> str:
    """``x`` to the precision its interval's half-width supports (23 ± 6, 0.42 ± 0.05);
    ``sign="+"`` writes a plus sign on positive numbers."""
    sign = sign if x != 0 else ""
    if half <= 0 or not math.isfinite(half):
        return f"{x:{sign}.6g}" if x != int(x) else f"{x:{sign}.0f}"
    decimals = max(0, min(3, -math.floor(math.log10(half))))
    if round(x, decimals) == 0:  # (-0.2 at 0 decimals is 0, not "-0")
        x, sign = 0.0, ""
    return f"{x:{sign}.{decimals}f}"


@dataclass(frozen=True)
class Ablation:
    """The effect of each rule on the tutor's return (see :func:`ablate`)."""

    baseline: Interval
    """The mean return of the tutor with every rule, and its interval over games."""
    rows: tuple[RuleEffect, ...]
    """One row per rule, in the order the rules were given (``str()`` sorts by effect)."""
    method: str
    """``leave-one-out`` or ``shapley``."""
    episodes: int
    seeds: tuple[int, ...]
    env: str
    sticky: float | None
    """The sticky-action probability the env was built with, when the caller said."""
    rules_sha256: str | None = None
    """The sha256 of the rule source the rules came from (``knowfn play``/``train`` record
    it): ``knowfn report`` shows the effects only for a run trained on those rules."""
    only: tuple[str, ...] | None = None
    """``--only``: the subset of the rules that was played (None: all of them). An effect
    within a subset is not its effect within the whole set."""

    # -- JSON ----------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The ``ablation.json`` document: ``kind`` (``knowfn-ablation``), ``version`` (1),
        ``method``, ``env``, ``episodes``, ``seeds``, ``sticky`` (float or null),
        ``baseline`` {mean, lo, hi} and ``rules`` [{name, kind, effect, lo, hi, n}]."""
        doc = {"kind": "knowfn-ablation", "version": 1, "method": self.method,
               "env": self.env, "episodes": self.episodes, "seeds": list(self.seeds),
               "sticky": self.sticky, "baseline": self.baseline._asdict(),
               "rules": [r._asdict() for r in self.rows]}
        if self.rules_sha256 is not None:
            doc["rules_sha256"] = self.rules_sha256
        if self.only is not None:
            doc["only"] = list(self.only)
        return doc

    def to_json(self) -> str:
        import json

        return json.dumps(self.to_dict(), indent=2, allow_nan=False)

    def save(self, path: str | Path) -> Path:
        """Write ``path`` atomically (a folder: ``ablation.json`` in it); returns the file."""
        from knowfn.runs.atomic import atomic_write

        file = save_target(path)
        refused = save_refusal(file, self.env, self.rules_sha256, self.only)
        if refused is not None:
            raise KnowfnError(f"{file}: {refused}; it was not written")
        if file.is_char_device():  # (/dev/null, /dev/stdout: written to, never replaced)
            with open(file, "w", encoding="utf-8") as stream:
                stream.write(self.to_json() + "\n")
            return file
        atomic_write(file, self.to_json() + "\n")
        if file.name == ABLATION_FILE:  # (a run folder's: its report.md shows the effects)
            _refresh_report_md(file.parent)
        return file

    @classmethod
    def load(cls, path: str | Path) -> Ablation:
        """Read ``path`` (a folder: its ``ablation.json``); a damaged file is one KnowfnError."""
        import json

        file = ablation_file(path)
        try:
            doc = json.loads(file.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise KnowfnError(f"{file}: not a readable ablation file ({_why(exc)}); "
                              f"write it again with `knowfn play ... --ablate --save`"
                              ) from None
        return _from_dict(doc, file)

    # -- text ----------------------------------------------------------------------------
    def sorted_rows(self) -> list[RuleEffect]:
        """The rows, largest effect first."""
        return sorted(self.rows, key=lambda r: -r.effect)

    def findings(self) -> list[str]:
        """One sentence per rule whose interval excludes 0 (or that changed no game)."""
        out = []
        for r in self.sorted_rows():
            half = (r.hi - r.lo) / 2
            size = f"{_num(abs(r.effect), half)} ± {_num(half, half)}"
            if r.hi < 0:
                out.append(f"`{r.name}` lowers the tutor's return by {size}: consider "
                           f"removing it")
            elif r.lo > 0:
                out.append(f"`{r.name}` raises the tutor's return by {size}: keep it")
            elif r.effect == r.lo == r.hi == 0 and self.method == LEAVE_ONE_OUT:
                out.append(f"`{r.name}` changes no score: every game scores the same "
                           f"without it")
        return out

    def __str__(self) -> str:
        b, pct = self.baseline, f"{LEVEL:.0%}"
        sticky = "" if self.sticky is None else f", sticky actions {self.sticky:g}"
        half = (b.hi - b.lo) / 2
        lines = [f"Effect of each rule on the tutor's return ({self.method}): {self.env}, "
                 f"{_count(len(self.seeds), 'seed')} × {_count(self.episodes, 'episode')}{sticky}",
                 f"tutor with every rule: mean return {_num(b.mean, half)} ({pct} CI "
                 f"{_num(b.lo, half)} to {_num(b.hi, half)})", ""]
        rows = self.sorted_rows()
        width = max([4, *(len(r.name) for r in rows)])
        lines.append(f"{'rule':<{width}}  {'kind':<9}  {'effect':>8}  {pct + ' CI':^20}  "
                     f"{'n':>5}")
        for r in rows:
            h = (r.hi - r.lo) / 2
            ci = f"[{_num(r.lo, h)}, {_num(r.hi, h)}]"
            lines.append(f"{r.name:<{width}}  {r.kind:<9}  {_num(r.effect, h, '+'):>8}  "
                         f"{ci:^20}  {r.n:>5}")
        lines.append("")
        if self.method == SHAPLEY:
            lines.append("effect: the return the rule adds when it joins the others, averaged "
                         "over random orders (sampled Shapley value); > 0: it helps")
        else:
            lines.append("effect: mean return with every rule - without this one, on the "
                         "same games; > 0: the rule helps")
        lines.append(f"{pct} CI: Student t over the paired differences (games treated as "
                     f"independent)")
        found = self.findings()
        if found:
            lines += ["", "findings:", *(f"  {f}" for f in found)]
        return "\n".join(lines)


def _count(n: int, what: str) -> str:
    return f"{n} {what}" + ("" if n == 1 else "s")


def _refresh_report_md(folder: Path) -> None:
    """Write a run folder's report.md again from its report.json, now with the effects of
    the ablation just saved beside it; nothing where it has no readable report (yet)."""
    from knowfn.report import AccuracyReport
    from knowfn.runs import RunFolder
    from knowfn.runs.folder import REPORT_JSON, REPORT_MD

    run = RunFolder(folder)
    report = run.file(REPORT_JSON)
    if not report.is_file():
        return
    try:
        shown = AccuracyReport.load(report).as_shown(folder)
    except Exception:  # noqa: BLE001 - a damaged report is knowfn report's to say
        return
    run.write_text(REPORT_MD, shown.to_markdown())


def ablation_file(path: str | Path) -> Path:
    """The ablation file ``path`` names: ``ablation.json`` in it when it is a folder, or is
    written as one (``out/``: ``Path`` would drop the slash and make ``out`` the file)."""
    p = Path(path)
    folder = p.is_dir() or (isinstance(path, str) and path.endswith(("/", os.sep)))
    return p / ABLATION_FILE if folder else p


def save_refusal(file: Path, env: str, rules_sha256: str | None,
                 only: tuple[str, ...] | None) -> str | None:
    """Why an ablation of ``env`` and these rules (``only``: the subset it measured) must not
    be written to ``file`` (:func:`save_target`), or None: the run in its folder trained on
    another env or other rules, or it would replace a whole-set ablation the run's report
    shows with a subset's, which the report cannot use. Checked before the games are played
    (``knowfn play --ablate --save``), and again when writing."""
    import json

    from knowfn.runs import RunError, RunFolder

    folder = file.parent
    try:
        info: dict[str, Any] | None = RunFolder(folder).info()
    except RunError:  # (no run there, or a damaged run.json: nothing to keep apart)
        info = None
    if info is not None:
        if isinstance(info.get("env"), str) and info["env"] != env:
            return f"it was played on {env}, the run in {folder} on {info['env']}"
        theirs = info.get("rules_sha256")
        if rules_sha256 and isinstance(theirs, str) and theirs != rules_sha256:
            return (f"it measured other rules than the run in {folder} trained with (their "
                    f"sha256 differ): save it elsewhere, or ablate the run's own rules")
    if only is not None and file.is_file():
        try:
            old = json.loads(file.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            return None
        if isinstance(old, dict) and old.get("only") is None and old.get("rules"):
            return (f"it measures a subset of the rules (--only {','.join(only)}) and would "
                    f"replace the ablation of every rule there, which the run's report shows; "
                    f"save it elsewhere (--save FILE.json), or remove {file.name} first")
    return None


def save_target(path: str | Path) -> Path:
    """:func:`ablation_file` to write: a run folder's own file names (checkpoint.pt,
    report.json, ...) are refused, since the ablation would replace the run's file
    (``--save RUN_DIR`` is what was meant), and so is a new name without a suffix (a file
    or a run folder to be?)."""
    from knowfn.runs import OWNED

    p = Path(path)
    if not p.exists() and not p.suffix and not str(path).endswith(("/", os.sep)):
        # (written as a file, it would sit where the run folder it was meant for belongs)
        raise KnowfnError(f"{path}: no such file or folder, and the name has no suffix: give "
                          f"NAME.json to write a file, or a run folder that knowfn train "
                          f"--out wrote (its {ABLATION_FILE}, which knowfn report shows)")
    file = ablation_file(path)
    if file.name in OWNED and file.name != ABLATION_FILE:
        raise KnowfnError(f"{file}: {file.name} is a run folder's own file, and the ablation "
                          f"would replace it; give the run folder (--save {file.parent}/: "
                          f"its {ABLATION_FILE}, which knowfn report reads) or another name")
    if file.is_file() and file.stat().st_size and not _is_ablation(file):
        raise KnowfnError(f"{file}: the file exists and is not a knowfn ablation (a rule "
                          f"file?); it was left as it is: give a new file name or a folder")
    return file


def _is_ablation(file: Path) -> bool:
    import json

    try:
        doc = json.loads(file.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    return isinstance(doc, dict) and doc.get("kind") == "knowfn-ablation"


def _why(exc: BaseException) -> str:
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(
        value)


def _from_dict(doc: Any, file: Path) -> Ablation:
    """Validate an ``ablation.json`` document (see :meth:`Ablation.to_dict`)."""
    def bad(what: str) -> KnowfnError:
        return KnowfnError(f"{file}: not a knowfn ablation file ({what}); write it again "
                           f"with `knowfn play ... --ablate --save`")

    if not isinstance(doc, dict) or doc.get("kind") != "knowfn-ablation":
        raise bad("expected a JSON object with \"kind\": \"knowfn-ablation\"")
    if doc.get("version") != 1:
        raise bad(f"version {doc.get('version')!r}, this knowfn reads version 1")
    if doc.get("method") not in (LEAVE_ONE_OUT, SHAPLEY):
        raise bad(f"method {doc.get('method')!r}, expected {LEAVE_ONE_OUT!r} or {SHAPLEY!r}")
    seeds, episodes, sticky = doc.get("seeds"), doc.get("episodes"), doc.get("sticky")
    if not isinstance(doc.get("env"), str):
        raise bad("env must be a string")
    if not (isinstance(episodes, int) and not isinstance(episodes, bool) and episodes >= 1):
        raise bad(f"episodes must be an integer >= 1, got {episodes!r}")
    if not (isinstance(seeds, list) and seeds and all(
            isinstance(s, int) and not isinstance(s, bool) for s in seeds)):
        raise bad(f"seeds must be a non-empty list of integers, got {seeds!r}")
    if sticky is not None and not _number(sticky):
        raise bad(f"sticky must be a number or null, got {sticky!r}")
    base = doc.get("baseline")
    if not (isinstance(base, dict) and all(_number(base.get(k)) for k in Interval._fields)):
        raise bad("baseline must be {\"mean\", \"lo\", \"hi\"} numbers")
    rules = doc.get("rules")
    if not isinstance(rules, list):
        raise bad("rules must be a list")
    rows = []
    for i, r in enumerate(rules):
        if not (isinstance(r, dict) and isinstance(r.get("name"), str)
                and r.get("kind") in ("guide", "constrain")
                and all(_number(r.get(k)) for k in ("effect", "lo", "hi"))
                and isinstance(r.get("n"), int) and not isinstance(r.get("n"), bool)):
            raise bad(f"rules[{i}] must be {{name, kind (guide|constrain), effect, lo, hi, "
                      f"n}}")
        rows.append(RuleEffect(r["name"], r["kind"], float(r["effect"]), float(r["lo"]),
                               float(r["hi"]), int(r["n"])))
    sha, only = doc.get("rules_sha256"), doc.get("only")
    if sha is not None and not isinstance(sha, str):
        raise bad(f"rules_sha256 must be a string, got {sha!r}")
    if only is not None and not (isinstance(only, list) and all(isinstance(o, str)
                                                               for o in only)):
        raise bad(f"only must be a list of rule names, got {only!r}")
    return Ablation(Interval(*(float(base[k]) for k in Interval._fields)), tuple(rows),
                    doc["method"], episodes, tuple(seeds), doc["env"],
                    None if sticky is None else float(sticky), sha,
                    None if only is None else tuple(only))

