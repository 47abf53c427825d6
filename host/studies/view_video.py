"""``canarm view --format mp4``: the ffmpeg it encodes with and the frames piped to it.

The ffmpeg is one on PATH if there is one, else the static binary of the imageio-ffmpeg
package (a dependency, imported only here), so MP4 works on a machine without ffmpeg.
"""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from host.studies.view import ViewError

__all__ = ["NO_FFMPEG", "ffmpeg_exe", "write_mp4"]

NO_FFMPEG = (
    "--format mp4 needs ffmpeg: none on PATH and no imageio-ffmpeg package "
    "(pip install imageio-ffmpeg, or put ffmpeg on PATH; or use --format gif)"
)


def ffmpeg_exe() -> str:
    """The ffmpeg program MP4s are encoded with: ``ffmpeg`` on PATH, else imageio-ffmpeg's
    bundled binary. Raises ViewError (NO_FFMPEG) when there is neither."""
    on_path = shutil.which("ffmpeg")
    if on_path is not None:
        return on_path
    try:
        import imageio_ffmpeg

        # RuntimeError: installed without a binary for this platform and none found
        return str(imageio_ffmpeg.get_ffmpeg_exe())
    except (ImportError, RuntimeError):
        raise ViewError(NO_FFMPEG) from None


def _last_line(err: Any) -> str:
    text = err.decode(errors="replace") if isinstance(err, bytes) else str(err or "")
    lines = [line.strip() for line in text.splitlines() if line.strip()]
    return lines[-1] if lines else "no message"


def write_mp4(
    fig: Any, show: Callable[[int], None], indices: np.ndarray, fps: float, path: Path, exe: str
) -> tuple[int, tuple[int, int]]:
    """Each of ``indices`` drawn by ``show`` and the whole figure piped to ``exe`` (matplotlib's
    ffmpeg writer, H.264 in yuv420p at ``fps``); the frames written and their size in pixels
    (H.264 wants even sides: matplotlib trims an odd one by a pixel). ffmpeg failing is a
    ViewError with its last line; no partial file is left."""
    import matplotlib
    from matplotlib.animation import FFMpegWriter

    # matplotlib's writers take a float fps (1000 / fps ms a frame); its stubs say int
    writer = FFMpegWriter(fps=fps)  # type: ignore[arg-type]
    written = 0
    try:
        with (
            matplotlib.rc_context({"animation.ffmpeg_path": exe}),
            writer.saving(fig, str(path), dpi=100),
        ):
            size = writer.frame_size
            for k in indices:
                show(int(k))
                writer.grab_frame()
                written += 1
    except subprocess.CalledProcessError as exc:
        path.unlink(missing_ok=True)
        raise ViewError(f"{exe} could not write {path}: {_last_line(exc.stderr)}") from None
    except OSError as exc:  # cannot start it, or it died while frames were piped in
        path.unlink(missing_ok=True)
        raise ViewError(f"{exe} could not write {path}: {exc}") from None
    return written, size
