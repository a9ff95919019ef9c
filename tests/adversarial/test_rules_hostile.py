"""Issue 13, items 3, 7 and 9: hostile rule files, each the failing input and its clean outcome.

- Weights are bounded at load (item 3): ``weight: 1e308`` is a FILE:LINE:COL error naming the
  rule, not a training that crashes at step 0.
- ``knowfn check`` of *any* file up to the size cap finishes in under two seconds, in-process
  (item 7): worst cases are generated just under every cap (many trivial rules, many long
  expressions, long operator chains, huge integer literals, the most YAML values, the most
  problems) and each is checked for its result and its time. Files that used to stall or
  crash the checker (``/dev/zero``, a FIFO, hex literals beyond ``repr``'s 4,300 digits) get
  one line and exit 1.
- ``allow_imports=False`` / ``knowfn check --no-imports`` (item 9) refuses every import form
  without running the module.

CLI cases run ``knowfn check`` in-process (``knowfn.cli.main``): exit 1, one line naming the
file, no traceback.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

import knowfn
from knowfn.cli import main
from knowfn.core import MAX_WEIGHT
from knowfn.rules import RuleError, limits, load_rules
from knowfn.rules.expr import check as check_expr

SECONDS = 2.0
"""The acceptance bound of issue 13 for ``knowfn check`` of any file up to the size cap."""

HEAD = "knowfn: 1\nactions: [A, B]\n"
FEATURES = "features:\n  define:\n    x: obs[0]\n    y: obs[1]\n"


def run_check(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, list[str], str]:
    rc = main(["check", *args])
    out, err = capsys.readouterr()
    assert "Traceback" not in out + err
    return rc, [ln for ln in err.splitlines() if ln], out


def one_error(capsys: pytest.CaptureFixture[str], path: Path, *text: str,
              args: tuple[str, ...] = ()) -> str:
    """``knowfn check path`` exits 1 with exactly one line, naming the file, holding ``text``."""
    rc, lines, out = run_check(capsys, *args, str(path))
    assert rc == 1 and out == "", (rc, out)
    assert len(lines) == 1, "\n".join(lines)
    assert lines[0].startswith(f"{path}:"), lines[0]
    for t in text:
        assert t in lines[0], lines[0]
    return lines[0]


def fill(head: str, item: Callable[[int], str], count: int, tail: str = "",
         pad: bool = True) -> str:
    """``head``, then ``item(i)`` for i < ``count`` while they fit under the size cap, then
    ``tail``; padded with a comment to just under the cap (the reader still reads it all)."""
    parts, size = [head], len(head.encode()) + len(tail.encode())
    for i in range(count):
        text = item(i)
        if size + len(text.encode()) > limits.MAX_FILE_BYTES - 64:
            break
        parts.append(text)
        size += len(text.encode())
    parts.append(tail)
    text = "".join(parts)
    if pad:
        text += "#" * (limits.MAX_FILE_BYTES - 2 - len(text.encode())) + "\n"
    return text


def timed(path: Path) -> tuple[float, RuleError | int]:
    """Load ``path`` as ``knowfn check`` does; the CPU time this thread spent (not wall time:
    other processes on the machine — the other test worker — must not decide the check) and
    the problems or rule count."""
    start = time.thread_time()
    try:
        outcome: RuleError | int = len(load_rules(path))
    except RuleError as exc:
        outcome = exc
    return time.thread_time() - start, outcome


# -- item 7: worst cases just under the caps -------------------------------------------------

def _parts(source: str, known: frozenset[str] = frozenset({"x", "y"})) -> int:
    return check_expr(source, known).parts


def _long_expression() -> str:
    """A valid expression of almost MAX_SOURCE characters with as many parts as it can."""
    return " and ".join(["x > 1"] * 60)[: limits.MAX_SOURCE - 20].rsplit(" and", 1)[0]


def _rules_under_budget(when: str, known: frozenset[str] = frozenset({"x", "y"}),
                        spent: tuple[int, int] | None = None) -> int:
    """How many rules with this condition fit the file's expression budgets (of which
    ``spent`` = (characters, parts) are used already; by default, by FEATURES)."""
    if spent is None:
        spent = (2 * len("obs[0]"), 2 * _parts("obs[0]"))
    return min(limits.MAX_RULES, (limits.MAX_EXPRESSION_PARTS - spent[1]) // _parts(when, known),
               (limits.MAX_EXPRESSION_CHARS - spent[0]) // len(when))


def _worst_many_trivial_rules() -> tuple[str, Callable[[RuleError | int], bool]]:
    text = fill(HEAD + "rules:\n", lambda i: f"- {{name: r{i}, forbid: [A]}}\n", limits.MAX_RULES)
    return text, lambda out: out == limits.MAX_RULES


def _worst_many_long_expressions() -> tuple[str, Callable[[RuleError | int], bool]]:
    when = _long_expression()
    n = _rules_under_budget(when)
    text = fill(HEAD + FEATURES + "rules:\n",
                lambda i: f"- name: r{i}\n  when: {when}\n  prefer: B\n", n)
    return text, lambda out: out == n


def _worst_budget_of_small_expressions() -> tuple[str, Callable[[RuleError | int], bool]]:
    when = "x > 1 and y < 3 or x == y + 1"
    n = _rules_under_budget(when)
    text = fill(HEAD + FEATURES + "rules:\n",
                lambda i: f"- name: r{i}\n  when: {when.replace('1', str(i))}\n  prefer: B\n",
                n)
    return text, lambda out: out == n


def _worst_every_rule_with_a_condition() -> tuple[str, Callable[[RuleError | int], bool]]:
    when = "x > 1 and y < 2"
    n = _rules_under_budget(when)
    text = fill(HEAD + FEATURES + "rules:\n",
                lambda i: f"- name: r{i}\n  when: {when.replace('1', str(i))}\n  prefer: B\n",
                n)
    return text, lambda out: out == n


def _worst_operator_chains() -> tuple[str, Callable[[RuleError | int], bool]]:
    # Constant folding used to re-parse the growing left operand at every operator.
    chain = "+".join(["1"] * (limits.MAX_SOURCE // 2 - 10))
    text = fill(HEAD + "rules:\n", lambda i: f"- name: r{i}\n  when: obs[0] > {chain}\n"
                                             f"  prefer: B\n", limits.MAX_RULES)
    return text, lambda out: isinstance(out, RuleError) and "nested more than" in str(out)


def _worst_balanced_folding() -> tuple[str, Callable[[RuleError | int], bool]]:
    def tree(d: int) -> str:
        return "1" if d == 0 else f"({tree(d - 1)}+{tree(d - 1)})"
    when = f"obs[0] > {tree(5)}*{tree(5)}"  # deep enough to fold, within every limit
    n = _rules_under_budget(when)
    text = fill(HEAD + "rules:\n", lambda i: f"- name: r{i}\n  when: {when}\n  prefer: B\n", n)
    return text, lambda out: out == n


def _worst_huge_integers() -> tuple[str, Callable[[RuleError | int], bool]]:
    hexa = "0x" + "f" * (limits.MAX_SOURCE - 20)
    text = fill(HEAD + "rules:\n",
                lambda i: (f"- name: r{i}\n  when: obs[0] > {hexa}\n  prefer: B\n" if i % 2 else
                           f"- name: r{i}\n  weight: {hexa}\n  prefer: B\n"), limits.MAX_RULES)
    return text, lambda out: (isinstance(out, RuleError) and all(
        "integer constant has more than" in p.message or "numbers in rule files" in p.message
        or "more problems" in p.message for p in out.problems))


def _worst_most_yaml_values() -> tuple[str, Callable[[RuleError | int], bool]]:
    text = fill(HEAD + "rules:\n- name: r\n  prefer: B\n  tags: [", lambda i: f"t{i}, ",
                limits.MAX_YAML_NODES - 20, "t]\n")
    return text, lambda out: out == 1


def _worst_most_problems() -> tuple[str, Callable[[RuleError | int], bool]]:
    actions = ", ".join(f"action_number_{i}" for i in range(limits.MAX_ACTIONS))
    text = fill(f"knowfn: 1\nactions: [{actions}]\nrules:\n",
                lambda i: f"- {{name: r{i}, forbid: [action_numbr_{i}], when: 'obs[0] > ('}}\n",
                limits.MAX_RULES)
    return text, lambda out: (isinstance(out, RuleError)
                              and len(out.problems) == limits.MAX_PROBLEMS + 1
                              and "more problems" in out.problems[-1].message)


def _worst_feature_chain() -> tuple[str, Callable[[RuleError | int], bool]]:
    n = limits.MAX_FEATURES
    define = "".join(f"    f{i}: f{i - 1} + 1\n" if i else "    f0: obs[0]\n" for i in range(n))
    when = " + ".join(f"f{n - 1 - j}" for j in range(8)) + " > 0"
    names = frozenset(f"f{i}" for i in range(n))
    spent = (len("f0 + 1") * n, _parts("f0 + 1", names) * n)
    rules = _rules_under_budget(when, names, spent)
    text = fill(HEAD + "features:\n  define:\n" + define + "rules:\n",
                lambda i: f"- name: r{i}\n  when: {when}\n  prefer: B\n", rules)
    return text, lambda out: out == rules


def _worst_near_miss_names() -> tuple[str, Callable[[RuleError | int], bool]]:
    """Hundreds of long, nearly identical feature names and a misspelling of one in every
    rule: each "did you mean" compares the name with every feature (84 s before the file's
    hint budget covered expressions), and each message listed all 500 names (5 MB)."""
    import random

    rng = random.Random(0)
    base = list("abcdefghij" * 10)

    def near() -> str:
        b = base[:]
        for _ in range(6):
            i, j = rng.randrange(100), rng.randrange(100)
            b[i], b[j] = b[j], b[i]
        return "".join(b)
    names = list(dict.fromkeys(near() for _ in range(limits.MAX_FEATURES + 40)))
    define = "".join(f"    {n}: obs[0]\n" for n in names[:limits.MAX_FEATURES])
    text = fill(HEAD + "features:\n  define:\n" + define + "rules:\n",
                lambda i: f"- {{name: r{i}, when: {near()}q > 0, prefer: A}}\n", 400)
    return text, lambda out: (isinstance(out, RuleError) and len(str(out)) < 200_000 and all(
        "unknown feature" in p.message and f"({limits.MAX_FEATURES + 1} in all)" in p.message
        for p in out.problems[:-1]))


WORST = {f.__name__.removeprefix("_worst_"): f for f in (
    _worst_many_trivial_rules, _worst_many_long_expressions,
    _worst_budget_of_small_expressions, _worst_every_rule_with_a_condition,
    _worst_operator_chains, _worst_balanced_folding,
    _worst_huge_integers, _worst_most_yaml_values, _worst_most_problems, _worst_feature_chain,
    _worst_near_miss_names)}


@pytest.mark.parametrize("case", list(WORST))
def test_worst_case_files_check_quickly(case: str, tmp_path: Path) -> None:
    text, expected = WORST[case]()
    path = tmp_path / f"{case}.yaml"
    path.write_text(text, encoding="utf-8")
    assert path.stat().st_size <= limits.MAX_FILE_BYTES
    elapsed, outcome = timed(path)
    assert expected(outcome), str(outcome)[:500]
    assert elapsed < SECONDS, f"{case}: {elapsed:.2f} s"


def test_check_is_linear_in_the_number_of_rules(tmp_path: Path) -> None:
    """Twice the rules cost about twice the time (31,164 rules used to take 62 s)."""
    def cost(n: int) -> float:
        path = tmp_path / f"n{n}.yaml"
        path.write_text(fill(HEAD + FEATURES + "rules:\n",
                             lambda i: f"- {{name: r{i}, when: x > {i}, forbid: [A]}}\n", n,
                             pad=False))
        return min(timed(path)[0] for _ in range(3))
    small, big = cost(limits.MAX_RULES // 8), cost(limits.MAX_RULES // 2)
    assert big < 8 * small + 0.05, (small, big)


def test_over_the_caps_is_one_clear_line(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    cases = {
        "rules": (HEAD + "rules:\n" + "".join(f"- {{name: r{i}, forbid: [A]}}\n"
                                              for i in range(limits.MAX_RULES + 1)),
                  f"at most {limits.MAX_RULES} are allowed"),
        "actions": ("knowfn: 1\nactions: [" + ", ".join(f"a{i}" for i in
                                                        range(limits.MAX_ACTIONS + 1)) + "]\n",
                    f"at most {limits.MAX_ACTIONS} are allowed"),
        "features": (HEAD + "features:\n  define:\n" + "".join(
            f"    f{i}: obs[0]\n" for i in range(limits.MAX_FEATURES + 1)),
            f"at most {limits.MAX_FEATURES} are allowed"),
        "budget": (HEAD + FEATURES + "rules:\n" + "".join(
            f"- {{name: r{i}, when: {_long_expression()}, prefer: B}}\n" for i in range(200)),
            f"more than {limits.MAX_EXPRESSION_PARTS} parts"),
        "values": (HEAD + "rules:\n- name: r\n  prefer: B\n  tags: [" + "t, " *
                   limits.MAX_YAML_NODES + "t]\n", f"more than {limits.MAX_YAML_NODES} values"),
        "bytes": (HEAD + "#" * limits.MAX_FILE_BYTES + "\n",
                  f"limited to {limits.MAX_FILE_BYTES} bytes"),
    }
    for name, (text, message) in cases.items():
        path = tmp_path / f"{name}.yaml"
        path.write_text(text)
        start = time.perf_counter()
        one_error(capsys, path, message)
        assert time.perf_counter() - start < SECONDS, name


# -- item 7: files that stalled or crashed the checker ---------------------------------------

def _finishes(fn: Callable[[], object], seconds: float = 5.0) -> None:
    """Run ``fn`` in a thread: a FIFO that blocks must fail the test, not hang it."""
    errors: list[BaseException] = []

    def target() -> None:
        try:
            fn()
        except BaseException as exc:  # noqa: BLE001 - re-raised below
            errors.append(exc)

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(seconds)
    assert not thread.is_alive(), "knowfn check blocked"
    if errors:
        raise errors[0]


@pytest.mark.skipif(not Path("/dev/zero").exists(), reason="needs /dev/zero")
def test_dev_zero_is_refused_unread(capsys: pytest.CaptureFixture[str]) -> None:
    start = time.perf_counter()
    _finishes(lambda: one_error(capsys, Path("/dev/zero"), "is a character device",
                                "not a regular file"))
    assert time.perf_counter() - start < SECONDS


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="needs FIFOs")
def test_fifo_is_refused_without_blocking(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    fifo = tmp_path / "rules.yaml"
    os.mkfifo(fifo)
    _finishes(lambda: one_error(capsys, fifo, "is a FIFO (named pipe)", "not a regular file"))
    # and through the Python API, with the same one problem
    with pytest.raises(RuleError) as info:
        _finishes(lambda: load_rules(fifo))
    assert len(info.value.problems) == 1 and "FIFO" in info.value.problems[0].message


def test_a_folder_named_as_a_rule_file_is_refused(tmp_path: Path) -> None:
    (tmp_path / "rules.yaml").mkdir()
    with pytest.raises(RuleError, match="is a folder, not a rule file"):
        load_rules(tmp_path / "rules.yaml")


@pytest.mark.parametrize(("where", "text"), [
    ("weight: 0x" + "f" * 5000, "numbers in rule files have at most"),
    ("weight: 0o" + "7" * 6000, "numbers in rule files have at most"),
    ("weight: " + "9" * 5000, "numbers in rule files have at most"),
    ("when: obs[0] > 0x" + "f" * 480, "integer constant has more than"),
    ("when: obs[0] > 0o" + "7" * 480, "integer constant has more than"),
])
def test_huge_integer_literals_are_one_positioned_error(
        where: str, text: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # repr() of these used to raise "ValueError: Exceeds the limit (4300 digits)".
    path = tmp_path / "huge.yaml"
    path.write_text(HEAD + f"rules:\n  - name: big\n    prefer: B\n    {where}\n")
    line = one_error(capsys, path, text, "rule 'big'")
    assert line.startswith(f"{path}:6:"), line


def test_huge_integers_as_keys_and_features(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "keys.yaml"
    path.write_text(HEAD + "features:\n  define:\n    big: 0x" + "f" * 5000 +
                    "\nrules:\n  - name: r\n    prefer: {0x" + "f" * 100 + ": 1}\n")
    rc, lines, _ = run_check(capsys, str(path))
    assert rc == 1 and len(lines) == 2, lines
    assert lines[0].startswith(f"{path}:5:10: number 0xfff") and "at most" in lines[0]
    assert lines[1].startswith(f"{path}:8:14: rule 'r': number 0xfff"), lines[1]


# -- item 3: weights are bounded at load -----------------------------------------------------

@pytest.mark.parametrize(("weight", "text"), [
    ("1e308", f"is above the largest weight, {MAX_WEIGHT:g}"),
    ("1e7", f"is above the largest weight, {MAX_WEIGHT:g}"),
    (".inf", "finite number"),
    (".nan", "finite number"),
    ("-1", "greater than or equal to 0"),
])
def test_weight_out_of_bounds_is_a_positioned_error(
        weight: str, text: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # Two guides at 1e308 used to sum to inf, inf - inf to NaN, and training crashed at
    # step 0 while `knowfn check` said ok.
    path = tmp_path / "weights.yaml"
    path.write_text(HEAD + "rules:\n  - name: ok\n    prefer: A\n"
                    f"  - name: heavy\n    prefer: B\n    weight: {weight}\n")
    line = one_error(capsys, path, text, "rule 'heavy'", "weight")
    assert line.startswith(f"{path}:8:13: "), line


def test_prefer_weights_are_bounded_too(tmp_path: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "prefer.yaml"
    path.write_text(HEAD + "rules:\n  - name: split\n    prefer: {A: 1e308, B: 1}\n")
    one_error(capsys, path, "rule 'split'", "largest weight")


def test_the_largest_weight_loads(tmp_path: Path) -> None:
    path = tmp_path / "max.yaml"
    path.write_text(HEAD + f"rules:\n  - name: a\n    prefer: A\n    weight: {MAX_WEIGHT:g}\n"
                    f"  - name: b\n    prefer: B\n    weight: {MAX_WEIGHT:g}\n")
    rules = load_rules(path)
    assert [f.weight for f in rules] == [MAX_WEIGHT, MAX_WEIGHT]


# -- item 9: imports refused for untrusted rule files ----------------------------------------

MARKER_MODULE = """
import os
from pathlib import Path
import knowfn

