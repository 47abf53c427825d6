"""The drive's SDO endpoints (drive_emulator.endpoints): every AxisConfig value reachable by its
ODrive name and ID, in ODrive's units; refusals; flat_endpoints.json against ODrive's published
Micro X4 0.6.10 file; saved configurations (drive_emulator.persist); serial numbers.

``tests/data/odrive-micro-0.6.10-flat_endpoints-excerpt.json`` is the real file's top level and
its entries (verbatim) for the names the emulator serves, taken from github
SlimeVR/SlimeVR-Testing-Gyro ``apps/gyro-server/flat_endpoints.json`` @ 72cb28b04eb0.
"""

from __future__ import annotations

import dataclasses
import json
import math
import struct
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from drive_emulator import endpoints as ep
from drive_emulator import load_scenario
from drive_emulator.endpoint_table import CANARM_ID_BASE, CONFIG, FUNCTION, STATE, TABLE
from drive_emulator.identity import (
    DriveIdentity,
    derived_serial_number,
    drive_identity,
    firmware_identity,
)
from drive_emulator.persist import (
    ConfigFileError,
    config_path,
    erase_configuration,
    load_saved_drives,
    power_on,
    save_configuration,
)
from firmware_model import Axis, AxisConfig, AxisError, AxisState, SensorInputs

ROOT = Path(__file__).resolve().parents[1]
REAL = json.loads(
    (ROOT / "tests/data/odrive-micro-0.6.10-flat_endpoints-excerpt.json").read_text("utf-8")
)
TURN = 2.0 * math.pi
DT = 1.0 / 8000.0  # the emulator's substep: the default estimator bandwidth needs dt < 1/2000 s
IDENTITY = DriveIdentity(0x123456789ABC, (0, 6, 11), (6, 2, 0))
NEWER_FIELDS = {  # the trajectory, inertia and calibration fields, by their endpoints
    "trap_vel_limit_rad_s": "axis0.trap_traj.config.vel_limit",
    "trap_accel_limit_rad_s2": "axis0.trap_traj.config.accel_limit",
    "trap_decel_limit_rad_s2": "axis0.trap_traj.config.decel_limit",
    "inertia_nm_s2_per_rad": "axis0.controller.config.inertia",
    "requires_calibration": "axis0.config.canarm.requires_calibration",
    "startup_motor_calibration": "axis0.config.startup_motor_calibration",
    "startup_encoder_offset_calibration": "axis0.config.startup_encoder_offset_calibration",
    "motor_calibration_duration_s": "axis0.config.canarm.motor_calibration_duration",
    "encoder_offset_calibration_duration_s": (
        "axis0.config.canarm.encoder_offset_calibration_duration"
    ),
}


def _drive(config: AxisConfig | None = None, node_id: int = 1) -> ep.DriveRecord:
    return ep.DriveRecord(Axis(config), ep.CanSettings(node_id), IDENTITY)


def _id(name: str) -> int:
    return ep.by_name(name).id


def _read(drive: ep.DriveRecord, name: str) -> Any:
    kind, raw = ep.read(drive, _id(name))
    fmt = {"float": "<f", "bool": "<?", "uint8": "<B", "uint32": "<I", "uint64": "<Q"}[kind]
    return struct.unpack(fmt, raw)[0]


def _write(drive: ep.DriveRecord, name: str, value: Any) -> ep.FunctionCall | None:
    endpoint = ep.by_name(name)
    fmt = {"float": "<f", "bool": "<B", "uint8": "<B", "uint32": "<I"}.get(endpoint.type, "")
    return ep.write(drive, endpoint.id, struct.pack(fmt, value) if fmt else b"")


def _f32(x: float) -> float:
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


# --- the table ------------------------------------------------------------------------------


def test_every_axisconfig_field_has_an_endpoint() -> None:
    served = {f for e in TABLE for f in e.fields}
    missing = [f.name for f in dataclasses.fields(AxisConfig) if f.name not in served]
    assert not missing, f"AxisConfig fields with no endpoint: {missing}"
    for f in dataclasses.fields(AxisConfig):  # and the model serves it (not filtered out)
        assert any(f.name in e.fields for e in ep.available_endpoints()), f.name


