"""ODrive CANSimple 0.6 behaviour beyond the basics (frame lengths ODrive's own clients use,
the 0.6.9 watchdog feeders, Get_Version and the other requests, SDO, Address, Reboot, gains,
trajectories, calibration, the broadcast node 0x3F), stated as the rest of the suite is (raw
bytes, one statement for emulator and hardware).

A test for behaviour the emulator does not have yet is marked ``not_emulated(WHAT)``: on
``[emulator]`` it is ``xfail(strict=True, reason="not emulated yet: issue 16 (WHAT)")``
(conftest.py), so it turns into a failure, "XPASS(strict)", the day the behaviour lands,
until the marker is removed; on ``[hardware]`` it is an ordinary test. None is marked now.
Sources as in test_conformance_cansimple.py.
"""

from __future__ import annotations

import math
import struct
import time

import pytest
from cansimple_client import (
    BROADCAST_NODE,
    AxisError,
    AxisState,
    CanSimpleDrive,
    Cmd,
    ControlMode,
    Heartbeat,
    InputMode,
    ProcedureResult,
    Received,
)

pytestmark = pytest.mark.conformance

CLOSED_LOOP = AxisState.CLOSED_LOOP_CONTROL
IDLE = AxisState.IDLE
FACTORY_POS_GAIN = 20.0
"""ODrive's factory controller.config.pos_gain, (rev/s)/rev: the tests that change it
restore it."""
FACTORY_VEL_GAINS = (1.0 / 6.0, 1.0 / 3.0)
"""ODrive's factory vel_gain N*m/(rev/s) and vel_integrator_gain N*m/rev."""


def _armed(h: Heartbeat) -> bool:
    return h.axis_state == CLOSED_LOOP


def _idle(h: Heartbeat) -> bool:
    return h.axis_state == IDLE


# --- frame lengths ODrive's own clients use ---------------------------------------------


def test_set_axis_state_dlc4(drive: CanSimpleDrive) -> None:
    """[RES] can_simple.py and can_simple_utils.py, [ROSN] odrive_can_node.cpp send
    Set_Axis_State with DLC 4 (``struct.pack('<I', state)``), shorter than the DBC's 8: the
    drive takes it (closed loop, then idle)."""
    setpoint = lambda: drive.set_input_vel(0.0)  # noqa: E731
    drive.set_controller_mode(ControlMode.VELOCITY_CONTROL, InputMode.PASSTHROUGH)
    with drive.feeding(setpoint):
        drive.set_axis_state(CLOSED_LOOP, dlc=4)
        drive.wait_heartbeat(_armed, 2.0)
        drive.set_axis_state(IDLE, dlc=4)
        drive.wait_heartbeat(_idle, 2.0)


def test_set_input_torque_dlc4(drive: CanSimpleDrive) -> None:
    """[ROSN] odrive_can_node.cpp sends Set_Input_Torque with DLC 4 (the float alone): the
    drive takes it, the shaft turns."""
    p0, _ = drive.estimates()
    drive.arm(ControlMode.TORQUE_CONTROL, lambda: drive.set_input_torque(0.0))
    with drive.feeding(lambda: drive.set_input_torque(0.05, dlc=4)):
        drive.wait_estimates(lambda pos, vel: vel > 0.2 and pos > p0 + 0.2, 3.0)
        drive.set_axis_state(IDLE)


# --- the watchdog's feeders ---------------------------------------------------------------


def test_watchdog_is_not_fed_by_other_commands(drive: CanSimpleDrive) -> None:
    """[CHL] 0.6.9: "Only Set_Input_Pos, Set_Input_Vel and Set_Input_Torque feed the
    watchdog" (before, every CAN message did). Set_Limits and Set_Controller_Mode every
    20 ms, and no setpoint: the watchdog expires (WATCHDOG_TIMER_EXPIRED)."""
    drive.arm(ControlMode.VELOCITY_CONTROL, lambda: drive.set_input_vel(0.0))

    def others() -> None:
        drive.set_limits(2.0, 10.0)
        drive.set_controller_mode(ControlMode.VELOCITY_CONTROL, InputMode.PASSTHROUGH)

    with drive.feeding(others):
        beat = drive.wait_heartbeat(_idle, 3.0)
    assert beat.axis_error & AxisError.WATCHDOG_TIMER_EXPIRED


