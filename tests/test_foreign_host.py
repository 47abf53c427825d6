"""A host written by others (docs/examples/foreign_host.py: python-can, cantools and the DBC
only) against canarm's emulator, as docs/lockstep-protocol.md describes it: the same encoder
feedback as canarm's own host, bit for bit; the documented refusal, never a hang, for a
host that breaks the protocol; a short cross-process run in lockstep and in real time.

Every wait here is bounded by a receive timeout (a protocol timeout, not a speed limit).
"""

from __future__ import annotations

import ast
import importlib.util
import math
import re
import struct
import subprocess
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from types import ModuleType
from typing import Any

import can
import cantools
import numpy as np
import pytest

from dbc import Codec
from drive_emulator import EmulatorCore, load_scenario
from drive_emulator.runner import EmulatorRunner, RunnerConfig
from host.config import HostConfig
from host.drives.client import ArmClient
from host.drives.spawn import fresh_local_bus
from tests.bench_helpers import LossyBus

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "docs" / "examples" / "foreign_host.py"
DBC_PATH = ROOT / "dbc" / "canarm.dbc"
WAIT_S = 10.0
"""The longest any answer is waited for (a protocol timeout: a hang fails, never a slow run)."""

Q0, DQ0, SEED, DT_US = (0.3, -0.5), (0.0, 0.0), 7, 1000
TORQUES = [(0.6 * math.sin(k / 40.0), 0.3 * math.cos(k / 25.0)) for k in range(300)]
"""Motor torques (N·m) per step; with the default host config joint torque = motor torque."""
ENCODER_IDS = {0x009: 0, 0x029: 1}
STEP_DONE_ID, RESET_ACK_ID, EMULATOR_ALIVE_ID = 0x18CA07E2, 0x18CA07E4, 0x18CA07E6


