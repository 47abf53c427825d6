"""The emulator core, sans-IO: frames in, frames out, no clock, no sockets."""

from __future__ import annotations

import dataclasses

import pytest

from dbc import (
    AxisState,
    Codec,
    ControlMode,
    EncoderEstimates,
    Frame,
    Heartbeat,
    InputMode,
    RemoteRequest,
    SetAxisState,
    SetControllerMode,
    SetInputTorque,
    SimAxisInit,
    SimAxisTruth,
    SimReset,
    SimResetAck,
    SimStatus,
    SimStep,
    SimStepDone,
)
from dbc.ids import CMD_GET_ENCODER_ESTIMATES, CMD_HEARTBEAT
from drive_emulator import EmulatorCore, TimeMode, load_scenario

CODEC = Codec()


def _core(name: str = "ideal", mode: str = TimeMode.LOCKSTEP) -> EmulatorCore:
    return EmulatorCore(load_scenario(name), CODEC, mode)


def _send(core: EmulatorCore, *msgs: object) -> list[object]:
    out: list[object] = []
    for msg in msgs:
        out.extend(CODEC.decode(f) for f in core.handle(CODEC.encode(msg)))
    return out


def _arm(core: EmulatorCore) -> None:
    for node in core.node_ids:
        _send(
            core,
            SetControllerMode(node, ControlMode.TORQUE, InputMode.PASSTHROUGH),
            SetAxisState(node, AxisState.CLOSED_LOOP_CONTROL),
        )


def test_rtr_heartbeat_answers_with_the_axis_state() -> None:
    core = _core()
    (hb,) = _send(core, RemoteRequest(0, CMD_HEARTBEAT))
    assert isinstance(hb, Heartbeat) and hb.node_id == 0 and hb.axis_state == AxisState.IDLE
    _arm(core)
    (hb,) = _send(core, RemoteRequest(1, CMD_HEARTBEAT))
    assert hb.axis_state == AxisState.CLOSED_LOOP_CONTROL and hb.axis_error == 0
    (enc,) = _send(core, RemoteRequest(1, CMD_GET_ENCODER_ESTIMATES))
    assert isinstance(enc, EncoderEstimates)


def test_frames_for_other_nodes_and_foreign_ids_are_ignored() -> None:
    core = _core()
    assert _send(core, SetAxisState(5, AxisState.CLOSED_LOOP_CONTROL)) == []
    assert core.handle(Frame(0x1FFFFFFF, bytes(8), is_extended=True)) == []
    assert core.handle(Frame(0x7FE, bytes(8))) == []  # node 0x3F, cmd 0x1E: no message
    assert core.axis(0).status.axis_state == AxisState.IDLE
    assert core.host_frames == 0
    # 0x7FF is Enter_DFU_Mode to the broadcast node: every drive hears it (and refuses it)
    assert core.handle(Frame(0x7FF, bytes(8))) == []
    assert core.host_frames == 1
    assert {(e.node_id, e.message) for e in core.cansimple.counts} == {
        (0, "Enter_DFU_Mode"),
        (1, "Enter_DFU_Mode"),
    }


def test_reset_publishes_the_new_state_then_acks() -> None:
    core = _core()
    out = _send(core, SimAxisInit(0, 0.25, 0.0), SimAxisInit(1, -0.5, 0.0), SimReset(77, 0))
    assert isinstance(out[-1], SimResetAck) and out[-1].token == 77 and out[-1].status == 0
    truth = {m.node_id: m for m in out if isinstance(m, SimAxisTruth)}
    assert truth[0].joint_position_rad == pytest.approx(0.25, abs=1e-7)
    assert truth[1].joint_position_rad == pytest.approx(-0.5, abs=1e-7)
    enc = {m.node_id: m for m in out if isinstance(m, EncoderEstimates)}
    # 24-bit encoder: the estimate starts within one count of the true shaft angle.
    assert enc[0].position_rad == pytest.approx(0.25, abs=2 * 3.1416 / 2**24)
    assert core.time_us == 0


def test_step_publishes_feedback_then_done_with_the_frame_count() -> None:
    core = _core()
    _arm(core)
    _send(core, SetInputTorque(0, 0.0), SetInputTorque(1, 0.0))
    out = _send(core, SimStep(1, 1000, 2, 0))
    done = out[-1]
    assert isinstance(done, SimStepDone) and done.status == SimStatus.OK and done.step_index == 1
    assert done.n_frames == len(out) - 1
    kinds = [type(m) for m in out[:-1]]
    assert kinds.count(EncoderEstimates) == 2 and kinds.count(SimAxisTruth) == 2
    assert core.time_us == 1000


def test_too_few_commands_is_refused_without_stepping() -> None:
    core = _core()
    _arm(core)  # the bring-up commands count towards step 1
    assert _send(core, SimStep(1, 1000, 4, 0))[-1].status == SimStatus.OK
    _send(core, SetInputTorque(0, 1.0))
    (done,) = _send(core, SimStep(2, 1000, 2, 0))
    assert done.status == SimStatus.MISSING_COMMANDS and core.time_us == 1000
    # The count restarts with each reply: the host resends both setpoints.
    _send(core, SetInputTorque(0, 1.0), SetInputTorque(1, 1.0))
    out = _send(core, SimStep(2, 1000, 2, 0))
    assert out[-1].status == SimStatus.OK and core.time_us == 2000