# --- requests the emulator does not answer ---------------------------------------------------


@pytest.mark.parametrize("remote", [True, False], ids=["rtr", "zero-length"])
def test_get_version(drive: CanSimpleDrive, remote: bool) -> None:
    """[DBC] BO_ 0 Get_Version, DLC 8: Protocol_Version u8 "Always reported as 2",
    Hw_Version major/minor/variant, Fw_Version major/minor/revision/unreleased u8; [RES]
    can_param_access.py requests it with a zero-length data frame and unpacks ``<BBBBBBBB``.
    This suite states firmware 0.6."""
    data = drive.request(Cmd.GET_VERSION, remote=remote)
    protocol, _, _, _, fw_major, fw_minor, _, _ = struct.unpack("<8B", data)
    assert protocol == 2
    assert (fw_major, fw_minor) == (0, 6)


@pytest.mark.parametrize(
    "cmd",
    [
        pytest.param(Cmd.GET_TEMPERATURE, id="Get_Temperature"),
        pytest.param(Cmd.GET_POWERS, id="Get_Powers"),
    ],
)
def test_more_requests_are_answered(drive: CanSimpleDrive, cmd: int) -> None:
    """[DBC] BO_ 21 Get_Temperature (FET_Temperature, Motor_Temperature float degC; the
    motor's NaN without a thermistor, [CHL] 0.6.6) and BO_ 29 Get_Powers (Electrical_Power,
    Mechanical_Power float W) are answered as every Get_* is (RTR), DLC 8."""
    first, second = struct.unpack("<ff", drive.request(cmd))
    assert math.isfinite(first)
    assert math.isfinite(second) or cmd == Cmd.GET_TEMPERATURE


# --- SDO, address, reboot -----------------------------------------------------------------


def test_sdo_reads_and_writes_an_endpoint(drive: CanSimpleDrive, vel_limit_endpoint: int) -> None:
    """[DBC] BO_ 4 RxSdo (Opcode u8 0 READ / 1 WRITE, Endpoint_ID u16 @8, Reserved u8, Value
    @32) and BO_ 5 TxSdo ("Sent by the ODrive in response to an RxSdo with Opcode=READ":
    Reserved0, Endpoint_ID, Reserved1, Value); [CHL] 0.6.9: TxSdo carries the endpoint id
    (it was 0 before). [RES] can_param_access.py reads with DLC 4 and writes DLC 4 +
    sizeof(value), then waits 0.1 s (0.6.11 confirms a write with a TxSdo). The endpoint is
    controller.config.vel_limit, which Set_Limits writes too ([DBC] CM_ SG_ 15); its id is
    the build's (``--conformance-vel-limit-endpoint``)."""

    def read() -> float:
        t0 = drive.now()
        drive.rx_sdo(0, vel_limit_endpoint)
        frame = drive.wait_frame(
            Cmd.TX_SDO,
            t0,
            1.0,
            lambda f: struct.unpack_from("<H", f.data, 1)[0] == vel_limit_endpoint,
        )
        assert frame is not None, "no TxSdo answer"
        return float(struct.unpack_from("<f", frame.data, 4)[0])

    drive.set_limits(1.5, 10.0)
    assert read() == 1.5
    drive.rx_sdo(1, vel_limit_endpoint, struct.pack("<f", 1.25))
    time.sleep(0.1)
    assert read() == 1.25


