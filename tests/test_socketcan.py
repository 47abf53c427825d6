"""The socketcan path, in one process: kernel receive filters, error frames, a full transmit
queue. This kernel has no AF_CAN, so these skip here (with the reason); they run on a Linux
box with vcan0 up (scripts/setup-vcan.sh) and in scripts/test-vcan's VM. The throttled-queue
tests also need root and ``tc`` (they add and remove an interface of their own).
``CANARM_VCAN`` names the vcan interface to use (default vcan0)."""

from __future__ import annotations

import errno
import logging
import os
import shutil
import socket
import struct
import subprocess
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import can
import numpy as np
import pytest
from af_can import has_af_can

from dbc import AxisError, AxisState, Codec, Frame, Heartbeat, SetInputTorque
from dbc.ids import SIM_BASE, SIM_GLOBAL_NODE

pytestmark = pytest.mark.socketcan

ROOT = Path(__file__).resolve().parents[1]
CHANNEL = os.environ.get("CANARM_VCAN", "vcan0")
CAN_EFF_FLAG = 0x80000000
CAN_ERR_TX_TIMEOUT = 0x001  # error classes (linux/can/error.h)
CAN_ERR_LOSTARB = 0x002


@pytest.fixture
def vcan0() -> str:
    if not has_af_can():
        pytest.skip("no AF_CAN in this kernel (CONFIG_CAN is not set)")
    if not Path(f"/sys/class/net/{CHANNEL}").exists():
        pytest.skip(f"{CHANNEL} is not up: run scripts/setup-vcan.sh")
    return CHANNEL


@contextmanager
def _throttled_vcan(rate: str) -> Iterator[str]:
    """A vcan of our own behind a token-bucket qdisc with room for 4 frames (16-byte
    can_frames), draining at ``rate``: a burst really ends in ENOBUFS, as on a saturated
    adapter. Plain vcan never does: its qdisc is noqueue, so txqueuelen changes nothing."""
    if os.geteuid() != 0 or shutil.which("tc") is None:
        pytest.skip("needs root and tc to add a throttled vcan (scripts/test-vcan runs it)")
    name = f"cthr{os.getpid() % 100000}"

    def run(*cmd: str) -> None:
        subprocess.run(cmd, check=True, capture_output=True, text=True)

    run("ip", "link", "add", "dev", name, "type", "vcan")
    try:
        run("ip", "link", "set", "up", "dev", name)
        run(*f"tc qdisc replace dev {name} root tbf rate {rate} burst 64 limit 64".split())
        yield name
    finally:
        subprocess.run(["ip", "link", "del", "dev", name], capture_output=True)


@pytest.fixture
def throttled(vcan0: str) -> Iterator[str]:
    """50 kbit/s: a frame every 2.56 ms, slower than Python sends even under emulation."""
    with _throttled_vcan("50kbit") as name:
        yield name


@pytest.fixture
def crawling(vcan0: str) -> Iterator[str]:
    """10 kbit/s: a frame every 12.8 ms, slower than a whole emulator step under emulation."""
    with _throttled_vcan("10kbit") as name:
        yield name


def _plain(channel: str) -> can.BusABC:
    """python-can's own socketcan bus, without canarm's policy (the control group)."""
    return can.Bus(interface="socketcan", channel=channel)


def _std(arb_id: int, data: bytes = bytes(8), rtr: bool = False) -> can.Message:
    return can.Message(
        arbitration_id=arb_id,
        data=b"" if rtr else data,
        is_extended_id=False,
        is_remote_frame=rtr,
        dlc=0 if rtr else len(data),
    )


def _ext(arb_id: int) -> can.Message:
    return can.Message(arbitration_id=arb_id, data=bytes(8), is_extended_id=True)


def _error_frame(cls: int) -> can.Message:
    return can.Message(arbitration_id=cls, data=bytes(8), is_error_frame=True, is_extended_id=False)


SENTINEL = 0x009  # node 0 Get_Encoder_Estimates: passes every filter used here
SENTINEL_DATA = b"sentinel"


