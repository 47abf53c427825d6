"""What the host commands its axes with, per control interface, sans-IO: the messages only.

Torque control sends Set_Input_Torque; a position or velocity controller's setpoints (joint
side) go to the drives' own loops as Set_Input_Pos (Input_Pos float, Vel_FF and Torque_FF
int16 x 0.001 rev/s and N.m: DBC ``dbc/canarm.dbc``) or Set_Input_Vel (two floats), each
converted per joint to the motor side (``host.config.JointConfig``: motor angle =
q·direction·gear + zero_offset, motor rate = dq·direction·gear, motor torque =
τ / (direction·gear)). The torque feed-forward is clipped like any torque the host commands,
to the joint's ``torque_limit_nm`` (each clip counted); one beyond what Set_Input_Pos's int16
carries (±32.767 N.m at the motor) follows it whole in a Set_Input_Torque (a float). A
velocity feed-forward beyond its int16 (±32.767 rev/s at the motor) or a position no float
carries is not reduced: the codec refuses its frame (``CodecError``) and the run stops.

Bring-up (:func:`bring_up_messages`) is the same for every interface: the mode, the hold,
closed loop, the hold again (an ODrive resets its inputs on entering closed loop; in
position control input_pos to where it is).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Final

import numpy as np

from dbc import (
    AxisState,
    ClearErrors,
    ControlMode,
    Estop,
    InputMode,
    Message,
    SetAxisState,
    SetControllerMode,
    SetInputPos,
    SetInputTorque,
    SetInputVel,
)
from host.drives.axes import AxisView

__all__ = [
    "CONTROL_MODES",
    "INPUT_POS_FF_NM",
    "INPUT_POS_VEL_FF_RAD_S",
    "bring_up_messages",
    "clip_joint_torques",
    "command_messages",
    "position_hold_messages",
    "setpoint_messages",
]

CONTROL_MODES: Final = {
    "torque": ControlMode.TORQUE,
    "velocity": ControlMode.VELOCITY,
    "position": ControlMode.POSITION,
}
"""The drive's control mode for each command interface (host.controllers.base)."""

INPUT_POS_FF_NM: Final = 32.767
"""The largest Torque_FF magnitude Set_Input_Pos carries (int16 x 0.001 N.m), motor side."""
INPUT_POS_VEL_FF_RAD_S: Final = 32.767 * 2.0 * math.pi
"""The largest Vel_FF magnitude Set_Input_Pos carries (int16 x 0.001 rev/s), motor side."""


def clip_joint_torques(axes: Sequence[AxisView], tau_joint_nm: np.ndarray) -> np.ndarray:
    """Joint torques clipped to each joint's ``torque_limit_nm``, as a new array; a
    non-finite torque is passed on, for the run to stop on, never turned into a limit."""
    out = np.array(tau_joint_nm, dtype=np.float64)
    for i, axis in enumerate(axes):
        limit = axis.joint.torque_limit_nm
        if out[i] > limit:
            out[i] = limit
        elif out[i] < -limit:
            out[i] = -limit
    return out


def setpoint_messages(
    axes: Sequence[AxisView],
    interface: str,
    q_rad: np.ndarray | None,
    dq_rad_s: np.ndarray,
    tau_ff_nm: np.ndarray,
    limited_out: np.ndarray,
) -> tuple[list[Message], np.ndarray]:
    """The Set_Input_Pos (``interface`` "position", ``q_rad`` given) or Set_Input_Vel
    ("velocity") messages for these joint-side setpoints, in axis order, and the joint
    torque feed-forwards they carry after clipping; ``limited_out[i]`` is incremented for a
    joint whose feed-forward was clipped."""
    tau = clip_joint_torques(axes, tau_ff_nm)
    msgs: list[Message] = []
    for i, axis in enumerate(axes):
        joint = axis.joint
        k = joint.direction * joint.gear_ratio
        clipped = tau[i] != tau_ff_nm[i]
        torque = joint.motor_torque_nm(float(tau[i]))
        velocity = float(dq_rad_s[i]) * k
        if interface == "position":
            assert q_rad is not None
            position = joint.motor_angle_rad(float(q_rad[i]))
            msgs += _input_pos(axis.node_id, position, velocity, torque)
        else:
            msgs.append(SetInputVel(axis.node_id, velocity, torque))
        if clipped:
            limited_out[i] += 1
    return msgs, tau


