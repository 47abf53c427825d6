"""One drive inside the emulator core: its slot (spec, firmware, place in the arm, faults),
the host commands it obeys, and the frames it answers with (telemetry, truth).

Kept apart from :class:`drive_emulator.core.EmulatorCore` so the core holds only the run's
state machine (frames, steps, time). The two tables below are the one place where a CANSimple
message gets its meaning: ``COMMANDS`` (what a host's command does to the drive) and
``TELEMETRY`` (what the drive answers a request with). A message the firmware model cannot
serve yet has its reason there (``NOT_EMULATED_YET``); docs/cansimple.md lists them all.
RxSdo, Address and Reboot act beyond one axis (replies, the node map, files): their entries
here only mark them as commands, :mod:`.cansimple` carries them out (``BUS_LEVEL``).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

from dbc import (
    Address,
    ClearErrors,
    Codec,
    EncoderEstimates,
    EnterDfuMode,
    Estop,
    Frame,
    GetBusVoltageCurrent,
    GetError,
    GetIq,
    GetPowers,
    GetTemperature,
    GetTorques,
    GetVersion,
    Heartbeat,
    Message,
    Reboot,
    RxSdo,
    SetAbsolutePosition,
    SetAxisState,
    SetControllerMode,
    SetInputPos,
    SetInputTorque,
    SetInputVel,
    SetLimits,
    SetPosGain,
    SetTrajAccelLimits,
    SetTrajInertia,
    SetTrajVelLimit,
    SetVelGains,
    SimAxisTruth,
    ids,
)
from firmware_model import Axis
from firmware_model.axis import (
    LIMITED_BY_CURRENT_LIMIT,
    LIMITED_BY_TORQUE_LIMIT,
    LIMITED_BY_VEL_LIMITER,
)
from firmware_model.config import AxisConfigError

from .arm import ArmState
from .endpoint_table import NODE_ID_UNADDRESSED, CanSettings
from .endpoints import DriveRecord
from .faults import AxisFaults
from .identity import DriveIdentity, drive_identity
from .persist import power_on
from .records import DisarmEvent
from .scenario import DriveSpec, Scenario
from .scenario_values import version_numbers

__all__ = [
    "BUS_LEVEL",
    "COMMANDS",
    "LIMIT_CAUSES",
    "NOT_EMULATED_YET",
    "PROTOCOL_VERSION",
    "TELEMETRY",
    "UNANSWERED",
    "AxisSlot",
    "apply_command",
    "build_slots",
    "drive_keys",
    "limit_counts",
    "limits_by_drive",
    "scenario_can",
    "telemetry_frame",
    "truth_frame",
]

NOT_EMULATED_YET = "not emulated yet"
"""Why a drive ignores a message the firmware model has no feature for yet."""
PROTOCOL_VERSION = 2
"""Get_Version's Protocol_Version: "Always reported as 2" (official DBC)."""


