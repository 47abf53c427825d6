"""Clients written by others for real ODrives, run unmodified against ``canarm-drive``.

odrive-can 2.1.0 (ROX Automation, PyPI) drives the emulator through its asyncio client as its
own examples do, and its CLI (``odrive_can demo``, ``inspect``) runs with only its bus
settings; ODrive's own example scripts (ODriveResources ``examples/``) run through
``scripts/odrive_examples.py`` where a copy of them is on this machine. docs/foreign-clients.md
describes both. Every wait is a protocol timeout (a hang fails), never a speed limit.
"""

from __future__ import annotations

import asyncio
import importlib.util
import itertools
import json
import math
import os
import signal
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import ModuleType
from typing import Any

import can
import pytest

from host.drives.spawn import LocalBusSettings, fresh_local_bus

odrive_can = pytest.importorskip("odrive_can")
from odrive_can.odrive import ODriveCAN  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
HARNESS = ROOT / "scripts" / "odrive_examples.py"
MIRROR = Path("/work/.mirror/odriverobotics+ODriveResources/repo")
START_S = 60.0
"""The longest the emulator is waited for to open its bus (a start timeout)."""
ODRIVE_CAN_PORT = 43113
"""odrive-can's CLI opens ``UdpMulticastBus(CAN_CHANNEL)``: python-can's default port only."""

ODRIVE_CAN_CLI = (
    "import runpy, signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
    "sys.argv[0] = 'odrive_can'; runpy.run_module('odrive_can.cli', run_name='__main__')"
)
"""``python -m odrive_can.cli`` as a terminal starts it: Ctrl-C raising KeyboardInterrupt (a
process started in the background by a shell inherits SIGINT ignored, and Python then keeps
it ignored, so the demo's Ctrl-C path would never run)."""
VEL_TOL = 0.05
"""turn/s per encoder sample at steady velocity: the 16-bit encoder's count (1/65536 turn)
through the 1000 rad/s PLL jitters the estimate by about 1.5e-5 * 1000 = 0.015 turn/s."""
POS_TOL = 0.002
"""turn at rest after a move: Coulomb friction (0.1 N m at the joint, 0.011 at the motor)
against the position loop's stiffness (pos_gain 5/s * vel_gain 0.4 N m s/rad = 2 N m/rad)
leaves at most 0.0056 rad = 0.0009 turn before the integrator removes it."""


def _load_harness() -> ModuleType:
    spec = importlib.util.spec_from_file_location("odrive_examples", HARNESS)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["odrive_examples"] = module
    spec.loader.exec_module(module)
    return module


harness = _load_harness()


