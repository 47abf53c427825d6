"""Bus logs in python-can's ASC and BLF formats, and a bus already in use by another run
(separate processes over udp_multicast)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import numpy as np
import pytest
from bench_helpers import wait_for_truth

from dbc import load_database
from host.arm.trajectories import load_trajectory
from host.config import HostConfig
from host.controllers import make_controller
from host.run.loop import RunSettings
from host.run.session import BusChoice, run_session
from host.studies.replay import replay

ROOT = Path(__file__).resolve().parents[1]
CANARM = [sys.executable, "-c", "from host.cli.main import main; main()"]


@pytest.mark.crossprocess
@pytest.mark.parametrize("fmt", ["asc", "blf"])
def test_asc_and_blf_bus_logs_hold_every_frame_and_replay(tmp_path: Path, fmt: str) -> None:
    cfg = HostConfig()
    settings = RunSettings(duration_s=0.2)
    ref = load_trajectory("circle", cfg.arm).sample(np.arange(settings.cycles) / 1000.0)
    ctrl = make_controller("ctpd", "default", cfg.arm)
    result = run_session(ctrl, ref, settings, cfg, BusChoice(), tmp_path, log_format=fmt)
    assert not result.record.partial, result.record.stop_reason
    log = tmp_path / f"bus.{fmt}"
    assert not (tmp_path / "bus.log").exists()
    frames = list(can.LogReader(str(log)))
    s = result.stats
    assert len(frames) == s.frames_sent + s.frames_received
    assert sum(m.is_rx for m in frames) == s.frames_received  # directions kept
    again = replay(log, "default", 0, tmp_path / "replay")
    assert again.identical and again.steps == 200, again.first_divergence


# python-can's BLFWriter compresses its frames in containers of 128 KiB of 48-byte objects
# (one object may be split across two, hence the + 1).
BLF_CONTAINER_FRAMES = 128 * 1024 // 48 + 1


@pytest.mark.crossprocess
def test_a_blf_log_stays_readable_when_the_host_is_killed(tmp_path: Path) -> None:
    # SIGKILL leaves no chance to finish the file: what the writer had compressed and
    # written is readable, and only the container it was filling (and the client's queue
    # of at most 64 frames) is lost.
    proc = subprocess.Popen(
        [*CANARM, "play", "--duration", "30", "--log-format", "blf", "--out", str(tmp_path)],
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        # ~3,500 steps in: ~20,000 frames, several containers.
        wait_for_truth(proc, tmp_path, 200_000, 60.0)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
    summary = tmp_path / "emulator.json"  # the emulator stops on its parent's death
    deadline = time.monotonic() + 30.0
    while not summary.exists():
        assert time.monotonic() < deadline
        time.sleep(0.05)
    stats = json.loads(summary.read_text())["stats"]
    on_bus = stats["frames_in"] + stats["frames_out"]
    frames = list(can.BLFReader(str(tmp_path / "bus.blf")))
    assert stats["steps"] < 30000  # killed during the run
    assert BLF_CONTAINER_FRAMES - 1 <= len(frames) <= on_bus + 6  # (+ frames in flight)
    assert on_bus - len(frames) <= BLF_CONTAINER_FRAMES + 64 + 6
    db = load_database()
    for m in frames:  # whole frames, every one of the DBC's
        spec = db.get_message_by_frame_id(m.arbitration_id)
        if not m.is_remote_frame:
            db.decode_message(spec.frame_id, m.data)


def _bus() -> list[str]:
    group = f"ff11::c4a2:b05e:{os.getpid() & 0xFFFF:x}"
    port = str(20000 + (os.getpid() * 13) % 40000)
    return ["--interface", "udp_multicast", "--channel", group, "--port", port]


@pytest.mark.crossprocess
def test_a_bus_in_use_by_another_run_is_refused_in_one_line(tmp_path: Path) -> None:
    bus = _bus()
    drive = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "drive_emulator",
            *bus,
            "--idle-timeout",
            "60",
        ],
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    host = None
    try:
        assert drive.stderr is not None and "canarm-drive: nodes 0,1" in drive.stderr.readline()
        # A second emulator for the same nodes on the same channel and port.
        second = subprocess.run(
            [sys.executable, "-m", "drive_emulator", *bus, "--idle-timeout", "5"],
            capture_output=True,
            text=True,
            timeout=60,
            cwd=ROOT,
        )
        assert second.returncode == 2
        assert second.stderr.count("\n") == 1 and "node(s) 0, 1 already answer" in second.stderr
        # A second host on the bus of a run in progress.
        host = subprocess.Popen(
            [
                *CANARM,
                "play",
                "--attach",
                *bus,
                "--duration",
                "60",
                "--quiet",
                "--out",
                str(tmp_path / "a"),
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            cwd=ROOT,
        )
        log = tmp_path / "a" / "bus.log"
        while not log.exists() or log.stat().st_size < 50_000:
            assert host.poll() is None
        other = subprocess.run(
            [
                *CANARM,
                "play",
                "--attach",
                *bus,
                "--duration",
                "1",
                "--quiet",
                "--out",
                str(tmp_path / "b"),
            ],
            capture_output=True,
            text=True,
            timeout=60,
            cwd=ROOT,
        )
        assert other.returncode == 2 and other.stderr.count("\n") == 1, other.stderr
        assert "is in use by another run: another host is sending" in other.stderr
        assert "Traceback" not in other.stderr
        assert not (tmp_path / "b" / "bus.log").exists()
    finally:
        for proc in (host, drive):
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGINT if proc is host else signal.SIGTERM)
                proc.communicate(timeout=30)


def test_a_recorded_answer_split_by_a_retry_is_still_the_answer() -> None:
    """A retry's request logged in the middle of an answer already on its way (the host timed
    out just before reading it) does not cut the answer; a later, incomplete republication
    (frames lost) does not replace a complete one."""
    from dbc import Codec, EncoderEstimates, SimAxisTruth, SimStatus, SimStep, SimStepDone
    from host.studies.replay import _recorded_answers

    codec = Codec()

    def msg(m: object, rx: bool) -> can.Message:
        f = codec.encode(m)  # type: ignore[arg-type]
        return can.Message(
            arbitration_id=f.arbitration_id, data=f.data, is_extended_id=f.is_extended, is_rx=rx
        )

    batch = [
        EncoderEstimates(0, 1.0, 0.0),
        SimAxisTruth(0, 1.0, 0.0),
        EncoderEstimates(1, 2.0, 0.0),
        SimAxisTruth(1, 2.0, 0.0),
    ]
    done = SimStepDone(1, SimStatus.OK, 4)
    log = [msg(SimStep(1, 1000, 2), False)]
    log += [msg(m, True) for m in batch[:2]]
    log += [msg(SimStep(1, 1000, 0, 1), False)]  # the retry, logged mid-answer
    log += [msg(m, True) for m in batch[2:]] + [msg(done, True)]
    log += [msg(m, True) for m in batch[1:]] + [msg(done, True)]  # republished, one lost
    want = [(codec.encode(m).arbitration_id, codec.encode(m).data) for m in [*batch, done]]
    assert _recorded_answers(log, codec)[("step", 1)] == want


def test_the_client_logs_every_frame_in_order_while_it_waits() -> None:
    """Log lines are written when the client is about to wait, in send/receive order; none
    is dropped, and ``flush_log`` hands over the rest."""
    from dbc import Codec, Heartbeat, RemoteRequest, SetInputTorque
    from host.drives.client import ArmClient

    channel = f"log-order-{os.getpid()}"
    host_bus = can.Bus(interface="virtual", channel=channel)
    drive_bus = can.Bus(interface="virtual", channel=channel)
    logged: list[can.Message] = []
    try:
        client = ArmClient(host_bus, HostConfig().joints, log=logged.append, channel_name="can0")
        codec = Codec()
        client.send(RemoteRequest(0, 0x01))
        beat = codec.encode(Heartbeat(0, 0, 8, 0, False))
        drive_bus.send(
            can.Message(arbitration_id=beat.arbitration_id, data=beat.data, is_extended_id=False)
        )
        assert client.poll(0.5) is not None  # taken at once: nothing logged yet
        assert logged == []
        client.send(SetInputTorque(0, 0.5))
        assert client.poll(0.01) is None  # about to wait: everything so far is written
        assert [(m.arbitration_id, m.is_rx) for m in logged] == [
            (0x001, False),
            (0x001, True),
            (0x00E, False),
        ]
        assert all(m.channel == "can0" for m in logged)
        client.send(SetInputTorque(0, 0.25))
        client.flush_log()
        assert len(logged) == 4 and logged[-1].arbitration_id == 0x00E
        for _ in range(100):  # a client that never waits still logs as it goes
            client.send(SetInputTorque(0, 0.0))
        assert len(logged) >= 4 + 100 - 64
    finally:
        host_bus.shutdown()
        drive_bus.shutdown()
