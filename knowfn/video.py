"""Videos of episodes for ``knowfn eval RUN_DIR --video out.mp4`` and ``knowfn play --video``.

Gymnasium's :class:`gymnasium.wrappers.RecordVideo` does the recording (its episode trigger,
its frame capture after each ``reset`` and ``step``), with the encoder its ``other`` extra
names: moviepy, which runs imageio-ffmpeg's own ffmpeg binary. The ``video`` extra installs
both, and pygame-ce, which Gymnasium's classic-control envs (CartPole, MountainCar) draw
their frames with. The env is made with ``render_mode="rgb_array"``.

The first ``episodes`` episodes go into one file, so an episode of ``L`` steps is ``L + 1``
frames (its reset, then each step), at the env's ``render_fps`` (30 where it names none).
Two things differ from a plain RecordVideo (:class:`_Recorder`): frames are handed to
moviepy's ffmpeg writer as they come instead of being kept until the episode ends (a
27,000-step Breakout game would hold 2.7 GB), and the file has exactly the frames recorded
(RecordVideo's ``ImageSequenceClip`` counts them as ``int(duration * fps)`` of a float sum,
which drops the last one for some lengths: 339 frames at 50 fps were written as 338).
RecordVideo writes into a folder under names of its own; :class:`Recording` gives it a
scratch folder beside the target and moves the file to exactly the path the user gave.

Everything a bad ``--video`` could fail on (the suffix, the folder, moviepy missing) is
checked by :func:`check_target` and :func:`check_encoder` before any episode is played.
"""

from __future__ import annotations

import os
import shutil
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import RecordVideo

from knowfn.errors import KnowfnError

#: How to get the encoder (and classic-control rendering).
INSTALL = "pip install 'knowfn[video]'"
SUFFIX = ".mp4"
#: RecordVideo stops a recording at the next reset unless its ``video_length`` is finite;
#: this one never ends by length, so several episodes go into one file.
_NO_LENGTH_LIMIT = 2**62
_PREFIX = "knowfn"


def options(path: str | Path | None, episodes: int | None,
            played: int) -> tuple[Path | None, int]:
    """``--video PATH`` / ``--video-episodes N`` of a command that plays ``played`` episodes,
    checked before anything runs: (target, episodes to record); target None without
    ``--video``."""
    if path is None:
        if episodes is not None:
            raise KnowfnError("--video-episodes says how many episodes --video records: give "
                              "--video FILE.mp4 too (or drop --video-episodes)")
        return None, 0
    n = episodes or 1
    if n > played:
        raise KnowfnError(f"--video-episodes {n} is more than the {played} episodes played "
                          f"(--episodes); raise --episodes or lower --video-episodes")
    target = check_target(path)
    check_encoder()
    return target, n


def check_target(path: str | Path, flag: str = "--video") -> Path:
    """``path`` as the video's target: an ``.mp4`` name (a regular file or none yet) in an
    existing, writable folder; a :class:`KnowfnError` naming the flag and the fix otherwise."""
    from knowfn.runs.atomic import unwritable_reason

    p = Path(path)
    if p.suffix.lower() != SUFFIX:
        shown = f"'{p.suffix}'" if p.suffix else "no suffix"
        raise KnowfnError(f"{flag} {p}: the video is written as MP4, so the name must end in "
                          f"{SUFFIX} (it has {shown}); e.g. {flag} {p.with_suffix(SUFFIX)}")
    if p.exists() and not p.is_file():
        raise KnowfnError(f"{flag} {p}: exists and is not a regular file; give a file name")
    folder = p.parent
    if not folder.is_dir():
        raise KnowfnError(f"{flag} {p}: the folder {folder} does not exist (or is not a "
                          f"folder); create it first or give another path")
    why = unwritable_reason(folder)
    if why is None and p.exists() and not os.access(p, os.W_OK):
        why = "the file is read-only"
    if why is not None:
        raise KnowfnError(f"{flag} {p}: cannot write there ({why}); choose another place")
    if p.is_file():  # (the user's file: replacing it is said, never silent)
        print(f"note: {flag} {str(p)!r} exists; it will be replaced", file=sys.stderr)
    return p


def check_encoder(flag: str = "--video") -> None:
    """A :class:`KnowfnError` saying how to install the encoder unless moviepy imports."""
    try:
        import moviepy  # noqa: F401
    except ImportError as exc:
        raise KnowfnError(f"{flag} needs moviepy, the encoder Gymnasium's RecordVideo writes "
                          f"with, which is not installed ({exc}); {INSTALL}") from None


def render_kwargs(env_name: str, flag: str = "--video") -> dict[str, Any]:
    """The env keyword that makes it render frames; an error for envs that have none."""
    if env_name.partition(":")[0].lower() == "autoscale":
        raise KnowfnError(f"{flag}: the env {env_name!r} draws no frames (it has no rgb_array "
                          f"render mode), so there is nothing to record; leave out {flag}")
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")  # pygame's frames, off-screen, no noise
    return {"render_mode": "rgb_array"}


def check_renders(env: Any, env_name: str, flag: str = "--video") -> None:
    """The env made with :func:`render_kwargs` must render RGB frames."""
    modes = (getattr(env, "metadata", None) or {}).get("render_modes") or []
    if getattr(env, "render_mode", None) != "rgb_array" or "rgb_array" not in modes:
        raise KnowfnError(f"{flag}: the env {env_name!r} has no rgb_array render mode (its "
                          f"modes: {list(modes) or 'none'}), so there is nothing to record; "
                          f"leave out {flag}")


