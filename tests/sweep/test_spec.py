"""Sweep files are validated like rule files: every problem as FILE:LINE:COL, before any run."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from knowfn.rules import RuleError
from knowfn.sweep import is_sweep_file, load_sweep, plan
from knowfn.sweep.spec import PRESETS, override_problems
from tests.sweep.conftest import ROOT, TINY, run_command


def _problems(path: Path) -> list[str]:
    with pytest.raises(RuleError) as info:
        load_sweep(path)
    return [str(p) for p in info.value.problems]


def test_the_shipped_sweeps_load_and_plan(tmp_path: Path) -> None:
    names = sorted(p.stem for p in (ROOT / "sweeps").glob("*.yaml"))
    assert {"cartpole", "breakout", "breakout-sticky", "breakout-stretch"} <= set(names)
    for name in names:  # every shipped sweep file
        sweep = load_sweep(ROOT / "sweeps" / f"{name}.yaml")
        jobs = plan(sweep, tmp_path)
        assert {j.variant for j in jobs} == {v.name for v in sweep.spec.variants}
        assert all(j.folder == tmp_path / j.variant / f"seed{j.seed}" for j in jobs)
        assert is_sweep_file(ROOT / "sweeps" / f"{name}.yaml")
    assert not is_sweep_file(ROOT / "rules" / "cartpole.yaml")


def test_breakout_runs_count_their_update_process(tmp_path: Path) -> None:
    jobs = plan(load_sweep(ROOT / "sweeps" / "breakout.yaml"), tmp_path)
    assert {j.cpus for j in jobs} == {2}  # the Nature CNN may fork its update process
    cart = plan(load_sweep(ROOT / "sweeps" / "cartpole.yaml"), tmp_path)
    assert {j.cpus for j in cart} == {1}  # an MLP updates in-process


def test_commands_carry_the_variant(tiny_spec: Path, tmp_path: Path) -> None:
    jobs = plan(load_sweep(tiny_spec), tmp_path / "out")
    tutor = next(j for j in jobs if j.variant == "tutor" and j.seed == 1)
    argv = list(tutor.train)
    assert argv[argv.index("--seed") + 1] == "1"
    assert "tau_decay_steps=300" in argv and "learning_starts=200" in argv
    given = Path(argv[argv.index("--rules") + 1])
    assert given.resolve() == (ROOT / "rules" / "cartpole.yaml").resolve()
    plain = next(j for j in jobs if j.variant == "plain")
    assert "--no-tutor" in plain.train
    assert [n for n, _ in plain.evals] == ["learned@det"]
    assert [j.key for j in jobs] == ["plain/seed0", "tutor/seed0", "plain/seed1", "tutor/seed1"]


STICKY_TRAINED = """\
knowfn-sweep: 1
name: sticky
env: breakout
steps: 100
variants:
  - name: plain
    tutor: false
  - name: plain-sticky
    tutor: false
    env_args: {sticky_actions: 0.25}
evaluation:
  episodes: 2
  sticky: 0.25
"""


def _eval_options(job_evals: tuple[tuple[str, tuple[str, ...]], ...], name: str) -> list[str]:
    argv = list(dict(job_evals)[name])
    return argv[argv.index("--json") + 1:]


def test_det_evaluations_are_deterministic_after_sticky_training(tmp_path: Path) -> None:
    spec = tmp_path / "sweep.yaml"
    spec.write_text(STICKY_TRAINED)
    jobs = {j.variant: j for j in plan(load_sweep(spec), tmp_path / "out")}
    trained = list(jobs["plain-sticky"].train)
    assert trained[trained.index("--env-arg") + 1] == "sticky_actions=0.25"
    # the env as trained would be sticky: @det names it off, @sticky on; plain runs unchanged
    assert _eval_options(jobs["plain-sticky"].evals, "learned@det") == ["--sticky", "0"]
    assert _eval_options(jobs["plain-sticky"].evals, "learned@sticky") == ["--sticky", "0.25"]
    assert _eval_options(jobs["plain"].evals, "learned@det") == []


BAD = """\
knowfn-sweep: 1
name: bad
env: CartPole-v1
steps: 100
seedz: 2
variants:
  - name: a
    rules: no-such-rules.yaml
  - name: a
    tutor: false
    preset: fancy
evaluation:
  episodes: -1
