"""``canarm view --format mp4``: the frames of host.studies.view.render_frames as H.264.

They are piped as raw RGB to ffmpeg by imageio-ffmpeg (a dependency, imported only here):
the very frames the GIF is made of, drawn the same way (the still figure once, each frame
only what moves). The ffmpeg is one on PATH if there is one, else the one imageio-ffmpeg
finds ($IMAGEIO_FFMPEG_EXE, else its bundled static binary), so MP4 works on a machine
without ffmpeg. ffmpeg's errors go to a log file (its FFREPORT), not to the terminal: a
failure is one line, ffmpeg's last.
"""

from __future__ import annotations

import itertools
import os
import shutil
import tempfile
from collections.abc import Generator, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from host.studies.view import ViewError

__all__ = ["NO_BINARY", "NO_FFMPEG", "ffmpeg_exe", "write_mp4"]

NO_FFMPEG = (
    "--format mp4 needs the imageio-ffmpeg package, which is not installed "
    "(pip install imageio-ffmpeg; or use --format gif)"
)
NO_BINARY = (
    "--format mp4 needs ffmpeg: none on PATH and imageio-ffmpeg has none for this platform "
    "(put ffmpeg on PATH, or name one in IMAGEIO_FFMPEG_EXE; or use --format gif)"
)
_LOG_LEVEL_ERROR = 16  # ffmpeg's AV_LOG_ERROR: the report keeps errors (and fatal ones) only


def ffmpeg_exe() -> str:
    """The ffmpeg program MP4s are encoded with: ``ffmpeg`` on PATH, else the one
    imageio-ffmpeg finds. Raises ViewError without imageio-ffmpeg (NO_FFMPEG) or when there
    is no ffmpeg at all (NO_BINARY)."""
    try:
        import imageio_ffmpeg
    except ImportError:
        raise ViewError(NO_FFMPEG) from None
    on_path = shutil.which("ffmpeg")
    if on_path is not None:
        return on_path
    try:
        return str(imageio_ffmpeg.get_ffmpeg_exe())
    except RuntimeError:  # installed without a binary for this platform, and none found
        raise ViewError(NO_BINARY) from None


@contextmanager
def _environ(**values: str) -> Iterator[None]:
    """``values`` in os.environ for the ``with`` block (the ffmpeg started in it sees them)."""
    before = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in before.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _report(log: Path) -> str:
    """FFREPORT's value that logs ffmpeg's errors to ``log`` ('%' doubled, and ':', quotes,
    backslashes and blanks escaped: FFREPORT is a ':'-separated key=value list)."""
    name = str(log).replace("%", "%%")
    name = "".join(f"\\{c}" if c in "\\':=" or c.isspace() else c for c in name)
    return f"file={name}:level={_LOG_LEVEL_ERROR}"


def _errors(log: Path) -> list[str]:
    """The errors ffmpeg logged: the report's lines after its "Command line:" header."""
    try:
        lines = log.read_text(encoding="utf-8", errors="replace").splitlines()
    except FileNotFoundError:
        return []
    if lines[:1] == ["Command line:"]:
        lines = lines[2:]
    return [line.strip() for line in lines if line.strip()]


def write_mp4(
    frames: Generator[np.ndarray, None, None], fps: float, path: Path, exe: str
) -> tuple[int, tuple[int, int]]:
    """Every one of ``frames`` ((height, width, 3) uint8 RGB) piped to ``exe``: H.264 in
    yuv420p at ``fps``, x264's default quality. H.264 wants even sides: a frame of an odd
    width or height loses its last column or row. Returns the frames written and their size
    (width, height). ffmpeg failing is a ViewError with its last error line, and no file is
    left; ``frames`` is closed in any case."""
    import imageio_ffmpeg

    written = 0
    with tempfile.TemporaryDirectory(prefix="canarm-ffmpeg-") as tmp:
        log = Path(tmp) / "ffmpeg.log"
        try:
            first = next(frames)
            h, w = first.shape[0] // 2 * 2, first.shape[1] // 2 * 2
            writer = imageio_ffmpeg.write_frames(
                str(path),
                (w, h),
                pix_fmt_in="rgb24",
                pix_fmt_out="yuv420p",
                fps=fps,
                quality=None,  # no -crf: x264's default (23)
                codec="libx264",
                macro_block_size=1,  # the sides are even: never rescaled
                ffmpeg_log_level="quiet",  # nothing on the terminal; errors to the log
            )
            try:
                with _environ(IMAGEIO_FFMPEG_EXE=exe, FFREPORT=_report(log)):
                    writer.send(None)  # starts ffmpeg, in that environment
                for frame in itertools.chain([first], frames):
                    writer.send(np.ascontiguousarray(frame[:h, :w]))
                    written += 1
            finally:
                writer.close()  # ffmpeg's input ends: it finishes the file and exits
            errors = _errors(log)
            if errors:
                raise ViewError(f"{exe} could not write {path}: {errors[-1]}")
            if not path.is_file():
                raise ViewError(f"{exe} could not write {path}: it exited without a file")
        except OSError as exc:  # cannot start it, or it died while frames were piped in
            path.unlink(missing_ok=True)
            said = _errors(log) or str(exc).splitlines()[:1] or [type(exc).__name__]
            raise ViewError(f"{exe} could not write {path}: {said[-1]}") from None
        except BaseException:
            path.unlink(missing_ok=True)
            raise
        finally:
            frames.close()
    return written, (w, h)