def test_repeated_step_republishes_without_advancing() -> None:
    core = _core()
    _arm(core)
    first = _send(core, SimStep(1, 1000, 0, 0))
    again = _send(core, SimStep(1, 1000, 0, 1))
    assert again == first and core.time_us == 1000
    (oos,) = _send(core, SimStep(5, 1000, 0, 0))
    assert oos.status == SimStatus.OUT_OF_SEQUENCE and core.time_us == 1000


def test_realtime_core_refuses_steps_and_emits_cyclic_frames() -> None:
    core = _core(mode=TimeMode.REALTIME)
    (done,) = _send(core, SimStep(1, 1000, 0, 0))
    assert done.status == SimStatus.NOT_LOCKSTEP
    frames = [CODEC.decode(f) for f in core.advance(200_000)]  # 0.2 s
    enc = [m for m in frames if isinstance(m, EncoderEstimates) and m.node_id == 0]
    beats = [m for m in frames if isinstance(m, Heartbeat) and m.node_id == 0]
    assert len(enc) == 201  # every 1 ms, both ends included: t = 0, 1, ..., 200 ms
    assert len(beats) == 3  # t = 0, 100 and 200 ms
    assert core.time_us == 200_000


def test_heartbeats_follow_simulated_time_in_lockstep() -> None:
    core = _core()
    _arm(core)
    beats = 0
    for k in range(1, 251):
        beats += sum(isinstance(m, Heartbeat) for m in _send(core, SimStep(k, 1000, 0, 0)))
    assert beats == 2 * 3  # at 0 (first step), 100 and 200 ms, two axes


def test_idle_axis_produces_no_torque_and_the_arm_falls() -> None:
    world = load_scenario("ideal")
    world = dataclasses.replace(
        world, drives=tuple(dataclasses.replace(d, brake_torque_nm=0.0) for d in world.drives)
    )
    core = EmulatorCore(world, CODEC, TimeMode.LOCKSTEP)
    _send(core, SimAxisInit(0, 0.0, 0.0), SimAxisInit(1, 0.0, 0.0), SimReset(1, 0))
    _send(core, SetInputTorque(0, 500.0), SetInputTorque(1, 500.0))  # ignored: not armed
    for k in range(1, 101):
        _send(core, SimStep(k, 1000, 0, 0))
    assert core.arm_state.q1_rad < -0.01  # fell under gravity


def test_same_inputs_give_bit_identical_outputs() -> None:
    def run() -> list[Frame]:
        core = _core("default")
        _arm(core)
        frames: list[Frame] = []
        for k in range(1, 300):
            for node in (0, 1):
                core.handle(CODEC.encode(SetInputTorque(node, 40.0 if k % 50 < 25 else -10.0)))
            frames.extend(core.handle(CODEC.encode(SimStep(k, 1000, 2, 0))))
        return frames

    assert run() == run()


def test_encoder_noise_is_seeded() -> None:
    world = load_scenario("default")
    drives = tuple(dataclasses.replace(d, encoder_noise_counts_rms=3.0) for d in world.drives)
    world = dataclasses.replace(world, drives=drives)

    def run(seed: int) -> list[Frame]:
        core = EmulatorCore(world, CODEC, TimeMode.LOCKSTEP, seed)
        return [f for k in range(1, 50) for f in core.handle(CODEC.encode(SimStep(k, 1000, 0, 0)))]

    assert run(3) == run(3)
    assert run(3) != run(4)


def test_the_holding_brake_keeps_an_idle_arm_up_and_releases_when_armed() -> None:
    core = _core("default")
    _send(core, SimAxisInit(0, 0.3, 0.0), SimAxisInit(1, 0.5, 0.0), SimReset(1, 0))
    for k in range(1, 501):  # 0.5 s idle: gravity torque ~120 N.m < the 300 N.m brake
        _send(core, SimStep(k, 1000, 0, 0))
    s = core.arm_state
    assert abs(s.q1_rad - 0.3) < 1e-6 and abs(s.q2_rad - 0.5) < 1e-6
    _arm(core)  # closed loop with zero torque: the brake lets go and the arm falls
    for k in range(501, 601):
        _send(core, SimStep(k, 1000, 0, 0))
    assert core.arm_state.q1_rad < 0.29


def test_leaving_the_joint_envelope_faults_the_drive() -> None:
    from dbc import AxisError

    core = _core("default")
    _send(core, SimAxisInit(0, 3.0, 4.0), SimAxisInit(1, 0.0, 0.0), SimReset(1, 0))
    _arm(core)
    for k in range(1, 200):
        _send(core, SimStep(k, 1000, 0, 0))
    status = core.axis(0).status
    assert status.axis_state == AxisState.IDLE
    assert status.active_errors & AxisError.POSITION_LIMIT_VIOLATION