def test_address_request_on_broadcast(drive: CanSimpleDrive) -> None:
    """[DBC] BO_ 6 Address: a request (RTR or empty payload) to the node's id or to 0x3F
    gets Node_ID u8 @0 and Serial_Number u48 @8 back; [RES] can_enumerate.py discovers with
    an RTR on 0x7E6 and reads ``data[0]`` and ``data[1:7]`` of any cmd-0x06 reply."""
    t0 = drive.now()
    drive.send(Cmd.ADDRESS, remote=True, node=BROADCAST_NODE)
    time.sleep(0.5)

    def reply(f: Received) -> bool:
        return (
            not f.is_remote
            and not f.is_extended
            and f.cmd_id == Cmd.ADDRESS
            and len(f.data) >= 7
            and f.data[0] == drive.node_id
        )

    replies = drive.frames_where(reply, t0)
    assert replies, "no Address reply naming our node"
    assert int.from_bytes(replies[0].data[1:7], "little") != 0


def test_reboot_comes_back_without_the_errors(drive: CanSimpleDrive) -> None:
    """[DBC] BO_ 22 Reboot, DLC 1, Action 0 = reboot() ("requires the axis to be in IDLE"):
    the drive restarts; the estop error latched before is gone without Clear_Errors, and
    the heartbeat comes back in IDLE."""
    drive.estop()
    drive.wait_heartbeat(lambda h: bool(h.axis_error & AxisError.ESTOP_REQUESTED), 2.0)
    drive.reboot(0)
    time.sleep(0.2)
    drive.wait_heartbeat(lambda h: _idle(h) and h.axis_error == 0, 5.0)


# --- position frame, gains, trajectories, calibration ---------------------------------------


def test_set_absolute_position_rereferences_the_estimate(drive: CanSimpleDrive) -> None:
    """[DBC] BO_ 25 Set_Absolute_Position: Position float rev is written to
    ``axis.pos_estimate`` (the user reference frame): the encoder estimate then reads it,
    the shaft not having moved."""
    drive.set_absolute_position(3.25)
    drive.wait_estimates(lambda pos, vel: abs(pos - 3.25) < 0.01, 2.0)


def test_zero_velocity_gains_give_no_torque(drive: CanSimpleDrive) -> None:
    """[DBC] BO_ 27 Set_Vel_Gains: Vel_Gain float N*m/(rev/s), Vel_Integrator_Gain float
    N*m/rev (controller.config.vel_gain, vel_integrator_gain). With both zero, velocity
    control gives no torque: asked for 1 rev/s, the shaft stays at rest. The test restores
    ODrive's factory gains."""
    drive.set_vel_gains(0.0, 0.0)
    try:
        setpoint = lambda: drive.set_input_vel(1.0, 0.0)  # noqa: E731
        drive.arm(ControlMode.VELOCITY_CONTROL, lambda: drive.set_input_vel(0.0, 0.0))
        with drive.feeding(setpoint):
            time.sleep(0.6)
            _, vel = drive.estimates()
            drive.set_axis_state(IDLE)
        assert abs(vel) < 0.05
    finally:
        drive.set_vel_gains(*FACTORY_VEL_GAINS)


def test_zero_position_gain_holds_still(drive: CanSimpleDrive) -> None:
    """[DBC] BO_ 26 Set_Pos_Gain: Pos_Gain float (rev/s)/rev (controller.config.pos_gain).
    With it zero, position control asks for no velocity: a target a turn away is not
    approached. The test restores ODrive's factory gain."""
    p0, _ = drive.estimates()
    drive.set_pos_gain(0.0)
    try:
        drive.set_controller_mode(ControlMode.POSITION_CONTROL, InputMode.PASSTHROUGH)
        drive.set_axis_state(CLOSED_LOOP)
        drive.wait_heartbeat(_armed, 2.0)
        with drive.feeding(lambda: drive.set_input_pos(p0 + 1.0)):
            time.sleep(0.6)
            pos, _ = drive.estimates()
            drive.set_axis_state(IDLE)
        assert abs(pos - p0) < 0.05
    finally:
        drive.set_pos_gain(FACTORY_POS_GAIN)