def _load_example() -> ModuleType:
    spec = importlib.util.spec_from_file_location("foreign_host", EXAMPLE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


fh = _load_example()


@contextmanager
def emulator(channel: str, mode: str = "lockstep", drop_every: int = 0) -> Iterator[EmulatorCore]:
    """canarm's emulator (the default scenario) in a thread, on a virtual bus."""
    ebus: can.BusABC = can.Bus(interface="virtual", channel=channel)
    if drop_every:
        ebus = LossyBus(ebus, drop_every)
    core = EmulatorCore(load_scenario("default"), Codec(), mode, compiled=False)
    runner = EmulatorRunner(ebus, core, RunnerConfig(host_timeout_s=WAIT_S, once=True))
    thread = threading.Thread(target=runner.run, daemon=True)
    thread.start()
    try:
        yield core
    finally:
        runner.request_stop()
        thread.join(WAIT_S)
        ebus.shutdown()


# --- the same feedback as canarm's own host ------------------------------------------------


def _segments(log: list[can.Message]) -> dict[int, dict[int, bytes]]:
    """Per step answered OK, each node's encoder payload: the frames before its Done."""
    steps: dict[int, dict[int, bytes]] = {}
    segment: dict[int, bytes] = {}
    for msg in log:
        if msg.is_extended_id and msg.arbitration_id == STEP_DONE_ID:
            k, status = struct.unpack_from("<IB", msg.data)
            if status == 0:
                steps[k] = segment
            segment = {}
        elif msg.is_extended_id and msg.arbitration_id == RESET_ACK_ID:
            segment = {}
        elif not msg.is_extended_id and msg.arbitration_id in ENCODER_IDS:
            segment[ENCODER_IDS[msg.arbitration_id]] = bytes(msg.data)
    return steps


def _canarm_run(channel: str) -> dict[int, dict[int, bytes]]:
    log: list[can.Message] = []
    with emulator(channel) as core:
        bus = can.Bus(interface="virtual", channel=channel)
        try:
            client = ArmClient(bus, HostConfig().joints, log=log.append)
            client.wait_present(WAIT_S)
            client.sim_reset(Q0, DQ0, seed=SEED)
            client.bring_up()
            for k, tau in enumerate(TORQUES, 1):
                client.send_torques(np.array(tau))
                client.sim_step(k, DT_US)
            client.flush_log()
        finally:
            bus.shutdown()
        assert core.stats.steps == len(TORQUES)
    return _segments(log)


def _foreign_run(channel: str, drop_every: int = 0) -> tuple[list[Any], Any]:
    with emulator(channel, drop_every=drop_every) as core:
        bus: can.BusABC = can.Bus(interface="virtual", channel=channel)
        if drop_every:
            bus = LossyBus(bus, drop_every + 2)
        try:
            host = fh.ForeignHost(bus)
            host.find_drives(WAIT_S)
            host.reset(Q0, DQ0, SEED)
            host.bring_up()
            steps = []
            for tau in TORQUES:
                host.send_torques(tau)
                steps.append(host.step(DT_US, peer_timeout_s=WAIT_S))
        finally:
            bus.shutdown()
        assert core.stats.steps == len(TORQUES)
        return steps, (host, core)


@pytest.mark.parametrize("drop_every", [0, 17], ids=["clean", "lossy"])
def test_the_foreign_host_sees_what_canarms_host_sees_bit_for_bit(
    virtual_channel: str, drop_every: int
) -> None:
    """Same scenario, seed, initial state and torques in lockstep: the same encoder payloads
    at every step, also when the foreign host's and the emulator's frames get lost (its
    retries: republished steps, MISSING_COMMANDS answered by resending the torques)."""
    ours = _canarm_run(virtual_channel + "-canarm")
    theirs, (host, core) = _foreign_run(virtual_channel + "-foreign", drop_every)
    assert sorted(ours) == list(range(1, len(TORQUES) + 1))
    for k, estimates in enumerate(theirs, 1):
        assert {n: raw for n, (_, _, raw) in estimates.items()} == ours[k], k
        for n, (pos, vel, _) in estimates.items():  # turns, turns/s as CANSimple sends them
            assert (pos, vel) == struct.unpack("<ff", ours[k][n])
    positions = {estimates[0][0] for estimates in theirs}
    assert len(positions) > 100  # the arm moved: the comparison is not of a resting arm
    if drop_every:
        assert host.retries > 0 and core.stats.step_retries > 0
        assert core.stats.missing_command_replies > 0


# --- a host that breaks the protocol ---------------------------------------------------------


class RawHost:
    """Frames built with cantools from the DBC, sent and awaited one by one."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        db = cantools.database.load_file(str(DBC_PATH))
        assert isinstance(db, cantools.database.can.Database)
        self.db = db

    def send(self, name: str, **signals: float) -> None:
        m = self.db.get_message_by_name(name)
        data = m.encode({s.name: signals.get(s.name, 0) for s in m.signals})
        self.bus.send(
            can.Message(arbitration_id=m.frame_id, data=data, is_extended_id=m.is_extended_frame)
        )

    def answer(self, name: str) -> tuple[dict[str, Any], bytes, list[bytes]]:
        """The next ``name`` frame (its signals, its data) and the frames before it."""
        m = self.db.get_message_by_name(name)
        before = []
        for _ in range(100_000):
            msg = self.bus.recv(WAIT_S)
            assert msg is not None, f"no {name} within {WAIT_S} s"
            if msg.arbitration_id == m.frame_id and msg.is_extended_id == m.is_extended_frame:
                data = bytes(msg.data)
                return dict(m.decode(data, decode_choices=False)), data, before
            if msg.arbitration_id != EMULATOR_ALIVE_ID:  # its keep-alive thread's, any time
                before.append(msg.arbitration_id.to_bytes(4, "big") + bytes(msg.data))
        raise AssertionError(f"no {name} among 100000 frames")

    def step(self, k: int, n_commands: int = 0, flags: int = 0) -> dict[str, Any]:
        self.send("Sim_Step", Step_Index=k, Dt_Us=DT_US, N_Commands=n_commands, Flags=flags)
        done, _, _ = self.answer("Sim_Step_Done")
        assert done["Step_Index"] == k
        return done

    def reset(self) -> dict[str, Any]:
        self.send("Sim_Reset", Token=0xC0FFEE, Seed=0)
        ack, _, _ = self.answer("Sim_Reset_Ack")
        assert ack["Token"] == 0xC0FFEE
        return ack

    def torques(self, *nodes: int) -> None:
        for n in nodes:
            self.send(f"Axis{n}_Set_Input_Torque", Input_Torque=0.25)


@contextmanager
def raw_host(channel: str, mode: str = "lockstep") -> Iterator[tuple[RawHost, EmulatorCore]]:
    with emulator(channel, mode) as core:
        bus = can.Bus(interface="virtual", channel=channel)
        try:
            yield RawHost(bus), core
        finally:
            bus.shutdown()


def test_too_few_commands_is_missing_commands_and_no_step(virtual_channel: str) -> None:
    with raw_host(virtual_channel) as (raw, core):
        assert raw.reset()["Status"] == 0
        raw.torques(0)
        done = raw.step(1, n_commands=2)  # one of the two torques never came
        assert (done["Status"], done["N_Frames"]) == (1, 0)  # MISSING_COMMANDS
        assert core.last_step == 0 and core.stats.steps == 0
        done = raw.step(1, n_commands=1)  # the count restarted with that answer: none since
        assert done["Status"] == 1
        raw.torques(0, 1)  # resent: the next Sim_Step counts these
        done = raw.step(1, n_commands=2)
        assert done["Status"] == 0 and done["N_Frames"] >= 4
        assert core.last_step == 1


def test_wrong_and_stale_step_indices(virtual_channel: str) -> None:
    with raw_host(virtual_channel) as (raw, core):
        raw.reset()
        assert raw.step(0)["Status"] == 2  # OUT_OF_SEQUENCE: after a reset the next is 1
        assert raw.step(2)["Status"] == 2  # skipping step 1
        assert raw.step(1)["Status"] == 0
        raw.send("Sim_Step", Step_Index=2, Dt_Us=DT_US, N_Commands=0, Flags=0)
        first, first_data, first_frames = raw.answer("Sim_Step_Done")
        assert first["Status"] == 0
        assert raw.step(1)["Status"] == 2  # a stale index, older than the last step
        assert raw.step(5)["Status"] == 2
        for flags in (0, 1):  # the last step asked again (REPUBLISH or not): its answer again
            raw.send("Sim_Step", Step_Index=2, Dt_Us=DT_US, N_Commands=0, Flags=flags)
            again, again_data, again_frames = raw.answer("Sim_Step_Done")
            assert (again_data, again_frames) == (first_data, first_frames)
        assert core.last_step == 2 and core.stats.steps == 2
        assert core.stats.out_of_sequence == 4 and core.stats.step_retries == 2
        assert len(first_frames) == first["N_Frames"]


def test_the_foreign_host_stops_on_a_refused_step(virtual_channel: str) -> None:
    with emulator(virtual_channel) as core:
        with can.Bus(interface="virtual", channel=virtual_channel) as bus:
            host = fh.ForeignHost(bus)
            host.find_drives(WAIT_S)
            host.reset(Q0, DQ0)
            host.step_index = 4  # a host that lost count
            with pytest.raises(fh.ProtocolError, match="OUT_OF_SEQUENCE"):
                host.step(DT_US, peer_timeout_s=WAIT_S)
        assert core.last_step == 0


def test_stepping_a_real_time_emulator_is_not_lockstep(virtual_channel: str) -> None:
    with raw_host(virtual_channel, "realtime") as (raw, _):
        done = raw.step(1)
        assert (done["Status"], done["N_Frames"]) == (3, 0)  # NOT_LOCKSTEP
        host = fh.ForeignHost(raw.bus)  # the same refusal for the foreign host: an error
        with pytest.raises(fh.ProtocolError, match="NOT_LOCKSTEP"):
            host.step(DT_US, peer_timeout_s=WAIT_S)


def test_a_reset_to_an_impossible_state_is_refused(virtual_channel: str) -> None:
    with raw_host(virtual_channel) as (raw, core):
        raw.send("Sim_Axis0_Init", Joint_Pos=2000.0, Joint_Vel=0.0)
        ack = raw.reset()
        assert (ack["Status"], ack["N_Axes"]) == (1, 2)  # REFUSED
        assert raw.reset()["Status"] == 0  # the refused state was dropped, not kept
        assert core.arm_state.q1_rad == pytest.approx(load_scenario("default").initial.q1_rad)


# --- the specification and the example themselves --------------------------------------------


def test_the_specification_gives_the_dbcs_ids_and_bytes() -> None:
    """docs/lockstep-protocol.md's frame tables and byte examples, against the DBC."""
    text = (ROOT / "docs" / "lockstep-protocol.md").read_text(encoding="utf-8")
    db = cantools.database.load_file(str(DBC_PATH))
    assert isinstance(db, cantools.database.can.Database)
    rows = re.findall(r"^\| `(\w+)` \| (0x[0-9A-F]+)", text, re.MULTILINE)
    assert len(rows) >= 14
    for name, number in rows:
        dbc_name = name.replace("AxisN", "Axis0") if name.startswith("Sim_") else "Axis0_" + name
        assert db.get_message_by_name(dbc_name).frame_id & 0x1FFFFFFF == int(number, 16), name
    examples = [
        ("Sim_Step", {"Step_Index": 1, "Dt_Us": 1000, "N_Commands": 10, "Flags": 0}),
        ("Sim_Step_Done", {"Step_Index": 1, "Status": 0, "N_Frames": 6, "Reserved": 0}),
        ("Axis1_Set_Input_Torque", {"Input_Torque": 0.5}),
        ("Sim_Axis1_Init", {"Joint_Pos": -0.5, "Joint_Vel": 0.0}),
        ("Axis0_Set_Controller_Mode", {"Control_Mode": 1, "Input_Mode": 1}),
    ]
    for name, signals in examples:
        m = db.get_message_by_name(name)
        line = f"{m.frame_id:X}".rjust(3, "0") + r"\s+" + m.encode(signals).hex(" ")
        assert re.search(line, text), name


def test_the_example_imports_nothing_of_canarm() -> None:
    tree = ast.parse(EXAMPLE.read_text(encoding="utf-8"))
    roots = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            roots |= {alias.name.split(".")[0] for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0 and node.module is not None
            roots.add(node.module.split(".")[0])
    assert not roots & {"dbc", "host", "drive_emulator", "firmware_model", "tests"}
    assert roots - set(sys.stdlib_module_names) == {"can", "cantools"}


@pytest.mark.crossprocess
@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_the_example_script_drives_canarm_drive(
    mode: str, capsys: pytest.CaptureFixture[str]
) -> None:
    """``main()`` against ``canarm-drive`` on a fresh canarm_udp group: it finds the drives,
    resets, brings them up and receives encoder estimates; the emulator notices the host
    has gone once it is silent (``--host-timeout``) and exits (``--once``)."""
    local = fresh_local_bus()
    bus = ["--interface", "canarm_udp", "--channel", local.group, "--port", str(local.port)]
    emu = subprocess.Popen(
        [sys.executable, "-m", "drive_emulator", *bus, "--mode", mode, "--once",
         "--idle-timeout", "120"],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=ROOT,
    )  # fmt: skip
    try:
        code = fh.main(
            [*bus, "--mode", mode, "--cycles", "300", "--torques", "0.5,-0.3",
             "--q0", "0.2,0.4", "--find-timeout", "120"]
        )  # fmt: skip
        _, err = emu.communicate(timeout=120)
    finally:
        if emu.poll() is None:
            emu.kill()
            emu.wait()
    assert code == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("node 0: position ") and out[1].startswith("node 1: position ")
    frames = int(out[2].split(" cycles, ")[1].split()[0])
    assert frames > 0
    if mode == "lockstep":
        assert frames >= 2 * 300  # one per node and step, the reset's too
    assert emu.returncode == 0, err
    assert "host silent for more than 1 s" in err, err
