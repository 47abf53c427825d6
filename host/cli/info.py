"""``canarm trajectories`` and ``canarm controllers``: what can be played, and with what."""

from __future__ import annotations

import click

from host.arm.trajectories import describe

__all__ = ["controllers_cmd", "trajectories_cmd"]


@click.command("trajectories")
def trajectories_cmd() -> None:
    """List the built-in trajectories."""
    click.echo(describe())


@click.command("controllers")
def controllers_cmd() -> None:
    """List the controllers and their gain presets: the built-ins and those installed
    packages declare (entry-point group canarm.controllers)."""
    from host.controllers import describe as describe_controllers

    click.echo(describe_controllers())