def test_the_newer_fields_have_their_endpoints() -> None:
    for field, name in NEWER_FIELDS.items():
        (endpoint,) = [e for e in TABLE if e.name == name]
        assert endpoint.fields == (field,)
        assert endpoint in ep.available_endpoints()


def test_ids_and_names_are_unique_and_canarm_ids_are_outside_odrives() -> None:
    assert len({e.id for e in TABLE}) == len(TABLE)
    assert len({e.name for e in TABLE}) == len(TABLE)
    real_max = max(v["id"] for v in REAL["endpoints"].values())
    for e in TABLE:
        if e.name.startswith("axis0.config.canarm."):
            assert e.canarm and e.id >= CANARM_ID_BASE > real_max
        else:
            assert not e.canarm
            assert REAL["endpoints"][e.name]["id"] == e.id, e.name
            assert REAL["endpoints"][e.name]["type"] == e.type, e.name


# --- reads and writes ----------------------------------------------------------------------

ROUND_TRIP = {  # a valid value for every configuration endpoint, in ODrive's units
    "axis0.config.motor.torque_constant": 0.123,
    "axis0.config.motor.current_soft_max": 7.3,
    "axis0.config.motor.current_hard_max": 25.1,
    "axis0.config.torque_soft_max": 3.3,
    "axis0.config.torque_soft_min": -2.7,
    "axis0.config.motor.current_control_bandwidth": 1500.5,
    "inc_encoder0.config.cpr": 4096,
    "axis0.config.encoder_bandwidth": 750.3,
    "axis0.controller.config.control_mode": 2,
    "axis0.controller.config.input_mode": 2,
    "axis0.controller.config.pos_gain": 33.3,
    "axis0.controller.config.vel_gain": 0.21,
    "axis0.controller.config.vel_integrator_gain": 0.45,
    "axis0.controller.config.vel_integrator_limit": 0.75,
    "axis0.controller.config.vel_limit": 5.5,
    "axis0.controller.config.vel_limit_tolerance": 1.5,
    "axis0.controller.config.enable_torque_mode_vel_limit": False,
    "axis0.controller.config.vel_ramp_rate": 12.5,
    "axis0.controller.config.torque_ramp_rate": 0.7,
    "axis0.controller.config.input_filter_bandwidth": 15.1,
    "axis0.controller.config.inertia": 0.0031,
    "axis0.trap_traj.config.vel_limit": 1.7,
    "axis0.trap_traj.config.accel_limit": 4.4,
    "axis0.trap_traj.config.decel_limit": 3.9,
    "axis0.config.enable_watchdog": True,
    "axis0.config.watchdog_timeout": 0.25,
    "axis0.config.startup_closed_loop_control": True,
    "axis0.config.canarm.bus_voltage": 24.5,
    "axis0.config.canarm.absurd_torque": 50.1,
    "axis0.config.canarm.pos_min": -1.3,
    "axis0.config.canarm.pos_max": 2.6,
    "axis0.config.canarm.requires_calibration": True,
    "axis0.config.startup_motor_calibration": True,
    "axis0.config.startup_encoder_offset_calibration": True,
    "axis0.config.canarm.motor_calibration_duration": 1.5,
    "axis0.config.canarm.encoder_offset_calibration_duration": 6.25,
    "axis0.config.can.node_id": 17,
    "axis0.config.can.input_vel_scale": 1000,
    "axis0.config.can.input_torque_scale": 1000,
    **{
        f"axis0.config.can.{m}_msg_rate_ms": 7 + i
        for i, m in enumerate(
            (
                "version",
                "heartbeat",
                "encoder",
                "iq",
                "error",
                "temperature",
                "bus_voltage",
                "torques",
                "powers",
            )
        )
    },
}


@pytest.mark.parametrize("name", [e.name for e in ep.available_endpoints() if e.kind == CONFIG])
def test_every_configuration_endpoint_reads_back_what_was_written(name: str) -> None:
    value = ROUND_TRIP[name]
    drive = _drive()
    before = _read(drive, name)
    if "input_" not in name:  # the fixed scales (1000) aside, the value changes
        assert before != (_f32(value) if isinstance(value, float) else value)
    assert _write(drive, name, value) is None
    assert _read(drive, name) == (_f32(value) if isinstance(value, float) else value)


