"""The emulator's drives on the bus as a whole ODrive: SDO access (RxSdo -> TxSdo), function
calls and Reboot with saved configurations, Address discovery and node assignment, the
trajectory and absolute-position commands, temperatures and powers, cyclic rates.

Frames are built with struct in the byte layouts of ODrive's own scripts (ODriveResources
``can_param_access.py``: ``'<BHB' + fmt``, ``can_enumerate.py``: Address ``bytes([node]) +
serial.to_bytes(6, 'little')``) and go through ``EmulatorCore.handle``.
"""

from __future__ import annotations

import dataclasses
import math
import struct
from pathlib import Path

import pytest

from dbc import Codec, Frame, SimStep, SimStepDone
from drive_emulator import EmulatorCore, TimeMode, load_scenario
from drive_emulator.identity import drive_identity
from drive_emulator.scenario import Scenario
from firmware_model import AxisState

CODEC = Codec()
BENCH = Path(__file__).parent / "conformance" / "bench_motor.toml"
TURN = 2.0 * math.pi
VEL_LIMIT = 388  # axis0.controller.config.vel_limit (turn/s)
POS_GAIN = 384
VEL_GAIN = 385
POS_ESTIMATE = 182
NODE_ID = 229
HEARTBEAT_RATE = 231
TEMPERATURE_RATE = 235
SAVE, ERASE, REBOOT = 606, 608, 609
GET_ADC_VOLTAGE = 603  # function(gpio: uint32) -> voltage: float
VEL_INTEGRATOR_LIMIT = 387
SERIAL_NUMBER = 5
CLOSED_LOOP = int(AxisState.CLOSED_LOOP_CONTROL)


def _world(name: str | Path = "ideal", **drive: object) -> Scenario:
    world = load_scenario(str(name))
    if drive:
        world = dataclasses.replace(
            world, drives=tuple(dataclasses.replace(d, **drive) for d in world.drives)
        )
    return world


def _core(
    world: Scenario | None = None, mode: str = TimeMode.LOCKSTEP, config_dir: Path | None = None
) -> EmulatorCore:
    return EmulatorCore(world or _world(), CODEC, mode, config_dir=config_dir)


def _id(node: int, cmd: int) -> int:
    return node << 5 | cmd


def _read(node: int, endpoint: int) -> Frame:
    return Frame(_id(node, 0x04), struct.pack("<BHB", 0, endpoint, 0))  # DLC 4


def _write(node: int, endpoint: int, fmt: str, value: object) -> Frame:
    return Frame(_id(node, 0x04), struct.pack("<BHB" + fmt, 1, endpoint, 0, value))


def _call(node: int, endpoint: int) -> Frame:
    return Frame(_id(node, 0x04), struct.pack("<BHB", 1, endpoint, 0))


def _tx(frames: list[Frame], node: int, fmt: str) -> tuple[int, int, int, object]:
    """The one TxSdo among ``frames``, unpacked as can_param_access.py does."""
    (frame,) = [f for f in frames if f.arbitration_id == _id(node, 0x05)]
    assert len(frame.data) == 8 and not frame.is_remote and not frame.is_extended
    r0, endpoint, r1, value = struct.unpack_from("<BHB" + fmt, frame.data)
    return r0, endpoint, r1, value


def _sdo_read(core: EmulatorCore, node: int, endpoint: int, fmt: str) -> object:
    r0, got, r1, value = _tx(core.handle(_read(node, endpoint)), node, fmt)
    assert (r0, got, r1) == (0, endpoint, 0)
    return value


def _rtr(node: int, cmd: int) -> Frame:
    return Frame(_id(node, cmd), b"", is_remote=True, dlc=8)


def _heartbeat(core: EmulatorCore, node: int) -> tuple[int, int, int, int]:
    (frame,) = core.handle(_rtr(node, 0x01))
    errors, state, result, flags, _ = struct.unpack("<IBBBB", frame.data)
    return errors, state, result, flags & 1


def _reasons(core: EmulatorCore) -> dict[tuple[int, str], str]:
    return {(e.node_id, e.message): e.reason for e in core.cansimple.counts}


# --- SDO -----------------------------------------------------------------------------------