Path(os.environ["KNOWFN_TEST_MARKER"]).write_text("imported")

@knowfn.feature
def ball(obs):
    return obs[0]

@knowfn.guide(actions=["A", "B"])
def go(ball):
    return "A"
"""


@pytest.fixture
def sibling(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[tuple[Path, str, Path]]:
    """A rule folder with a sibling module that leaves a marker file when imported."""
    name = f"kf_hostile_{os.getpid()}_{id(tmp_path) % 100000}"
    (tmp_path / f"{name}.py").write_text(MARKER_MODULE)
    marker = tmp_path / "marker"
    monkeypatch.setenv("KNOWFN_TEST_MARKER", str(marker))
    yield tmp_path, name, marker
    for key in [k for k in sys.modules if name in k]:
        del sys.modules[key]


IMPORT_FORMS = {
    "features module": "features:\n  import: [{m}]\n",
    "features one object": "features:\n  import: ['{m}:ball']\n",
    "functions module": "functions:\n  import: [{m}]\n",
    "functions one object": "functions:\n  import: ['{m}:go']\n",
    "stdlib module": "features:\n  import: [json]\n",
}


@pytest.mark.parametrize("form", list(IMPORT_FORMS))
def test_no_imports_refuses_every_import_form(form: str, sibling: tuple[Path, str, Path],
                                              capsys: pytest.CaptureFixture[str]) -> None:
    folder, module, marker = sibling
    path = folder / "untrusted.yaml"
    path.write_text(HEAD + IMPORT_FORMS[form].format(m=module))
    entry_line = 4  # every form puts its import list on line 4
    for load in (lambda: load_rules(path, allow_imports=False),
                 lambda: knowfn.load_rules(path, allow_imports=False)):
        with pytest.raises(RuleError) as info:
            load()
        problems = info.value.problems
        assert [p.line for p in problems] == [entry_line], [str(p) for p in problems]
        assert "imports are disabled" in problems[0].message
        assert "untrusted" in problems[0].message and "run that Python module" in \
            problems[0].message
    line = one_error(capsys, path, "imports are disabled", args=("--no-imports",))
    assert line.startswith(f"{path}:{entry_line}:")
    assert not marker.exists(), "the module ran although imports were disabled"
    assert not any(module in k for k in sys.modules)


def test_imports_run_the_module_when_allowed(sibling: tuple[Path, str, Path],
                                             capsys: pytest.CaptureFixture[str]) -> None:
    """The other side of the trust model: without --no-imports the module runs."""
    folder, module, marker = sibling
    path = folder / "trusted.yaml"
    path.write_text(HEAD + IMPORT_FORMS["features module"].format(m=module) +
                    "rules:\n  - {name: r, when: ball > 1, prefer: A}\n")
    rc, lines, out = run_check(capsys, str(path))
    assert (rc, lines) == (0, []) and ": ok (1 rule, 1 feature" in out
    assert marker.read_text() == "imported"


def test_no_imports_still_checks_everything_else(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "plain.yaml"
    path.write_text(HEAD + FEATURES + "rules:\n  - {name: r, when: x > y, prefer: A}\n")
    rc, lines, out = run_check(capsys, "--no-imports", str(path))
    assert (rc, lines) == (0, []) and out.startswith(f"{path}: ok (1 rule")
    bad = tmp_path / "bad.yaml"
    bad.write_text(HEAD + "features:\n  import: [os]\nrules:\n  - {name: r, when: zz, "
                          "prefer: A}\n")
    rc, lines, _ = run_check(capsys, "--no-imports", str(bad))
    assert rc == 1 and len(lines) == 2
    assert "imports are disabled" in lines[0] and "unknown feature 'zz'" in lines[1]


def test_each_expression_is_checked_once(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every expression used to be checked twice (by the loader, then again by Program)."""
    import knowfn.rules.context as context_module
    import knowfn.rules.program as program_module

    calls: list[str] = []

    def counting(source: str, known: object, *hint: object) -> object:
        calls.append(source)
        return check_expr(source, known, *hint)  # type: ignore[arg-type]

    monkeypatch.setattr(context_module, "check", counting)
    monkeypatch.setattr(program_module, "check", counting)
    path = tmp_path / "once.yaml"
    path.write_text(HEAD + FEATURES + "rules:\n  - {name: a, when: x > y, prefer: A}\n"
                                      "  - {name: b, when: x < 2 * y, forbid: [A]}\n")
    rules = load_rules(path)
    assert sorted(calls) == sorted(["obs[0]", "obs[1]", "x > y", "x < 2 * y"])
    a, b = rules.get("a"), rules.get("b")
    assert a is not None and b is not None
    assert a(2, 1) == "A" and b(1, 1) == ["A"]