"""


def test_a_bad_spec_names_file_line_col(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(BAD)
    found = _problems(path)
    assert any(re.match(rf"{re.escape(str(path))}:5:1: unknown field 'seedz' — did you mean "
                        r"'seeds'\?", p) for p in found), found
    assert any(p.startswith(f"{path}:11:13: ") and "fancy" in p for p in found), found
    assert any(p.startswith(f"{path}:13:13: ") and "greater than or equal to 0" in p
               for p in found), found


def test_semantic_problems_name_their_line(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(BAD.replace("seedz", "seeds").replace("    preset: fancy\n", "")
                    .replace("episodes: -1", "episodes: 1"))
    found = _problems(path)
    assert found[0].startswith(f"{path}:8:12: rule file 'no-such-rules.yaml' not found"), found
    assert found[1].startswith(f"{path}:9:11: duplicate variant name 'a' (first at line 7)")


def test_missing_version_and_wrong_types(tmp_path: Path) -> None:
    path = tmp_path / "v.yaml"
    path.write_text("name: x\nenv: CartPole-v1\nsteps: many\nvariants: []\n")
    found = _problems(path)
    assert any("missing 'knowfn-sweep: 1'" in p and p.startswith(f"{path}:1:1:") for p in found)
    assert any(p.startswith(f"{path}:3:8: steps: expected a valid integer") for p in found)
    assert any(p.startswith(f"{path}:4:11: variants: ") for p in found), found


def test_duplicate_keys_are_refused_by_the_rule_reader(tmp_path: Path) -> None:
    path = tmp_path / "d.yaml"
    path.write_text("knowfn-sweep: 1\nname: x\nname: y\n")
    assert _problems(path)[0].startswith(f"{path}:3:1: duplicate key 'name'")


def test_unknown_config_fields_fail_before_any_run(tiny_spec: Path, tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    from knowfn.commands.sweep import config_check

    text = tiny_spec.read_text().replace("tau_decay_steps: 300", "tau_decay_stepz: 300")
    tiny_spec.write_text(text)
    sweep = load_sweep(tiny_spec)
    found = [str(p) for p in override_problems(sweep, config_check(600))]
    line = text.splitlines().index("    set: {tau_decay_stepz: 300}") + 1
    assert len(found) == 1 and found[0].startswith(f"{tiny_spec}:{line}:11: set.tau_decay_stepz: ")
    assert "did you mean 'tau_decay_steps'" in found[0]
    out = tmp_path / "never"
    assert run_command(str(tiny_spec), "--out", str(out)) == 1
    assert f"{tiny_spec}:{line}:11:" in capsys.readouterr().err
    assert not out.exists()  # nothing ran


def test_the_preset_names_are_agents_own() -> None:
    """knowfn may not import agents, so sweep files and the CLI keep their own list."""
    from agents.config import PRESETS as AGENT_PRESETS

    assert PRESETS == AGENT_PRESETS


def _validate(path: Path) -> list[str]:
    from knowfn.commands.sweep import validate

    try:
        validate(str(path))
    except RuleError as exc:
        return [str(p) for p in exc.problems]
    return []


def test_set_entries_are_checked_together_as_each_variants_runs_get_them(
        tiny_spec: Path) -> None:
    """buffer_size 50 fits with batch_size 32 beside it (each alone against the preset's 64
    did not); a sweep-level batch_size over a variant's buffer_size does not fit."""
    text = tiny_spec.read_text()
    tiny_spec.write_text(text.replace("  buffer_size: 1000\n", "  buffer_size: 50\n"
                                      "  batch_size: 32\n"))
    assert _validate(tiny_spec) == []
    tiny_spec.write_text(text.replace("  buffer_size: 1000\n", "  batch_size: 128\n").replace(
        "set: {tau_decay_steps: 300}", "set: {tau_decay_steps: 300, buffer_size: 100}"))
    found = _validate(tiny_spec)
    line = tiny_spec.read_text().splitlines().index(
        "    set: {tau_decay_steps: 300, buffer_size: 100}") + 1
    assert len(found) == 1 and found[0].startswith(f"{tiny_spec}:{line}:")
    assert "set.buffer_size: batch_size (128) exceeds buffer_size (100)" in found[0]


def test_settings_the_sweep_owns_and_seeds_past_the_limit_are_refused(tiny_spec: Path) -> None:
    text = tiny_spec.read_text().replace("seeds: 2\n", "seeds: 2\nfirst_seed: 4294967295\n")
    tiny_spec.write_text(text.replace("  buffer_size: 1000\n", "  buffer_size: 1000\n"
                                      "  total_steps: 50\n  seed: 3\n"))
    found = _problems(tiny_spec)
    assert any(":6:13:" in p and "the seeds reach 4294967296, above 4294967295" in p
               for p in found), found
    assert any("set.total_steps: each run's total_steps comes from the sweep's steps:" in p
               for p in found), found
    assert any("set.seed: each run's seed comes from the sweep's seeds:" in p for p in found)