def _input_pos(node: int, position: float, velocity: float, torque: float) -> list[Message]:
    """Set_Input_Pos; a torque feed-forward beyond what its int16 carries goes whole in a
    Set_Input_Torque right after it (a float: in position control an ODrive's input_torque
    is the feed-forward either frame sets, the later one holding)."""
    if abs(torque) <= INPUT_POS_FF_NM:
        return [SetInputPos(node, position, velocity, torque)]
    carried = math.copysign(INPUT_POS_FF_NM, torque)  # no wrap-around in the int16
    return [SetInputPos(node, position, velocity, carried), SetInputTorque(node, torque)]


def bring_up_messages(
    axes: Sequence[AxisView], interface: str, hold_joint_nm: np.ndarray | None
) -> list[Message]:
    """Per axis: Clear_Errors if its heartbeat shows errors, the interface's control mode in
    passthrough, its hold, closed loop, and (with ``hold_joint_nm``) the hold again.

    The hold is a torque (joint side, already clipped; zero without ``hold_joint_nm``): as
    Set_Input_Torque in torque control, else as the feed-forward of Set_Input_Pos at the
    motor angle the last estimate gave (position) or of Set_Input_Vel at rest (velocity)."""
    mode = CONTROL_MODES[interface]
    msgs: list[Message] = []
    for i, axis in enumerate(axes):
        hb = axis.heartbeat
        node = axis.node_id
        if hb is not None and hb.axis_error:
            msgs.append(ClearErrors(node, 0))
        msgs.append(SetControllerMode(node, mode, InputMode.PASSTHROUGH))
        torque = 0.0
        if hold_joint_nm is not None:
            torque = axis.joint.motor_torque_nm(float(hold_joint_nm[i]))
        hold: list[Message]
        if mode is ControlMode.TORQUE:
            hold = [SetInputTorque(node, torque)]
        elif mode is ControlMode.POSITION:
            pos = axis.motor_pos_rad  # no estimate: the drive holds where it is by itself
            hold = _input_pos(node, pos, 0.0, torque) if math.isfinite(pos) else []
        else:
            hold = [SetInputVel(node, 0.0, torque)]
        msgs += hold
        msgs.append(SetAxisState(node, AxisState.CLOSED_LOOP_CONTROL))
        if hold_joint_nm is not None:
            msgs += hold
    return msgs


def position_hold_messages(axes: Sequence[AxisView]) -> list[Message]:
    """Per axis, Set_Controller_Mode POSITION_CONTROL / PASSTHROUGH and Set_Input_Pos at the
    motor angle of its last estimate, which is kept as its ``hold_pos_rad``."""
    msgs: list[Message] = []
    for axis in axes:
        axis.hold_pos_rad = axis.motor_pos_rad
        mode = SetControllerMode(axis.node_id, ControlMode.POSITION, InputMode.PASSTHROUGH)
        msgs += [mode, SetInputPos(axis.node_id, axis.hold_pos_rad)]
    return msgs


def command_messages(do: str, nodes: Sequence[int]) -> list[Message]:
    """A command by name ("estop", "idle", "clear_errors") to each of ``nodes``."""
    if do == "estop":
        return [Estop(n) for n in nodes]
    if do == "idle":
        return [SetAxisState(n, AxisState.IDLE) for n in nodes]
    if do == "clear_errors":
        return [ClearErrors(n, 0) for n in nodes]
    raise ValueError(f"unknown drive command {do!r}")
