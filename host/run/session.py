"""One run through the bench: open the bus (starting the emulator if asked), bring the drives
up, run the control loop, and put everything back in a safe state, whatever happens.

Used by ``canarm play``, ``compare``, ``sweep``, ``faults`` and ``host.api`` (which attaches
to a bus its caller opened: ``BusChoice.bus``). The bus log is written as
frames pass; the caller writes the other result files from the returned record. An
emulator the session started writes its own summary (its counts, the faults it injected,
when each axis disarmed) to ``emulator.json`` at exit; the session reads it into
``RunRecord.emulator``, so it reaches ``metrics.json``.
"""

from __future__ import annotations

import contextlib
import json
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import can
import numpy as np

from dbc import HOST_MESSAGES, Codec, CodecError, RemoteRequest
from dbc.transport.message import frame_from_message
from dbc.transport.udp import use_lockstep_spin
from host.arm.trajectories import ReferenceSamples, with_approach
from host.config import HostConfig, JointConfig
from host.controllers.base import COMMAND_INTERFACES, Controller, command_interface
from host.drives.bus import open_bus
from host.drives.client import ArmClient, ClientStats
from host.drives.params import DriveTargets, ParamsReport, check_drive_parameters
from host.drives.spawn import EmulatorProcess, fresh_local_bus
from host.errors import BusError, CanarmError
from host.run.loop import CycleObserver, RunRecord, RunSettings, run_loop
from host.run.plausibility import arming_check
from host.run.rtsched import CpuWakeupLatency
from host.run.truth import fill_truth, read_truth_record

__all__ = [
    "EMULATOR_SUMMARY",
    "LOG_FORMATS",
    "check_no_other_host",
    "BusChoice",
    "SessionResult",
    "open_client",
    "read_emulator_summary",
    "run_session",
]

EMULATOR_SUMMARY = "emulator.json"


@dataclass(frozen=True, slots=True)
class BusChoice:
    """Where the drives are: ``attach=False`` starts an emulator on a private local bus."""

    attach: bool = False
    interface: str | None = None
    channel: str | None = None
    bitrate: int | None = None
    port: int | None = None
    scenario: str = "default"
    seed: int = 0
    hardware: bool = False
    approach_s: float = 3.0
    faults: str | None = None
    """Passed to the spawned emulator's --fault (its syntax, checked by it)."""
    pace_bitrate: int | None = None
    """Passed to the spawned emulator's --pace-bitrate: frames held for their wire time."""
    compiled_emulator: bool = False
    """The spawned emulator's --compiled: its physics+firmware in the compiled kernel."""
    bus: can.BusABC | None = None
    """With ``attach``: an open bus of the caller's, used instead of opening one from
    ``interface``/``channel``/``bitrate``/``port``; the session never shuts it down."""

    def __post_init__(self) -> None:
        if self.bus is not None and not self.attach:
            raise ValueError("BusChoice.bus is a bus to attach to: it needs attach=True")


@dataclass(slots=True)
class SessionResult:
    record: RunRecord
    settings: RunSettings
    stats: ClientStats
    wall_total_s: float


def _log_channel(bus: Any) -> str:
    """The channel name for bus.log: the interface's own (vcan0, can0), else can0.

    A udp_multicast group (``ff11::...``) is no candump channel name, so it is logged as can0.
    """
    name = getattr(bus, "channel", None)
    if isinstance(name, str) and name and ":" not in name and " " not in name:
        return name
    return "can0"


LOG_FORMATS = {"log": "bus.log", "asc": "bus.asc", "blf": "bus.blf"}
"""The bus log's formats, each through python-can's writer: candump log, Vector ASC and
BLF (the latter two number channels, so every frame is on channel 1)."""


def _bus_log_writer(out: Path, log_format: str, channel_name: str) -> can.Listener:
    name = LOG_FORMATS.get(log_format)
    if name is None:
        known = ", ".join(LOG_FORMATS)
        raise CanarmError(f"unknown bus log format {log_format!r} (known: {known})")
    if log_format == "asc":
        return can.ASCWriter(out / name)
    if log_format == "blf":
        return can.BLFWriter(out / name)
    return can.CanutilsLogWriter(out / name, channel=channel_name)


