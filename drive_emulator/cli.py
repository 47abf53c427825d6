"""``canarm-drive``: the drive emulator as a program on a CAN bus."""

from __future__ import annotations

import contextlib
import math
import os
import stat
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any, NoReturn

import can
import click

from dbc import BROADCAST_NODE_ID, Codec, ids
from dbc.transport.settings import BusSettingsError, open_bus
from dbc.transport.udp import BenchUdpBus

from .babble import Babbler
from .core import EmulatorCore, TimeMode
from .endpoints import flat_endpoints_text
from .faults import parse_faults
from .identity import firmware_identity
from .persist import ConfigFileError, load_saved_drives, write_atomically
from .runner import EmulatorRunner, RunnerConfig, default_host_timeout
from .scenario import SEED_MAX, Scenario, ScenarioError, load_scenario
from .summary import cansimple_summary, limits_summary, wire_summary, write_summary

__all__ = ["main"]


def _parse_nodes(text: str | None) -> list[int] | None:
    if text is None:
        return None
    try:
        nodes = [int(part, 0) for part in text.split(",") if part.strip()]
    except ValueError:
        raise click.BadParameter(f"{text!r} is not a comma-separated list of node IDs") from None
    if not nodes or any(not 0 <= n <= 0x3F for n in nodes) or len(set(nodes)) != len(nodes):
        raise click.BadParameter(f"{text!r}: node IDs must be distinct, in 0..63")
    return nodes


class _FiniteFloatRange(click.FloatRange):
    """``click.FloatRange`` that also refuses NaN, which passes every range check (each
    comparison with it is false), and +-inf."""

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        rv = super().convert(value, param, ctx)
        if not math.isfinite(rv):
            self.fail(
                f"{rv} is not a finite number in the range {self._describe_range()}.", param, ctx
            )
        return rv


def _check_output(option: str, path: Path, *, replaced: bool = False) -> None:
    """Refuse, as a usage error, an output file that cannot be written, before anything
    starts; a file already there is not touched (opened to append, never truncated).
    ``replaced``: the file is written beside it (a fresh temporary name) and renamed over it."""

    def fail(why: str) -> NoReturn:
        raise click.UsageError(f"{option}: cannot write {path}: {why}")

    try:
        st = path.stat()
    except FileNotFoundError:
        if path.is_symlink():
            return  # dangling: opening it creates its target, which a probe should not
        st = None
    except OSError as exc:
        fail(exc.strerror or str(exc))
    if st is not None and stat.S_ISDIR(st.st_mode):
        fail("it is a directory")
    if st is not None and not stat.S_ISREG(st.st_mode):
        if replaced:  # renaming over a device or a pipe would replace it (as root: /dev/null)
            fail("not a regular file")
        return  # a device or a pipe (/dev/null, /dev/stdout): opening it may block; let it be
    try:
        if replaced:  # a fresh name of its own in the folder: no file of anyone's touched
            fd, probe = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
            os.close(fd)
            os.unlink(probe)
        elif st is not None:
            with open(path, "a", encoding="utf-8"):
                pass
        else:
            with open(path, "x", encoding="utf-8"):
                pass
            path.unlink()
    except OSError as exc:
        fail(exc.strerror or str(exc))


def _check_parent_pid(pid: int) -> None:
    """``--parent-pid`` must name the process that started us: another one that is alive
    would make us report "parent process exited" at once. One that is gone already may be
    our parent that died meanwhile: the run then ends with that report."""
    if pid == os.getppid():
        return
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return
    except OSError:
        pass  # it exists (EPERM: someone else's)
    raise click.UsageError(
        f"--parent-pid {pid} is not the process that started this one (that is {os.getppid()})"
    )


class _OneLineErrors(click.Command):
    """Usage errors (a bad option value, a bus already in use) as one line, exit 2, as the
    host's CLI does: the line is what the host shows of an emulator it started that would
    not run."""

    def main(self, *args: Any, **kwargs: Any) -> Any:
        kwargs.pop("standalone_mode", None)
        try:
            return super().main(*args, standalone_mode=False, **kwargs)  # type: ignore[call-overload]
        except click.exceptions.Exit as exc:
            sys.exit(exc.exit_code)
        except click.Abort:
            sys.exit(1)
        except click.ClickException as exc:
            click.echo(f"canarm-drive: error: {exc.format_message()}", err=True)
            sys.exit(2)