def test_sdo_read_and_write_in_odrive_units_with_the_write_confirmed() -> None:
    core = _core()
    assert core.handle(Frame(_id(0, 0x0F), struct.pack("<ff", 1.5, 10.0))) == []  # Set_Limits
    assert _sdo_read(core, 0, VEL_LIMIT, "f") == 1.5  # turn/s
    # 0.6.11 (the default fw_version) confirms a write: the endpoint and the value written
    assert _tx(core.handle(_write(0, VEL_LIMIT, "f", 1.25)), 0, "f") == (0, VEL_LIMIT, 0, 1.25)
    assert core.axis(0).status.vel_limit_rad_s == pytest.approx(1.25 * TURN, rel=1e-15)
    assert _sdo_read(core, 0, VEL_LIMIT, "f") == 1.25
    assert _sdo_read(core, 1, VEL_LIMIT, "f") != 1.25  # the other drive's own
    # a gain per turn: Nm/(turn/s) in, Nm/(rad/s) in the model
    core.handle(_write(0, VEL_GAIN, "f", 0.5))
    assert core.axis(0).config.vel_gain_nm_s_per_rad == pytest.approx(0.5 / TURN)
    assert _sdo_read(core, 0, VEL_GAIN, "f") == pytest.approx(0.5, rel=1e-6)


def test_firmware_before_0_6_11_does_not_confirm_writes() -> None:
    core = _core(_world(fw_version="0.6.10"))
    assert core.handle(_write(0, VEL_LIMIT, "f", 1.25)) == []
    assert _sdo_read(core, 0, VEL_LIMIT, "f") == 1.25
    # a function's output answers it in any version
    assert _tx(core.handle(_call(0, SAVE)), 0, "B") == (0, SAVE, 0, 0)  # no --config-dir


@pytest.mark.parametrize("fw_version", ["0.6.10", "0.6.11"])
def test_a_function_call_with_an_input_answers_its_output(fw_version: str) -> None:
    """can_param_access.py's call: ``'<BHB' + 'I'`` (gpio after byte 3), the output read with
    ``struct.unpack_from('<BHB' + 'f')`` from the TxSdo."""
    core = _core(_world(fw_version=fw_version))
    for gpio, volts in ((1, 0.0), (7, 0.0)):  # pins of the board, nothing wired: 0 V
        reply = _tx(core.handle(_write(0, GET_ADC_VOLTAGE, "I", gpio)), 0, "f")
        assert reply == (0, GET_ADC_VOLTAGE, 0, volts)
    _, _, _, value = _tx(core.handle(_write(0, GET_ADC_VOLTAGE, "I", 8)), 0, "f")  # no GPIO 8
    assert isinstance(value, float) and math.isnan(value)
    assert core.disarms == []


def test_the_integrator_limit_is_written_in_nm() -> None:
    """can_param_access.py's write and read-back of 387 (tests/test_fast_substeps.py: the
    clamp itself, in the firmware model and the compiled kernel)."""
    core = _core()
    assert _sdo_read(core, 0, VEL_INTEGRATOR_LIMIT, "f") == math.inf
    core.handle(_write(0, VEL_INTEGRATOR_LIMIT, "f", 0.5))
    assert core.axis(0).config.vel_integrator_limit_nm == 0.5
    assert _sdo_read(core, 0, VEL_INTEGRATOR_LIMIT, "f") == 0.5


def test_bad_sdo_accesses_get_no_reply_and_are_reported_with_the_reason() -> None:
    core = _core()
    gain = core.axis(0).config.vel_gain_nm_s_per_rad
    assert core.handle(_read(0, 9999)) == []
    assert core.handle(_write(0, POS_ESTIMATE, "f", 1.0)) == []
    assert core.handle(_write(0, VEL_GAIN, "f", -1.0)) == []
    assert core.handle(_read(0, SERIAL_NUMBER)) == []  # a uint64 does not fit
    assert core.axis(0).config.vel_gain_nm_s_per_rad == gain
    got = [(e.node_id, e.reason) for e in core.cansimple.counts]
    assert got == [
        (0, "no reply: no endpoint has ID 9999"),
        (0, "no reply: axis0.pos_estimate (ID 182) is read-only"),
        (0, got[2][1]),
        (0, "no reply: endpoint 5 is a uint64, wider than a TxSdo's 4 value bytes"),
    ]
    assert got[2][1].startswith("no reply: axis0.controller.config.vel_gain = -1.0 refused")


def test_can_setting_write_moves_the_drive_to_its_new_node() -> None:
    core = _core()
    reply = core.handle(_write(1, NODE_ID, "I", 9))
    assert _tx(reply, 9, "I") == (0, NODE_ID, 0, 9)  # confirmed from the new node
    assert core.node_ids == (0, 9)
    assert _heartbeat(core, 9)[1] == int(AxisState.IDLE)
    assert core.handle(_rtr(1, 0x01)) == []  # nobody at node 1 now
    assert core.handle(_write(9, NODE_ID, "I", 0)) == []  # node 0 is the other drive's
    assert _reasons(core)[(9, "RxSdo")] == "no reply: refused: node 0 is another drive's"
    assert core.node_ids == (0, 9)


