"""Every CANSimple message of ODrive's 0.6.10 DBC on canarm's bus, and the emulator's drives
reading frames as ODrive's firmware does (docs/cansimple.md).

The layouts below are transcribed from the official ``odrive-cansimple-0.6.10.dbc`` (and
0.6.11's Address.Connection_ID from ODriveArduino's generated header), never taken from our
codec; the round trips go through a second, independent reading of canarm.dbc by cantools.
Short frames are the ones ODrive's own clients send: Set_Axis_State with DLC 4
(``struct.pack('<I', 8)``, ODriveResources can_simple.py and ros_odrive), DLC 1
(pyodrivecan), a Get_Version data frame without payload (can_param_access.py).
"""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import cantools
import pytest

import dbc
from dbc import (
    Address,
    AxisState,
    ClearErrors,
    Codec,
    CodecError,
    EnterDfuMode,
    Frame,
    GetPowers,
    GetTemperature,
    GetVersion,
    Heartbeat,
    Reboot,
    RebootAction,
    RemoteRequest,
    RxSdo,
    SdoOpcode,
    SetAbsolutePosition,
    SetPosGain,
    SetTrajAccelLimits,
    SetTrajInertia,
    SetTrajVelLimit,
    SetVelGains,
    SimStatus,
    SimStep,
    SimStepDone,
    TxSdo,
    ids,
)
from drive_emulator import EmulatorCore, ScenarioError, TimeMode, load_scenario
from drive_emulator.cansimple import BROADCAST, DRIVE_ONLY
from drive_emulator.summary import cansimple_summary, write_summary

TAU = 2 * math.pi
CODEC = Codec()
DBC_PATH = Path(dbc.__file__).with_name("canarm.dbc")


def _dbc() -> cantools.database.can.Database:
    database = cantools.database.load_file(DBC_PATH, strict=True)
    assert isinstance(database, cantools.database.can.Database)
    return database


# --- the official 0.6.10 DBC, transcribed --------------------------------------------------

# name: (cmd_id, DLC, {signal: (start, length, is_float, unit)}); all unsigned, little-endian.
OFFICIAL = {
    "Get_Version": (0x00, 8, {
        "Protocol_Version": (0, 8, False, ""), "Hw_Version_Major": (8, 8, False, ""),
        "Hw_Version_Minor": (16, 8, False, ""), "Hw_Version_Variant": (24, 8, False, ""),
        "Fw_Version_Major": (32, 8, False, ""), "Fw_Version_Minor": (40, 8, False, ""),
        "Fw_Version_Revision": (48, 8, False, ""), "Fw_Version_Unreleased": (56, 8, False, ""),
    }),
    "RxSdo": (0x04, 8, {
        "Opcode": (0, 8, False, ""), "Endpoint_ID": (8, 16, False, ""),
        "Reserved": (24, 8, False, ""), "Value": (32, 32, False, ""),
    }),
    "TxSdo": (0x05, 8, {
        "Reserved0": (0, 8, False, ""), "Endpoint_ID": (8, 16, False, ""),
        "Reserved1": (24, 8, False, ""), "Value": (32, 32, False, ""),
    }),
    # Connection_ID: firmware 0.6.11 (ODriveArduino can_simple_messages.hpp @ 64c4445a)
    "Address": (0x06, 8, {
        "Node_ID": (0, 8, False, ""), "Serial_Number": (8, 48, False, ""),
        "Connection_ID": (56, 8, False, ""),
    }),
    "Set_Traj_Vel_Limit": (0x11, 8, {"Traj_Vel_Limit": (0, 32, True, "rev/s")}),
    "Set_Traj_Accel_Limits": (0x12, 8, {
        "Traj_Accel_Limit": (0, 32, True, "rev/s^2"), "Traj_Decel_Limit": (32, 32, True, "rev/s^2"),
    }),
    "Set_Traj_Inertia": (0x13, 8, {"Traj_Inertia": (0, 32, True, "Nm/(rev/s^2)")}),
    "Get_Temperature": (0x15, 8, {
        "FET_Temperature": (0, 32, True, "deg C"), "Motor_Temperature": (32, 32, True, "deg C"),
    }),
    "Reboot": (0x16, 1, {"Action": (0, 8, False, "")}),
    "Set_Absolute_Position": (0x19, 8, {"Position": (0, 32, True, "rev")}),
    "Set_Pos_Gain": (0x1A, 8, {"Pos_Gain": (0, 32, True, "(rev/s) / rev")}),
    "Set_Vel_Gains": (0x1B, 8, {
        "Vel_Gain": (0, 32, True, "Nm / (rev/s)"),
        "Vel_Integrator_Gain": (32, 32, True, "Nm / rev"),
    }),
    "Get_Powers": (0x1D, 8, {
        "Electrical_Power": (0, 32, True, "W"), "Mechanical_Power": (32, 32, True, "W"),
    }),
    "Enter_DFU_Mode": (0x1F, 0, {}),
}  # fmt: skip