class AxisSlot:
    """One drive: its spec, its firmware, its place in the arm and its injected faults, and
    (``record``) what its endpoints see: its CAN settings, node ID included, and identity.

    ``spec`` is the drive as it powered on (its ``node_id`` keys the scenario's faults and
    the summary's per-drive counts); ``node_id`` is the one it has now (Address, a write to
    ``axis0.config.can.node_id``): the frames it sends carry it. 0x3F: unaddressed."""

    __slots__ = (
        "spec",
        "factory",
        "axis",
        "joint_index",
        "faults",
        "armed",
        "limited",
        "identify",
        "version",
        "record",
        "power_on_can",
    )

    def __init__(
        self,
        spec: DriveSpec,
        identity: DriveIdentity | None = None,
        can: CanSettings | None = None,
        factory: DriveSpec | None = None,
    ) -> None:
        self.spec = spec
        self.factory = spec if factory is None else factory
        """The drive as the scenario gives it, before a saved configuration: what a reboot
        after erase_configuration comes back to."""
        self.axis = Axis(spec.firmware)
        self.joint_index = spec.joint - 1
        self.faults: AxisFaults | None = None
        self.armed = False
        self.limited = [0, 0, 0, 0]
        """Periods whose last tick limited the torque, by ``Axis.torque_limit_cause``."""
        self.identify = False
        """ODrive.identify: the LED blinks to identify the drive (Clear_Errors' Identify)."""
        hw, fw = version_numbers(spec.hw_version), version_numbers(spec.fw_version)
        self.version = GetVersion(spec.node_id, PROTOCOL_VERSION, *hw, *fw, 0)
        """The drive's Get_Version answer (scenario ``fw_version``, ``hw_version``)."""
        if identity is None:
            identity = DriveIdentity(0, fw, hw)
        self.power_on_can = CanSettings(spec.node_id) if can is None else can
        """The CAN settings it powered on with."""
        self.record = DriveRecord(self.axis, self.power_on_can, identity)

    @property
    def node_id(self) -> int:
        return self.record.can.node_id

    @property
    def addressed(self) -> bool:
        """It has a node ID (not 0x3F): it sends its cyclic messages."""
        return self.record.can.node_id != NODE_ID_UNADDRESSED

    def reset(self) -> None:
        """Power-on: the firmware reset, disarmed, no limit counted, the LED not blinking.
        The configuration stays, CAN settings included (a Sim_Reset resets the world, not
        what a host configured)."""
        self.axis.reset()
        self.armed = False
        self.limited = [0, 0, 0, 0]
        self.identify = False

    def count_limit(self) -> None:
        """At a period's end: count it if its last tick limited the torque, by cause."""
        cause = self.axis.torque_limit_cause()
        if cause:
            self.limited[cause] += 1

    def disarm_event(self, time_us: int) -> DisarmEvent:
        """The record of this axis leaving closed loop now, with its errors and the
        commands it refused since it last accepted one."""
        status = self.axis.status
        return DisarmEvent(
            self.spec.node_id, time_us, int(status.active_errors), status.refused_since_accepted
        )


def scenario_can(heartbeat_us: int, encoder_us: int) -> CanSettings:
    """The CAN settings a drive without a saved configuration powers on with (node ID 0x3F
    here): the scenario's heartbeat and encoder periods (whole ms, at least 1), the rest off."""
    return CanSettings(
        heartbeat_msg_rate_ms=max(1, round(heartbeat_us / 1000)),
        encoder_msg_rate_ms=max(1, round(encoder_us / 1000)),
    )


def build_slots(
    world: Scenario, config_dir: Path | None, heartbeat_us: int, encoder_us: int
) -> tuple[list[AxisSlot], CanSettings]:
    """The scenario's drives as they power on: each from its saved configuration in
    ``config_dir`` if it has one (:func:`.persist.power_on`: ConfigFileError for a bad file),
    else the scenario's values; and the CAN settings of a drive without one
    (:func:`scenario_can`). ValueError for two drives on one node ID."""
    default = scenario_can(heartbeat_us, encoder_us)
    slots: list[AxisSlot] = []
    for index, drive in enumerate(world.drives):
        identity = drive_identity(world, index)
        spec, can = drive, dataclasses.replace(default, node_id=drive.node_id)
        if config_dir is not None:
            spec, can, _ = power_on(drive, identity.serial_number, config_dir, default)
        slots.append(AxisSlot(spec, identity, can, factory=drive))
    nodes = [s.node_id for s in slots if s.addressed]
    if len(set(nodes)) != len(nodes):
        raise ValueError(f"two drives have one node ID: {nodes}")
    return slots, default


def drive_keys(slots: list[AxisSlot]) -> list[str]:
    """Each drive's key in the summary's per-drive counts: its power-on node ID (a string:
    the JSON key), with its serial number (``63 sn 3934357A3233``) where drives share the
    node ID (unaddressed ones, 0x3F)."""
    nodes = [s.spec.node_id for s in slots]
    return [
        str(n) if nodes.count(n) == 1 else f"{n} sn {s.record.identity.serial_number:012X}"
        for n, s in zip(nodes, slots, strict=True)
    ]


def limits_by_drive(slots: list[AxisSlot]) -> dict[str, dict[str, int]]:
    """:func:`limit_counts` of each drive, by :func:`drive_keys`."""
    return {k: limit_counts(s) for k, s in zip(drive_keys(slots), slots, strict=True)}


LIMIT_CAUSES = ("vel_limiter_cycles", "torque_limit_cycles", "current_limit_cycles")
"""The causes :func:`limit_counts` splits ``torque_limited_cycles`` into."""


