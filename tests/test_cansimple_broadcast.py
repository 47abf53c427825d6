"""Node 0x3F and the drives behind it: broadcast commands (ODrive 0.6.9+ receives node 0x3F
as its own), the heartbeat's Axis_Error (active errors | disarm reason), the
``odrive-factory`` scenario's two unaddressed drives assigned by serial number, and the
versions a written ``flat_endpoints.json`` states against Get_Version.

Frames are built with struct as ODrive's own scripts build them (ODriveResources
``can_enumerate.py``, ``can_param_access.py``), so the tests read as the wire does.
"""

from __future__ import annotations

import dataclasses
import json
import struct
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import pytest

from dbc import Codec, Frame, Heartbeat, SimStep, SimStepDone, ids
from drive_emulator import EmulatorCore, ScenarioError, TimeMode, load_scenario
from drive_emulator.cansimple import BROADCAST
from drive_emulator.scenario import Scenario
from drive_emulator.slots import telemetry_frame
from firmware_model import AxisError, AxisState

CODEC = Codec()
ROOT = Path(__file__).resolve().parents[1]
BROADCAST_NODE = 0x3F
CLOSED_LOOP = int(AxisState.CLOSED_LOOP_CONTROL)
IDLE = int(AxisState.IDLE)
ESTOP = int(AxisError.ESTOP_REQUESTED)
VEL_LIMIT = 388  # axis0.controller.config.vel_limit (ODrive Micro 0.6.10's ID)
FACTORY_SERIALS = (0x3934357A3231, 0x3934357A3232)


def _id(node: int, cmd: int) -> int:
    return node << 5 | cmd


def _core(world: Scenario | str = "ideal", mode: str = TimeMode.LOCKSTEP) -> EmulatorCore:
    scenario = load_scenario(world) if isinstance(world, str) else world
    return EmulatorCore(scenario, CODEC, mode)


def _heartbeat(core: EmulatorCore, node: int) -> tuple[int, int]:
    (frame,) = core.handle(Frame(_id(node, 0x01), b"", is_remote=True, dlc=8))
    errors, state, _, _, _ = struct.unpack("<IBBBB", frame.data)
    return errors, state


def _arm_velocity(core: EmulatorCore, node: int) -> None:
    core.handle(Frame(_id(node, 0x0B), struct.pack("<II", 2, 1)))  # velocity, passthrough
    core.handle(Frame(_id(node, 0x07), struct.pack("<I", CLOSED_LOOP)))  # DLC 4


# --- broadcast commands ------------------------------------------------------------------


def test_broadcast_estop_disarms_every_drive_and_clear_errors_clears_them() -> None:
    core = _core()
    for node in (0, 1):
        _arm_velocity(core, node)
    assert [_heartbeat(core, n) for n in (0, 1)] == [(0, CLOSED_LOOP)] * 2
    assert core.handle(Frame(0x7E2, b"")) == []  # Estop to 0x3F, DLC 0
    assert [_heartbeat(core, n) for n in (0, 1)] == [(ESTOP, IDLE)] * 2
    assert [e.node_id for e in core.disarms] == [0, 1]
    core.handle(Frame(0x7F8, b"\x00"))  # Clear_Errors to 0x3F (can_enumerate.py)
    assert [_heartbeat(core, n) for n in (0, 1)] == [(0, IDLE)] * 2
    assert not core.cansimple.counts


def test_broadcast_set_axis_state_and_setpoints_reach_every_drive() -> None:
    core = _core()
    core.handle(Frame(0x7EB, struct.pack("<II", 2, 1)))  # Set_Controller_Mode to 0x3F
    core.handle(Frame(0x7E7, struct.pack("<I", CLOSED_LOOP)))  # Set_Axis_State to 0x3F
    assert [_heartbeat(core, n)[1] for n in (0, 1)] == [CLOSED_LOOP] * 2
    core.handle(Frame(0x7ED, struct.pack("<ff", 0.5, 0.0)))  # Set_Input_Vel 0.5 turn/s
    assert [core.axis(n).status.axis_state for n in (0, 1)] == [CLOSED_LOOP] * 2
    # a broadcast is not one of the step's commands: a Sim_Step counting none runs
    (done,) = [
        m
        for f in core.handle(CODEC.encode(SimStep(1, 1000, 0)))
        if isinstance(m := CODEC.decode(f), SimStepDone)
    ]
    assert done.status == 0
    core.handle(Frame(0x7E7, struct.pack("<I", IDLE)))
    assert [_heartbeat(core, n)[1] for n in (0, 1)] == [IDLE] * 2


def test_broadcast_sdo_read_is_answered_by_every_drive() -> None:
    core = _core()
    core.handle(Frame(0x00F, struct.pack("<ff", 1.5, 10.0)))  # node 0's Set_Limits
    replies = core.handle(Frame(0x7E4, struct.pack("<BHB", 0, VEL_LIMIT, 0)))  # DLC 4
    got = {f.arbitration_id: struct.unpack_from("<BHBf", f.data) for f in replies}
    assert set(got) == {0x005, 0x025}
    assert got[0x005] == (0, VEL_LIMIT, 0, 1.5)
    assert got[0x025][1] == VEL_LIMIT and got[0x025][3] != 1.5