@pytest.mark.parametrize("name", sorted(OFFICIAL))
@pytest.mark.parametrize("node", [0, 1])
def test_new_messages_have_the_official_layout(name: str, node: int) -> None:
    cmd, dlc, signals = OFFICIAL[name]
    message = _dbc().get_message_by_name(f"Axis{node}_{name}")
    assert (message.frame_id, message.length, message.is_extended_frame) == (
        node << 5 | cmd,
        dlc,
        False,
    )
    found = {
        s.name: (s.start, s.length, s.is_float, s.unit or "")
        for s in message.signals
        if not s.is_signed and s.byte_order == "little_endian"
    }
    assert found == signals


# value object, DBC name, the signals in DBC units (as cantools takes them)
ROUND_TRIPS: list[tuple[Any, str, dict[str, float]]] = [
    (GetVersion(1, 2, 6, 2, 0, 0, 6, 11, 0), "Axis1_Get_Version", {
        "Protocol_Version": 2, "Hw_Version_Major": 6, "Hw_Version_Minor": 2,
        "Hw_Version_Variant": 0, "Fw_Version_Major": 0, "Fw_Version_Minor": 6,
        "Fw_Version_Revision": 11, "Fw_Version_Unreleased": 0,
    }),
    (RxSdo(0, SdoOpcode.WRITE, 385, 0x3E800000), "Axis0_RxSdo",
     {"Opcode": 1, "Endpoint_ID": 385, "Reserved": 0, "Value": 0x3E800000}),
    (TxSdo(1, 0xFFFF, 0xFFFFFFFF), "Axis1_TxSdo",
     {"Reserved0": 0, "Endpoint_ID": 0xFFFF, "Reserved1": 0, "Value": 0xFFFFFFFF}),
    (Address(0, 5, 0x2082_3930_4E4D, 9), "Axis0_Address",
     {"Node_ID": 5, "Serial_Number": 0x2082_3930_4E4D, "Connection_ID": 9}),
    (Address(1, 0x3F, 2**48 - 1), "Axis1_Address",
     {"Node_ID": 0x3F, "Serial_Number": 2**48 - 1, "Connection_ID": 0}),
    (SetTrajVelLimit(0, 2.5 * TAU), "Axis0_Set_Traj_Vel_Limit", {"Traj_Vel_Limit": 2.5}),
    (SetTrajAccelLimits(1, 4.0 * TAU, 0.5 * TAU), "Axis1_Set_Traj_Accel_Limits",
     {"Traj_Accel_Limit": 4.0, "Traj_Decel_Limit": 0.5}),
    (SetTrajInertia(0, 0.125 / TAU), "Axis0_Set_Traj_Inertia", {"Traj_Inertia": 0.125}),
    (GetTemperature(1, 45.5, -12.25), "Axis1_Get_Temperature",
     {"FET_Temperature": 45.5, "Motor_Temperature": -12.25}),
    (Reboot(0, RebootAction.SAVE_CONFIGURATION), "Axis0_Reboot", {"Action": 1}),
    (SetAbsolutePosition(1, -0.75 * TAU), "Axis1_Set_Absolute_Position", {"Position": -0.75}),
    (SetPosGain(0, 20.0), "Axis0_Set_Pos_Gain", {"Pos_Gain": 20.0}),
    (SetVelGains(1, 0.25 / TAU, 0.5 / TAU), "Axis1_Set_Vel_Gains",
     {"Vel_Gain": 0.25, "Vel_Integrator_Gain": 0.5}),
    (GetPowers(0, 120.5, -3.0), "Axis0_Get_Powers",
     {"Electrical_Power": 120.5, "Mechanical_Power": -3.0}),
    (EnterDfuMode(1), "Axis1_Enter_DFU_Mode", {}),
]  # fmt: skip