TRUTH_RECORD = "emulator-truth.csv"
"""The spawned lockstep emulator's truth record (host/run/truth.py); removed once merged."""

BUS_CHECK_S = 0.2
"""How long an attached host listens before it speaks: another host commanding the same
drives (a run already going on this channel and port) is heard within a few ms."""


def check_no_other_host(bus: can.BusABC, where: str, listen_s: float = BUS_CHECK_S) -> None:
    """Refuse a bus on which another host is already commanding drives (BusError)."""
    codec = Codec()
    deadline = time.monotonic() + listen_s
    while (left := deadline - time.monotonic()) > 0:
        try:
            msg = bus.recv(left)
        except can.CanError as exc:
            raise BusError(f"receiving from the bus failed: {exc}") from exc
        if msg is None:
            continue
        try:
            decoded = codec.decode(frame_from_message(msg))
        except CodecError:
            continue
        if isinstance(decoded, HOST_MESSAGES) and not isinstance(decoded, RemoteRequest):
            raise BusError(
                f"{where} is in use by another run: another host is sending "
                f"{type(decoded).__name__} frames there"
            )


def _describe_bus(b: BusChoice, bus: can.BusABC) -> str:
    if b.bus is not None:  # the caller's: python-can's own description of it
        return f"the given bus ({getattr(bus, 'channel_info', None) or type(bus).__name__})"
    channel = b.channel or getattr(bus, "channel", None) or "the bus"
    return f"channel {channel}" + (f" port {b.port}" if b.port is not None else "")


def _make_safe(client: ArmClient, emulator: EmulatorProcess | None) -> None:
    """Axes to IDLE on every way out; a bus that already failed cannot make it worse. (No
    wait for heartbeats confirming it from an emulator that is gone.)"""
    gone = emulator is not None and not emulator.alive()
    try:
        client.idle_all(confirm_timeout=0.0 if gone else 0.3)
    except CanarmError:
        pass


@contextlib.contextmanager
def open_client(
    joints: Sequence[JointConfig],
    interface: str | None = None,
    channel: str | None = None,
    bitrate: int | None = None,
    port: int | None = None,
) -> Iterator[ArmClient]:
    """A client on an existing bus (python-can's settings), for one-off drive commands."""
    # Kernel-side receive filters on socketcan: only our drives' frames wake us.
    bus = open_bus(interface, channel, bitrate, port, node_ids=[j.node_id for j in joints])
    try:
        yield ArmClient(bus, joints)
    finally:
        bus.shutdown()


def _notice(line: str) -> None:
    print(f"canarm: {line}", file=sys.stderr, flush=True)