# --- save, erase, reboot -------------------------------------------------------------------


def test_save_configuration_then_reboot_restores_it_and_erase_goes_back(tmp_path: Path) -> None:
    world = _world()
    core = _core(world, config_dir=tmp_path)
    factory = core.axis(0).config.pos_gain_per_s
    serial = drive_identity(world, 0).serial_number
    core.handle(_write(0, POS_GAIN, "f", 33.0))
    assert _tx(core.handle(_call(0, SAVE)), 0, "B") == (0, SAVE, 0, 1)  # success = True
    path = tmp_path / f"{serial:012X}.json"
    assert path.is_file() and [p.name for p in tmp_path.iterdir()] == [path.name]
    core.handle(_write(0, POS_GAIN, "f", 5.0))
    core.handle(Frame(_id(0, 0x0D), struct.pack("<ff", 0.0, 0.0)))  # Set_Input_Vel
    core.handle(Frame(_id(0, 0x02), b""))  # Estop: an error the reboot clears
    assert _heartbeat(core, 0)[0] != 0
    assert core.handle(Frame(_id(0, 0x16), b"\x00")) == []  # Reboot, Action 0 (DLC 1)
    assert core.axis(0).config.pos_gain_per_s == pytest.approx(33.0, rel=1e-6)
    assert _heartbeat(core, 0)[:2] == (0, int(AxisState.IDLE))
    # a fresh emulator on the same directory powers on with the saved value
    again = _core(world, config_dir=tmp_path)
    assert again.axis(0).config.pos_gain_per_s == pytest.approx(33.0, rel=1e-6)
    assert again.axis(1).config.pos_gain_per_s == factory
    # erase (Reboot Action 2), then a reboot: back to the scenario's value
    assert again.handle(Frame(_id(0, 0x16), b"\x02")) == []
    assert not path.exists()
    assert again.axis(0).config.pos_gain_per_s == pytest.approx(33.0, rel=1e-6)  # until...
    again.handle(_call(0, REBOOT))
    assert again.axis(0).config.pos_gain_per_s == factory
    assert not again.cansimple.counts  # nothing ignored on the way


def test_save_without_config_dir_answers_false_and_says_why() -> None:
    core = _core()
    assert _tx(core.handle(_call(0, SAVE)), 0, "B") == (0, SAVE, 0, 0)
    assert _reasons(core)[(0, "RxSdo")] == "save_configuration: no --config-dir, nothing saved"


def test_saved_node_id_and_rates_come_back_at_reboot(tmp_path: Path) -> None:
    core = _core(config_dir=tmp_path)
    core.handle(_write(1, NODE_ID, "I", 7))
    core.handle(Frame(_id(7, 0x16), b"\x01"))  # Reboot Action 1: save_configuration
    core.handle(_write(7, NODE_ID, "I", 3))
    assert core.node_ids == (0, 3)
    core.handle(Frame(_id(3, 0x16), b"\x00"))
    assert core.node_ids == (0, 7)  # as saved


def test_reboot_requires_idle_and_dfu_is_refused() -> None:
    core = _core(_world(BENCH))
    core.handle(Frame(_id(0, 0x0B), struct.pack("<II", 2, 1)))  # velocity, passthrough
    core.handle(Frame(_id(0, 0x07), struct.pack("<I", 8)))
    assert _heartbeat(core, 0)[1] == CLOSED_LOOP
    for action in (0, 1, 2):
        core.handle(Frame(_id(0, 0x16), bytes([action])))
    assert _heartbeat(core, 0)[1] == CLOSED_LOOP
    assert _reasons(core) == {(0, "Reboot"): "requires IDLE"}
    assert list(core.cansimple.counts.values()) == [3]
    core.handle(Frame(_id(0, 0x07), struct.pack("<I", 1)))  # IDLE
    core.handle(Frame(_id(0, 0x16), b"\x03"))  # Action 3: enter DFU
    assert [e.reason for e in core.cansimple.counts] == [
        "requires IDLE",
        "refused: a drive without a bootloader cannot enter DFU mode",
    ]


