"""Controllers that command the drives' own loops (``command = "position"``/``"velocity"``):
the frames they send, their bring-up, the feed-forward's limits, and drive-pos tracking the
circle in lockstep through the drives' position loops."""

from __future__ import annotations

import math
import struct
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from bench_helpers import bench

from dbc import (
    AxisState,
    Codec,
    ControlMode,
    InputMode,
    SetAxisState,
    SetControllerMode,
    SetInputPos,
    SetInputTorque,
    SetInputVel,
)
from drive_emulator.scenario import load_scenario
from host.arm.model import ROD
from host.config import HostConfig, load_host_config
from host.controllers import make_controller
from host.controllers.base import DriveSetpoint, JointState, Reference
from host.drives.protocol import DriveProtocol, TorqueNotEncoded
from host.drives.setpoints import INPUT_POS_FF_NM
from host.run.loop import RunSettings, run_loop
from host.run.plan import plan_run

ROOT = Path(__file__).resolve().parents[1]
GEARED = ROOT / "docs" / "examples" / "geared_arm" / "host.toml"
GAINS = ROOT / "docs" / "examples" / "drive_gains" / "scenario.toml"
TURN = 2.0 * math.pi


def _geared(interface: str) -> DriveProtocol:
    proto = DriveProtocol(load_host_config(GEARED).joints)
    proto.interface = interface
    return proto


def test_position_frames_carry_the_motor_side_setpoints() -> None:
    # Joint 1: gear 9, reversed, zero offset 0.3 rad; joint 2 direct. Motor angle =
    # q*direction*gear + offset, motor rate = dq*direction*gear, motor torque = tau/(dir*gear).
    proto = _geared("position")
    limited = np.zeros(2, dtype=np.int64)
    frames, tau = proto.setpoint_frames(
        np.array([0.4, -0.2]), np.array([0.5, 1.0]), np.array([18.0, 3.0]), limited
    )
    assert [f.arbitration_id for f in frames] == [0 << 5 | 0x0C, 1 << 5 | 0x0C]
    got = [struct.unpack("<fhh", f.data) for f in frames]
    assert got[0] == (
        np.float32((0.4 * -9 + 0.3) / TURN),
        round(0.5 * -9 / TURN * 1000),
        round(18.0 / -9 * 1000),
    )
    assert got[1] == (np.float32(-0.2 / TURN), round(1.0 / TURN * 1000), 3000)
    np.testing.assert_array_equal(tau, [18.0, 3.0])
    np.testing.assert_array_equal(limited, [0, 0])


def test_velocity_frames_carry_the_motor_side_setpoints() -> None:
    proto = _geared("velocity")
    limited = np.zeros(2, dtype=np.int64)
    frames, _ = proto.setpoint_frames(None, np.array([0.5, -1.5]), np.array([18.0, 3.0]), limited)
    assert [f.arbitration_id for f in frames] == [0 << 5 | 0x0D, 1 << 5 | 0x0D]
    got = [struct.unpack("<ff", f.data) for f in frames]
    assert got[0] == (np.float32(0.5 * -9 / TURN), np.float32(-2.0))
    assert got[1] == (np.float32(-1.5 / TURN), np.float32(3.0))


def test_torque_ff_beyond_the_host_limit_is_clipped_and_counted() -> None:
    proto = _geared("position")  # joint 1's limit 239.9 N.m, joint 2's 75 N.m
    limited = np.zeros(2, dtype=np.int64)
    frames, tau = proto.setpoint_frames(np.zeros(2), np.zeros(2), np.array([-300.0, 20.0]), limited)
    np.testing.assert_array_equal(tau, [-239.9, 20.0])
    assert struct.unpack("<fhh", frames[0].data)[2] == round(-239.9 / -9 * 1000)
    np.testing.assert_array_equal(limited, [1, 0])
    proto.setpoint_frames(np.zeros(2), np.zeros(2), np.array([-300.0, 80.0]), limited)
    np.testing.assert_array_equal(limited, [2, 1])


