"""One drive inside the emulator core: its slot (spec, firmware, place in the arm, faults),
the host commands it obeys, and the frames it answers with (telemetry, truth).

Kept apart from :class:`drive_emulator.core.EmulatorCore` so the core holds only the run's
state machine (frames, steps, time).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from dbc import (
    ClearErrors,
    Codec,
    EncoderEstimates,
    Estop,
    Frame,
    GetBusVoltageCurrent,
    GetError,
    GetIq,
    GetTorques,
    Heartbeat,
    SetAxisState,
    SetControllerMode,
    SetInputPos,
    SetInputTorque,
    SetInputVel,
    SetLimits,
    SimAxisTruth,
    ids,
)
from firmware_model import Axis
from firmware_model.axis import (
    LIMITED_BY_CURRENT_LIMIT,
    LIMITED_BY_TORQUE_LIMIT,
    LIMITED_BY_VEL_LIMITER,
)

from .arm import ArmState
from .faults import AxisFaults
from .records import DisarmEvent
from .scenario import DriveSpec

__all__ = [
    "COMMANDS",
    "LIMIT_CAUSES",
    "AxisSlot",
    "apply_command",
    "limit_counts",
    "telemetry_frame",
    "truth_frame",
]


COMMANDS: dict[type, Callable[[Axis, Any], None]] = {
    SetInputTorque: lambda axis, m: axis.set_input_torque(m.torque_nm),
    SetAxisState: lambda axis, m: axis.request_state(m.requested_state),
    SetControllerMode: lambda axis, m: axis.set_controller_mode(m.control_mode, m.input_mode),
    SetInputVel: lambda axis, m: axis.set_input_vel(m.velocity_rad_s, m.torque_ff_nm),
    SetInputPos: lambda axis, m: axis.set_input_pos(
        m.position_rad, m.velocity_ff_rad_s, m.torque_ff_nm
    ),
    SetLimits: lambda axis, m: axis.set_limits(m.velocity_limit_rad_s, m.current_limit_a),
    Estop: lambda axis, m: axis.estop(),
    ClearErrors: lambda axis, m: axis.clear_errors(),
}
"""What a host commands a drive with, and how each applies (counted by a Sim_Step)."""


def apply_command(axis: Axis, msg: object) -> bool:
    """Apply a host command to an axis; True if ``msg`` was a command at all."""
    apply = COMMANDS.get(type(msg))
    if apply is None:
        return False
    apply(axis, msg)
    return True


class AxisSlot:
    """One drive: its spec, its firmware, its place in the arm and its injected faults."""

    __slots__ = ("spec", "axis", "joint_index", "faults", "armed", "limited")

    def __init__(self, spec: DriveSpec) -> None:
        self.spec = spec
        self.axis = Axis(spec.firmware)
        self.joint_index = spec.joint - 1
        self.faults: AxisFaults | None = None
        self.armed = False
        self.limited = [0, 0, 0, 0]
        """Periods whose last tick limited the torque, by ``Axis.torque_limit_cause``."""

    def reset(self) -> None:
        """Power-on: the firmware reset, disarmed, no limit counted."""
        self.axis.reset()
        self.armed = False
        self.limited = [0, 0, 0, 0]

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


def telemetry_frame(codec: Codec, slot: AxisSlot, cmd_id: int) -> Frame | None:
    """The frame an axis answers ``cmd_id`` with (heartbeat or a ``Get_*`` reply), or None."""
    status = slot.axis.status
    node = slot.spec.node_id
    msg: object
    if cmd_id == ids.CMD_HEARTBEAT:
        msg = Heartbeat(
            node_id=node,
            axis_error=status.active_errors,
            axis_state=status.axis_state,
            procedure_result=status.procedure_result,
            trajectory_done=status.trajectory_done,
        )
    elif cmd_id == ids.CMD_GET_ENCODER_ESTIMATES:
        msg = EncoderEstimates(node, status.pos_estimate_rad, status.vel_estimate_rad_s)
    elif cmd_id == ids.CMD_GET_ERROR:
        msg = GetError(node, status.active_errors, status.disarm_reason)
    elif cmd_id == ids.CMD_GET_IQ:
        msg = GetIq(node, status.iq_setpoint_a, status.iq_measured_a)
    elif cmd_id == ids.CMD_GET_TORQUES:
        msg = GetTorques(node, status.torque_target_nm, status.torque_estimate_nm)
    elif cmd_id == ids.CMD_GET_BUS_VOLTAGE_CURRENT:
        msg = GetBusVoltageCurrent(node, status.bus_voltage_v, status.bus_current_a)
    else:
        return None
    return codec.encode(msg)


def truth_frame(codec: Codec, slot: AxisSlot, state: ArmState) -> Frame:
    """The true joint state of the slot's joint, as its ``Sim_AxisN_Truth`` frame."""
    if slot.joint_index == 0:
        q, dq = state.q1_rad, state.dq1_rad_s
    else:
        q, dq = state.q2_rad, state.dq2_rad_s
    return codec.encode(SimAxisTruth(slot.spec.node_id, q, dq))
