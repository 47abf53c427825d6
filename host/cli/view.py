"""``canarm view``: a recorded run (or every run of a study) as an animation and an HTML report.

The work is host.studies.view's; here the options, and one line per file written.
"""

from __future__ import annotations

import re
from pathlib import Path

import click

from host.cli.options import CliError, FloatRange, prepare_out
from host.errors import CanarmError

__all__ = ["view_cmd"]


def _size(text: str) -> tuple[int, int]:
    match = re.fullmatch(r"(\d+)x(\d+)", text.strip())
    if not match:
        raise CliError(f"--size {text!r}: expected WIDTHxHEIGHT in pixels, e.g. 640x480")
    w, h = int(match.group(1)), int(match.group(2))
    if not (160 <= w <= 1920 and 120 <= h <= 1080):
        raise CliError(f"--size {text}: width 160-1920 and height 120-1080 pixels")
    return w, h


@click.command("view")
@click.argument("run_dir", type=click.Path(path_type=Path), metavar="RUN_DIR")
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Where to write (default: RUN_DIR/view; a study's runs: each runs/<id>/view).",
)
@click.option(
    "--format",
    "fmt",
    type=click.Choice(["gif", "mp4"]),
    default="gif",
    show_default=True,
    help="The animation's format (mp4: an ffmpeg on PATH, else imageio-ffmpeg's).",
)
@click.option(
    "--fps", type=FloatRange(1, 60), default=20.0, show_default=True, help="Frames per second."
)
@click.option(
    "--speed",
    type=FloatRange(0.05, 100),
    default=1.0,
    show_default=True,
    help="Simulated seconds per second of playback.",
)
@click.option("--size", "size", default="640x480", show_default=True, help="WIDTHxHEIGHT, px.")
@click.option(
    "--host-config",
    type=click.Path(dir_okay=False, path_type=Path),
    help="A host config whose arm's links draw the arm (default: the arm the run recorded "
    "in run.mcap, else the default host config's).",
)
def view_cmd(
    run_dir: Path,
    out: Path | None,
    fmt: str,
    fps: float,
    speed: float,
    size: str,
    host_config: Path | None,
) -> None:
    """Animate a run's arm (arm.gif or arm.mp4) and write its report.html with interactive
    plots.

    RUN_DIR: a directory of canarm play (trace.csv), or a compare, faults or sweep folder:
    then every run it kept a trace of, each into its runs/<id>/view/, where the study's
    report.md (sweep.csv's view column) links.
    """
    from host.studies.view import (
        ViewOptions,
        default_out,
        load_run_dir,
        view_study,
        write_view,
    )

    options = ViewOptions(fps=fps, speed=speed, size_px=_size(size), fmt=fmt)
    if not run_dir.is_dir():
        raise CliError(f"{run_dir}: no such directory")
    if host_config is not None and not host_config.is_file():
        raise CliError(f"--host-config {host_config}: no such file")
    try:
        if (run_dir / "trace.csv").exists() or not (run_dir / "runs").is_dir():
            view = load_run_dir(run_dir, host_config)
            target = out if out is not None else default_out(run_dir)
            prepare_out(target)
            written = write_view(view, target, options)
        else:
            if out is not None:
                raise CliError(
                    f"{run_dir} is a study folder: its views go into runs/<id>/view/, where "
                    "its report links; --out is for one run directory"
                )
            if host_config is not None:
                raise CliError(
                    "--host-config is for a run directory: a study's runs record their arm"
                )
            written = view_study(run_dir, options)
    except CanarmError as exc:
        raise CliError(str(exc)) from None
    except OSError as exc:
        raise CliError(f"cannot write the view: {exc}") from None
    for item in written:
        click.echo(item.summary)
