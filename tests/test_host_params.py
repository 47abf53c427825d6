"""The host's bring-up check of the drives' configuration by SDO (host/drives/params.py),
against the emulator: in-process on a virtual bus, and one spawned real-time canarm-drive."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from dbc import CMD_RX_SDO, CMD_TX_SDO, cmd_id_of
from dbc.endpoints import encode_write, float32, load_table
from dbc.transport.message import message_from_frame
from drive_emulator.inprocess import EmulatedDrives
from host.config import JointConfig
from host.drives.params import (
    CURRENT_SOFT_MAX,
    ENABLE_WATCHDOG,
    ENCODER_RATE,
    HEARTBEAT_RATE,
    TORQUE_CONSTANT,
    TORQUE_SOFT_MAX,
    WATCHDOG_TIMEOUT,
    DriveParameterRefused,
    DriveTargets,
    check_drive_parameters,
)
from host.drives.spawn import EmulatorProcess, fresh_local_bus
from host.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
JOINTS = (JointConfig(0, torque_limit_nm=200.0), JointConfig(1, torque_limit_nm=75.0))
# The lockstep emulator's rates do not shape its answers (docs/endpoints.md): any value is
# taken; real-time canarm-drive runs on them.
LOCKSTEP_TARGETS = DriveTargets(encoder_rate_ms=2, heartbeat_rate_ms=50, watchdog_timeout_s=0.2)


@pytest.fixture(scope="module")
def table_path(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The default scenario's flat_endpoints.json, as canarm-drive writes it."""
    path = tmp_path_factory.mktemp("endpoints") / "flat_endpoints.json"
    subprocess.run(
        [sys.executable, "-m", "drive_emulator", "--scenario", "default"]
        + ["--write-endpoints", str(path)],
        check=True,
        capture_output=True,
        cwd=ROOT,
        stdin=subprocess.DEVNULL,
    )
    return path


@pytest.fixture
def drives(virtual_channel: str) -> Iterator[can.BusABC]:
    """The default scenario's two drives in lockstep, and the host's end of their bus."""
    with (
        EmulatedDrives(virtual_channel, scenario="default"),
        can.Bus(interface="virtual", channel=virtual_channel) as bus,
    ):
        yield bus


class Recorder:
    """The ``log`` callable: every frame the check sent or received, in order."""

    def __init__(self) -> None:
        self.frames: list[can.Message] = []

    def __call__(self, msg: can.Message) -> None:
        self.frames.append(msg)

    def cmds(self, cmd: int) -> list[can.Message]:
        return [
            m for m in self.frames if not m.is_extended_id and cmd_id_of(m.arbitration_id) == cmd
        ]


class DropFirstTxSdo:
    """The host's bus (what the check uses of it: send, recv), losing the first TxSdo of
    ``node`` it receives."""

    def __init__(self, bus: can.BusABC, node: int) -> None:
        self._bus, self._id, self.dropped = bus, node << 5 | CMD_TX_SDO, 0

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._bus.send(msg, timeout)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        msg = self._bus.recv(timeout)
        if msg is not None and msg.arbitration_id == self._id and not self.dropped:
            self.dropped += 1
            msg = self._bus.recv(timeout)
        return msg


def _tables(path: Path) -> dict[int, Path]:
    return {0: path, 1: path}


def test_a_matching_table_reads_the_scenarios_values_and_sets_the_rates(
    drives: can.BusABC, table_path: Path
) -> None:
    log = Recorder()
    report = check_drive_parameters(drives, JOINTS, _tables(table_path), LOCKSTEP_TARGETS, log=log)
    assert report.verified
    first, second = report.drives
    assert (first.fw_version, first.hw_version) == ("0.6.11", "6.2.0")
    node0, node1 = dict(first.values), dict(second.values)
    # default.toml: Kt 4 N.m/A, 60 A, 240 N.m (node 0); 1.5 N.m/A, 50 A, 75 N.m (node 1)
    assert (node0[TORQUE_CONSTANT], node0[CURRENT_SOFT_MAX], node0[TORQUE_SOFT_MAX]) == (
        4.0,
        60.0,
        240.0,
    )
    assert (node1[TORQUE_CONSTANT], node1[CURRENT_SOFT_MAX], node1[TORQUE_SOFT_MAX]) == (
        1.5,
        50.0,
        75.0,
    )
    assert node0[ENABLE_WATCHDOG] is True
    # set, and read back: the scenario's 1 ms / 100 ms / 0.1 s became the targets
    for drive in report.drives:
        changes = {c.name: (c.before, c.after) for c in drive.changes}
        assert changes == {
            ENCODER_RATE: (1, 2),
            HEARTBEAT_RATE: (100, 50),
            WATCHDOG_TIMEOUT: (float32(0.1), float32(0.2)),
        }
        assert drive.sdo_retries == 0
    # the frames went through log: 2 Get_Version, 11 reads and 3 writes + 3 read-backs each
    assert len(log.cmds(CMD_RX_SDO)) == 2 * (11 + 3 + 3)
    assert len(log.cmds(CMD_TX_SDO)) == 2 * (11 + 3 + 3)  # 0.6.11 confirms each write
    # a second check finds them in force and writes nothing
    again = check_drive_parameters(drives, JOINTS, _tables(table_path), LOCKSTEP_TARGETS)
    assert [d.changes for d in again.drives] == [(), ()]
    assert dict(again.drives[0].values)[HEARTBEAT_RATE] == 50
    assert json.loads(json.dumps(report.as_dict()))["drives"][0]["changes"][1] == {
        "endpoint": HEARTBEAT_RATE,
        "before": 100,
        "written": 50,
        "after": 50,
    }
    assert report.lines()[0].startswith("node 0: configuration verified by SDO (firmware 0.6.11")