@click.command(cls=_OneLineErrors, context_settings={"help_option_names": ["-h", "--help"]})
@click.option(
    "--interface",
    "-i",
    help="python-can interface (default: python-can's config, else udp_multicast).",
)
@click.option("--channel", "-c", help="python-can channel (udp_multicast: an ff11:: group).")
@click.option("--bitrate", type=int, help="Bitrate for interfaces that take one.")
@click.option(
    "--port", type=click.IntRange(1, 65535), help="udp_multicast port (each run its own)."
)
@click.option(
    "--scenario", "-s", default="default", show_default=True, help="Built-in name or TOML path."
)
@click.option(
    "--mode",
    type=click.Choice([TimeMode.LOCKSTEP, TimeMode.REALTIME]),
    default=TimeMode.LOCKSTEP,
    show_default=True,
)
@click.option(
    "--seed", type=click.IntRange(0, SEED_MAX), help="Random seed (default: the scenario's)."
)
@click.option("--nodes", help="Comma-separated node IDs overriding the scenario's, in drive order.")
@click.option(
    "--record",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Write the arm's true state at each feedback to this CSV.",
)
@click.option(
    "--truth-record",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Lockstep: write the truth frames of steps whose Sim_Step asks to keep them off "
    "the bus to this file (one frame a line: time_us,id hex,data hex); without it they are "
    "always sent.",
)
@click.option(
    "--host-timeout",
    type=_FiniteFloatRange(0.0, min_open=True),
    default=None,
    help="Seconds of host silence (wall time) before disarming (default 1; in real time with "
    "every drive's watchdog off, as ODrive ships, none: such an ODrive never disarms on "
    "silence). In lockstep the host's keep-alives count, and a host that started this "
    "emulator (--parent-pid) is waited for as long as it lives.",
)
@click.option(
    "--idle-timeout",
    type=_FiniteFloatRange(0.0),
    help="Exit if no host appears within this many seconds (0: unless one already talks).",
)
@click.option(
    "--once",
    is_flag=True,
    help="Exit (instead of waiting for the next host) when the host goes silent.",
)
@click.option(
    "--parent-pid",
    type=click.IntRange(1),
    help="Exit when this process (the one that started us) is gone.",
)
@click.option(
    "--fault",
    default=None,
    metavar="NAME=VALUE,...",
    help="Inject seeded faults (over the scenario's [faults]): drop, drop_in, duplicate, "
    "reorder, corrupt, short_dlc, delay_s, jitter_s, bus_off, babble_hz, babble_id, "
    "babble_start_s, babble_duration_s, babble_count, encoder_noise_counts, stuck_encoder, "
    "encoder_dropout, feedback_dropout, torque_limit, payload (docs/faults.md).",
)
@click.option(
    "--summary",
    type=click.Path(dir_okay=False, path_type=Path),
    help="At exit, write the run's counts (frames, faults injected, disarms) to this JSON.",
)
@click.option(
    "--bus-check/--no-bus-check",
    default=True,
    show_default=True,
    help="Before starting, ask for our nodes' heartbeats (RTR) and refuse a bus where a drive "
    "already answers for one.",
)
@click.option(
    "--pace-bitrate",
    type=click.IntRange(10_000, 1_000_000),
    metavar="BIT/S",
    help="Hold every frame for its exact wire time on a real bus of this bitrate.",
)
@click.option(
    "--rt-priority",
    type=click.IntRange(1, 99),
    metavar="1-99",
    help="Run under SCHED_FIFO at this priority (real-time mode on a busy machine).",
)
@click.option(
    "--compiled/--no-compiled",
    default=False,
    show_default=True,
    help="Run physics+firmware in the compiled kernel (numba; bitwise the same results, "
    "less CPU per simulated ms, but a load time at start: for long runs).",
)
@click.option(
    "--write-endpoints",
    type=click.Path(dir_okay=False, path_type=Path),
    help="Write the drives' flat_endpoints.json (their SDO endpoints: names, IDs, types, as "
    "ODrive publishes one per firmware) to this file and exit (docs/endpoints.md).",
)
@click.option(
    "--config-dir",
    type=click.Path(file_okay=False, path_type=Path),
    help="Saved drive configurations, one JSON file per serial number: loaded over the "
    "scenario's at start; save_configuration writes them (docs/endpoints.md).",
)
def main(
    interface: str | None,
    channel: str | None,
    bitrate: int | None,
    port: int | None,
    scenario: str,
    mode: str,
    seed: int | None,
    nodes: str | None,
    record: Path | None,
    truth_record: Path | None,
    host_timeout: float | None,
    idle_timeout: float | None,
    once: bool,
    parent_pid: int | None,
    fault: str | None,
    summary: Path | None,
    bus_check: bool,
    pace_bitrate: int | None,
    rt_priority: int | None,
    compiled: bool,
    write_endpoints: Path | None,
    config_dir: Path | None,
) -> None:
    """Emulate ODrive-like servo drives (CANSimple 0.6) on a pymunk 2-link arm."""
    if rt_priority is not None:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt_priority))
        except (AttributeError, PermissionError) as exc:
            raise click.UsageError(
                f"--rt-priority: cannot use SCHED_FIFO here ({exc.__class__.__name__}); it "
                "needs root, CAP_SYS_NICE or an rtprio limit"
            ) from None
    try:
        world = load_scenario(scenario)
    except ScenarioError as exc:
        raise click.UsageError(str(exc)) from None
    for line in world.warnings:
        print(f"canarm-drive: warning: {line}", file=sys.stderr, flush=True)
    node_ids = _parse_nodes(nodes)
    if node_ids is not None:
        if len(node_ids) != len(world.drives):
            raise click.UsageError(
                f"--nodes gives {len(node_ids)} IDs but the scenario has {len(world.drives)} drives"
            )
        world = replace(
            world,
            drives=tuple(
                replace(d, node_id=n) for d, n in zip(world.drives, node_ids, strict=True)
            ),
        )
    if write_endpoints is not None:
        _write_endpoints(write_endpoints, world)
        return
    factory = world  # a drive's reboot after erase_configuration comes back to it
    if config_dir is not None:
        world = _load_configurations(world, config_dir)
    faults = world.faults
    if fault:
        try:
            faults = faults.merged(parse_faults(fault))
        except ValueError as exc:
            raise click.UsageError(str(exc)) from None
    problem = faults.node_problem([d.node_id for d in world.drives])
    if problem is not None:
        raise click.UsageError(f"--fault: {problem}")
    if parent_pid is not None:
        _check_parent_pid(parent_pid)
    outputs = [
        (option, path)
        for option, path in (
            ("--record", record),
            ("--truth-record", truth_record),
            ("--summary", summary),
        )
        if path is not None
    ]
    for i, (option, path) in enumerate(outputs):
        for other, other_path in outputs[:i]:
            if os.path.abspath(path) == os.path.abspath(other_path):
                raise click.UsageError(f"{other} and {option} name the same file, {path}")
        _check_output(option, path, replaced=option == "--summary")
    try:
        # Receive filters for our drives' ids and the simulation range (on socketcan the
        # kernel's): another emulator's or drive's traffic on a shared bus never wakes us.
        bus = open_bus(
            interface,
            channel,
            bitrate,
            port,
            # and the broadcast node 0x3F (Address, Reboot, Clear_Errors reach every drive)
            node_ids=sorted({*(d.node_id for d in world.drives), BROADCAST_NODE_ID}),
            program="canarm-drive",
        )
    except BusSettingsError as exc:
        raise click.UsageError(str(exc)) from None
    runner: EmulatorRunner | None = None
    try:  # until the run starts, any failure shuts the bus (and closes the records) first
        where = _where(bus, channel, port)
        if bus_check:
            taken = _nodes_answering(
                bus, [d.node_id for d in world.drives if d.node_id != BROADCAST_NODE_ID]
            )
            if taken:
                raise click.UsageError(
                    f"node(s) {', '.join(map(str, taken))} already answer on {where}: another "
                    "emulator (or a drive) is on this bus; give this one its own --port or --nodes"
                )
        # --compiled loads the kernel before the first frame is answered: loading it in a
        # thread beside the running loop would hold the GIL, slowing lockstep steps and
        # making real-time periods late.
        try:  # the drives power on from config_dir themselves, over the scenario's values
            core = EmulatorCore(
                factory, Codec(), mode, seed, compiled=compiled, config_dir=config_dir
            )
        except (ConfigFileError, ValueError) as exc:
            raise click.UsageError(f"--config-dir: {exc}") from None
        runner = EmulatorRunner(
            bus,
            core,
            RunnerConfig(
                host_timeout_s=default_host_timeout(mode, world.drives)
                if host_timeout is None
                else host_timeout,
                idle_timeout_s=idle_timeout,
                once=once,
                parent_pid=parent_pid,
                record_path=record,
                truth_record_path=truth_record,
                faults=faults,
                pace_bitrate=pace_bitrate,
            ),
        )
        try:  # checked above; opened (truncated) only now the run is about to start
            runner.open_outputs()
        except OSError as exc:
            option = "--record" if exc.filename == str(record) else "--truth-record"
            raise click.UsageError(
                f"{option}: cannot write {exc.filename}: {exc.strerror or exc}"
            ) from None
        runner.install_signal_handlers()
        babbler = None
        if faults.babble_hz > 0.0:
            babbler = Babbler(
                lambda: open_bus(interface, channel, bitrate, port, program="canarm-drive"),
                faults,
                core.seed,
                lambda: core.time_us,
            )
    except BaseException:
        if runner is not None:
            runner.close_outputs()
        bus.shutdown()
        raise
    nodes_text = ",".join(str(n) for n in core.node_ids)
    print(
        f"canarm-drive: nodes {nodes_text}, {mode}, scenario '{world.name}', on {where}",
        file=sys.stderr,
        flush=True,
    )
    reason = "crashed"
    try:
        with babbler if babbler is not None else contextlib.nullcontext():
            reason = runner.run()
    finally:
        bus.shutdown()
        if babbler is not None:
            core.fault_counts["babble"] = babbler.sent
        if summary is not None:
            write_summary(summary, reason, world.name, mode, core, runner)
    s = core.stats
    injected = {k: v for k, v in core.fault_counts.items() if v}
    print(
        f"canarm-drive: exit ({reason}); steps {s.steps}, frames in {s.frames_in} "
        f"out {s.frames_out}, retries {s.step_retries}, malformed {s.malformed_frames}, "
        f"send errors {runner.send_errors}, overruns {runner.overruns}, "
        f"periods lost {runner.lost_periods}"
        + (f", faults injected {injected}" if core.faults.any else "")
        + (wire_summary(runner.pacer) if runner.pacer is not None else "")
        + limits_summary(core)
        + cansimple_summary(core),
        file=sys.stderr,
        flush=True,
    )