def run_session(
    controller: Controller,
    ref: ReferenceSamples,
    settings: RunSettings,
    host: HostConfig,
    bus_choice: BusChoice,
    out: Path,
    initial_error: tuple[float, float] = (0.0, 0.0),
    progress: Callable[[int], None] | None = None,
    record_diagnostics: bool = False,
    log_bus: bool = True,
    log_format: str = "log",
    meanwhile: Callable[[], None] | None = None,
    loop_ended: Callable[[], None] | None = None,
    notice: Callable[[str], None] | None = _notice,
    observe: CycleObserver | None = None,
) -> SessionResult:
    """Run once; raises CanarmError if the run cannot start, KeyboardInterrupt if stopped
    before it started. Failures during the run end it early and are in the record.
    ``out`` receives the bus log (unless ``log_bus`` is off: bus.log, or bus.asc / bus.blf
    for ``log_format`` asc / blf) and the emulator's log. ``meanwhile`` is called once the
    emulator it starts has been started, before the host's bus is opened: the caller's own
    start-up work (loading what its results need) then runs while the emulator starts on the
    other core. Attached to a bus it is not called: nothing would hide it. ``loop_ended`` is
    called as soon as the control loop has ended, however it ended, before the drives are
    made safe and the bus and emulator are closed: a caller that must not lose the record
    to a second interrupt shields itself from then on (canarm play). ``notice`` gets the
    lines that report a long lockstep wait for the emulator (default: stderr). ``observe``
    is the control loop's per-cycle observer (``host.run.loop.run_loop``)."""
    b = bus_choice
    sim = not b.hardware
    started = time.monotonic()
    # The truth frames of a lockstep run with its own emulator stay off the bus (host.run.truth):
    # the emulator writes them to a file, merged into the record once it has exited.
    lockstep_own = not b.attach and settings.mode == "lockstep"
    truth_record = out / TRUTH_RECORD if lockstep_own else None
    with contextlib.ExitStack() as stack:
        # Idle CPUs stay quick to wake while the run lasts (emulator start-up included).
        latency = stack.enter_context(CpuWakeupLatency())
        emulator: EmulatorProcess | None = None
        if b.bus is not None:  # the caller's bus, as it is (its filters too), left open
            bus = b.bus
            check_no_other_host(bus, _describe_bus(b, bus))
        elif b.attach:
            nodes = [j.node_id for j in host.joints]  # receive filters: our drives only
            bus = open_bus(b.interface, b.channel, b.bitrate, b.port, node_ids=nodes)
            stack.callback(bus.shutdown)
            check_no_other_host(bus, _describe_bus(b, bus))
        else:
            local = fresh_local_bus()
            args = [*local.cli_args(), "--scenario", b.scenario, "--mode", settings.mode]
            args += ["--idle-timeout", "30", *(["--seed", str(b.seed)] if b.seed else [])]
            args += ["--fault", b.faults] if b.faults else []
            args += ["--pace-bitrate", str(b.pace_bitrate)] if b.pace_bitrate else []
            args += ["--compiled"] if b.compiled_emulator else []
            args += ["--summary", str(out / EMULATOR_SUMMARY)]
            (out / EMULATOR_SUMMARY).unlink(missing_ok=True)
            if truth_record is not None:  # lockstep: the truth goes to a file, not the bus
                args += ["--truth-record", str(truth_record)]
                truth_record.unlink(missing_ok=True)
            args += ["--no-bus-check"]  # a fresh private group and port: nobody else is there
            emulator = stack.enter_context(EmulatorProcess(args, out / "emulator.log"))
            if meanwhile is not None:
                # Before our bus exists: a real-time emulator's cyclic frames do not pile
                # up unread in its socket meanwhile.
                meanwhile()
            bus = open_bus("udp_multicast", local.group, None, local.port)
            stack.callback(bus.shutdown)
        if settings.mode == "lockstep":
            if b.bus is not None and hasattr(bus, "spin_s"):  # the caller's gets its own back
                stack.callback(setattr, bus, "spin_s", bus.spin_s)
            use_lockstep_spin(bus)  # udp: poll briefly before sleeping (dbc.transport.udp)
        channel_name = _log_channel(bus)
        log = None
        if log_bus:
            writer = _bus_log_writer(out, log_format, channel_name)
            stack.callback(writer.stop)
            log = writer.on_message_received
        client = ArmClient(bus, host.joints, log=log, channel_name=channel_name)
        client.notice = notice
        if emulator is not None:
            client.peer_alive = emulator.alive
            client.peer_stopped = emulator.stopped
        elif sim and settings.mode == "lockstep":
            # A standalone emulator knows us by our keep-alives while we compute or pause.
            client.start_keepalive()
            stack.callback(client.stop_keepalive)
        stack.callback(client.flush_log)  # before the writer stops, after the last frames
        stack.callback(_make_safe, client, emulator)
        try:
            client.wait_present(
                20.0 if emulator else 3.0, process_alive=emulator.alive if emulator else None
            )
            client.refuse_if_estopped()  # before a reset could restart the firmware
            params = None
            if b.attach:  # drives of someone else's: check their configuration (by SDO)
                # said on real drives, or where a table asked for it; always in metrics.json
                say = notice if b.hardware or host.endpoint_tables else None
                params = _check_parameters(client, bus, host, settings, log, say)
            if sim:  # reset first (it restarts the drives' firmware too), then bring up
                client.sim_reset(ref.q[0] + np.asarray(initial_error), ref.dq[0], seed=0)
            q_arm, hold = _gravity_hold(client, host, sim)
            # The drives' control mode for what the controller commands (torque by default):
            # the bring-up below, and the arming check's, arm them in it (an unknown one is
            # the control loop's to refuse, at once).
            interface = command_interface(controller)
            if interface in COMMAND_INTERFACES:
                client.protocol.interface = interface
            realtime = settings.mode == "realtime"
            check = None
            if sim:
                resend = settings.period_s if realtime else None
                client.bring_up(hold_joint_nm=hold, resend_s=resend)
            else:  # real drives: armed and watched from the request (host.run.plausibility)
                check = arming_check(client, host.arm, q_arm, hold, settings.rate_hz)
            if check is not None and not check.passed:
                rec = RunRecord.empty(0)
                rec.stop("implausible", check.reason)
            else:
                if not sim:
                    ref = with_approach(host.arm, client.wait_measured(1.0), ref, b.approach_s)
                    settings = replace(settings, duration_s=len(ref.t) / settings.rate_hz)
                rec = run_loop(
                    client,
                    controller,
                    ref,
                    settings,
                    sim=sim,
                    progress=progress,
                    record_diagnostics=record_diagnostics,
                    truth_on_bus=truth_record is None,
                    observe=observe,
                )
            if check is not None:
                rec.arming = check.summary()
            if params is not None:
                rec.drive_parameters = params.as_dict()
            if loop_ended is not None:
                loop_ended()
        except CanarmError as exc:
            if emulator is not None and not emulator.alive():
                raise CanarmError(f"{exc} (the emulator exited: {emulator.log_tail()})") from None
            raise
        rec.cpu_wakeup_latency = latency.status
        code = emulator.proc.poll() if emulator is not None and emulator.proc else None
        if rec.partial and code is not None:
            how = f"killed by signal {-code}" if code < 0 else f"exit code {code}"
            rec.stop_reason += f" (the emulator exited: {how})"
    if emulator is not None:
        rec.emulator = read_emulator_summary(out / EMULATOR_SUMMARY)
    if truth_record is not None:
        nodes = [j.node_id for j in host.joints]
        missing = fill_truth(rec, read_truth_record(truth_record), nodes, settings.period_us)
        if missing == 0:
            truth_record.unlink(missing_ok=True)  # all of it is in the record now
        # else it stays, next to a trace whose true state is NaN where the record ends
    return SessionResult(rec, settings, client.stats, time.monotonic() - started)