@contextmanager
def emulator(tmp: Path, bus: LocalBusSettings) -> Iterator[Path]:
    """canarm-drive in real time on ``bus`` (the examples' scenario); yields the path of its
    emulator.json, written when it has exited at the block's end."""
    (tmp / "scenario.toml").write_text(harness.scenario_toml())
    log = tmp / "emulator.log"
    args = [
        sys.executable, "-m", "drive_emulator", "-s", str(tmp / "scenario.toml"),
        "--mode", "realtime", "-i", "canarm_udp", "-c", bus.group, "--port", str(bus.port),
        "--idle-timeout", "120", "--summary", str(tmp / "emulator.json"),
    ]  # fmt: skip
    with open(log, "wb") as out:
        proc = subprocess.Popen(args, stdout=out, stderr=subprocess.STDOUT, cwd=ROOT)
    try:
        deadline = time.monotonic() + START_S
        while " on canarm_udp group " not in log.read_text(errors="replace"):
            assert proc.poll() is None and time.monotonic() < deadline, log.read_text()
            time.sleep(0.05)
        yield tmp / "emulator.json"
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(START_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, log.read_text()


def _summary(path: Path) -> dict[str, Any]:
    data: dict[str, Any] = json.loads(path.read_text())
    return data


def _clean(summary: dict[str, Any]) -> None:
    """Nothing the client sent was ignored or malformed, and every disarm was asked for."""
    assert summary["ignored"] == []
    assert summary["stats"]["malformed_frames"] == 0
    assert summary["disarms"] and all(
        d["reason"] == "requested" and d["errors"] == 0 for d in summary["disarms"]
    ), summary["disarms"]


# --- odrive-can: stale getters ---------------------------------------------------------------

STALE = ("get_motor_error", "get_encoder_error", "get_sensorless_error", "get_encoder_count",
         "get_sensorless_estimates", "get_adc_voltage", "get_controller_error")  # fmt: skip
"""odrive-can's getters named after 0.5 messages; the 0.6.10 DBC it loads has none of them."""


class _Recorder(can.BusABC):
    """A bus that keeps what is sent on it and receives nothing."""

    def __init__(self) -> None:
        super().__init__(channel="recorder")
        self.sent: list[can.Message] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append(msg)

    def _recv_internal(self, timeout: float | None) -> tuple[None, bool]:
        return None, False


def test_odrive_cans_05_getters_fail_in_the_client_before_sending() -> None:
    """They raise KeyError looking the message up in its own DBC: nothing reaches the bus,
    while the 0.6 getters send their RTR request."""
    bus = _Recorder()

    async def calls() -> None:
        drv = ODriveCAN(0, bus)
        for name in STALE:
            with pytest.raises(KeyError):
                await getattr(drv, name)()
        with pytest.raises(KeyError):
            drv.set_axis_node_id(3)
        assert bus.sent == []
        for name in ("get_encoder_estimates", "get_iq", "get_bus_voltage_current"):
            with pytest.raises(TimeoutError):  # (no drive on this bus)
                await getattr(drv, name)()

    asyncio.run(calls())
    assert [(m.arbitration_id, m.is_remote_frame) for m in bus.sent] == [
        (0x009, True), (0x014, True), (0x017, True)
    ]  # fmt: skip


# --- odrive-can: its client, as its examples use it ------------------------------------------


async def _drive_with_odrive_can(bus: can.BusABC, watch: can.BusABC) -> dict[str, Any]:
    drv = ODriveCAN(0, bus)
    feedback: list[tuple[float, float, float]] = []
    drv.feedback_callback = lambda msg, _: feedback.append(
        (time.monotonic(), msg.data["Pos_Estimate"], msg.data["Vel_Estimate"])
    )
    got: dict[str, Any] = {}
    await drv.start()
    await asyncio.sleep(0.5)
    drv.check_alive()
    drv.clear_errors()
    await drv.wait_for_heartbeat()
    drv.check_errors()
    got["state_at_start"] = drv.axis_state

    # velocity_control.py: configure_controller, then setpoints every SETPOINT_DELAY (0.1 s)
    drv.set_linear_count(0)
    drv.set_controller_mode("VELOCITY_CONTROL", "VEL_RAMP")
    await drv.set_axis_state("CLOSED_LOOP_CONTROL")
    await drv.wait_for_heartbeat()
    drv.check_errors()
    got["state_armed"] = drv.axis_state
    for _ in range(30):
        drv.check_errors()
        drv.set_input_vel(2.0)
        await asyncio.sleep(0.1)
    end = time.monotonic()
    got["velocity_window"] = [f for f in feedback if f[0] > end - 1.0]
    # Estimates from the cyclic frames (the feedback callback, as odrive-can's examples read
    # them), never by RTR: odrive-can queues every frame with the requested ID as an answer,
    # so a cyclic estimate arriving beside the answer stays queued and becomes the answer to
    # its next request (a race of the client's, with a real ODrive as here). Iq and the bus
    # voltage are not cyclic in this scenario: their RTR answers are the only such frames.
    got["estimates"] = {"Vel_Estimate": feedback[-1][2]}
    got["iq"] = await drv.get_iq()
    got["bus"] = await drv.get_bus_voltage_current()
    await drv.set_axis_state("IDLE")

    # position_control.py: configure_controller (TRAP_TRAJ, one of its CLI's input modes)
    drv.clear_errors()
    drv.set_pos_gain(5.0)
    drv.set_traj_vel_limit(40.0)
    drv.set_traj_accel_limits(120.0, 120.0)
    drv.set_linear_count(0)
    drv.set_controller_mode("POSITION_CONTROL", "TRAP_TRAJ")
    await drv.set_axis_state("CLOSED_LOOP_CONTROL")
    drv.check_errors()
    got["positions"] = []
    for target in (5.0, -5.0):
        drv.set_input_pos(target)
        await asyncio.sleep(2.5)
        drv.check_errors()
        got["positions"].append((target, feedback[-1][1]))
    got["traj_done"] = (
        drv._last_heartbeat.data["Trajectory_Done_Flag"] if drv._last_heartbeat else None
    )
    drv.stop()  # Set_Axis_State IDLE
    got["state_after_stop"] = _next_heartbeat_state(watch, after=time.time() + 0.2)
    return got


def _next_heartbeat_state(watch: can.BusABC, after: float) -> int | None:
    """Node 0's state in the first heartbeat that reached ``watch`` after ``after`` (wall
    clock, ``time.time()``: frames queued in its socket meanwhile carry their arrival time)."""
    for _ in range(100_000):
        msg = watch.recv(5.0)
        if msg is None:
            return None
        if msg.arbitration_id == 0x001 and msg.timestamp > after:
            return int(msg.data[4])
    return None


def _lines_of(proc: subprocess.Popen[str]) -> list[str]:
    """The lines ``proc`` prints, collected by a thread as they come (the list grows)."""
    lines: list[str] = []

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)

    threading.Thread(target=read, daemon=True).start()
    return lines


