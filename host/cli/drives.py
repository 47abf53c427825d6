"""``canarm status``, ``estop`` and ``clear-errors``: one-off commands to the drives on a bus,
each showing what the drives' heartbeats say afterwards."""

from __future__ import annotations

from typing import Any

import click

from host.cli.options import CliError, bus_options
from host.errors import CanarmError, DriveNotFound

__all__ = ["clear_errors_cmd", "estop_cmd", "status_cmd"]


def _bus_name(bus: Any) -> str:
    """Which bus a one-off command listened on, for its error message."""
    udp = getattr(bus, "_multicast", None)  # python-can's udp_multicast bus (and ours)
    if udp is not None:
        return f"udp_multicast {udp.group} port {udp.port}"
    info = str(getattr(bus, "channel_info", "") or "")
    return info if info and info != "unknown" else f"the {type(bus).__name__}"


def _drive_command(action: str, **bus: Any) -> None:
    """Open the bus, act on each node, and show what the drives' heartbeats say."""
    from host.config import JointConfig
    from host.run.session import open_client

    given = str(bus.pop("nodes"))
    try:
        nodes = [int(n, 0) for n in given.split(",") if n.strip()]
    except ValueError:
        raise CliError(f"--nodes {given!r}: expected node IDs like 0,1") from None
    try:
        joints = [JointConfig(n) for n in nodes]
    except CanarmError as exc:
        raise CliError(f"--nodes: {exc}") from None
    try:
        with open_client(joints, **bus) as client:
            try:
                client.wait_present(3.0)
            except DriveNotFound as exc:
                raise DriveNotFound(f"{exc} on {_bus_name(client.bus)}") from None
            if action == "estop":
                client.estop_all()
            elif action == "clear-errors":
                client.clear_errors_all()
            client.refresh_heartbeats(0.3)
            for axis in client.axes:
                click.echo(axis.describe_state())
    except CanarmError as exc:
        raise CliError(str(exc)) from None


@click.command("estop")
@bus_options
def estop_cmd(**bus: Any) -> None:
    """Send Estop to the drives (they disarm and latch ESTOP_REQUESTED), then show them."""
    _drive_command("estop", **bus)


@click.command("clear-errors")
@bus_options
def clear_errors_cmd(**bus: Any) -> None:
    """Send Clear_Errors to the drives, then show their state and error bits."""
    _drive_command("clear-errors", **bus)


@click.command("status")
@bus_options
def status_cmd(**bus: Any) -> None:
    """Show each drive's state and error bits, from its heartbeat."""
    _drive_command("status", **bus)