def test_a_request_to_0x3f_other_than_address_is_reported() -> None:
    core = _core()
    assert core.handle(Frame(0x7E0, b"", is_remote=True)) == []  # Get_Version to 0x3F
    assert [(e.node_id, e.message, e.reason) for e in core.cansimple.counts] == [
        (BROADCAST_NODE, "Get_Version request", BROADCAST)
    ]


# --- the heartbeat's Axis_Error --------------------------------------------------------------


def test_heartbeat_axis_error_is_active_errors_or_disarm_reason() -> None:
    """DBC ``CM_ SG_ 1``: Axis_Error = active_errors | disarm_reason. The firmware model
    latches its active errors, so a stand-in status shows a reason no longer active."""
    core = _core()
    slot = core.cansimple.by_node[0]
    status = dataclasses.replace(
        slot.axis.status,
        active_errors=AxisError.MISSING_INPUT,
        disarm_reason=AxisError.WATCHDOG_TIMER_EXPIRED,
    )
    slot.axis = SimpleNamespace(status=status)  # type: ignore[assignment]
    frame = telemetry_frame(CODEC, slot, ids.CMD_HEARTBEAT)
    assert frame is not None
    (errors,) = struct.unpack_from("<I", frame.data)
    assert errors == int(AxisError.MISSING_INPUT | AxisError.WATCHDOG_TIMER_EXPIRED)


def test_a_disarmed_drive_keeps_showing_its_reason_until_clear_errors() -> None:
    world = load_scenario("default")  # watchdogs on, 0.1 s
    core = _core(world)
    _arm_velocity(core, 0)
    frames = []
    for k in range(1, 5):  # no setpoint for 0.2 s
        frames += core.handle(CODEC.encode(SimStep(k, 50_000, 2 if k == 1 else 0)))
    beats = [m for f in frames if isinstance(m := CODEC.decode(f), Heartbeat) and m.node_id == 0]
    beats = beats[-1:]
    assert beats
    assert beats[0].axis_state == IDLE
    assert beats[0].axis_error & AxisError.WATCHDOG_TIMER_EXPIRED
    status = core.axis(0).status
    assert beats[0].axis_error == status.active_errors | status.disarm_reason
    assert _heartbeat(core, 0)[0] & int(AxisError.WATCHDOG_TIMER_EXPIRED)
    core.handle(Frame(0x018, b"\x00"))
    assert _heartbeat(core, 0) == (0, IDLE)


# --- odrive-factory: two unaddressed drives --------------------------------------------------


def _address(node_id: int, serial: int) -> Frame:
    """can_enumerate.py's assignment: to 0x3F, DLC 7, [node_id] + the serial's 6 bytes LE."""
    return Frame(0x7E6, bytes([node_id]) + serial.to_bytes(6, "little"))


def _discover(core: EmulatorCore) -> list[tuple[int, int]]:
    """can_enumerate.py's discovery (RTR on 0x7E6): each reply's (data[0], data[1:7])."""
    replies = core.handle(Frame(0x7E6, b"", is_remote=True, dlc=0))
    assert all(f.arbitration_id & 0x1F == 0x06 and len(f.data) == 8 for f in replies)
    return [(f.data[0], int.from_bytes(f.data[1:7], "little")) for f in replies]


def test_odrive_factory_is_odrives_defaults() -> None:
    world = load_scenario("odrive-factory")
    assert world.warnings == ()
    assert [d.node_id for d in world.drives] == [0x3F, 0x3F]
    assert tuple(d.serial_number for d in world.drives) == FACTORY_SERIALS
    assert (world.heartbeat_period_s, world.encoder_period_s) == (0.1, 0.01)
    core = _core(world)
    for drive in world.drives:
        fw = drive.firmware
        assert not fw.enable_watchdog
        assert fw.pos_gain_per_s == 20.0
        turn = 2.0 * 3.141592653589793
        assert fw.vel_gain_nm_s_per_rad * turn == pytest.approx(0.16, rel=1e-15)
        assert fw.vel_integrator_gain_nm_per_rad * turn == pytest.approx(0.32, rel=1e-15)
        assert fw.vel_ramp_rate_rad_s2 / turn == pytest.approx(10.0, rel=1e-15)
        assert fw.input_filter_bandwidth_rad_s == 20.0
    for slot in core.cansimple.slots:
        can = slot.record.can
        assert (can.heartbeat_msg_rate_ms, can.encoder_msg_rate_ms) == (100, 10)
        others = dataclasses.asdict(can)
        for name in ("heartbeat_msg_rate_ms", "encoder_msg_rate_ms", "node_id"):
            others.pop(name)
        assert all(v == 0 for k, v in others.items() if k.endswith("_msg_rate_ms"))