def test_writes_convert_odrive_units_to_si() -> None:
    drive = _drive()
    _write(drive, "axis0.controller.config.vel_limit", 2.0)  # turn/s
    _write(drive, "axis0.controller.config.vel_gain", 0.5)  # Nm/(turn/s)
    _write(drive, "axis0.controller.config.vel_integrator_gain", 2.0)  # Nm/turn
    _write(drive, "axis0.controller.config.vel_ramp_rate", 0.25)  # turn/s^2
    _write(drive, "axis0.config.canarm.pos_min", -0.25)  # turn
    _write(drive, "axis0.config.motor.torque_constant", 0.5)  # Nm/A: no conversion
    cfg = drive.axis.config
    assert cfg.vel_limit_rad_s == 4.0 * math.pi == drive.axis.status.vel_limit_rad_s
    assert cfg.vel_gain_nm_s_per_rad == pytest.approx(0.0795774715459477, rel=1e-15)  # 0.5/2pi
    assert cfg.vel_integrator_gain_nm_per_rad == pytest.approx(0.3183098861837907, rel=1e-15)
    assert cfg.vel_ramp_rate_rad_s2 == math.pi / 2.0
    assert cfg.pos_min_rad == -math.pi / 2.0
    assert cfg.torque_constant_nm_per_a == 0.5


def test_reads_convert_si_to_odrive_units() -> None:
    drive = _drive()  # AxisConfig's defaults are ODrive's, in SI
    assert _read(drive, "axis0.controller.config.vel_gain") == _f32(1.0 / 6.0)
    assert _read(drive, "axis0.controller.config.vel_integrator_gain") == _f32(1.0 / 3.0)
    assert _read(drive, "axis0.controller.config.vel_limit") == 2.0
    assert _read(drive, "axis0.controller.config.vel_ramp_rate") == 1.0
    assert _read(drive, "axis0.config.motor.current_hard_max") == 18.0  # 10 A + 8 A margin
    assert _read(drive, "axis0.config.torque_soft_min") == -math.inf
    assert _read(drive, "axis0.config.canarm.absurd_torque") == 0.0  # derived
    for k in range(400):  # the estimator tracks a shaft turning at 3 rad/s (while idle too)
        drive.axis.step(SensorInputs(shaft_angle_rad=3.0 * k * DT), DT)
    status = drive.axis.status
    assert status.pos_estimate_rad > 0.1 and status.vel_estimate_rad_s > 2.0
    assert _read(drive, "axis0.pos_estimate") == _f32(status.pos_estimate_rad / TURN)
    assert _read(drive, "axis0.vel_estimate") == _f32(status.vel_estimate_rad_s / TURN)
    assert _read(drive, "axis0.current_state") == AxisState.IDLE
    assert _read(drive, "axis0.controller.effective_torque_setpoint") == _f32(
        status.torque_target_nm
    )
    assert _read(drive, "vbus_voltage") == 48.0
    assert _read(drive, "serial_number") == 0x123456789ABC
    assert [_read(drive, f"fw_version_{p}") for p in ("major", "minor", "revision")] == [0, 6, 11]
    assert [_read(drive, f"hw_version_{p}") for p in ("major", "minor", "variant")] == [6, 2, 0]


def test_the_current_limits_keep_odrives_meaning() -> None:
    drive = _drive()
    _write(drive, "axis0.config.motor.current_soft_max", 4.0)  # the hard max stays at 18 A
    assert drive.axis.config.current_limit_a == 4.0
    assert drive.axis.config.current_limit_margin_a == 14.0
    assert _read(drive, "axis0.config.motor.current_hard_max") == 18.0
    drive.axis.set_limits(3.0 * TURN, 2.5)  # Set_Limits writes ODrive's configuration too
    assert _read(drive, "axis0.controller.config.vel_limit") == 3.0
    assert _read(drive, "axis0.config.motor.current_soft_max") == 2.5
    assert _read(drive, "axis0.config.motor.current_hard_max") == 16.5  # the model trips there
    _write(drive, "axis0.config.torque_soft_min", -2.0)  # the model's limit is symmetric
    assert _read(drive, "axis0.config.torque_soft_max") == 2.0