@dataclass(frozen=True)
class Written:
    """What :meth:`Recording.finish` wrote."""

    path: Path
    episodes: int
    frames: int
    fps: float

    def __str__(self) -> str:
        s = "" if self.episodes == 1 else "s"
        return (f"video written to {self.path} ({self.episodes} episode{s}, {self.frames} "
                f"frames at {self.fps:g} fps)")


class Recording:
    """The first ``episodes`` episodes played on :attr:`env` go into ``target`` (an ``.mp4``).

    Play on :attr:`env` (``env`` wrapped in RecordVideo), then call :meth:`finish`, which
    closes it, moves the file into place and returns :class:`Written`; :meth:`discard` drops
    the recording (an error while playing). Usable as a context manager that discards on an
    exception.
    """

    def __init__(self, env: Any, target: str | Path, episodes: int = 1) -> None:
        if episodes < 1:
            raise KnowfnError(f"--video-episodes must be at least 1, got {episodes}")
        self.target = Path(target)
        self.episodes = episodes
        self.frames = 0  # frames in the file, once written
        self.recorded = 0  # episodes begun while recording
        self._scratch = Path(tempfile.mkdtemp(prefix=".knowfn-video-", dir=self.target.parent))
        # (a folder RecordVideo creates: it warns about "overwriting" one that exists)
        self._folder = self._scratch / "video"
        try:
            self._recorder = _Recorder(env, str(self._folder), episode_trigger=lambda e: e == 0,
                                       video_length=_NO_LENGTH_LIMIT, name_prefix=_PREFIX,
                                       disable_logger=True)
        except gym.error.DependencyNotInstalled:
            self._cleanup()
            check_encoder()
            raise
        except BaseException:
            self._cleanup()
            raise
        self.env: Any = _StopAfter(self._recorder, episodes, self)

    def _stop(self) -> None:
        """Called at the reset that begins episode ``episodes + 1``: write the file now."""
        if self._recorder.recording:
            self._recorder.stop_recording()

    def finish(self) -> Written:
        """Close the env, write the video and move it to the target."""
        try:
            self.env.close()  # (RecordVideo writes a recording still open when closed)
            self.frames = self._recorder.frames_written
            files = sorted(self._folder.glob(f"{_PREFIX}-*{SUFFIX}"))
            if not files or self.frames == 0:
                raise KnowfnError(f"--video {self.target}: the env rendered no frames, so no "
                                  f"video was written")
            os.replace(files[0], self.target)
        finally:
            self._cleanup()
        fps = float(self._recorder.frames_per_sec)
        return Written(self.target, min(self.recorded, self.episodes), self.frames, fps)

    def discard(self) -> None:
        """Drop the recording: nothing is written to the target."""
        try:
            self._recorder.recorded_frames = []
            self._recorder.close_writer()
            self._recorder.recording = False
            self.env.close()
        finally:
            self._cleanup()

    def _cleanup(self) -> None:
        shutil.rmtree(self._scratch, ignore_errors=True)

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, kind: Any, exc: Any, tb: Any) -> None:
        if kind is not None and self._scratch.exists():
            self.discard()


class _Recorder(RecordVideo):
    """RecordVideo that streams its frames into moviepy's ffmpeg writer (see the module doc):
    after each ``reset`` and ``step`` the frames RecordVideo captured go to the file and its
    list is emptied; ``stop_recording`` closes the file."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._writer: Any = None
        self._path: str | None = None
        self.frames_written = 0

    def reset(self, **kwargs: Any) -> Any:
        out = super().reset(**kwargs)
        self._flush()
        return out

    def step(self, action: Any) -> Any:
        out = super().step(action)
        self._flush()
        return out

    def _flush(self) -> None:
        if not (self.recording and self.recorded_frames):
            return
        if self._writer is None:
            from moviepy.video.io.ffmpeg_writer import FFMPEG_VideoWriter

            height, width = np.asarray(self.recorded_frames[0]).shape[:2]
            self._path = os.path.join(self.video_folder, f"{self._video_name}{SUFFIX}")
            self._writer = FFMPEG_VideoWriter(self._path, (width, height),
                                              self.frames_per_sec)
        for frame in self.recorded_frames:
            self._writer.write_frame(np.ascontiguousarray(frame, dtype=np.uint8))
            self.frames_written += 1
        self.recorded_frames = []

    def close_writer(self) -> None:
        if self._writer is not None:
            writer, self._writer = self._writer, None
            writer.close()

    def stop_recording(self) -> None:
        self._flush()
        self.close_writer()
        self.recorded_frames = []
        self.recording = False
        self._video_name = None


class _StopAfter(gym.Wrapper):
    """Ends the recording at the reset that starts episode ``episodes + 1``."""

    def __init__(self, env: Any, episodes: int, recording: Recording) -> None:
        super().__init__(env)
        self._episodes = episodes
        self._recording = recording

    def reset(self, **kwargs: Any) -> Any:
        if self._recording.recorded >= self._episodes:
            self._recording._stop()
        else:
            self._recording.recorded += 1
        return self.env.reset(**kwargs)