@pytest.mark.parametrize(("msg", "name", "signals"), ROUND_TRIPS, ids=[r[1] for r in ROUND_TRIPS])
def test_round_trip_against_the_dbc_read_by_cantools(
    msg: Any, name: str, signals: dict[str, float]
) -> None:
    message = _dbc().get_message_by_name(name)
    frame = CODEC.encode(msg)
    assert (frame.arbitration_id, frame.is_extended) == (message.frame_id, False)
    assert frame.data == message.encode(signals, strict=True)
    decoded = message.decode(frame.data, decode_choices=False)
    assert isinstance(decoded, dict)
    assert decoded == pytest.approx(signals, rel=1e-6)
    # The DBC values are exact float32s: the value object comes back bit for bit.
    assert CODEC.decode(frame) == msg


def test_units_convert_from_turns() -> None:
    gains = CODEC.decode(Frame(0x01B, struct.pack("<ff", 0.25, 0.5)))
    assert gains == SetVelGains(0, 0.25 / TAU, 0.5 / TAU)
    inertia = CODEC.decode(Frame(0x013, struct.pack("<f", 0.125) + bytes(4)))
    assert inertia == SetTrajInertia(0, 0.125 / TAU)
    assert CODEC.decode(Frame(0x01A, struct.pack("<f", 35.0) + bytes(4))) == SetPosGain(0, 35.0)
    accel = CODEC.decode(Frame(0x032, struct.pack("<ff", 2.0, 3.0)))
    assert accel == SetTrajAccelLimits(1, 2.0 * TAU, 3.0 * TAU)


def test_serial_numbers_beyond_48_bits_and_negative_are_refused() -> None:
    for serial in (2**48, -1):
        with pytest.raises(CodecError, match="serial_number"):
            CODEC.encode(Address(0, 1, serial))
    with pytest.raises(CodecError):
        CODEC.encode(RxSdo(0, 0, 1, 2**32))


# --- frame lengths -------------------------------------------------------------------------


def test_hosts_short_frames_read_missing_bytes_as_zero() -> None:
    assert CODEC.decode(Frame(0x007, struct.pack("<I", 8))) == SetAxisState(0, 8)
    assert CODEC.decode(Frame(0x027, b"\x08")) == SetAxisState(1, 8)
    assert CODEC.decode(Frame(0x00E, struct.pack("<f", 1.5))) == SetInputTorque(0, 1.5)
    assert CODEC.decode(Frame(0x018, b"\x01")) == ClearErrors(0, 1)
    assert CODEC.decode(Frame(0x016, b"\x02")) == Reboot(0, RebootAction.ERASE_CONFIGURATION)
    # can_enumerate.py assigns a node ID with 7 bytes: no Connection_ID (0.6.10 form).
    serial = 0x1234_5678_9ABC
    seven = bytes([3]) + serial.to_bytes(6, "little")
    assert CODEC.decode(Frame(0x7E6, seven)) == Address(0x3F, 3, serial, 0)
    # can_param_access.py: an SDO read is 4 bytes, a bool write 5.
    assert CODEC.decode(Frame(0x004, struct.pack("<BHB", 0, 384, 0))) == RxSdo(0, 0, 384, 0)
    assert CODEC.decode(Frame(0x024, struct.pack("<BHBB", 1, 377, 0, 1))) == RxSdo(1, 1, 377, 1)