def test_requested_state_and_functions() -> None:
    drive = _drive()
    drive.axis.step(SensorInputs(shaft_angle_rad=0.0), DT)
    _write(drive, "axis0.requested_state", int(AxisState.CLOSED_LOOP_CONTROL))
    assert drive.axis.status.axis_state == AxisState.CLOSED_LOOP_CONTROL
    assert _read(drive, "axis0.requested_state") == 0  # taken up at once
    drive.axis.estop()
    assert _read(drive, "axis0.disarm_reason") == AxisError.ESTOP_REQUESTED
    call = _write(drive, "clear_errors", None)
    assert call == ep.FunctionCall("clear_errors", caller_acts=False)
    assert _read(drive, "axis0.disarm_reason") == 0
    save = _write(drive, "save_configuration", None)
    assert save is not None and save.caller_acts
    assert (save.outputs(True), save.outputs(False)) == (b"\x01", b"\x00")
    for name in ("erase_configuration", "reboot"):
        call = _write(drive, name, None)
        assert call is not None and call.caller_acts and call.outputs() == b""
    dfu = _write(drive, "enter_dfu_mode2", None)
    assert dfu is not None and not dfu.caller_acts and dfu.outputs() == b"\x00"  # ok = false


def test_a_function_with_an_input_reads_its_argument_after_byte_3() -> None:
    drive = _drive()
    endpoint = ep.by_name("get_adc_voltage")
    assert (endpoint.id, endpoint.inputs, endpoint.outputs) == (
        603,
        (("gpio", "uint32"),),
        (("voltage", "float"),),
    )
    for gpio in range(ep.GPIO_COUNT):  # the board's GPIOs: nothing wired, 0 V
        call = ep.write(drive, 603, struct.pack("<I", gpio))
        assert call == ep.FunctionCall("get_adc_voltage", False, (gpio,), struct.pack("<f", 0.0))
        assert call.outputs() == bytes(4)
    for gpio in (ep.GPIO_COUNT, 1000, 2**32 - 1):  # no such GPIO: NaN
        call = ep.write(drive, 603, struct.pack("<I", gpio))
        assert call is not None and call.arguments == (gpio,)
        assert math.isnan(struct.unpack("<f", call.outputs())[0])
    with pytest.raises(ep.EndpointValueError, match="get_adc_voltage takes 4 byte"):
        ep.write(drive, 603, b"\x01\x00")


def test_a_function_takes_one_id_per_input_and_output() -> None:
    """As in ODrive's file: a function's inputs and outputs take the IDs after its own, so
    the next endpoint's ID is at least ``id + 1 + len(inputs) + len(outputs)``."""
    served = ep.available_endpoints()
    for this, after in zip(served, served[1:], strict=False):
        if this.kind == FUNCTION:
            assert after.id >= this.id + 1 + len(this.inputs) + len(this.outputs), this.name
    real = sorted(REAL["endpoints"].items(), key=lambda kv: kv[1]["id"])
    for (_, entry), (_, following) in zip(real, real[1:], strict=False):
        if entry["type"] == "function":
            assert following["id"] >= entry["id"] + 1 + len(entry["inputs"]) + len(entry["outputs"])


def test_the_integrator_limit_is_odrives_in_nm() -> None:
    drive = _drive()
    assert _read(drive, "axis0.controller.config.vel_integrator_limit") == math.inf  # default
    _write(drive, "axis0.controller.config.vel_integrator_limit", 1.234)  # Nm: no conversion
    assert drive.axis.config.vel_integrator_limit_nm == _f32(1.234)
    with pytest.raises(ep.EndpointValueError, match="vel_integrator_limit must be >= 0"):
        _write(drive, "axis0.controller.config.vel_integrator_limit", -1.0)


def test_extra_bytes_are_padding() -> None:
    drive = _drive()
    ep.write(drive, _id("axis0.config.enable_watchdog"), b"\x01\x00\x00\x00")  # DLC-8 frame
    assert drive.axis.config.enable_watchdog is True