def _heard(watch: can.BusABC, log: Path) -> str:
    """For a failure message: the first 50 frames ``watch`` hears, the emulator's log."""
    ids = [m.arbitration_id for m in itertools.islice(iter(lambda: watch.recv(0.2), None), 50)]
    return f"\n-- the bench heard {[hex(i) for i in ids]}; emulator.log:\n{log.read_text()}"


def _exit_or_dump(proc: subprocess.Popen[str], lines: list[str], timeout: float) -> None:
    """Wait for ``proc`` to exit; if it has not within ``timeout`` s (a start timeout), fail
    with what it printed and its threads' stacks (PYTHONFAULTHANDLER: SIGABRT dumps them)."""
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGABRT)
        proc.wait(timeout=timeout)
        time.sleep(0.5)  # the reader thread takes the last lines
        pytest.fail(f"{proc.args!r} did not exit:\n" + "".join(lines))


def _wait_for_line(lines: list[str], text: str, timeout: float) -> bool:
    """Whether a line containing ``text`` arrives within ``timeout`` s (a start timeout)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if any(text in line for line in lines):
            return True
        time.sleep(0.05)
    return False


@pytest.mark.crossprocess
def test_odrive_can_client_drives_canarm_drive(tmp_path: Path) -> None:
    """odrive-can's ODriveCAN on canarm_udp: closed loop reached, the measured velocity on
    the commanded 2 turn/s, trapezoidal moves to +-5 turn, IDLE at the end, and nothing it
    sent ignored or malformed."""
    local = fresh_local_bus()
    with emulator(tmp_path, local) as summary_path:
        settings: dict[str, Any] = {
            "channel": local.group,
            "port": local.port,
            "bitrate": 1_000_000,
        }
        bus = can.Bus(interface="canarm_udp", **settings)
        watch = can.Bus(interface="canarm_udp", **settings)
        try:
            got = asyncio.run(_drive_with_odrive_can(bus, watch))
        finally:
            watch.shutdown()
            bus.shutdown()
    assert got["state_at_start"] == "IDLE"
    assert got["state_armed"] == "CLOSED_LOOP_CONTROL"
    window = got["velocity_window"]
    assert len(window) >= 50  # 10 ms encoder messages over the last second
    assert all(abs(v - 2.0) < VEL_TOL for _, _, v in window), window
    (t0, p0, _), (t1, p1, _) = window[0], window[-1]
    assert abs((p1 - p0) - 2.0 * (t1 - t0)) < 0.05  # the position estimate moves with it
    assert abs(got["estimates"]["Vel_Estimate"] - 2.0) < VEL_TOL
    assert math.isfinite(got["iq"]["Iq_Measured"]) and abs(got["iq"]["Iq_Measured"]) <= 30.0
    assert got["bus"]["Bus_Voltage"] == 48.0  # the scenario's bus_voltage_v
    for target, pos in got["positions"]:
        assert abs(pos - target) < POS_TOL, got["positions"]
    assert got["traj_done"] == 1
    assert got["state_after_stop"] == 1  # IDLE
    summary = _summary(summary_path)
    _clean(summary)
    assert len(summary["disarms"]) == 2  # the IDLE between the examples and stop()


# --- odrive-can's CLI --------------------------------------------------------------------------


@pytest.mark.crossprocess
def test_odrive_can_cli_position_demo_and_inspect(tmp_path: Path) -> None:
    """``odrive_can demo position`` and ``odrive_can inspect`` with only CAN_INTERFACE and
    CAN_CHANNEL set (its CLI reads no port: python-can's default one). The demo moves the
    axis to its amplitude and holds it; Ctrl-C stops it in IDLE; inspect decodes the
    emulator's heartbeats and estimates."""
    local = LocalBusSettings(group=fresh_local_bus().group, port=ODRIVE_CAN_PORT)
    # Without CI: odrive-can's get_can_bus() takes CI=true (as CI services set it) for "use
    # 224.0.0.1" and ignores CAN_CHANNEL, an IPv4 group this bench never uses.
    env = {key: value for key, value in os.environ.items() if key != "CI"}
    env |= {"CAN_INTERFACE": "udp_multicast", "CAN_CHANNEL": local.group,
            "UDP_DATA_DEST": "127.0.0.1", "PYTHONPATH": str(ROOT),
            "PYTHONFAULTHANDLER": "1"}  # fmt: skip
    cli = [sys.executable, "-c", ODRIVE_CAN_CLI]
    with emulator(tmp_path, local) as summary_path:
        watch = can.Bus(interface="canarm_udp", channel=local.group, port=local.port)
        demo = subprocess.Popen(
            [*cli, "demo", "position", "--axis-id", "0", "--amplitude", "5"],
            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        inspect = subprocess.Popen(
            [*cli, "inspect"], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            text=True,
        )  # fmt: skip
        try:
            demo_lines = _lines_of(demo)
            running = _wait_for_line(demo_lines, "Running position control", START_S)
            assert running, "".join(demo_lines) + _heard(watch, tmp_path / "emulator.log")
            positions = []
            until = time.monotonic() + 3.0  # its first setpoint holds 2 s + SETTLE_TIME 5 s
            while time.monotonic() < until:
                msg = watch.recv(5.0)
                assert msg is not None
                if msg.arbitration_id == 0x009:
                    positions.append(struct.unpack("<f", msg.data[:4])[0])
            for proc in (demo, inspect):
                proc.send_signal(signal.SIGINT)
            _exit_or_dump(demo, demo_lines, START_S)
            inspect_out, _ = inspect.communicate(timeout=START_S)
            demo_out = "".join(demo_lines)
            state = _next_heartbeat_state(watch, after=time.time())
        finally:
            watch.shutdown()
            for proc in (demo, inspect):
                if proc.poll() is None:
                    proc.kill()
                    proc.wait(timeout=60)
    assert abs(positions[-1] - 5.0) < POS_TOL, positions[-20:]
    assert state == 1  # its finally: drv.stop()
    assert demo.returncode == 0 and inspect.returncode == 0, (demo_out, inspect_out)
    assert "Axis0_Heartbeat:{'Axis_Error': 'NONE'" in inspect_out
    assert "Axis0_Get_Encoder_Estimates:" in inspect_out
    _clean(_summary(summary_path))


# --- ODrive's example scripts ------------------------------------------------------------------


def _resources() -> Path | None:
    given = os.environ.get("CANARM_ODRIVE_RESOURCES")
    if given:
        return Path(given)
    return MIRROR if MIRROR.exists() else None


@pytest.fixture(scope="module")
def example_outcomes(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    resources = _resources()
    if resources is None:
        pytest.skip("no ODriveResources here: set CANARM_ODRIVE_RESOURCES to a checkout")
    out = tmp_path_factory.mktemp("odrive-examples") / "outcomes.json"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    run = subprocess.run(
        [sys.executable, str(HARNESS), "--resources", str(resources), "--json", str(out)],
        env=env, capture_output=True, text=True, timeout=900,
    )  # fmt: skip
    assert out.exists(), run.stdout + run.stderr
    return {o["name"]: o for o in json.loads(out.read_text())}


@pytest.mark.crossprocess
@pytest.mark.parametrize("name", [c.name for c in harness.CASES])
def test_odrives_example_script_passes(
    name: str, example_outcomes: dict[str, dict[str, Any]]
) -> None:
    """Each script passes by its own checks, and the emulator ignored nothing it sent."""
    outcome = example_outcomes[name]
    assert outcome["passed"], outcome["verdict"] + "\n" + outcome["output"][-2000:]
    assert outcome["ignored"] == [] and outcome["malformed_frames"] == 0
    assert outcome["emulator_nodes_at_exit"] == [0, 1]  # the unaddressed one got node 1
    if not name.startswith("can_simple"):
        assert outcome["returncode"] == 0