def test_hosts_longer_frames_read_the_bytes_needed() -> None:
    assert CODEC.decode(Frame(0x016, bytes([1, 0xAA, 0xBB]))) == Reboot(0, 1)
    assert CODEC.decode(Frame(0x01F, bytes(8))) == EnterDfuMode(0)
    assert CODEC.decode(Frame(0x038, b"\x01" + bytes(7))) == ClearErrors(1, 1)


def test_drive_frames_stay_strict_and_an_empty_one_is_a_request() -> None:
    # The host decodes the drives' answers: a short one is malformed, never zero-filled.
    for frame_id in (0x000, 0x001, 0x005, 0x009, 0x015, 0x01D):
        with pytest.raises(CodecError, match="malformed"):
            CODEC.decode(Frame(frame_id, bytes(4)))
        assert CODEC.decode(Frame(frame_id, b"")) == RemoteRequest(0, frame_id)
    assert CODEC.decode(Frame(0x7E6, b"", is_remote=True, dlc=0)) == RemoteRequest(0x3F, 6)
    assert CODEC.decode(Frame(0x7E6, b"")) == RemoteRequest(0x3F, 6)  # "RTR=1 (or empty)"
    with pytest.raises(CodecError):
        CODEC.decode(Frame(0x016, b"", is_remote=True, dlc=1))  # a command is not requested


def test_address_is_no_host_only_message() -> None:
    assert Address not in dbc.HOST_MESSAGES  # drives answer discovery with it
    for cls in (RxSdo, SetTrajVelLimit, Reboot, SetPosGain, SetVelGains, EnterDfuMode):
        assert cls in dbc.HOST_MESSAGES
    for cls in (GetVersion, TxSdo, GetTemperature, GetPowers):
        assert cls not in dbc.HOST_MESSAGES


# --- the emulator ------------------------------------------------------------------------------

# imported late: these names are also the dbc package's
from dbc import SetAxisState, SetInputTorque  # noqa: E402


def _core(scenario: Any = "ideal") -> EmulatorCore:
    world = scenario if not isinstance(scenario, str) else load_scenario(scenario)
    return EmulatorCore(world, CODEC, TimeMode.LOCKSTEP)


def _decoded(frames: list[Frame]) -> list[object]:
    return [CODEC.decode(f) for f in frames]


@pytest.mark.parametrize("payload", [struct.pack("<I", 8), b"\x08", struct.pack("<II", 8, 0)])
def test_set_axis_state_of_any_length_arms_the_drive(payload: bytes) -> None:
    core = _core()
    assert core.handle(Frame(0x007, payload)) == []
    assert core.axis(0).status.axis_state == AxisState.CLOSED_LOOP_CONTROL
    assert core.axis(1).status.axis_state == AxisState.IDLE
    assert (core.stats.malformed_frames, core.host_frames) == (0, 1)
    assert core.cansimple.counts == {}


def test_odrives_can_simple_example_runs() -> None:
    """ODriveResources can_simple.py: Set_Axis_State DLC 4, then Set_Input_Vel every 100 ms."""
    core = _core()
    core.handle(Frame(0x027, struct.pack("<I", 8)))
    core.handle(Frame(0x02B, struct.pack("<II", 2, 1)))  # velocity control, passthrough
    core.handle(Frame(0x02D, struct.pack("<ff", 0.5, 0.0)))
    out = _decoded(core.handle(CODEC.encode(SimStep(1, 1000, 3))))
    assert isinstance(out[-1], SimStepDone) and out[-1].status == SimStatus.OK
    beats = _decoded(core.handle(Frame(0x021, b"")))
    assert isinstance(beats[0], Heartbeat) and beats[0].axis_state == 8
    assert core.axis(1).status.control_mode == 2 and core.cansimple.counts == {}


def test_set_input_torque_with_four_bytes_reaches_the_drive() -> None:
    core = _core()
    core.handle(Frame(0x00B, struct.pack("<II", 1, 1)))
    core.handle(Frame(0x007, struct.pack("<I", 8)))
    core.handle(Frame(0x00E, struct.pack("<f", 0.75)))  # ros_odrive's DLC 4
    core.handle(CODEC.encode(SimStep(1, 1000, 3)))
    assert core.axis(0).status.torque_target_nm == pytest.approx(0.75)