@pytest.mark.parametrize(
    ("name", "data", "error", "words"),
    [
        ("axis0.pos_estimate", struct.pack("<f", 1.0), ep.EndpointAccessError, "read-only"),
        ("vbus_voltage", struct.pack("<f", 1.0), ep.EndpointAccessError, "read-only"),
        ("serial_number", bytes(8), ep.EndpointAccessError, "read-only"),
        ("axis0.controller.config.vel_gain", b"\x00\x00", ep.EndpointValueError, "4 byte"),
        ("axis0.config.enable_watchdog", b"\x02", ep.EndpointValueError, "0 or 1"),
        (
            "axis0.controller.config.vel_gain",
            struct.pack("<f", -1.0),
            ep.EndpointValueError,
            "vel_gain must be >= 0",
        ),
        (
            "axis0.controller.config.vel_limit",
            struct.pack("<f", math.nan),
            ep.EndpointValueError,
            "vel_limit must be >= 0",
        ),
        ("axis0.controller.config.control_mode", b"\x00", ep.EndpointValueError, "not emulated"),
        (
            "axis0.config.motor.current_soft_max",
            struct.pack("<f", 30.0),
            ep.EndpointValueError,
            "current_hard_max",
        ),
        (
            "axis0.config.motor.current_hard_max",
            struct.pack("<f", 5.0),
            ep.EndpointValueError,
            "current_hard_max = 5.0 refused: axis0.config.motor.current_hard_max must be >= 0",
        ),
        ("axis0.config.can.node_id", struct.pack("<I", 64), ep.EndpointValueError, "0..63"),
        (
            "axis0.config.can.input_vel_scale",
            struct.pack("<I", 500),
            ep.EndpointValueError,
            "only 1000",
        ),
    ],
)
def test_refused_writes_change_nothing(
    name: str, data: bytes, error: type[ep.EndpointError], words: str
) -> None:
    drive = _drive()
    before = (drive.axis.config, drive.can, drive.axis.config_version)
    with pytest.raises(error) as caught:
        ep.write(drive, _id(name), data)
    assert name in str(caught.value) and words in str(caught.value), str(caught.value)
    assert (drive.axis.config, drive.can, drive.axis.config_version) == before


def test_the_encoder_changes_only_while_not_armed() -> None:
    drive = _drive()
    drive.axis.step(SensorInputs(shaft_angle_rad=0.0), DT)
    drive.axis.request_state(AxisState.CLOSED_LOOP_CONTROL)
    with pytest.raises(ep.EndpointValueError, match="while the axis is not armed"):
        _write(drive, "inc_encoder0.config.cpr", 4096)
    assert drive.axis.config.encoder_cpr == 65536


def test_unknown_ids_and_function_reads_are_refused() -> None:
    drive = _drive()
    for endpoint_id in (0, 3, 607, 999, 9999):  # 607: save_configuration's output slot
        with pytest.raises(ep.UnknownEndpointError, match=f"ID {endpoint_id}"):
            ep.read(drive, endpoint_id)
        with pytest.raises(ep.UnknownEndpointError):
            ep.write(drive, endpoint_id, bytes(4))
    with pytest.raises(ep.EndpointAccessError, match="is a function"):
        ep.read(drive, _id("save_configuration"))


# --- flat_endpoints.json --------------------------------------------------------------------


def test_flat_endpoints_has_the_real_files_structure() -> None:
    text = ep.flat_endpoints_text(IDENTITY)
    document = json.loads(text)
    assert json.dumps(document, indent=4) == text  # laid out as ODrive's file is
    assert list(document) == list(REAL) == ["fw_version", "hw_version", "crc", "endpoints"]
    assert (document["fw_version"], document["hw_version"]) == ("0.6.11", "6.2.0")
    assert isinstance(document["crc"], int) and 0 <= document["crc"] <= 0xFFFF
    entries = document["endpoints"]
    ids = [entry["id"] for entry in entries.values()]
    assert ids == sorted(ids)
    real_types = {entry["type"] for entry in REAL["endpoints"].values()}
    for name, entry in entries.items():
        keys = (
            ["id", "type", "inputs", "outputs"] if entry["type"] == "function" else ["id", "type"]
        )
        assert list(entry) == keys, name
        assert entry["type"] in real_types, name
        if name in REAL["endpoints"]:
            assert entry == REAL["endpoints"][name], name
        else:
            assert name.startswith("axis0.config.canarm.") and entry["id"] >= CANARM_ID_BASE
    kinds = {e.kind for e in ep.available_endpoints()}
    assert kinds == {CONFIG, STATE, FUNCTION}