def test_broadcast_reboot_and_clear_errors_reach_every_drive() -> None:
    core = _core()
    for node in (0, 1):
        core.handle(Frame(_id(node, 0x02), b""))  # Estop
        assert _heartbeat(core, node)[0] != 0
    core.handle(Frame(0x7F8, b"\x00"))  # Clear_Errors to 0x3F (can_enumerate.py)
    assert [_heartbeat(core, n)[0] for n in (0, 1)] == [0, 0]
    for node in (0, 1):
        core.handle(Frame(_id(node, 0x02), b""))
    core.handle(Frame(0x7F6, b"\x00"))  # Reboot to 0x3F
    assert [_heartbeat(core, n)[:2] for n in (0, 1)] == [(0, 1), (0, 1)]
    assert not core.cansimple.counts


# --- Address ---------------------------------------------------------------------------------


@pytest.mark.parametrize("remote", [True, False], ids=["rtr", "zero-length"])
def test_discovery_on_broadcast_is_answered_by_every_drive(remote: bool) -> None:
    world = _world()
    core = _core(world)
    request = Frame(0x7E6, b"", is_remote=remote, dlc=8 if remote else None)
    replies = core.handle(request)
    got = [(f.arbitration_id, f.data[0], int.from_bytes(f.data[1:7], "little")) for f in replies]
    serials = [drive_identity(world, i).serial_number for i in (0, 1)]
    assert got == [(0x006, 0, serials[0]), (0x026, 1, serials[1])]
    assert all(len(f.data) == 8 for f in replies)
    # to one node: that drive alone
    assert [f.arbitration_id for f in core.handle(_rtr(1, 0x06))] == [0x026]


def _address(node: int, new: int, serial: int) -> Frame:
    return Frame(_id(node, 0x06), bytes([new]) + serial.to_bytes(6, "little"))  # DLC 7


def test_address_assigns_a_node_id_and_the_cyclic_frames_follow() -> None:
    world = _world()
    core = _core(world)
    serial1 = drive_identity(world, 1).serial_number
    assert core.handle(_address(0x3F, 5, serial1)) == []
    assert core.node_ids == (0, 5)
    assert _heartbeat(core, 5)[1] == int(AxisState.IDLE)
    assert core.handle(_rtr(1, 0x01)) == []
    # the lockstep step answer: drive 1's estimates and truth under node 5 (a broadcast is
    # not one of the step's commands)
    frames = core.handle(CODEC.encode(SimStep(1, 1000, 0)))
    done = CODEC.decode(frames[-1])
    assert isinstance(done, SimStepDone) and done.n_frames == len(frames) - 1
    ids = {f.arbitration_id for f in frames if not f.is_extended}
    assert ids == {0x009, _id(5, 0x09), 0x001, _id(5, 0x01)}
    # real time: the heartbeat goes out on node 5's ID
    rt = _core(world, TimeMode.REALTIME)
    rt.handle(_address(0x3F, 5, serial1))
    sent = {f.arbitration_id for f in rt.advance(250_000)}
    assert _id(5, 0x01) in sent and 0x021 not in sent


def test_serial_zero_matches_every_drive_and_a_node_in_use_is_refused() -> None:
    core = _core()
    core.handle(_address(0x3F, 4, 0))
    assert core.node_ids == (4, 1)  # the first took it; the second may not share it
    assert _reasons(core) == {(1, "Address"): "refused: node 4 is another drive's"}


def test_another_serial_with_our_node_id_unaddresses_the_drive() -> None:
    world = _world()
    core = _core(world)
    core.handle(_address(0, 0, 0x123456))  # node 0 for someone else
    assert core.node_ids == (0x3F, 1)
    frames = core.handle(CODEC.encode(SimStep(1, 1000, 0)))
    assert {f.arbitration_id for f in frames if not f.is_extended} == {0x029, 0x021}
    rt = _core(world, TimeMode.REALTIME)
    rt.handle(_address(0, 0, 0x123456))
    assert all(f.arbitration_id >> 5 == 1 for f in rt.advance(250_000) if not f.is_extended)
    # it still answers discovery, as node 0x3F, and takes a node ID by its serial
    replies = core.handle(Frame(0x7E6, b""))
    assert [(f.arbitration_id, f.data[0]) for f in replies] == [(0x7E6, 0x3F), (0x026, 1)]
    core.handle(_address(0x3F, 2, drive_identity(world, 0).serial_number))
    assert core.node_ids == (2, 1)


# --- trajectories, absolute position, temperatures, powers ---------------------------------


def _beats(frames: list[Frame], node: int) -> list[tuple[int, int]]:
    out = []
    for f in frames:
        if f.arbitration_id == _id(node, 0x01):
            _, state, _, flags, _ = struct.unpack("<IBBBB", f.data)
            out.append((state, flags & 1))
    return out