def _check_parameters(
    client: ArmClient,
    bus: can.BusABC,
    host: HostConfig,
    settings: RunSettings,
    log: Callable[[can.Message], None] | None,
    notice: Callable[[str], None] | None,
) -> ParamsReport:
    """Attached drives: read, check and set their configuration by SDO where the host config
    gives their endpoint tables (host.drives.params); say so where it cannot."""
    client.flush_log()  # the client's frames first: the bus log stays in order
    report = check_drive_parameters(
        bus,
        host.joints,
        host.endpoint_tables,
        DriveTargets(encoder_rate_ms=1 if settings.mode == "realtime" else None),
        log=log,
        send_lock=client.send_lock,
    )
    for line in report.lines():
        if notice is not None:
            notice(line)
    return report


def _gravity_hold(client: ArmClient, host: HostConfig, sim: bool) -> tuple[np.ndarray, np.ndarray]:
    """The pose the arm is in before arming (the reset's estimates in a simulation, fresh ones
    asked for from real drives) and the host model's gravity torque holding it there: the
    first torque the armed drives get (zero for a joint whose estimate is missing)."""
    q, dq = np.zeros(2), np.zeros(2)
    if sim:
        client.measured(q, dq)
    else:
        q = client.wait_measured(1.0)
    hold = host.arm.gravity(np.nan_to_num(q)) if np.isfinite(q).all() else np.zeros(2)
    return q, hold


def read_emulator_summary(path: Path) -> dict[str, Any] | None:
    """What the emulator reported at exit; None if it wrote nothing (it was killed)."""
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None