def test_the_docs_list_every_configuration_endpoint() -> None:
    text = (ROOT / "docs/endpoints.md").read_text("utf-8")
    for endpoint in TABLE:
        if endpoint.kind == CONFIG:
            assert f"| `{endpoint.name}` | {endpoint.id} | {endpoint.type} |" in text, endpoint.name
        elif not endpoint.name.startswith(("hw_version_", "fw_version_")):  # rows of parts
            assert f"`{endpoint.name}`" in text and str(endpoint.id) in text, endpoint.name


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "drive_emulator", *args],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
        stdin=subprocess.DEVNULL,
    )


def test_cli_writes_flat_endpoints(tmp_path: Path) -> None:
    out = tmp_path / "flat_endpoints.json"
    res = _run("--scenario", "default", "--write-endpoints", str(out))
    assert res.returncode == 0, res.stderr
    assert res.stderr.splitlines() == [f"canarm-drive: wrote {out} (fw 0.6.11, hw 6.2.0)"]
    world = load_scenario("default")
    assert out.read_text("utf-8") == ep.flat_endpoints_text(firmware_identity(world))


@pytest.mark.parametrize("where", ["missing/dir/f.json", "."])
def test_cli_refuses_a_bad_endpoints_path(tmp_path: Path, where: str) -> None:
    res = _run("--write-endpoints", str(tmp_path / where))
    assert res.returncode == 2, res.stderr
    (line,) = res.stderr.splitlines()
    assert line.startswith("canarm-drive: error: ") and "--write-endpoints" in line, line


# --- saved configurations -----------------------------------------------------------------


def test_save_load_erase_round_trip(tmp_path: Path) -> None:
    world = load_scenario("default")
    identity = drive_identity(world, 1)
    spec = world.drives[1]
    drive = ep.DriveRecord(Axis(spec.firmware), ep.CanSettings(spec.node_id), identity)
    _write(drive, "axis0.controller.config.vel_gain", 0.21)
    _write(drive, "axis0.config.can.node_id", 9)
    _write(drive, "axis0.config.can.heartbeat_msg_rate_ms", 50)
    path = save_configuration(tmp_path, drive)
    assert path == tmp_path / f"{identity.serial_number:012X}.json"
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary left
    loaded_world, loaded = load_saved_drives(world, tmp_path)
    (entry,) = loaded
    assert (entry.index, entry.path, entry.can.heartbeat_msg_rate_ms) == (1, path, 50)
    assert entry.describe().endswith(f"configuration loaded from {path}, node 9")
    new = loaded_world.drives[1]
    assert new.node_id == 9 and loaded_world.drives[0] == world.drives[0]
    assert new.firmware == dataclasses.replace(
        spec.firmware, vel_gain_nm_s_per_rad=_f32(0.21) / TURN
    )  # unchanged values load back bit for bit
    assert power_on(spec, identity.serial_number, tmp_path) == (new, entry.can, path)  # reboot
    assert erase_configuration(tmp_path, identity.serial_number) is True
    assert power_on(spec, identity.serial_number, tmp_path) == (spec, ep.CanSettings(1), None)
    assert erase_configuration(tmp_path, identity.serial_number) is False
    assert load_saved_drives(world, tmp_path) == (world, ())


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("{not json", "not valid JSON"),
        ('{"format": "other"}', "not a saved drive configuration"),
        ('CONFIG:{"axis0.controller.config.vel_gain": "fast"}', "vel_gain must be a float"),
        ('CONFIG:{"axis0.controller.config.vel_gain": -1}', "vel_gain must be >= 0"),
        ('CONFIG:{"axis0.nonsense": 1}', "no endpoint named 'axis0.nonsense'"),
        ('CONFIG:{"axis0.pos_estimate": 1.0}', "no configuration value"),
        ('CONFIG:{"axis0.config.can.node_id": 0}', "node ID 0 is another drive's too"),
    ],
)
def test_a_bad_saved_file_is_one_error_naming_it(tmp_path: Path, text: str, words: str) -> None:
    world = load_scenario("default")
    serial = drive_identity(world, 1).serial_number
    path = config_path(tmp_path, serial)
    if text.startswith("CONFIG:"):
        text = json.dumps(
            {
                "format": "canarm-drive-configuration/1",
                "serial_number": f"{serial:012X}",
                "config": json.loads(text.removeprefix("CONFIG:")),
            }
        )
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigFileError) as caught:
        load_saved_drives(world, tmp_path)
    message = str(caught.value)
    assert message.startswith(f"{path}: ") and words in message and "\n" not in message
    res = _run("--scenario", "default", "--config-dir", str(tmp_path), "--idle-timeout", "0")
    assert res.returncode == 2, res.stderr
    assert res.stderr.splitlines() == [f"canarm-drive: error: --config-dir: {message}"]


