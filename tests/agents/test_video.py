"""``knowfn eval RUN_DIR --video out.mp4`` and ``knowfn play ... --video`` (issue 17): the MP4
lands at exactly the path given, holds one frame per reset and per step of the recorded
episodes (read back with OpenCV), and every bad ``--video`` is one error before anything is
loaded or played. Also ``--sticky`` on an env that is not Atari."""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

import cv2
import gymnasium as gym
import numpy as np
import pytest

from knowfn import video
from knowfn.cli import main
from knowfn.commands._config_file import with_sticky
from knowfn.errors import KnowfnError
from tests.agents.fakes import train_cartpole_run


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return train_cartpole_run(tmp_path_factory.mktemp("video"), 300)


def _frames(path: Path) -> list[np.ndarray]:
    """Every frame of an MP4, decoded by OpenCV (not by the library that wrote it)."""
    cap = cv2.VideoCapture(str(path))
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame)
    cap.release()
    return frames


def _no_scratch_left(folder: Path) -> None:
    assert not list(folder.glob(".knowfn-video-*")), list(folder.iterdir())


def test_eval_video_holds_the_first_episode_frame_by_frame(
        run_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "first.mp4"
    assert main(["eval", str(run_dir), "--episodes", "2", "--video", str(target)]) == 0
    out = capsys.readouterr().out
    returns = json.loads((run_dir / "eval.json").read_text())["returns"]
    length = int(returns[0])  # CartPole pays 1 per step: the return is the episode's length
    frames = _frames(target)
    assert len(frames) == length + 1  # the reset's frame, then one per step
    assert frames[0].shape == (400, 600, 3)
    assert not np.array_equal(frames[0], frames[-1])  # the pole moved
    assert f"video written to {target} (1 episode, {length + 1} frames at 50 fps)" in out
    assert json.loads((run_dir / "eval.json").read_text())["video"] == str(target)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["first.mp4"]  # nothing else


def test_eval_video_episodes_go_into_one_file(run_dir: Path, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "two.mp4"
    assert main(["eval", str(run_dir), "--episodes", "3", "--video", str(target),
                 "--video-episodes", "2", "--json"]) == 0
    captured = capsys.readouterr()
    result = json.loads(captured.out)  # stdout stays the JSON; the video line goes to stderr
    first, second = (int(r) for r in result["returns"][:2])
    assert len(_frames(target)) == first + 1 + second + 1
    assert f"(2 episodes, {first + second + 2} frames" in captured.err
    _no_scratch_left(tmp_path)


def test_play_video_records_the_tutors_first_game(tmp_path: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    target = tmp_path / "tutor.mp4"
    assert main(["play", "--env", "CartPole-v1", "--rules", "cartpole", "--episodes", "2",
                 "--max-steps", "120", "--video", str(target)]) == 0
    out = capsys.readouterr().out
    game = re.search(r"game 1: score \S+ \((\d+) steps", out)
    assert game is not None, out
    steps = int(game.group(1))
    assert len(_frames(target)) == steps + 1
    assert f"video written to {target} (1 episode, {steps + 1} frames" in out
    _no_scratch_left(tmp_path)


def test_play_video_of_breakout_is_the_emulators_screen(tmp_path: Path) -> None:
    target = tmp_path / "breakout.mp4"
    assert main(["play", "--env", "breakout", "--rules", "breakout", "--episodes", "1",
                 "--max-steps", "40", "--video", str(target)]) == 0
    frames = _frames(target)
    assert len(frames) == 41  # the game is capped at 40 steps: reset + 40
    assert frames[0].shape == (210, 160, 3)  # the raw ALE screen, not the 105x105 observation


def test_recording_counts_resets_and_steps_and_discards_cleanly(tmp_path: Path) -> None:
    env = gym.make("CartPole-v1", **video.render_kwargs("CartPole-v1"))
    rec = video.Recording(env, tmp_path / "r.mp4", episodes=1)
    lengths = []
    for seed in (0, 1):  # two episodes played, one recorded
        rec.env.reset(seed=seed)
        n, done = 0, False
        while not done:
            _obs, _r, term, trunc, _info = rec.env.step(int(n % 3 == 0))
            n, done = n + 1, term or trunc
        lengths.append(n)
    written = rec.finish()
    assert (written.episodes, written.frames) == (1, lengths[0] + 1)
    assert len(_frames(tmp_path / "r.mp4")) == lengths[0] + 1
    # an error while playing: nothing at the target, no scratch folder
    env = gym.make("CartPole-v1", **video.render_kwargs("CartPole-v1"))
    with pytest.raises(RuntimeError), video.Recording(env, tmp_path / "x.mp4") as rec:
        rec.env.reset(seed=0)
        rec.env.step(0)
        raise RuntimeError("the policy failed")
    assert not (tmp_path / "x.mp4").exists()
    _no_scratch_left(tmp_path)


@pytest.mark.parametrize(("name", "words"), [
    ("out.gif", "the name must end in .mp4 (it has '.gif'); e.g. --video "),
    ("out", "the name must end in .mp4 (it has no suffix)"),
    ("missing/out.mp4", "the folder"),
    ("folder.mp4", "exists and is not a regular file"),
])
def test_a_bad_video_path_is_refused_before_anything_runs(
        name: str, words: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "folder.mp4").mkdir()
    target = tmp_path / name
    # no run folder and no rule file exist: the --video error comes before either is read
    assert main(["eval", str(tmp_path / "no-run"), "--video", str(target)]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"knowfn eval: error: --video {target}: ") and words in err, err
    assert main(["play", "--env", "CartPole-v1", "--rules", str(tmp_path / "none.yaml"),
                 "--video", str(target)]) == 1
    err = capsys.readouterr().err
    assert err.startswith(f"knowfn play: error: --video {target}: ") and words in err, err


def test_without_moviepy_the_error_says_what_to_install(
        run_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    before = (run_dir / "eval.json").read_text() if (run_dir / "eval.json").exists() else None
    monkeypatch.setitem(sys.modules, "moviepy", None)  # `import moviepy` now fails
    assert main(["eval", str(run_dir), "--video", str(tmp_path / "v.mp4")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("knowfn eval: error: --video needs moviepy"), err
    assert err.endswith("pip install 'knowfn[video]'"), err
    after = (run_dir / "eval.json").read_text() if (run_dir / "eval.json").exists() else None
    assert after == before  # nothing was played
    assert main(["play", "--env", "CartPole-v1", "--rules", "cartpole",
                 "--video", str(tmp_path / "v.mp4")]) == 1
    assert "pip install 'knowfn[video]'" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_video_options_that_cannot_work_are_errors(run_dir: Path, tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    target = str(tmp_path / "v.mp4")
    cases = [
        (["eval", str(run_dir), "--video-episodes", "2"], "give --video FILE.mp4 too"),
        (["eval", str(run_dir), "--episodes", "2", "--video", target, "--video-episodes", "3"],
         "--video-episodes 3 is more than the 2 episodes played"),
        (["play", "--env", "autoscale", "--rules", "autoscale", "--video", target],
         "the env 'autoscale' draws no frames"),
        (["play", "--env", "CartPole-v1", "--rules", "cartpole", "--ablate", "--video",
          target], "drop one of the two"),
    ]
    for argv, words in cases:
        assert main(argv) == 1, argv
        assert words in capsys.readouterr().err, argv
    assert list(tmp_path.iterdir()) == []


# --- --sticky is ALE's ----------------------------------------------------------------------
def test_eval_sticky_on_an_env_that_is_not_atari_is_an_error(
        run_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["eval", str(run_dir), "--sticky", "0.25"]) == 1
    err = capsys.readouterr().err
    assert "--sticky 0.25 is ALE's repeat_action_probability; 'CartPole-v1'" in err
    assert "is not an Atari env" in err
    for name in ("autoscale", "autoscale:eval-flash", "MountainCar-v0"):
        with pytest.raises(KnowfnError, match=f"'{re.escape(name)}' .* is not an Atari env"):
            with_sticky(name, {}, 0.25, "run.json")
    assert with_sticky("breakout", {"preset": "paper"}, 0.25, "x") == {
        "preset": "paper", "sticky_actions": 0.25}
    assert with_sticky("ALE/Pong-v5", {}, 0.1, "x") == {
        "repeat_action_probability": 0.1}
    assert with_sticky("autoscale", {"a": 1}, None, "x") == {"a": 1}