def limit_counts(slot: AxisSlot) -> dict[str, int]:
    """How often the slot's drive limited the torque since the last reset.

    ``torque_limited_cycles`` counts the periods (a lockstep step, or a real-time encoder
    period) whose last firmware tick limited the torque, split by cause
    (``vel_limiter_cycles``: the torque-mode velocity limiter, ``torque_limit_cycles``,
    ``current_limit_cycles``); ``current_limit_ticks`` counts every tick at the current
    limit; the command counts are the firmware's (``over_limit_commands``: beyond the
    effective torque limit, clamped; ``absurd_commands``: of those, beyond the absurd
    threshold; ``rejected_commands``: refused).
    """
    s = slot.axis.status
    by = slot.limited
    return {
        "torque_limited_cycles": by[1] + by[2] + by[3],
        "vel_limiter_cycles": by[LIMITED_BY_VEL_LIMITER],
        "torque_limit_cycles": by[LIMITED_BY_TORQUE_LIMIT],
        "current_limit_cycles": by[LIMITED_BY_CURRENT_LIMIT],
        "current_limit_ticks": s.current_limit_hits,
        "over_limit_commands": s.over_limit_commands,
        "absurd_commands": s.absurd_commands,
        "rejected_commands": s.rejected_commands,
    }


# --- what a host's command does -------------------------------------------------------

Handler = Callable[[AxisSlot, Any], str | None]
"""Applies a host command to a drive: None, or why the drive ignored it (reported once)."""


def _bus_level(slot: AxisSlot, msg: object) -> str:
    raise AssertionError(f"{type(msg).__name__} is carried out by cansimple.py")


BUS_LEVEL = frozenset({RxSdo, Address, Reboot})
"""The commands :mod:`.cansimple` carries out itself (``COMMANDS`` only lists them)."""


def _configure(slot: AxisSlot, **changes: float) -> str | None:
    """A write to controller.config, refused whole (and reported) if a value is not one the
    firmware model runs with (NaN, a negative gain): the configuration stays as it was."""
    try:
        slot.axis.configure(**changes)
    except AxisConfigError as exc:
        return f"refused: {exc}"
    return None


def _clear_errors(slot: AxisSlot, msg: ClearErrors) -> None:
    slot.axis.clear_errors()
    slot.identify = msg.identify != 0


COMMANDS: dict[type, Handler] = {
    SetInputTorque: lambda s, m: s.axis.set_input_torque(m.torque_nm),
    SetAxisState: lambda s, m: s.axis.request_state(m.requested_state),
    SetControllerMode: lambda s, m: s.axis.set_controller_mode(m.control_mode, m.input_mode),
    SetInputVel: lambda s, m: s.axis.set_input_vel(m.velocity_rad_s, m.torque_ff_nm),
    SetInputPos: lambda s, m: s.axis.set_input_pos(
        m.position_rad, m.velocity_ff_rad_s, m.torque_ff_nm
    ),
    SetLimits: lambda s, m: s.axis.set_limits(m.velocity_limit_rad_s, m.current_limit_a),
    Estop: lambda s, m: s.axis.estop(),
    ClearErrors: _clear_errors,
    # CANSimple's gains are per turn, the model's per rad: the codec converted them.
    SetPosGain: lambda s, m: _configure(s, pos_gain_per_s=m.pos_gain_per_s),
    SetVelGains: lambda s, m: _configure(
        s,
        vel_gain_nm_s_per_rad=m.vel_gain_nm_s_per_rad,
        vel_integrator_gain_nm_per_rad=m.vel_integrator_gain_nm_per_rad,
    ),
    # trap_traj.config and controller.config.inertia: the codec converted rev to rad
    SetTrajVelLimit: lambda s, m: _configure(s, trap_vel_limit_rad_s=m.traj_vel_limit_rad_s),
    SetTrajAccelLimits: lambda s, m: _configure(
        s,
        trap_accel_limit_rad_s2=m.traj_accel_limit_rad_s2,
        trap_decel_limit_rad_s2=m.traj_decel_limit_rad_s2,
    ),
    SetTrajInertia: lambda s, m: _configure(s, inertia_nm_s2_per_rad=m.traj_inertia_nm_s2_per_rad),
    # a non-finite position (or no estimate yet) is refused and counted by the firmware
    SetAbsolutePosition: lambda s, m: s.axis.set_absolute_position(m.position_rad),
    # carried out by cansimple.py (they answer, move the drive's node, touch files):
    RxSdo: _bus_level,
    Address: _bus_level,
    Reboot: _bus_level,
    EnterDfuMode: lambda s, m: "refused: a drive without a bootloader cannot enter DFU mode",
}
"""Every message a host commands a drive with, and what it does (each counts towards a
Sim_Step's n_commands, as the host counts it, whether the drive acts on it or not)."""