def _until_sentinel(bus: can.BusABC, timeout: float = 5.0) -> list[can.Message]:
    got = []
    while True:
        msg = bus.recv(timeout)
        assert msg is not None, f"sentinel frame not received; got {got}"
        if msg.arbitration_id == SENTINEL and bytes(msg.data) == SENTINEL_DATA:
            return got
        got.append(msg)


def test_frames_cross_a_socketcan_bus(vcan0: str) -> None:
    from dbc.transport.socketcan import BenchSocketcanBus
    from host.drives.bus import open_bus

    codec = Codec()
    with open_bus("socketcan", vcan0) as a, open_bus("socketcan", vcan0) as b:
        assert isinstance(a, BenchSocketcanBus)
        frame = codec.encode(SetInputTorque(1, 2.5))
        a.send(
            can.Message(arbitration_id=frame.arbitration_id, data=frame.data, is_extended_id=False)
        )
        got = b.recv(1.0)
        assert got is not None and bytes(got.data) == frame.data
        assert codec.decode(Frame(got.arbitration_id, bytes(got.data))) == SetInputTorque(1, 2.5)


TRAFFIC = [
    _std(0x001),  # node 0 heartbeat
    _std(0x021, rtr=True),  # RTR for node 1's heartbeat
    _std(0x041),  # node 2: not ours
    _std(0x0AE),  # node 5 Set_Input_Torque: not ours
    _ext(SIM_BASE | SIM_GLOBAL_NODE << 5 | 0x01),  # Sim_Step
    _ext(SIM_BASE | 1 << 5 | 0x10),  # Sim_Axis1_Truth
    _ext(0x18CB0000),  # someone else's extended frame
    _ext(0x00000001),  # extended id 1 is not standard id 1
]


@pytest.mark.parametrize("side", ["host.drives.bus", "dbc.transport.settings"])
def test_node_filters_are_set_in_the_kernel(vcan0: str, side: str) -> None:
    """Both programs' open_bus(node_ids=...) install CAN_RAW_FILTER: only our nodes' standard
    ids and the simulation range get through; an unfiltered socket hears everything."""
    import importlib

    bus_mod = importlib.import_module(side)
    with (
        bus_mod.open_bus("socketcan", vcan0, node_ids=[0, 1]) as ours,
        _plain(vcan0) as everything,
        _plain(vcan0) as tx,
    ):
        raw = ours.socket.getsockopt(socket.SOL_CAN_RAW, socket.CAN_RAW_FILTER, 8 * 16)
        assert struct.unpack(f"={len(raw) // 4}I", raw) == (
            0x000, 0x7E0 | CAN_EFF_FLAG,
            0x020, 0x7E0 | CAN_EFF_FLAG,
            SIM_BASE | CAN_EFF_FLAG, 0x1FFFF800 | CAN_EFF_FLAG,
        )  # fmt: skip
        for msg in [*TRAFFIC, _std(SENTINEL, SENTINEL_DATA)]:
            tx.send(msg)
        heard = [(m.arbitration_id, m.is_extended_id) for m in _until_sentinel(ours)]
        assert heard == [
            (0x001, False),
            (0x021, False),
            (SIM_BASE | SIM_GLOBAL_NODE << 5 | 0x01, True),
            (SIM_BASE | 1 << 5 | 0x10, True),
        ]
        assert len(_until_sentinel(everything)) == len(TRAFFIC)


def test_bad_node_ids_are_refused() -> None:
    from host.drives.bus import BusSettingsError, node_filters

    with pytest.raises(BusSettingsError, match="node IDs must be in 0..63"):
        node_filters([0, 64])