@pytest.mark.parametrize("remote", [False, True])
def test_an_empty_get_version_or_heartbeat_is_answered(remote: bool) -> None:
    core = _core()
    (version,) = _decoded(core.handle(Frame(0x000, b"", is_remote=remote)))
    assert version == GetVersion(0, 2, 6, 2, 0, 0, 6, 11, 0)
    (reply,) = core.handle(Frame(0x020, b"", is_remote=remote))
    assert reply.arbitration_id == 0x020 and len(reply.data) == 8 and not reply.is_remote
    assert struct.unpack("<BBBBBBBB", reply.data) == (2, 6, 2, 0, 0, 6, 11, 0)
    (beat,) = _decoded(core.handle(Frame(0x001, b"", is_remote=remote)))
    assert isinstance(beat, Heartbeat) and beat.node_id == 0
    for cmd in (ids.CMD_GET_ENCODER_ESTIMATES, ids.CMD_GET_IQ, ids.CMD_GET_ERROR):
        assert len(core.handle(Frame(0x020 | cmd, b"", is_remote=remote))) == 1
    assert core.cansimple.counts == {}


def test_get_version_reports_the_scenarios_versions(tmp_path: Path) -> None:
    path = tmp_path / "pro.toml"
    path.write_text('base = "ideal"\n[[drive]]\nfw_version = "0.6.10"\nhw_version = "4.4.58"\n')
    world = load_scenario(path)
    assert (world.drives[0].fw_version, world.drives[0].hw_version) == ("0.6.10", "4.4.58")
    assert (world.drives[1].fw_version, world.drives[1].hw_version) == ("0.6.11", "6.2.0")
    core = _core(world)
    assert _decoded(core.handle(Frame(0x000, b""))) == [GetVersion(0, 2, 4, 4, 58, 0, 6, 10, 0)]
    assert _decoded(core.handle(Frame(0x020, b""))) == [GetVersion(1, 2, 6, 2, 0, 0, 6, 11, 0)]