def apply_command(slot: AxisSlot, msg: object) -> str | None:
    """Apply a host command (a type in ``COMMANDS``) to a drive: None, or why it was ignored."""
    return COMMANDS[type(msg)](slot, msg)


# --- what a drive answers a request with ---------------------------------------------------


def _heartbeat(slot: AxisSlot) -> Message:
    """Axis_Error is ``active_errors | disarm_reason`` (DBC ``CM_ SG_ 1``): the firmware
    model latches its active errors until Clear_Errors, so today the OR adds no bit, but a
    disarm's reason is never missing from the heartbeat."""
    status = slot.axis.status
    return Heartbeat(
        node_id=slot.node_id,
        axis_error=status.active_errors | status.disarm_reason,
        axis_state=status.axis_state,
        procedure_result=status.procedure_result,
        trajectory_done=status.trajectory_done,
    )


def _encoder(slot: AxisSlot) -> Message:
    s = slot.axis.status
    return EncoderEstimates(slot.node_id, s.pos_estimate_rad, s.vel_estimate_rad_s)


def _error(slot: AxisSlot) -> Message:
    s = slot.axis.status
    return GetError(slot.node_id, s.active_errors, s.disarm_reason)


def _iq(slot: AxisSlot) -> Message:
    s = slot.axis.status
    return GetIq(slot.node_id, s.iq_setpoint_a, s.iq_measured_a)


def _torques(slot: AxisSlot) -> Message:
    s = slot.axis.status
    return GetTorques(slot.node_id, s.torque_target_nm, s.torque_estimate_nm)


def _temperature(slot: AxisSlot) -> Message:
    s = slot.axis.status
    return GetTemperature(slot.node_id, s.fet_temperature_c, s.motor_temperature_c)


def _powers(slot: AxisSlot) -> Message:
    s = slot.axis.status
    return GetPowers(slot.node_id, s.electrical_power_w, s.mechanical_power_w)


def _bus(slot: AxisSlot) -> Message:
    s = slot.axis.status
    return GetBusVoltageCurrent(slot.node_id, s.bus_voltage_v, s.bus_current_a)


TELEMETRY: dict[int, Callable[[AxisSlot], Message]] = {
    ids.CMD_GET_VERSION: lambda slot: dataclasses.replace(slot.version, node_id=slot.node_id),
    ids.CMD_HEARTBEAT: _heartbeat,
    ids.CMD_GET_ENCODER_ESTIMATES: _encoder,
    ids.CMD_GET_ERROR: _error,
    ids.CMD_GET_IQ: _iq,
    ids.CMD_GET_TORQUES: _torques,
    ids.CMD_GET_BUS_VOLTAGE_CURRENT: _bus,
    ids.CMD_GET_TEMPERATURE: _temperature,
    ids.CMD_GET_POWERS: _powers,
}
"""What a drive answers each request (a remote frame or an empty one) with, by cmd_id."""

UNANSWERED: dict[int, str] = {
    ids.CMD_TX_SDO: "a TxSdo answers an RxSdo, it is not requested",
}
"""Why a drive does not answer a request for these messages (reported once)."""


def telemetry_frame(codec: Codec, slot: AxisSlot, cmd_id: int) -> Frame | None:
    """The frame an axis answers ``cmd_id`` with (``TELEMETRY``), or None."""
    make = TELEMETRY.get(cmd_id)
    return None if make is None else codec.encode(make(slot))


def truth_frame(codec: Codec, slot: AxisSlot, state: ArmState) -> Frame:
    """The true joint state of the slot's joint, as its ``Sim_AxisN_Truth`` frame."""
    if slot.joint_index == 0:
        q, dq = state.q1_rad, state.dq1_rad_s
    else:
        q, dq = state.q2_rad, state.dq2_rad_s
    return codec.encode(SimAxisTruth(slot.node_id, q, dq))