def test_error_frames_are_counted_never_read_as_data(
    vcan0: str, caplog: pytest.LogCaptureFixture
) -> None:
    """The kernel delivers error frames to python-can as standard-id messages whose id is the
    error class: TX_TIMEOUT (0x001) decodes as node 0's heartbeat. canarm's bus drops them."""
    from host.drives.bus import open_bus

    with _plain(vcan0) as raw, open_bus("socketcan", vcan0) as ours, _plain(vcan0) as tx:
        tx.send(_error_frame(CAN_ERR_TX_TIMEOUT))
        tx.send(_error_frame(CAN_ERR_LOSTARB))
        tx.send(_std(SENTINEL, SENTINEL_DATA))
        seen = _until_sentinel(raw)
        assert [(m.arbitration_id, m.is_error_frame) for m in seen] == [(1, True), (2, True)]
        # ... which is the hazard: as a data frame it is a perfectly good heartbeat.
        decoded = Codec().decode(Frame(seen[0].arbitration_id, bytes(seen[0].data)))
        assert isinstance(decoded, Heartbeat) and decoded.node_id == 0
        assert _until_sentinel(ours) == []
        assert ours.error_frames == 2
        assert ours.last_error_frame is not None
        assert ours.last_error_frame.arbitration_id == CAN_ERR_LOSTARB
        with caplog.at_level(logging.WARNING, logger="canarm.bus"):
            ours.shutdown()
    assert caplog.messages == [
        f"canarm: socketcan {vcan0}: 2 error frame(s) received and ignored, last class 0x002"
    ]


@contextmanager
def _lockstep_bench(channel: str, emulator_bus: can.BusABC) -> Iterator[object]:
    """The emulator (in a thread, on ``emulator_bus``) and a host client on canarm's bus."""
    from drive_emulator import EmulatorCore, load_scenario
    from drive_emulator.runner import EmulatorRunner, RunnerConfig
    from host.config import HostConfig
    from host.drives.bus import open_bus
    from host.drives.client import ArmClient

    core = EmulatorCore(load_scenario("default"), Codec(), "lockstep")
    runner = EmulatorRunner(emulator_bus, core, RunnerConfig(host_timeout_s=30.0, once=True))
    thread = threading.Thread(target=runner.run, daemon=True)
    thread.start()
    hbus = open_bus("socketcan", channel, node_ids=[0, 1])
    try:
        yield ArmClient(hbus, HostConfig().joints)
    finally:
        runner.request_stop()
        thread.join(10.0)
        hbus.shutdown()
        emulator_bus.shutdown()


@pytest.mark.parametrize("emulator_bus", ["canarm", "plain python-can"])
def test_an_error_frame_does_not_estop_the_drives(vcan0: str, emulator_bus: str) -> None:
    """LOSTARB (0x002), common on a busy real bus, reads as node 0's Estop on a plain
    python-can socket. On canarm's bus the armed axes do not notice it."""
    from dbc.transport.settings import open_bus as emulator_open_bus

    ebus = emulator_open_bus("socketcan", vcan0) if emulator_bus == "canarm" else _plain(vcan0)
    with _lockstep_bench(vcan0, ebus) as client, _plain(vcan0) as tx:
        client.wait_present(10.0)  # type: ignore[attr-defined]
        client.bring_up(10.0)  # type: ignore[attr-defined]
        tx.send(_error_frame(CAN_ERR_LOSTARB))
        client.refresh_heartbeats(5.0)  # type: ignore[attr-defined]
        beats = [a.heartbeat for a in client.axes]  # type: ignore[attr-defined]
        assert client.bus.error_frames == 1  # type: ignore[attr-defined]
        client.idle_all()  # type: ignore[attr-defined]
    assert all(b is not None for b in beats)
    node0, node1 = beats
    assert node1.axis_state == AxisState.CLOSED_LOOP_CONTROL and node1.axis_error == 0
    if emulator_bus == "canarm":
        assert node0.axis_state == AxisState.CLOSED_LOOP_CONTROL and node0.axis_error == 0
    else:
        assert node0.axis_state == AxisState.IDLE
        assert node0.axis_error & AxisError.ESTOP_REQUESTED


def _numbered(i: int) -> can.Message:
    return _std(0x00E, struct.pack("<II", i, 0))  # node 0 Set_Input_Torque, numbered


def test_enobufs_is_real_on_a_full_queue_for_plain_python_can(throttled: str) -> None:
    failures = []
    with _plain(throttled) as tx:
        for i in range(100):
            try:
                tx.send(_numbered(i))
            except can.CanOperationError as exc:
                failures.append(exc.error_code)
    assert failures and set(failures) == {errno.ENOBUFS}


