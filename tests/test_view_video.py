"""``canarm view --format mp4``: the MP4 is the GIF's frames, encoded as H.264 by ffmpeg.

Each test reads what was written back through imageio-ffmpeg's ffmpeg (size, fps, every
frame) and compares it with the frames host.studies.view.render_frames draws.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Generator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from host.studies import view_video
from host.studies.view import (
    ViewError,
    ViewOptions,
    frame_plan,
    load_run_dir,
    render_frames,
    write_animation,
)
from host.studies.view_video import NO_BINARY, NO_FFMPEG, write_mp4
from tests.test_view import _assert_arm_moves, _canarm, _synthetic_run


def _mp4_frames(mp4: Path) -> tuple[dict[str, Any], list[np.ndarray]]:
    """An MP4's metadata and its frames decoded back to RGB by imageio-ffmpeg's ffmpeg."""
    import imageio_ffmpeg

    frames = imageio_ffmpeg.read_frames(str(mp4))
    meta = next(frames)
    w, h = meta["size"]
    return meta, [np.frombuffer(f, np.uint8).reshape(h, w, 3).astype(float) for f in frames]


def _assert_the_frames_drawn(decoded: list[np.ndarray], drawn: list[np.ndarray]) -> None:
    """Each decoded frame is the frame drawn for it, in order: H.264 is lossy, but its mean
    absolute difference from that frame is under 1.2 of 255 (measured: at most 0.33 at
    640x480, 0.73 at 320x240), and smaller than from the frames drawn before and after it
    (measured: at least 1.77 and 3.17; a frame shifted by a pixel: at least 5)."""
    assert len(decoded) == len(drawn)
    for k, frame in enumerate(decoded):
        mad = [np.abs(frame - d).mean() for d in drawn]
        assert mad[k] < 1.2, (k, mad[k])
        assert mad[k] < min(mad[max(k - 1, 0) : k] + mad[k + 1 : k + 2], default=np.inf), k


def test_view_as_mp4_without_an_ffmpeg_on_path(tmp_path: Path) -> None:
    run = _synthetic_run(tmp_path / "run")
    (tmp_path / "bin").mkdir()  # PATH without ffmpeg: the imageio-ffmpeg package's binary
    env = {**os.environ, "PATH": str(tmp_path / "bin")}
    env.pop("IMAGEIO_FFMPEG_EXE", None)
    res = _canarm("view", str(run), "--format", "mp4", "--fps", "10", env=env)
    assert res.returncode == 0, res.stderr
    assert res.stderr == ""  # ffmpeg's log goes to its report file, not to the terminal
    mp4 = run / "view" / "arm.mp4"
    line = res.stdout.splitlines()[0]
    assert line.startswith(f"{mp4}: 20 frames, 640x480, 10 fps, 2 s simulated at 1x ("), line
    assert line.endswith(" kB)") or line.endswith(" MB)")
    meta, frames = _mp4_frames(mp4)
    assert meta["size"] == (640, 480) and meta["fps"] == 10.0
    assert len(frames) == 20  # 2 s x 10 fps: every frame piped in, none padded or dropped
    _assert_arm_moves(frames)
    view = load_run_dir(run)
    plan = frame_plan(view, ViewOptions(fps=10.0))
    _assert_the_frames_drawn(frames, list(render_frames(view, plan.indices, (640, 480))))
    page = (run / "view" / "report.html").read_text(encoding="utf-8")
    assert '<video src="arm.mp4"' in page


def test_an_odd_size_loses_its_last_column_and_row(tmp_path: Path) -> None:
    run = _synthetic_run(tmp_path / "run", duration_s=1.0)
    res = _canarm("view", str(run), "--format", "mp4", "--size", "321x241")
    assert res.returncode == 0, res.stderr
    assert "20 frames, 320x240, 20 fps, 1 s simulated" in res.stdout  # what was written
    meta, frames = _mp4_frames(run / "view" / "arm.mp4")
    assert meta["size"] == (320, 240) and len(frames) == 20
    view = load_run_dir(run)
    drawn = list(render_frames(view, frame_plan(view, ViewOptions()).indices, (321, 241)))
    assert drawn[0].shape == (241, 321, 3)
    _assert_the_frames_drawn(frames, [f[:240, :320] for f in drawn])  # trimmed, not rescaled


def test_mp4_without_imageio_ffmpeg_is_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from host.cli.main import main

    run = _synthetic_run(tmp_path / "run", duration_s=0.2)
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # import imageio_ffmpeg fails
    with pytest.raises(ViewError) as caught:
        write_animation(load_run_dir(run), tmp_path / "arm.mp4", ViewOptions(fmt="mp4"))
    assert str(caught.value) == NO_FFMPEG
    assert "\n" not in NO_FFMPEG and "pip install imageio-ffmpeg" in NO_FFMPEG
    assert not (tmp_path / "arm.mp4").exists()
    # the command: the same line on stderr, exit 2, nothing written
    with pytest.raises(SystemExit) as exited:
        main.main(["view", str(run), "--format", "mp4"], prog_name="canarm")
    assert exited.value.code == 2
    out, err = capsys.readouterr()
    assert out == "" and err == f"canarm: error: {NO_FFMPEG}\n"
    assert not (run / "view" / "arm.mp4").exists()


def test_mp4_without_any_ffmpeg_is_one_line(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import imageio_ffmpeg

    def none() -> str:
        raise RuntimeError("No ffmpeg exe could be found.")

    run = _synthetic_run(tmp_path / "run", duration_s=0.2)
    (tmp_path / "bin").mkdir()
    monkeypatch.setenv("PATH", str(tmp_path / "bin"))
    monkeypatch.setattr(imageio_ffmpeg, "get_ffmpeg_exe", none)  # no binary for the platform
    with pytest.raises(ViewError) as caught:
        write_animation(load_run_dir(run), tmp_path / "arm.mp4", ViewOptions(fmt="mp4"))
    assert str(caught.value) == NO_BINARY and "\n" not in NO_BINARY
    assert "ffmpeg on PATH" in NO_BINARY and "IMAGEIO_FFMPEG_EXE" in NO_BINARY
    assert not (tmp_path / "arm.mp4").exists()


def test_ffmpeg_failing_is_its_last_line_and_leaves_no_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    view = load_run_dir(_synthetic_run(tmp_path / "run", duration_s=0.2))
    options = ViewOptions(fmt="mp4")
    mp4 = tmp_path / "missing" / "arm.mp4"  # ffmpeg cannot open its output
    with pytest.raises(ViewError) as caught:
        write_animation(view, mp4, options)
    said = str(caught.value)
    assert "\n" not in said and said.endswith("No such file or directory"), said
    assert f"could not write {mp4}: " in said
    assert not mp4.exists()

    import imageio_ffmpeg

    (tmp_path / "bin").mkdir()  # an ffmpeg on PATH is the one used (named in the error)
    (tmp_path / "bin" / "ffmpeg").symlink_to(imageio_ffmpeg.get_ffmpeg_exe())
    env = {k: os.environ.get(k) for k in ("IMAGEIO_FFMPEG_EXE", "FFREPORT")}
    monkeypatch.setenv("PATH", str(tmp_path / "bin"))
    with pytest.raises(ViewError) as caught:
        write_animation(view, mp4, options)
    assert str(caught.value).startswith(f"{tmp_path / 'bin' / 'ffmpeg'} could not write {mp4}: ")
    assert str(caught.value).endswith("No such file or directory")
    assert {k: os.environ.get(k) for k in env} == env  # scoped to the call

    exe = str(tmp_path / "no-ffmpeg")  # cannot be started at all
    with pytest.raises(ViewError) as caught:
        write_mp4(render_frames(view, [0], (64, 48)), 20.0, tmp_path / "a.mp4", exe)
    assert str(caught.value).startswith(f"{exe} could not write {tmp_path / 'a.mp4'}: ")
    assert "\n" not in str(caught.value) and not (tmp_path / "a.mp4").exists()


def test_a_drawing_that_fails_midway_leaves_no_file(tmp_path: Path) -> None:
    closed: list[bool] = []

    def frames() -> Generator[np.ndarray, None, None]:
        try:
            for _ in range(3):
                yield np.full((48, 64, 3), 128, np.uint8)
            raise KeyError("a frame that cannot be drawn")
        finally:
            closed.append(True)

    mp4 = tmp_path / "arm.mp4"
    with pytest.raises(KeyError):
        write_mp4(frames(), 20.0, mp4, view_video.ffmpeg_exe())
    assert not mp4.exists() and closed == [True]