def test_a_table_of_another_firmware_cannot_verify_and_writes_nothing(
    drives: can.BusABC, table_path: Path, tmp_path: Path
) -> None:
    doc = json.loads(table_path.read_text(encoding="utf-8"))
    doc["fw_version"] = "0.6.10"
    other = tmp_path / "other.json"
    other.write_text(json.dumps(doc), encoding="utf-8")
    log = Recorder()
    report = check_drive_parameters(drives, JOINTS, {0: other}, LOCKSTEP_TARGETS, log=log)
    assert not report.verified
    first, second = report.drives
    assert first.reason == (
        f"the drive reports firmware 0.6.11, hardware 6.2.0; {other} is for firmware 0.6.10, "
        "hardware 6.2.0"
    )
    assert second.reason == "no endpoint table (endpoints_json) for this node"
    assert first.values == () and first.changes == ()
    assert log.cmds(CMD_RX_SDO) == []  # not one SDO frame: another build's IDs are not used
    assert report.lines()[0] == (
        f"node 0: cannot verify the drive's configuration ({first.reason}): relying on "
        "plausibility checks"
    )


def test_a_host_torque_limit_beyond_the_drives_is_refused_naming_the_value(
    drives: can.BusABC, table_path: Path
) -> None:
    joints = (JointConfig(0, torque_limit_nm=300.0), JOINTS[1])
    log = Recorder()
    with pytest.raises(DriveParameterRefused) as err:
        check_drive_parameters(drives, joints, _tables(table_path), LOCKSTEP_TARGETS, log=log)
    assert str(err.value) == (
        "node 0: axis0.config.torque_soft_max = 240 N.m (x gear 1 = 240 N.m at the joint) is "
        "below the host's torque_limit_nm = 300 N.m: the host cannot get the torque it plans: "
        "refused (lower torque_limit_nm or raise the drive's limit)"
    )
    # refused before anything was written to either drive
    assert all(m.data[0] == 0 for m in log.cmds(CMD_RX_SDO))
    # a gear multiplies the drive's torque: 240 N.m x 1.5 gives 300 N.m
    geared = (JointConfig(0, gear_ratio=1.5, torque_limit_nm=300.0), JOINTS[1])
    assert check_drive_parameters(drives, geared, _tables(table_path), LOCKSTEP_TARGETS).verified


def test_a_current_limit_below_the_torque_limit_is_the_one_named(
    drives: can.BusABC, table_path: Path
) -> None:
    table = load_table(table_path)
    endpoint = table.get(CURRENT_SOFT_MAX)
    assert endpoint is not None
    drives.send(message_from_frame(encode_write(1, endpoint, 40.0)))  # 40 A x 1.5 = 60 N.m
    with pytest.raises(DriveParameterRefused) as err:
        check_drive_parameters(drives, JOINTS, _tables(table_path), LOCKSTEP_TARGETS)
    assert str(err.value).startswith(
        "node 1: axis0.config.motor.current_soft_max = 40 A (x 1.5 N.m/A x gear 1 = 60 N.m at "
        "the joint) is below the host's torque_limit_nm = 75 N.m"
    )