@pytest.mark.parametrize(
    ("value", "problem"),
    [
        ("0.6", "three numbers"),
        ("0.6.256", "0..255"),
        ("0.6.011", "three numbers"),
        ("0.6.-1", "three numbers"),
        ("0.6.11-dev", "three numbers"),
        (" 0.6.11", "three numbers"),
        (611, "expected a string"),
    ],
)
@pytest.mark.parametrize("key", ["fw_version", "hw_version"])
def test_bad_versions_are_refused_naming_the_key(
    tmp_path: Path, key: str, value: object, problem: str
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(f'base = "ideal"\n[[drive]]\n{key} = {json.dumps(value)}\n')
    with pytest.raises(ScenarioError, match=rf"drive\[0\]\.{key}: .*{problem}"):
        load_scenario(path)


def test_gains_change_the_axis_config_in_turns() -> None:
    core = _core()
    core.handle(Frame(0x01A, struct.pack("<f", 35.0) + bytes(4)))  # (rev/s)/rev = 1/s
    core.handle(Frame(0x03B, struct.pack("<ff", 0.25, 0.5)))  # Nm/(rev/s), Nm/rev
    cfg0, cfg1 = core.axis(0).config, core.axis(1).config
    assert cfg0.pos_gain_per_s == 35.0
    assert cfg1.vel_gain_nm_s_per_rad == 0.25 / TAU
    assert cfg1.vel_integrator_gain_nm_per_rad == 0.5 / TAU
    assert (
        cfg0.vel_gain_nm_s_per_rad
        == load_scenario("ideal").drives[0].firmware.vel_gain_nm_s_per_rad
    )
    assert core.host_frames == 2 and core.cansimple.counts == {}


def test_a_gain_the_model_cannot_run_is_refused_whole_and_reported() -> None:
    core = _core()
    before = core.axis(0).config
    core.handle(CODEC.encode(SetVelGains(0, 0.1, math.nan)))
    assert core.axis(0).config == before
    ((entry, count),) = core.cansimple.counts.items()
    assert (entry.node_id, entry.message, count) == (0, "Set_Vel_Gains", 1)
    assert entry.reason.startswith("refused: vel_integrator_gain_nm_per_rad")


def test_clear_errors_identify_is_stored_and_shown() -> None:
    core = _core()
    core.handle(Frame(0x038, b"\x01"))  # can_enumerate.py's identify, DLC 1
    assert core.cansimple.identify() == {"0": False, "1": True}
    assert cansimple_summary(core) == ", identify: node 1"
    core.handle(Frame(0x038, b"\x00"))
    assert core.cansimple.identify() == {"0": False, "1": False}
    assert cansimple_summary(core) == ""


def test_ignored_frames_are_reported_once_with_their_reason(tmp_path: Path) -> None:
    core = _core()
    lines: list[str] = []
    core.cansimple.on_first = lines.append
    dfu = "refused: a drive without a bootloader cannot enter DFU mode"
    frames = [
        CODEC.encode(Reboot(0, RebootAction.ENTER_DFU_MODE)),
        CODEC.encode(Reboot(0, RebootAction.ENTER_DFU_MODE)),  # the same kind: counted
        Frame(0x004, struct.pack("<BHB", 0, 9999, 0)),  # RxSdo read of no endpoint
        Frame(0x01F, b""),  # Enter_DFU_Mode
        Frame(0x005, b"", is_remote=True, dlc=8),  # a TxSdo request
        Frame(0x001, bytes(8)),  # someone else's heartbeat with node 0's id
        Frame(0x7E0, b"", is_remote=True),  # Get_Version to node 0x3F
        Frame(0x0A7, struct.pack("<I", 8)),  # node 5: not ours, not reported
    ]
    for frame in frames:
        assert core.handle(frame) == []
    got = {(e.node_id, e.message, e.reason): n for e, n in core.cansimple.counts.items()}
    assert got == {
        (0, "Reboot", dfu): 2,
        (0, "RxSdo", "no reply: no endpoint has ID 9999"): 1,
        (0, "Enter_DFU_Mode", dfu): 1,
        (0, "TxSdo request", "a TxSdo answers an RxSdo, it is not requested"): 1,
        (0, "Heartbeat", DRIVE_ONLY): 1,
        (0x3F, "Get_Version request", BROADCAST): 1,
    }
    assert len(lines) == len(got)  # one line per kind, at its first occurrence
    assert lines[0] == (
        f"canarm-drive: node 0 ignores Reboot ({dfu}); the summary counts any further ones"
    )
    assert core.axis(0).status.axis_state == AxisState.IDLE  # node 5's Set_Axis_State
    assert f"node 0 Reboot ({dfu}) x2" in cansimple_summary(core)
    # emulator.json: the list with counts, in order of first occurrence
    runner = SimpleNamespace(send_errors=0, overruns=0, lost_periods=0, keepalive=None)
    path = tmp_path / "emulator.json"
    write_summary(path, "stopped", "ideal", TimeMode.LOCKSTEP, core, runner)  # type: ignore[arg-type]
    summary = json.loads(path.read_text())
    assert summary["ignored"][0] == {
        "node": 0,
        "message": "Reboot",
        "reason": dfu,
        "count": 2,
    }
    assert len(summary["ignored"]) == len(got) and summary["identify"] == {"0": False, "1": False}


def test_ignored_commands_still_count_for_the_lockstep_step() -> None:
    """The host counts every command frame it sends into Sim_Step's n_commands."""
    core = _core()
    core.handle(CODEC.encode(Reboot(0, RebootAction.ENTER_DFU_MODE)))  # refused
    core.handle(CODEC.encode(SetTrajVelLimit(1, 1.0)))
    core.handle(Frame(0x001, bytes(8)))  # a drive's message: no command
    out = _decoded(core.handle(CODEC.encode(SimStep(1, 1000, 2))))
    assert isinstance(out[-1], SimStepDone) and out[-1].status == SimStatus.OK
    assert core.host_frames == 3  # two commands and the step