def test_torque_ff_beyond_the_int16_goes_whole_in_a_set_input_torque() -> None:
    # Direct drive, no host limit: 40 N.m does not fit Torque_FF's int16 x 0.001 N.m, so
    # Set_Input_Pos carries 32.767 and a Set_Input_Torque right after it the whole 40 (an
    # ODrive's input_torque is the feed-forward in position control, the later frame's).
    proto = DriveProtocol(HostConfig().joints)
    proto.interface = "position"
    limited = np.zeros(2, dtype=np.int64)
    frames, tau = proto.setpoint_frames(np.zeros(2), np.zeros(2), np.array([40.0, -32.0]), limited)
    codec = Codec()
    msgs = [codec.decode(f) for f in frames]
    assert [type(m).__name__ for m in msgs] == ["SetInputPos", "SetInputTorque", "SetInputPos"]
    assert [struct.unpack("<fhh", f.data)[2] for f in (frames[0], frames[2])] == [32767, -32000]
    assert struct.unpack("<f", frames[1].data[:4])[0] == 40.0
    np.testing.assert_array_equal(tau, [40.0, -32.0])
    np.testing.assert_array_equal(limited, [0, 0])  # nothing was taken off
    # The host's own limit still clips, and counts.
    proto = DriveProtocol(tuple(replace(j, torque_limit_nm=35.0) for j in HostConfig().joints))
    proto.interface = "position"
    frames, tau = proto.setpoint_frames(np.zeros(2), np.zeros(2), np.array([40.0, 0.0]), limited)
    assert struct.unpack("<f", frames[1].data[:4])[0] == 35.0
    np.testing.assert_array_equal(limited, [1, 0])
    # Set_Input_Vel carries a float: no such frame range.
    proto = DriveProtocol(HostConfig().joints)
    proto.interface = "velocity"
    frames, tau = proto.setpoint_frames(None, np.zeros(2), np.array([40.0, 0.0]), limited)
    assert struct.unpack("<ff", frames[0].data)[1] == 40.0
    np.testing.assert_array_equal(limited, [1, 0])


def test_a_velocity_ff_beyond_its_int16_is_refused() -> None:
    proto = DriveProtocol(HostConfig().joints)
    proto.interface = "position"
    limited = np.zeros(2, dtype=np.int64)
    with pytest.raises(TorqueNotEncoded) as caught:  # 33 rev/s > 32.767 rev/s
        proto.setpoint_frames(np.zeros(2), np.array([1.0, 33.0 * TURN]), np.zeros(2), limited)
    assert len(caught.value.encoded) == 1  # joint 1's frame still goes out


def test_bring_up_arms_in_the_controllers_mode_holding_the_pose() -> None:
    codec = Codec()
    proto = _geared("position")
    for axis, pos in zip(proto.axes, (-3.0, 0.7), strict=True):
        axis.motor_pos_rad = pos
    msgs = [codec.decode(f) for f in proto.bring_up_frames(np.array([90.0, 30.0]))]
    hold0 = SetInputPos(0, pytest.approx(-3.0, rel=1e-7), 0.0, 90.0 / -9)  # a float32
    assert msgs[:4] == [
        SetControllerMode(0, ControlMode.POSITION, InputMode.PASSTHROUGH),
        hold0,
        SetAxisState(0, AxisState.CLOSED_LOOP_CONTROL),
        hold0,
    ]
    assert isinstance(msgs[5], SetInputPos) and msgs[5].torque_ff_nm == 30.0
    proto.interface = "velocity"
    msgs = [codec.decode(f) for f in proto.bring_up_frames(np.array([90.0, 30.0]))]
    assert msgs[0] == SetControllerMode(0, ControlMode.VELOCITY, InputMode.PASSTHROUGH)
    assert msgs[1] == SetInputVel(0, 0.0, 90.0 / -9)
    # Torque control, as it always was: mode, torque, closed loop, torque.
    proto.interface = "torque"
    msgs = [codec.decode(f) for f in proto.bring_up_frames(np.array([90.0, 30.0]))]
    assert msgs[:4] == [
        SetControllerMode(0, ControlMode.TORQUE, InputMode.PASSTHROUGH),
        SetInputTorque(0, pytest.approx(-10.0)),
        SetAxisState(0, AxisState.CLOSED_LOOP_CONTROL),
        SetInputTorque(0, pytest.approx(-10.0)),
    ]


def test_drive_pos_sends_the_reference_and_inverse_dynamics() -> None:
    ctl = make_controller("drive-pos", "default", ROD)
    assert getattr(ctl, "command") == "position"  # noqa: B009
    ref = Reference(np.array([0.1, 0.8]), np.array([0.3, -0.2]), np.array([1.0, 0.5]))
    out = ctl.step(ref, JointState(np.zeros(2), np.zeros(2)), 1e-3)
    assert isinstance(out, DriveSetpoint)
    assert out.q_rad is not None
    np.testing.assert_array_equal(out.q_rad, ref.q)
    np.testing.assert_array_equal(out.dq_rad_s, ref.dq)
    np.testing.assert_array_equal(out.tau_ff_nm, ROD.inverse_dynamics(ref.q, ref.dq, ref.ddq))


class _Returns:
    """A position controller returning what it is given, for the guard."""

    command = "position"
    name = "returns"

    def __init__(self, out: object) -> None:
        self.out = out

    def reset(self) -> None:
        pass

    def step(self, ref: Reference, meas: JointState, dt: float) -> object:
        return self.out