def test_values_too_big_for_repr_are_shown_safely() -> None:
    """repr() of a 6,000-digit integer raises ValueError in Python 3.11+; messages that show a
    value (schema errors, inline features given as numbers) use short_repr instead."""
    from knowfn.rules.loader import short_repr
    from knowfn.rules.schema import _got

    big = int("f" * 5000, 16)
    with pytest.raises(ValueError, match="4300"):
        repr(big)
    assert short_repr(big) == "<an integer of about 6021 digits>"
    assert _got(big).startswith("<an integer of about 6021 digits> (int)")
    assert short_repr("x" * 10_000).endswith("...") and len(short_repr("x" * 10_000)) == 60


def test_the_documented_limits_are_the_real_ones() -> None:
    docs = (Path(__file__).resolve().parents[2] / "docs" / "rules.md").read_text()
    table = docs[docs.index("## Limits"):]
    rows = {row.split("|")[-2].strip(): row.split("|")[2].strip()
            for row in table.splitlines() if row.startswith("|") and "`MAX_" in row}
    documented = " ".join(rows.values())
    for name in limits.__all__:
        if not name.startswith("MAX_") or name in ("MAX_HINTS", "MAX_PROBLEMS"):
            continue
        assert any(f"`{name}`" in key for key in rows), f"{name} is not in docs/rules.md"
        value = getattr(limits, name)
        shown = "1 MiB" if name == "MAX_FILE_BYTES" else f"{value:,}"
        assert shown in documented, (name, shown)