def test_the_emulator_loads_a_saved_configuration_at_start(tmp_path: Path) -> None:
    world = load_scenario("default")
    identity = drive_identity(world, 0)
    spec = world.drives[0]
    drive = ep.DriveRecord(Axis(spec.firmware), ep.CanSettings(spec.node_id), identity)
    _write(drive, "axis0.controller.config.pos_gain", 12.0)
    path = save_configuration(tmp_path, drive)
    res = _run(
        "--scenario",
        "default",
        "--config-dir",
        str(tmp_path),
        "--idle-timeout",
        "0",
        "--interface",
        "virtual",
        "--channel",
        f"test-endpoints-{tmp_path.name}",
        "--no-bus-check",
    )
    assert res.returncode == 0, res.stderr
    line = (
        f"canarm-drive: drive 0 (serial {identity.serial_number:012X}): configuration loaded "
        f"from {path}, node {spec.node_id}"
    )
    assert line in res.stderr.splitlines(), res.stderr


# --- serial numbers -------------------------------------------------------------------------


def test_serial_numbers_are_stable_48_bit_and_distinct() -> None:
    assert derived_serial_number("default", 0, 0) == 0x7B062CEB51EE  # files are named by it
    world = load_scenario("default")
    serials = [drive_identity(world, i).serial_number for i in range(len(world.drives))]
    assert serials == [0x7CD7909AD50A, 0xB022AC6BE928]
    assert serials == [derived_serial_number(world.name, world.seed, i) for i in (0, 1)]
    renumbered = dataclasses.replace(
        world, drives=tuple(dataclasses.replace(d, node_id=d.node_id + 20) for d in world.drives)
    )
    assert drive_identity(renumbered, 0).serial_number == serials[0]  # node IDs do not count
    assert derived_serial_number(world.name, world.seed + 1, 0) != serials[0]
    assert all(0 < s < 1 << 48 for s in serials)


def test_a_scenario_drive_may_set_its_identity() -> None:
    drive = SimpleNamespace(serial_number=0x3875346E3539, fw_version="0.6.10", hw_version="4.4.58")
    world: Any = SimpleNamespace(name="x", seed=0, drives=(drive,))
    identity = drive_identity(world, 0)
    assert identity == DriveIdentity(0x3875346E3539, (0, 6, 10), (4, 4, 58))
    document = ep.flat_endpoints(identity)
    assert (document["fw_version"], document["hw_version"]) == ("0.6.10", "4.4.58")
    for bad in ({"serial_number": 1 << 48}, {"fw_version": "0.6"}, {"hw_version": "4.x.1"}):
        world = SimpleNamespace(name="x", seed=0, drives=(SimpleNamespace(**bad),))
        with pytest.raises(ValueError):
            drive_identity(world, 0)


@pytest.mark.parametrize("volts", [2.4e-41, 0.05, 2.0e4])
def test_a_write_outside_the_scenario_range_is_refused_and_changes_nothing(volts: float) -> None:
    """The frame fuzzer's find: a bus voltage of 2.4e-41 V (a float32 denormal) made the bus
    current it reports overflow float32. A scenario may give 0.1..1e4 V; SDO the same."""
    drive = _drive()
    name = "axis0.config.canarm.bus_voltage"
    before = (drive.axis.config, drive.axis.config_version)
    with pytest.raises(ep.EndpointValueError, match=r"must be in 0\.1\.\.10000 V"):
        _write(drive, name, volts)
    assert (drive.axis.config, drive.axis.config_version) == before
    _write(drive, name, 24.0)  # inside: taken
    assert drive.axis.config.bus_voltage_v == 24.0