def test_odrive_factory_drives_are_silent_until_assigned_by_serial_number() -> None:
    core = _core("odrive-factory", TimeMode.REALTIME)
    assert core.node_ids == (0x3F, 0x3F)
    assert core.announce() == [] and core.advance(500_000) == []  # silent (CHL 0.6.9)
    assert _discover(core) == [(0x3F, FACTORY_SERIALS[0]), (0x3F, FACTORY_SERIALS[1])]
    core.handle(_address(3, FACTORY_SERIALS[1]))  # the second drive takes node 3
    assert core.node_ids == (0x3F, 3)
    sent = core.advance(1_000_000)
    standard = [f.arbitration_id for f in sent if not f.is_extended]
    assert standard.count(_id(3, 0x01)) == 10  # 100 ms heartbeats for 1 s
    assert standard.count(_id(3, 0x09)) == 100  # 10 ms encoder estimates
    assert {i >> 5 for i in standard} == {3}  # the other is still silent
    assert _discover(core) == [(0x3F, FACTORY_SERIALS[0]), (3, FACTORY_SERIALS[1])]
    core.handle(_address(4, FACTORY_SERIALS[0]))
    assert core.node_ids == (4, 3)
    assert {f.arbitration_id >> 5 for f in core.advance(200_000) if not f.is_extended} == {3, 4}
    assert not core.cansimple.counts
    # the summary keeps the two drives apart though they powered on with one node ID
    keys = ["63 sn 3934357A3231", "63 sn 3934357A3232"]
    assert list(core.drive_limits()) == keys and list(core.cansimple.identify()) == keys


def test_only_node_63_may_be_shared_and_serial_numbers_are_distinct(tmp_path: Path) -> None:
    text = (ROOT / "drive_emulator/scenarios/odrive-factory.toml").read_text("utf-8")
    shared = tmp_path / "shared.toml"
    shared.write_text(text.replace("node_id = 63", "node_id = 5"), "utf-8")
    with pytest.raises(ScenarioError, match=r"two drives share a node_id \(\[5, 5\]\)"):
        load_scenario(str(shared))
    twins = tmp_path / "twins.toml"
    twins.write_text(text.replace("0x3934357A3232", "0x3934357A3231"), "utf-8")
    with pytest.raises(ScenarioError, match="two drives share a serial_number"):
        load_scenario(str(twins))
    big = tmp_path / "big.toml"
    big.write_text(text.replace("0x3934357A3232", str(1 << 48)), "utf-8")
    with pytest.raises(ScenarioError, match=r"drive\[1\]\.serial_number"):
        load_scenario(str(big))


# --- flat_endpoints.json states the versions Get_Version reports --------------------------


def _scenario_with_versions(tmp_path: Path, fw: str, hw: str) -> Path:
    path = tmp_path / f"fw-{fw}.toml"
    path.write_text(
        f'base = "ideal"\n[[drive]]\nnode_id = 0\njoint = 1\nfw_version = "{fw}"\n'
        f'hw_version = "{hw}"\n[[drive]]\nnode_id = 1\njoint = 2\nfw_version = "{fw}"\n'
        f'hw_version = "{hw}"\n',
        "utf-8",
    )
    return path


@pytest.mark.parametrize(
    ("fw", "hw", "confirmed"),
    [("0.6.10", "4.4.58", False), ("0.6.11", "6.2.0", True), ("0.6.12", "5.2.0", True)],
)
def test_written_endpoints_state_what_get_version_reports(
    tmp_path: Path, fw: str, hw: str, confirmed: bool
) -> None:
    """ODrive's can_restore_config.py compares the file's fw_version and hw_version with
    Get_Version's bytes joined by '.', exactly; 0.6.11 confirms a WRITE, 0.6.10 does not."""
    scenario = _scenario_with_versions(tmp_path, fw, hw)
    out = tmp_path / "flat_endpoints.json"
    res = subprocess.run(
        [sys.executable, "-m", "drive_emulator", "--scenario", str(scenario)]
        + ["--write-endpoints", str(out)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
        stdin=subprocess.DEVNULL,
    )
    assert res.returncode == 0, res.stderr
    document = json.loads(out.read_text("utf-8"))
    core = _core(load_scenario(str(scenario)))
    for node in (0, 1):
        (frame,) = core.handle(Frame(_id(node, 0x00), b""))  # can_param_access.py: DLC 0
        _, hw_a, hw_b, hw_c, fw_a, fw_b, fw_c, _ = struct.unpack("<8B", frame.data)
        assert document["fw_version"] == f"{fw_a}.{fw_b}.{fw_c}"
        assert document["hw_version"] == f"{hw_a}.{hw_b}.{hw_c}"
        write = Frame(_id(node, 0x04), struct.pack("<BHBf", 1, VEL_LIMIT, 0, 1.25))
        replies = core.handle(write)
        assert len(replies) == int(confirmed)
        if confirmed:
            assert struct.unpack_from("<BHBf", replies[0].data) == (0, VEL_LIMIT, 0, 1.25)