def test_trap_traj_moves_to_input_pos_under_the_set_limits() -> None:
    core = _core(_world(BENCH), TimeMode.REALTIME)
    frames = [
        Frame(0x011, struct.pack("<f", 0.5)),  # Set_Traj_Vel_Limit 0.5 rev/s
        Frame(0x012, struct.pack("<ff", 2.0, 2.0)),  # Set_Traj_Accel_Limits rev/s^2
        Frame(0x013, struct.pack("<f", 0.0)),  # Set_Traj_Inertia Nm/(rev/s^2)
        Frame(0x00B, struct.pack("<II", 3, 5)),  # position control, TRAP_TRAJ
        Frame(0x007, struct.pack("<I", 8)),
    ]
    for frame in frames:
        assert core.handle(frame) == []
    cfg = core.axis(0).config
    assert cfg.trap_vel_limit_rad_s == pytest.approx(0.5 * TURN)
    assert cfg.trap_accel_limit_rad_s2 == pytest.approx(2.0 * TURN)
    assert cfg.trap_decel_limit_rad_s2 == pytest.approx(2.0 * TURN)
    assert not core.cansimple.counts
    p0, _ = struct.unpack("<ff", core.handle(_rtr(0, 0x09))[0].data)
    target = p0 + 1.0
    core.handle(Frame(0x00C, struct.pack("<fhh", target, 0, 0)))
    beats: list[tuple[int, int]] = []
    top = 0.0
    for _ in range(300):  # 3 s; the move takes 0.25 + 1.75 + 0.25 = 2.25 s
        out = core.advance(10_000)
        beats += _beats(out, 0)
        core.handle(Frame(0x00C, struct.pack("<fhh", target, 0, 0)))  # the watchdog's feed
        pos, vel = struct.unpack("<ff", core.handle(_rtr(0, 0x09))[0].data)
        top = max(top, abs(vel))
    assert (CLOSED_LOOP, 0) in beats  # moving: trajectory not done
    assert beats[-1] == (CLOSED_LOOP, 1)  # arrived
    assert pos == pytest.approx(target, abs=0.02)
    assert 0.45 < top < 0.6  # the trajectory's 0.5 rev/s cruise


def test_set_absolute_position_rereferences_the_estimate() -> None:
    core = _core(_world(BENCH))
    assert core.handle(Frame(0x019, struct.pack("<f", 3.25))) == []
    pos, vel = struct.unpack("<ff", core.handle(_rtr(0, 0x09))[0].data)
    assert pos == pytest.approx(3.25, abs=1e-6) and vel == 0.0
    core.handle(Frame(0x019, struct.pack("<f", math.nan)))  # refused, counted by the axis
    assert core.axis(0).status.rejected_commands == 1


@pytest.mark.parametrize("remote", [True, False], ids=["rtr", "zero-length"])
def test_temperature_and_powers_are_answered(remote: bool) -> None:
    core = _core()
    for cmd in (0x15, 0x1D):
        frame = Frame(cmd, b"", is_remote=remote, dlc=8 if remote else None)
        (reply,) = core.handle(frame)
        assert reply.arbitration_id == cmd and len(reply.data) == 8
        first, second = struct.unpack("<ff", reply.data)
        status = core.axis(0).status
        if cmd == 0x15:
            assert first == pytest.approx(status.fet_temperature_c) and math.isnan(second)
        else:
            assert (first, second) == (0.0, 0.0)  # idle: no power


# --- cyclic rates in real time -----------------------------------------------------------------


def test_message_rates_apply_in_real_time() -> None:
    core = _core(mode=TimeMode.REALTIME)
    core.handle(_write(0, HEARTBEAT_RATE, "I", 20))
    core.handle(_write(1, TEMPERATURE_RATE, "I", 50))
    frames = core.advance(1_000_000)
    count = lambda i: sum(f.arbitration_id == i for f in frames)  # noqa: E731
    assert count(0x001) == 50  # every 20 ms from the write on: 20 ms .. 1 s
    assert count(0x021) == 11  # the scenario's 0.1 s, at 0 s and at 1 s included
    assert count(0x035) == 20 and count(0x015) == 0
    core.handle(_write(1, HEARTBEAT_RATE, "I", 0))  # off
    assert not any(f.arbitration_id == 0x021 for f in core.advance(500_000))


def test_lockstep_step_answers_keep_their_content_whatever_the_rates() -> None:
    core = _core()
    core.handle(_write(0, HEARTBEAT_RATE, "I", 20))
    core.handle(_write(0, TEMPERATURE_RATE, "I", 10))
    frames = core.handle(CODEC.encode(SimStep(1, 1000, 2)))
    assert {f.arbitration_id for f in frames if not f.is_extended} == {0x001, 0x009, 0x021, 0x029}
