"""What every ``canarm`` command shares: exit codes, one-line errors, option types and the
bus options, and the output-directory check.

Click's usage errors and canarm's own errors both end as one ``canarm: error: ...`` line
with exit 2, so a bench's logs and CI output name the problem without click's three lines.
"""

from __future__ import annotations

import contextlib
import math
import signal
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import click

from host.drives.unsplit import interrupt
from host.errors import CanarmError

__all__ = [
    "EXIT_BAD_INPUT",
    "EXIT_CHECK_FAILED",
    "EXIT_INTERRUPTED",
    "EXIT_PARTIAL",
    "CliError",
    "FloatRange",
    "Finished",
    "OneLineErrors",
    "bus_options",
    "prepare_out",
    "sigterm_interrupts",
]

EXIT_BAD_INPUT = 2
EXIT_PARTIAL = 1
EXIT_CHECK_FAILED = 3
"""A run that completed, one of whose ``--check`` verdicts failed (a partial run stays 1)."""
EXIT_INTERRUPTED = 130


class CliError(click.ClickException):
    exit_code = EXIT_BAD_INPUT

    def show(self, file: Any = None) -> None:
        click.echo(f"canarm: error: {self.message}", err=True)


class FloatRange(click.FloatRange):
    """click's ``FloatRange``, without NaN: NaN compares false with every bound, so click lets
    it through any range (``--duration nan`` would fail deep inside a run)."""

    name = "float"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        number = super().convert(value, param, ctx)
        if math.isnan(number):
            self.fail(f"{value!r} is not a number", param, ctx)
        return number


class OneLineErrors(click.Group):
    """Click's usage errors (a bad option value, a missing argument) as one line, exit 2.

    Click prints usage, a hint and the error on three lines; a bench's logs and CI output
    read better with the one line that names the problem, like every other canarm error.
    """

    def main(self, *args: Any, **kwargs: Any) -> Any:
        kwargs["standalone_mode"] = False
        try:
            return super().main(*args, **kwargs)
        except click.exceptions.Exit as exc:
            sys.exit(exc.exit_code)
        except click.Abort:
            click.echo("canarm: aborted", err=True)
            sys.exit(EXIT_PARTIAL)
        except click.ClickException as exc:
            # Plain ``canarm``: the help (click >= 8.2 raises NoArgsIsHelpError for it).
            if type(exc).__name__ == "NoArgsIsHelpError":
                click.echo(exc.format_message())
                sys.exit(EXIT_BAD_INPUT)
            click.echo(f"canarm: error: {exc.format_message()}", err=True)
            sys.exit(exc.exit_code if isinstance(exc, CliError) else EXIT_BAD_INPUT)
        except CanarmError as exc:  # one a command did not turn into a CliError itself
            click.echo(f"canarm: error: {exc}", err=True)
            sys.exit(EXIT_BAD_INPUT)


class Finished(SystemExit):
    """The end of a command that has written and closed everything it made (its files, its
    buses, its emulator): the program may leave at once (``host.cli.main.entry``)."""


def bus_options(f: Callable[..., Any]) -> Callable[..., Any]:
    """The options that pick a bus and its drives, for the one-off drive commands."""
    for opt in reversed(
        [
            click.option("--interface", "-i", help="python-can interface (default: its config)."),
            click.option("--channel", "-c", help="python-can channel."),
            click.option("--bitrate", type=int, help="Bitrate, for interfaces that take one."),
            click.option("--port", type=click.IntRange(1, 65535), help="udp_multicast port."),
            click.option(
                "--nodes", default="0,1", show_default=True, help="Comma-separated node IDs."
            ),
        ]
    ):
        f = opt(f)
    return f


def prepare_out(out: Path) -> None:
    """Make the output directory ``out`` and check it can be written, before any work."""
    if out.exists() and not out.is_dir():
        raise CanarmError(
            f"cannot write to output directory {out}: it exists and is not a directory"
        )
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".canarm-write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise CanarmError(f"cannot write to output directory {out}: {exc}") from None


def _terminate(signum: int, frame: object) -> None:
    interrupt()  # a run stopped from outside ends like Ctrl-C: safely, results kept


@contextlib.contextmanager
def sigterm_interrupts() -> Iterator[None]:
    """SIGTERM raises KeyboardInterrupt inside: a run stopped from outside ends as a Ctrl-C."""
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