def test_a_watchdog_off_or_another_torque_constant_is_refused(
    drives: can.BusABC, table_path: Path
) -> None:
    tables = _tables(table_path)
    with pytest.raises(DriveParameterRefused) as err:
        check_drive_parameters(
            drives, JOINTS, tables, LOCKSTEP_TARGETS, torque_constants_nm_per_a={1: 1.6}
        )
    assert str(err.value) == (
        "node 1: axis0.config.motor.torque_constant = 1.5 N.m/A, the host assumes 1.6 N.m/A: "
        "refused"
    )
    endpoint = load_table(table_path).get(ENABLE_WATCHDOG)
    assert endpoint is not None
    drives.send(message_from_frame(encode_write(0, endpoint, False)))
    with pytest.raises(DriveParameterRefused) as err:
        check_drive_parameters(drives, JOINTS, tables, LOCKSTEP_TARGETS)
    assert str(err.value) == (
        "node 0: axis0.config.enable_watchdog = false, the host expects the drive's watchdog "
        "on (true): refused"
    )
    no_watchdog = DriveTargets(watchdog_required=False)
    assert check_drive_parameters(drives, JOINTS, tables, no_watchdog).verified


def test_a_lost_txsdo_answer_is_asked_for_again(drives: can.BusABC, table_path: Path) -> None:
    lossy = DropFirstTxSdo(drives, node=0)
    report = check_drive_parameters(lossy, JOINTS, _tables(table_path), LOCKSTEP_TARGETS)
    assert lossy.dropped == 1
    assert report.verified
    assert [d.sdo_retries for d in report.drives] == [1, 0]
    assert dict(report.drives[0].values)[TORQUE_CONSTANT] == 4.0


def test_an_unusable_table_file_is_a_config_error(drives: can.BusABC, tmp_path: Path) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text('{"fw_version": "0.6.11"}', encoding="utf-8")
    with pytest.raises(ConfigError) as err:
        check_drive_parameters(drives, JOINTS, {0: bad})
    assert str(err.value) == f"node 0: endpoints_json: {bad}: 'hw_version' missing or not a string"


def test_a_silent_drive_cannot_be_verified(virtual_channel: str, table_path: Path) -> None:
    with can.Bus(interface="virtual", channel=virtual_channel) as bus:
        report = check_drive_parameters(bus, JOINTS[:1], {0: table_path}, attempts=2)
    assert report.drives[0].reason == "no Get_Version reply in 2 tries"
    assert report.drives[0].sdo_retries == 1


@pytest.mark.crossprocess
def test_a_real_time_canarm_drive_is_verified_and_takes_the_rates(
    table_path: Path, tmp_path: Path
) -> None:
    local = fresh_local_bus()
    args = [*local.cli_args(), "--scenario", "default", "--mode", "realtime"]
    args += ["--idle-timeout", "30", "--no-bus-check"]
    with EmulatorProcess(args, tmp_path / "emulator.log") as emulator:
        bus = can.Bus(interface="udp_multicast", channel=local.group, port=local.port)
        try:
            heard = None
            while heard is None and emulator.alive():  # the drives are up: heartbeats
                msg = bus.recv(1.0)
                if msg is not None and cmd_id_of(msg.arbitration_id) == 1:
                    heard = msg
            assert heard is not None, emulator.log_tail()
            targets = DriveTargets(encoder_rate_ms=1, heartbeat_rate_ms=50, watchdog_timeout_s=0.1)
            report = check_drive_parameters(bus, JOINTS, _tables(table_path), targets)
            again = check_drive_parameters(bus, JOINTS, _tables(table_path), targets)
        finally:
            bus.shutdown()
    assert report.verified, report.lines()
    for drive in report.drives:  # 1 ms and 0.1 s are the scenario's already
        assert [(c.name, c.before, c.after) for c in drive.changes] == [(HEARTBEAT_RATE, 100, 50)]
    assert dict(report.drives[0].values)[TORQUE_SOFT_MAX] == 240.0
    assert [d.changes for d in again.drives] == [(), ()]
    assert math.isclose(float(dict(again.drives[1].values)[WATCHDOG_TIMEOUT]), 0.1, rel_tol=1e-7)


def test_a_value_the_drive_does_not_take_is_refused_after_the_retries(
    drives: can.BusABC, table_path: Path
) -> None:
    refused = DriveTargets(encoder_rate_ms=None, heartbeat_rate_ms=None, watchdog_timeout_s=-1.0)
    log = Recorder()
    with pytest.raises(DriveParameterRefused) as err:
        check_drive_parameters(drives, JOINTS, _tables(table_path), refused, log=log)
    assert str(err.value) == (
        "node 0: wrote axis0.config.watchdog_timeout = -1 (it was 0.1), it reads 0.1 (3 tries): "
        "the drive does not take the value the host needs: refused"
    )
    writes = [m for m in log.cmds(CMD_RX_SDO) if m.data[0] == 1]
    assert len(writes) == 3 and all(m.arbitration_id == CMD_RX_SDO for m in writes)  # node 0