def test_rule_files_and_the_env_are_checked_before_any_run(tiny_spec: Path,
                                                           tmp_path: Path) -> None:
    rules = tmp_path / "three.yaml"
    rules.write_text((ROOT / "rules" / "cartpole.yaml").read_text().replace(
        "actions: [left, right]", "actions: [left, right, up]"))
    text = tiny_spec.read_text().replace(str(ROOT / "rules" / "cartpole.yaml"), str(rules))
    tiny_spec.write_text(text)
    found = _validate(tiny_spec)
    assert len(found) == 1 and "three.yaml: the tutor knows 3 actions ['left', 'right', 'up'], " \
        "the env has 2 (numbered 0..1)" in found[0], found
    bad = tmp_path / "bad.yaml"
    bad.write_text("knowfn: 1\nactions: [left, right]\nrules:\n  - name: r\n    when: obs[0] > 0\n"
                   "    prefer: jump\n")
    tiny_spec.write_text(text.replace(str(rules), str(bad)))
    found = _validate(tiny_spec)
    assert len(found) == 1 and found[0].startswith(f"{bad}:6:") and "jump" in found[0], found
    tiny_spec.write_text(text.replace("env: CartPole-v1", "env: CartPoel-v1"))
    found = _validate(tiny_spec)
    assert len(found) == 1 and found[0].startswith(f"{tiny_spec}:3:")
    assert "unknown environment 'CartPoel-v1'" in found[0]


