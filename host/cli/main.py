"""``canarm``: the click group, its commands registered, and the program's entry.

Each command (or group of like commands) lives in its own module under host/cli/; what they
share is in host/cli/options.py. The studies behind bench, compare, faults, sweep, tune,
replay and view are imported only when those commands run, so ``canarm --help`` stays quick.
"""

from __future__ import annotations

import contextlib
import os
import sys

import click

from host.cli.bench import bench_cmd
from host.cli.commission import commission_cmd
from host.cli.compare import compare_cmd
from host.cli.drives import clear_errors_cmd, estop_cmd, status_cmd
from host.cli.faults import faults_cmd
from host.cli.info import controllers_cmd, trajectories_cmd
from host.cli.options import Finished, OneLineErrors
from host.cli.play import play_cmd
from host.cli.replay import replay_cmd
from host.cli.sweep import sweep_cmd
from host.cli.tune import tune_cmd
from host.cli.view import view_cmd

__all__ = ["entry", "main"]


@click.group(cls=OneLineErrors, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="canarm")
def main() -> None:
    """canarm: a drive firmware-in-the-loop bench over CAN for robot-arm controllers."""


for _command in (
    trajectories_cmd,
    controllers_cmd,
    estop_cmd,
    clear_errors_cmd,
    status_cmd,
    bench_cmd,
    replay_cmd,
    compare_cmd,
    faults_cmd,
    sweep_cmd,
    tune_cmd,
    play_cmd,
    commission_cmd,
    view_cmd,
):
    main.add_command(_command)
del _command


def entry() -> None:
    """The ``canarm`` program: ``main``; after a command that ends with ``Finished`` (play),
    out without the interpreter's teardown of numpy, scipy, matplotlib and numba, which
    nothing needs."""
    try:
        main()
    except Finished as done:
        code = done.code if isinstance(done.code, int) else 0 if done.code is None else 1
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(OSError):  # a reader gone (canarm play | head)
                stream.flush()
        os._exit(code)