def _lockstep(controller: object, scenario: str | Path, duration_s: float, channel: str):  # type: ignore[no-untyped-def]
    cfg = HostConfig()
    settings = RunSettings(duration_s=duration_s)
    plan = plan_run(cfg, settings, "ctpd", "default", trajectory="circle")
    with bench(load_scenario(scenario), channel) as b:
        b.client.wait_present(5.0)
        b.client.sim_reset(plan.ref.q[0], plan.ref.dq[0])
        q, dq = np.zeros(2), np.zeros(2)
        b.client.measured(q, dq)
        b.client.protocol.interface = getattr(controller, "command", "torque")
        b.client.bring_up(hold_joint_nm=cfg.arm.gravity(q))
        rec = run_loop(b.client, controller, plan.ref, settings)  # type: ignore[arg-type]
        b.client.idle_all()
    return rec


def test_drive_pos_tracks_the_circle_through_the_drives_loops() -> None:
    # The drives' loops with gains sized for the arm (docs/examples/drive_gains), joint 1's
    # feed-forward (88-138 N.m of gravity, beyond Set_Input_Pos's int16) carried whole by a
    # Set_Input_Torque: measured 0.54 mrad RMS of the joint-error norm over t = 2-4 s; the
    # limit is over twice that. A wrong conversion, mode or a clipped feed-forward fails.
    ctl = make_controller("drive-pos", "default", HostConfig().arm)
    rec = _lockstep(ctl, GAINS, 4.0, "f21-track")
    assert not rec.partial, rec.stop_reason
    assert rec.command_interface == "position"
    late = rec.t >= 2.0
    err = np.linalg.norm(rec.q_ref[late] - rec.q[late], axis=1)
    assert math.sqrt(float(np.mean(err**2))) < 1.5e-3
    assert rec.tau_ff_limited.tolist() == [0, 0]
    assert float(np.max(np.abs(rec.tau[:, 0]))) > 2 * INPUT_POS_FF_NM  # recorded whole


def test_a_velocity_controller_of_your_own_tracks_through_the_velocity_loops() -> None:
    # docs/examples/drive_velocity_controller.py: Set_Input_Vel carries the whole
    # feed-forward (a float), so nothing is clipped; measured 0.42 mrad RMS (max 1.2 mrad)
    # of the joint-error norm over these 3 s, against the limit of 1 mrad.
    example = ROOT / "docs" / "examples" / "drive_velocity_controller.py"
    ctl = make_controller(f"{example}:DriveVelocity", "default", HostConfig().arm)
    rec = _lockstep(ctl, GAINS, 3.0, "f21-velocity")
    assert not rec.partial, rec.stop_reason
    assert rec.command_interface == "velocity"
    err = np.linalg.norm(rec.q_ref - rec.q, axis=1)
    assert math.sqrt(float(np.mean(err**2))) < 1e-3
    assert rec.tau_ff_limited.tolist() == [0, 0]


def test_the_factory_gains_of_the_default_scenario_do_not_hold_the_arm() -> None:
    # pos_gain 20 (turn/s)/turn, vel_gain 0.16 N.m/(turn/s): about 0.5 N.m/rad and
    # 0.03 N.m.s/rad at the joint. Even with the whole inverse-dynamics feed-forward the
    # error they leave grows until the arm leaves its position envelope (at t = 4.5 s).
    ctl = make_controller("drive-pos", "default", HostConfig().arm)
    rec = _lockstep(ctl, "default", 6.0, "f21-factory")
    assert rec.partial and rec.stop_kind == "drive-fault"
    assert "POSITION_LIMIT_VIOLATION" in rec.stop_reason


def test_a_wrong_setpoint_stops_the_run_naming_it() -> None:
    bad = DriveSetpoint(None, np.zeros(2), np.zeros(2))  # position control without q
    rec = _lockstep(_Returns(bad), "default", 0.05, "f21-bad")
    assert rec.partial and rec.stop_kind == "controller" and rec.cycles == 0
    assert "without q_rad" in rec.stop_reason and "'returns'" in rec.stop_reason
    rec = _lockstep(_Returns(np.zeros(2)), "default", 0.05, "f21-array")
    assert "not a DriveSetpoint" in rec.stop_reason


def test_a_mode_the_drives_were_not_brought_up_in_is_refused() -> None:
    ctl = make_controller("drive-pos", "default", HostConfig().arm)
    cfg = HostConfig()
    settings = RunSettings(duration_s=0.05)
    plan = plan_run(cfg, settings, "ctpd", "default", trajectory="circle")
    with bench(load_scenario("default"), "f21-mode") as b:
        b.client.wait_present(5.0)
        b.client.sim_reset(plan.ref.q[0], plan.ref.dq[0])
        b.client.bring_up()  # torque control
        rec = run_loop(b.client, ctl, plan.ref, settings)
        b.client.idle_all()
    assert rec.partial and rec.cycles == 0
    assert "commands position but the drives were brought up for torque" in rec.stop_reason
