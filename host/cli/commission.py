"""``canarm commission``: find each joint's direction, gear and zero offset on the drives
(or the emulator) before any run, and write a host config with them or check one.

The procedure is host/commission/ (docs/commission.md). Against a spawned emulator (the
default, ``--scenario``) or an attached one it runs in lockstep unless ``--mode realtime``;
against real drives (``--attach --mode realtime``) in real time.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import click

from host.cli.options import (
    EXIT_CHECK_FAILED,
    EXIT_INTERRUPTED,
    EXIT_PARTIAL,
    CliError,
    FloatRange,
)
from host.errors import CanarmError

__all__ = ["commission_cmd"]


@click.command("commission")
@click.option("--host-config", type=click.Path(path_type=Path), help="The nominal host.toml.")
@click.option("--write", "write", type=click.Path(path_type=Path), help="Write the found config.")
@click.option("--check", is_flag=True, help="Refuse (exit 3) a --host-config that does not fit.")
@click.option("--scenario", default="default", show_default=True, help="Spawned emulator's.")
@click.option(
    "--mode", type=click.Choice(["lockstep", "realtime"]), default="lockstep", show_default=True
)
@click.option("--attach", is_flag=True, help="Use drives already on the bus; start no emulator.")
@click.option("--interface", "-i", help="python-can interface (with --attach).")
@click.option("--channel", "-c", help="python-can channel (with --attach).")
@click.option("--bitrate", type=int, help="Bitrate, for interfaces that take one.")
@click.option("--port", type=click.IntRange(1, 65535), help="udp_multicast port (with --attach).")
@click.option(
    "--range",
    "range_rad",
    type=FloatRange(0.01, 1.0),
    default=0.3,
    show_default=True,
    help="How far each joint may move each way from where it stands (rad, at the joint).",
)
@click.option("--quiet", "-q", is_flag=True, help="Only the result lines.")
def commission_cmd(**o: Any) -> None:
    """Find (or check) each joint's direction, gear and zero offset from hold torques."""
    if o["check"] and o["host_config"] is None:
        raise CliError("--check needs the --host-config to check")
    if o["check"] and o["write"] is not None:
        raise CliError("--check and --write are exclusive: check a config, or write one")
    from host.commission.procedure import CommissionAborted

    try:
        code = _commission(o)
    except CommissionAborted as exc:  # it moved and stopped: the drives are IDLE
        click.echo(f"canarm: {exc}", err=True)  # "commissioning stopped: ..."
        sys.exit(EXIT_PARTIAL)
    except KeyboardInterrupt:
        click.echo("canarm: commissioning interrupted: the drives were set IDLE", err=True)
        sys.exit(EXIT_INTERRUPTED)
    except CanarmError as exc:
        raise CliError(str(exc)) from None
    sys.exit(code)


@contextlib.contextmanager
def _link(o: dict[str, Any], host: Any, log_dir: Path) -> Iterator[Any]:
    from dbc.transport.udp import use_lockstep_spin
    from host.commission.link import DriveLink
    from host.drives.bus import open_bus
    from host.drives.client import ArmClient
    from host.drives.spawn import EmulatorProcess, fresh_local_bus

    lockstep = o["mode"] == "lockstep"
    nodes = [j.node_id for j in host.joints]
    with contextlib.ExitStack() as stack:
        emulator = None
        if o["attach"]:
            bus = open_bus(o["interface"], o["channel"], o["bitrate"], o["port"], node_ids=nodes)
        else:
            local = fresh_local_bus()
            args = [*local.cli_args(), "--scenario", o["scenario"], "--mode", o["mode"]]
            args += ["--idle-timeout", "30", "--no-bus-check"]
            emulator = stack.enter_context(EmulatorProcess(args, log_dir / "emulator.log"))
            bus = open_bus("udp_multicast", local.group, None, local.port)
        stack.callback(bus.shutdown)
        if lockstep:
            use_lockstep_spin(bus)
        client = ArmClient(bus, host.joints)
        if emulator is not None:
            client.peer_alive = emulator.alive
        elif lockstep:
            client.start_keepalive()
            stack.callback(client.stop_keepalive)
        try:
            client.wait_present(
                20.0 if emulator else 3.0, process_alive=emulator.alive if emulator else None
            )
        except CanarmError as exc:
            if emulator is not None and not emulator.alive():
                raise CanarmError(f"{exc} (the emulator exited: {emulator.log_tail()})") from None
            raise
        client.refuse_if_estopped()
        link = DriveLink(client, lockstep, 0.005)
        if lockstep:
            link.reset_simulation()
        try:
            yield link
        finally:
            with contextlib.suppress(CanarmError):
                client.idle_all()


def _commission(o: dict[str, Any]) -> int:
    import tempfile

    from host.commission.procedure import CommissionSettings, measure
    from host.commission.result import check_config, choose, render_host_config
    from host.config import load_host_config

    nominal = load_host_config(o["host_config"])
    settings = CommissionSettings(range_rad=o["range_rad"])
    say = (lambda line: None) if o["quiet"] else (lambda line: click.echo(line, err=True))
    with tempfile.TemporaryDirectory(prefix="canarm-commission-") as tmp:
        with _link(o, nominal, Path(tmp)) as link:
            measured = measure(link, nominal, settings, say)
    found, why = choose(measured.hypotheses, nominal, measured.start_motor_rad)
    best = measured.hypotheses[0]
    clock = "simulated" if o["mode"] == "lockstep" else "wall"
    reads = len(measured.samples.moved)
    click.echo(
        f"commissioned in {measured.time_s:.1f} s ({clock}), {reads} torque reads, residual "
        f"{best.residual_rms_nm:.3f} N.m rms; {why}"
    )
    for j, m in enumerate(found):
        truth = measured.truth_span_rad[j]
        moved = "" if truth != truth else f", moved at most {truth:.3f} rad (emulator truth)"
        click.echo(
            f"joint {j + 1} (node {m.node_id}): direction {m.direction:+d}, gear "
            f"{m.gear_ratio:.4f} +- {m.gear_sigma:.2g}, zero offset {m.zero_offset_rad:.4f} +- "
            f"{m.offset_sigma_rad:.2g} rad (motor side); stood at q = {m.start_q_rad:.4f} rad"
            f"{moved}"
        )
    if o["write"] is not None:
        import datetime

        note = f"residual {best.residual_rms_nm:.3f} N.m rms"
        stamp = {
            "by": "canarm commission",
            "at": datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "mode": o["mode"],
            "residual_nm": round(best.residual_rms_nm, 6),
        }
        text = render_host_config(found, o["host_config"], nominal, note, stamp)
        try:
            Path(o["write"]).write_text(text, encoding="utf-8")
        except OSError as exc:
            raise CanarmError(f"cannot write {o['write']}: {exc}") from None
        load_host_config(Path(o["write"]))  # it reads back
        click.echo(f"wrote {o['write']}")
    if o["check"]:
        bad = check_config(found, nominal)
        if bad:
            for line in bad:
                click.echo(f"canarm: mismatch: {line}", err=True)
            click.echo(f"canarm: {o['host_config']} does not fit the drives: refused", err=True)
            return EXIT_CHECK_FAILED
        click.echo(f"{o['host_config']} fits the drives")
    return 0