def test_knowfn_check_on_a_sweep_file_loads_its_rule_files(tiny_spec: Path, tmp_path: Path,
                                                           capsys: pytest.CaptureFixture[str]
                                                           ) -> None:
    from knowfn.cli import main

    assert main(["check", str(tiny_spec)]) == 0
    out = capsys.readouterr().out
    assert "ok (sweep: 2 variants, 4 runs; its structure and rule files" in out
    assert "--dry-run" in out  # (what check does not cover is said)
    bad = tmp_path / "bad.yaml"
    bad.write_text("knowfn: 1\nactions: [left, right]\nrules:\n  - name: r\n    when: obs[0] > 0\n"
                   "    prefer: jump\n")
    tiny_spec.write_text(tiny_spec.read_text().replace(str(ROOT / "rules" / "cartpole.yaml"),
                                                       str(bad)))
    assert main(["check", str(tiny_spec)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"{bad}:6:") and "unknown action 'jump'" in err[0]


def test_every_stage_of_problems_is_reported_at_once(tiny_spec: Path, tmp_path: Path) -> None:
    """A missing rule file no longer hides a set: typo (the file's own problems, then the
    overrides, then the rule files were three rounds of fix-and-rerun)."""
    text = tiny_spec.read_text().replace("tau_decay_steps: 300", "tau_decay_stepz: 300")
    tiny_spec.write_text(text.replace(str(ROOT / "rules" / "cartpole.yaml"),
                                      str(tmp_path / "missing.yaml")))
    found = _validate(tiny_spec)
    assert any("rule file" in p and "missing.yaml' not found" in p for p in found), found
    assert any("set.tau_decay_stepz: " in p for p in found), found


def test_ray_only_options_and_an_unusable_publish_folder_are_refused_before_any_run(
        tiny_spec: Path, tmp_path: Path) -> None:
    from knowfn.errors import KnowfnError

    out = tmp_path / "out"
    with pytest.raises(KnowfnError, match="--retries is for --backend ray"):
        run_command(str(tiny_spec), "--out", str(out), "--retries", "5")
    (tmp_path / "afile").write_text("x")
    with pytest.raises(KnowfnError, match="exists and is not a folder"):
        run_command(str(tiny_spec), "--out", str(out), "--publish", str(tmp_path / "afile"))
    with pytest.raises(KnowfnError, match="cannot write there"):
        run_command(str(tiny_spec), "--out", str(out), "--publish", "/proc/knowfn-pub")
    assert not out.exists()  # (refused before the first run)


def test_a_variants_extra_seeds_never_repeat_the_sweeps(tmp_path: Path) -> None:
    path = tmp_path / "s.yaml"
    path.write_text(TINY.replace("seeds: 2", "seeds: [1, 0]").replace(
        "  - name: plain\n    tutor: false\n", "  - name: plain\n    tutor: false\n    seeds: 3\n"))
    sweep = load_sweep(path)
    plain, tutor = sweep.spec.variants
    assert sweep.spec.seed_list(plain) == [1, 0, 2]  # was [1, 0, 1]: seed 1 counted twice
    assert sweep.spec.seed_list(tutor) == [1, 0]


def test_a_variants_env_args_and_a_sticky_evaluation_are_checked_before_any_run(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "s.yaml"
    path.write_text(TINY.replace(
        "  - name: plain\n    tutor: false\n",
        "  - name: plain\n    tutor: false\n    env_args: {bogus_kw: 3}\n").replace(
        "  tutor_alone: false\n", "  tutor_alone: false\n  sticky: 0.25\n"))
    assert run_command(str(path), "--dry-run", "--out", str(tmp_path / "out")) == 1
    err = capsys.readouterr().err
    assert re.search(r"s\.yaml:\d+:\d+: env 'CartPole-v1': env_args: the env 'CartPole-v1' "
                     r"refused bogus_kw=3", err)
    assert re.search(r"s\.yaml:\d+:\d+: --sticky 0\.25 is ALE's repeat_action_probability; "
                     r"'CartPole-v1' .* is not an Atari env", err)
    assert not (tmp_path / "out").exists()


def test_a_csv_trace_env_is_found_beside_the_sweep_file(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    folder = tmp_path / "exp"
    folder.mkdir()
    (folder / "trace.csv").write_text("timestamp,requests\n" + "".join(
        f"{60 * i},{100 + 10 * i}\n" for i in range(40)))
    (folder / "auto.yaml").write_text("knowfn-sweep: 1\nname: auto\nenv: autoscale:trace.csv\n"
                                      "steps: 300\nvariants:\n  - name: plain\n    tutor: false\n"
                                      "evaluation:\n  episodes: 1\n")
    monkeypatch.chdir(tmp_path)  # not the sweep file's folder
    sweep = load_sweep(folder / "auto.yaml")
    assert sweep.spec.env == f"autoscale:{folder / 'trace.csv'}"
    assert run_command(str(folder / "auto.yaml"), "--dry-run", "--out", str(tmp_path / "o")) == 0
    job = plan(sweep, tmp_path / "o")[0]
    assert job.train[job.train.index("--env") + 1] == f"autoscale:{folder / 'trace.csv'}"


def test_first_seed_with_a_list_of_seeds_is_refused_at_its_line(tmp_path: Path) -> None:
    path = tmp_path / "fs.yaml"
    path.write_text("knowfn-sweep: 1\nname: fs\nenv: CartPole-v1\nsteps: 300\n"
                    "seeds: [0, 1]\nfirst_seed: 5\nvariants:\n  - name: plain\n"
                    "    tutor: false\n")
    found = _problems(path)
    assert found == [f"{path}:6:13: first_seed: first_seed is where a count of seeds starts, "
                     f"and seeds is a list ([0, 1]): drop first_seed, or give seeds as a "
                     f"count"], found
    path.write_text(path.read_text().replace("seeds: [0, 1]", "seeds: 2"))
    assert [j.seed for j in plan(load_sweep(path), tmp_path / "out")] == [5, 6]


def test_env_args_strings_reach_knowfn_train_as_the_same_values(tmp_path: Path) -> None:
    from knowfn.commands.train import parse_kv

    path = tmp_path / "ea.yaml"
    path.write_text("knowfn-sweep: 1\nname: ea\nenv: CartPole-v1\nsteps: 300\n"
                    "env_args: {render_mode: rgb_array, label: 'null', n: '3', flag: 'true'}\n"
                    "variants:\n  - name: plain\n    tutor: false\n")
    spec_args = {"render_mode": "rgb_array", "label": "null", "n": "3", "flag": "true"}
    (job,) = plan(load_sweep(path), tmp_path / "out")
    argv = list(job.train)
    given = [argv[i + 1] for i, a in enumerate(argv) if a == "--env-arg"]
    assert parse_kv(given, "--env-arg") == spec_args  # (not None, 3 and True)
    assert "render_mode=rgb_array" in given and 'label="null"' in given


def test_an_empty_or_listed_sweep_file_is_called_a_sweep_file(tmp_path: Path) -> None:
    path = tmp_path / "s.yaml"
    path.write_text("")
    assert _problems(path) == [f"{path}:1:1: empty sweep file; expected a mapping with "
                               f"'knowfn-sweep: 1', 'name', 'env', 'steps' and 'variants'"]
    path.write_text("- a\n")
    assert "a sweep file must be a mapping (knowfn-sweep: 1" in _problems(path)[0]


def test_a_union_field_says_only_what_is_wrong_with_the_value(tmp_path: Path) -> None:
    path = tmp_path / "s.yaml"
    base = ("knowfn-sweep: 1\nname: x\nenv: CartPole-v1\nsteps: 300\nseeds: {}\n"
            "variants:\n  - name: p\n    tutor: false\n")
    path.write_text(base.format("0"))
    assert _problems(path) == [f"{path}:5:8: seeds: expected greater than or equal to 1, "
                               f"got 0"]
    path.write_text(base.format("[-1]"))
    assert _problems(path) == [f"{path}:5:9: seeds[0]: expected greater than or equal to 0, "
                               f"got -1"]
    path.write_text(base.format("fast"))  # neither branch: both say so
    assert len(_problems(path)) == 2