def test_trapezoidal_trajectory(drive: CanSimpleDrive) -> None:
    """[DBC] BO_ 17 Set_Traj_Vel_Limit, BO_ 18 Set_Traj_Accel_Limits, BO_ 19
    Set_Traj_Inertia; Input_Mode 5 TRAP_TRAJ; the heartbeat's Trajectory_Done_Flag mirrors
    controller.trajectory_done. A one-turn move under a 0.5 rev/s trajectory limit: the flag
    clears while moving, the speed stays near the limit, the shaft arrives and the flag
    sets."""
    p0, _ = drive.estimates()
    drive.set_traj(0.5, 2.0, 2.0, 0.0)
    drive.set_controller_mode(ControlMode.POSITION_CONTROL, InputMode.TRAP_TRAJ)
    drive.set_axis_state(CLOSED_LOOP)
    drive.wait_heartbeat(_armed, 2.0)
    target = p0 + 1.0
    with drive.feeding(lambda: drive.set_input_pos(target)):
        drive.wait_heartbeat(lambda h: _armed(h) and not h.trajectory_done, 2.0)
        top = 0.0
        deadline = drive.now() + 10.0
        while drive.now() < deadline:
            pos, vel = drive.estimates()
            top = max(top, abs(vel))
            if abs(pos - target) < 0.02 and abs(vel) < 0.05:
                break
            time.sleep(0.02)
        assert abs(pos - target) < 0.02, pos
        assert top < 0.6
        drive.wait_heartbeat(lambda h: h.trajectory_done, 2.0)
        drive.set_axis_state(IDLE)


def test_full_calibration_sequence(drive: CanSimpleDrive) -> None:
    """[DBC] Axis_Requested_State 3 FULL_CALIBRATION_SEQUENCE ([CHL] 0.6.5: motor
    calibration, then encoder offset calibration); [RES] can_calibrate.py requests it with
    DLC 4 after Clear_Errors, then waits for IDLE and requires Axis_Error 0 and
    Procedure_Result SUCCESS. The heartbeat shows a calibration state (3, 4 or 7) meanwhile.
    The motor turns a little."""
    drive.set_axis_state(AxisState.FULL_CALIBRATION_SEQUENCE)
    calibrating = (
        AxisState.FULL_CALIBRATION_SEQUENCE,
        AxisState.MOTOR_CALIBRATION,
        AxisState.ENCODER_OFFSET_CALIBRATION,
    )
    drive.wait_heartbeat(lambda h: h.axis_state in calibrating, 2.0)
    beat = drive.wait_heartbeat(_idle, 60.0)
    assert (beat.axis_error, beat.procedure_result) == (0, ProcedureResult.SUCCESS)


# --- broadcast ------------------------------------------------------------------------------


def test_broadcast_clear_errors_and_estop(drive: CanSimpleDrive) -> None:
    """[CHL] 0.6.9: "support for receiving broadcast node ID 0x3F"; [RES] can_enumerate.py
    sends Clear_Errors to 0x7F8 (node 0x3F). An Estop to 0x3F disarms our armed axis with
    ESTOP_REQUESTED; a Clear_Errors to 0x3F clears it. (It reaches every ODrive on the bus.)"""
    setpoint = lambda: drive.set_input_vel(0.0)  # noqa: E731
    drive.arm(ControlMode.VELOCITY_CONTROL, setpoint)
    with drive.feeding(setpoint):
        drive.estop(node=BROADCAST_NODE)
        beat = drive.wait_heartbeat(_idle, 2.0)
    assert beat.axis_error & AxisError.ESTOP_REQUESTED
    drive.clear_errors(node=BROADCAST_NODE)
    drive.wait_heartbeat(lambda h: _idle(h) and h.axis_error == 0, 2.0)