def _write_endpoints(path: Path, world: Scenario) -> None:
    try:
        identity = firmware_identity(world)
    except ValueError as exc:
        raise click.UsageError(f"--write-endpoints: {exc}") from None
    _check_output("--write-endpoints", path, replaced=True)
    try:
        write_atomically(path, flat_endpoints_text(identity))
    except OSError as exc:
        raise click.UsageError(f"--write-endpoints: cannot write {path}: {exc.strerror}") from None
    print(
        f"canarm-drive: wrote {path} (fw {identity.fw_text}, hw {identity.hw_text})",
        file=sys.stderr,
        flush=True,
    )


def _load_configurations(world: Scenario, config_dir: Path) -> Scenario:
    """``--config-dir``: each drive's saved configuration over the scenario's, one line each."""
    try:
        world, loaded = load_saved_drives(world, config_dir)
    except ConfigFileError as exc:
        raise click.UsageError(f"--config-dir: {exc}") from None
    for drive in loaded:
        print(f"canarm-drive: {drive.describe()}", file=sys.stderr, flush=True)
    return world


BUS_CHECK_S = 0.2


def _where(bus: can.BusABC, channel: str | None, port: int | None) -> str:
    """The bus as the banner names it: a udp bench bus by its group and port."""
    if isinstance(bus, BenchUdpBus):
        return f"canarm_udp group {bus.group} port {bus.port}"
    where = f"{type(bus).__name__} {getattr(bus, 'channel', None) or channel or ''}".strip()
    return where + (f" port {port}" if port is not None else "")


def _nodes_answering(bus: can.BusABC, nodes: list[int]) -> list[int]:
    """Our node IDs for which some other node answers a heartbeat request (or already sends
    heartbeats or encoder estimates) within BUS_CHECK_S."""
    ours = {ids.arbitration_id(n, ids.CMD_HEARTBEAT): n for n in nodes}
    ours |= {ids.arbitration_id(n, ids.CMD_GET_ENCODER_ESTIMATES): n for n in nodes}
    for node in nodes:
        request = ids.arbitration_id(node, ids.CMD_HEARTBEAT)
        with contextlib.suppress(can.CanError):
            bus.send(
                can.Message(
                    arbitration_id=request, is_extended_id=False, is_remote_frame=True, dlc=8
                )
            )
    taken: set[int] = set()
    deadline = time.monotonic() + BUS_CHECK_S
    while (left := deadline - time.monotonic()) > 0:
        try:
            msg = bus.recv(left)
        except can.CanError:
            break
        if msg is not None and not msg.is_extended_id and not msg.is_remote_frame:
            other = ours.get(msg.arbitration_id)
            if other is not None:
                taken.add(other)
    return sorted(taken)