def _blast(channel: str, n: int, tx_retry_s: float) -> tuple[list[int], int, int]:
    """Send n numbered frames as fast as possible on canarm's bus; return the numbers heard
    by a receiver and the sender's (queue-full, dropped) counts."""
    from host.drives.bus import open_bus

    with _plain(channel) as rx, open_bus("socketcan", channel) as tx:
        tx.tx_retry_s = tx_retry_s  # type: ignore[attr-defined]
        for i in range(n):
            tx.send(_numbered(i))
        counts = (tx.tx_queue_full, tx.tx_dropped)  # type: ignore[attr-defined]
        tx.tx_retry_s = 1.0  # type: ignore[attr-defined]  # the sentinel must get through
        tx.send(_std(SENTINEL, SENTINEL_DATA))
        heard = [struct.unpack_from("<I", bytes(m.data))[0] for m in _until_sentinel(rx, 30.0)]
    return heard, *counts


def test_a_full_queue_is_ridden_out_by_retrying(throttled: str) -> None:
    heard, full, dropped = _blast(throttled, 100, tx_retry_s=1.0)
    assert full > 0 and dropped == 0
    assert heard == list(range(100))


def test_a_full_queue_drops_and_counts_when_retries_run_out(throttled: str) -> None:
    heard, full, dropped = _blast(throttled, 100, tx_retry_s=0.0)
    assert full > 0 and dropped == full
    assert len(heard) == 100 - dropped
    assert heard == sorted(heard) and len(set(heard)) == len(heard)  # in order, none twice


def _lockstep_record(channel: str, duration_s: float, tx_retry_s: float) -> tuple[object, int]:
    from dbc.transport.settings import open_bus as emulator_open_bus
    from host.arm.trajectories import load_trajectory
    from host.config import HostConfig
    from host.controllers import make_controller
    from host.run.loop import RunSettings, run_loop

    cfg = HostConfig()
    settings = RunSettings(duration_s=duration_s)
    ebus = emulator_open_bus("socketcan", channel, node_ids=[0, 1])
    ebus.tx_retry_s = tx_retry_s  # type: ignore[attr-defined]
    with _lockstep_bench(channel, ebus) as client:
        client.bus.tx_retry_s = tx_retry_s  # type: ignore[attr-defined]
        ref = load_trajectory("circle", cfg.arm).sample(
            np.arange(settings.cycles) / settings.rate_hz
        )
        client.wait_present(10.0)  # type: ignore[attr-defined]
        client.sim_reset(ref.q[0], ref.dq[0])  # type: ignore[attr-defined]
        client.bring_up(10.0)  # type: ignore[attr-defined]
        rec = run_loop(client, make_controller("ctpd", "default", cfg.arm), ref, settings)  # type: ignore[arg-type]
        client.idle_all()  # type: ignore[attr-defined]
        full = client.bus.tx_queue_full + ebus.tx_queue_full  # type: ignore[attr-defined]
        assert client.bus.tx_dropped == ebus.tx_dropped == 0  # type: ignore[attr-defined]
    return rec, full


def test_lockstep_over_a_saturated_queue_rides_out_enobufs(
    vcan0: str, crawling: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The emulator bursts 7 frames a step into a 4-frame queue draining one every 12.8 ms:
    ENOBUFS on every step, ridden out by retrying, never a crash, and the run is bit for bit
    the run on plain vcan. (The client's 20 ms step retry is tuned for 1 Mbit/s; a step takes
    ~130 ms at this rate, so it is lengthened here to keep the test about ENOBUFS. Each frame
    is retried for up to 2 s, 156 of the queue's 12.8 ms drains: a slow or descheduled
    machine (a software-emulated VM) waits longer, it does not drop.)"""
    import host.drives.protocol

    monkeypatch.setattr(host.drives.protocol, "_RETRY_S", 10.0)
    clean, full0 = _lockstep_record(vcan0, 0.03, tx_retry_s=2.0)
    slow, full = _lockstep_record(crawling, 0.03, tx_retry_s=2.0)
    assert full0 == 0
    assert full > 0, "the throttled queue never filled: the test proved nothing"
    assert not slow.partial, slow.stop_reason  # type: ignore[attr-defined]
    np.testing.assert_array_equal(slow.q, clean.q)  # type: ignore[attr-defined]
    np.testing.assert_array_equal(slow.tau, clean.tau)  # type: ignore[attr-defined]
    print(f"throttled lockstep: {full} frames met a full queue, none dropped")
