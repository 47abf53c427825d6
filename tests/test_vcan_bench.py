"""The bench over a real SocketCAN bus, as separate processes: ``canarm play --attach`` and
``canarm-drive`` on vcan, lockstep and real time, with a host that dies.

Skips without AF_CAN (this kernel). Runs on a Linux box with vcan up (scripts/setup-vcan.sh)
and in scripts/test-vcan's VM, which sets:

- ``CANARM_VCAN``: the lockstep run's interface (default vcan0); ``CANARM_VCAN_RT``: the
  real-time runs' (default the same).
- ``CANARM_VCAN_OUT``: keep each test's results (metrics, trace, bus.log, emulator.log)
  under this folder instead of a temporary one.
- ``CANARM_VCAN_REFERENCE``: a folder with a ``canarm play --duration 3`` run over
  udp_multicast; the vcan trace must equal it byte for byte. Without it the test makes one.
- ``CANARM_VCAN_RT_RATE``: the real-time control rate (default 1000 Hz). Under software
  emulation (the VM) Python is ~20x slower than here and a 1 kHz loop cannot keep up.

Nothing here asserts speed; waits are for conditions, with generous deadlines because the
VM is slow.
"""

from __future__ import annotations

import json
import os
import signal
import statistics
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import can
import cantools
import pytest
from conftest import has_af_can

from dbc import AxisError, AxisState, Codec, Frame, Heartbeat

pytestmark = [
    pytest.mark.socketcan,
    pytest.mark.skipif(not has_af_can(), reason="no AF_CAN in this kernel (CONFIG_CAN is not set)"),
]

ROOT = Path(__file__).resolve().parents[1]
CANARM = [sys.executable, "-c", "from host.cli import main; main()"]
LOCKSTEP_CH = os.environ.get("CANARM_VCAN", "vcan0")
REALTIME_CH = os.environ.get("CANARM_VCAN_RT", LOCKSTEP_CH)
RT_RATE = os.environ.get("CANARM_VCAN_RT_RATE", "1000")
SLOW = 600.0  # seconds: a deadline for anything that includes starting Python in the VM


def _need(channel: str) -> list[str]:
    if not Path(f"/sys/class/net/{channel}").exists():
        pytest.skip(f"{channel} is not up: run scripts/setup-vcan.sh {channel}")
    return ["--interface", "socketcan", "--channel", channel]


@pytest.fixture
def results(request: pytest.FixtureRequest, tmp_path: Path) -> Path:
    keep = os.environ.get("CANARM_VCAN_OUT")
    if not keep:
        return tmp_path
    out = Path(keep) / request.node.name
    out.mkdir(parents=True, exist_ok=True)
    return out


def _wait(what: str, cond, deadline_s: float = SLOW, poll_s: float = 0.05) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + deadline_s
    while not cond():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out after {deadline_s:g} s waiting for {what}")
        time.sleep(poll_s)


@contextmanager
def _emulator(bus: list[str], mode: str, log: Path) -> Iterator[subprocess.Popen[bytes]]:
    """A standalone canarm-drive, up (its start line logged) before the block starts."""
    with open(log, "wb") as f:
        proc = subprocess.Popen(
            [sys.executable, "-m", "drive_emulator", *bus, "--mode", mode,
             "--host-timeout", "1", "--idle-timeout", str(SLOW)],
            stdout=f, stderr=subprocess.STDOUT, cwd=ROOT,
        )  # fmt: skip
    try:

        def up() -> bool:
            assert proc.poll() is None, f"the emulator exited: {log.read_text()}"
            return "canarm-drive: nodes 0,1" in log.read_text()

        _wait("the emulator to start", up)
        yield proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def _play(out: Path, *args: str) -> subprocess.CompletedProcess[str]:
    res = subprocess.run(
        [*CANARM, "play", "--out", str(out), "--quiet", *args],
        capture_output=True,
        text=True,
        timeout=SLOW,
        cwd=ROOT,
    )
    (out / "play.log").write_text(res.stdout + res.stderr)
    return res


def _metrics(out: Path) -> dict:  # type: ignore[type-arg]
    return json.loads((out / "metrics.json").read_text())


def _reference(tmp_path: Path) -> Path:
    given = os.environ.get("CANARM_VCAN_REFERENCE")
    if given:
        return Path(given)
    ref = tmp_path / "udp-reference"
    res = _play(ref, "--duration", "3")  # the emulator canarm starts, over udp_multicast
    assert res.returncode == 0, res.stderr
    return ref


def test_lockstep_playback_over_vcan(results: Path, tmp_path: Path) -> None:
    """The udp_multicast tier's lockstep bounds, over socketcan, and the same run bit for bit."""
    bus = _need(LOCKSTEP_CH)
    with _emulator(bus, "lockstep", results / "emulator.log") as drive:
        res = _play(results, "--attach", *bus, "--duration", "3")
        assert res.returncode == 0, res.stderr
        assert drive.poll() is None  # a standalone emulator outlives its host
    assert drive.returncode == 0
    exit_line = (results / "emulator.log").read_text().strip().splitlines()[-1]
    assert "canarm-drive: exit (stopped by signal); steps 3000" in exit_line, exit_line
    assert "malformed 0, send errors 0" in exit_line, exit_line
    m = _metrics(results)
    assert m["cycles"] == 3000 and m["partial"] is False and m["mode"] == "lockstep"
    assert m["rms_cartesian_error_m"] <= 2e-3
    # (no real-time-factor bound: under emulation lockstep is slower than real time)
    ref = _reference(tmp_path)
    assert (results / "trace.csv").read_bytes() == (ref / "trace.csv").read_bytes()
    db = cantools.database.load_file(ROOT / "dbc" / "canarm.dbc")
    n = 0
    for msg in can.LogReader(results / "bus.log"):
        assert msg.channel == LOCKSTEP_CH
        spec = db.get_message_by_frame_id(msg.arbitration_id)
        if not msg.is_remote_frame:
            db.decode_message(spec.frame_id, msg.data)
        n += 1
    assert n == m["frames_sent"] + m["frames_received"]


@dataclass
class _Beat:
    t: float
    node: int
    state: int
    error: int


@dataclass
class _Listener:
    """Heartbeats heard on the bus by a third party (kernel receive timestamps)."""

    beats: list[_Beat] = field(default_factory=list)
    stop: threading.Event = field(default_factory=threading.Event)

    def since(self, t0: float, node: int) -> list[_Beat]:
        return [b for b in list(self.beats) if b.node == node and b.t >= t0]


@contextmanager
def _listen(channel: str) -> Iterator[_Listener]:
    from host.bus import open_bus

    heard = _Listener()
    codec = Codec()
    bus = open_bus("socketcan", channel, node_ids=[0, 1])

    def loop() -> None:
        while not heard.stop.is_set():
            msg = bus.recv(0.1)
            if msg is None or msg.is_remote_frame or msg.is_extended_id:
                continue
            decoded = codec.decode(Frame(msg.arbitration_id, bytes(msg.data)))
            if isinstance(decoded, Heartbeat):
                b = _Beat(msg.timestamp, decoded.node_id, decoded.axis_state, decoded.axis_error)
                heard.beats.append(b)

    thread = threading.Thread(target=loop, daemon=True)
    thread.start()
    try:
        yield heard
    finally:
        heard.stop.set()
        thread.join(10)
        bus.shutdown()


def _armed(b: _Beat) -> bool:
    return b.state == AxisState.CLOSED_LOOP_CONTROL and b.error == 0


def test_realtime_over_vcan_heartbeats_and_the_watchdog(results: Path) -> None:
    """A real-time run completes and tracks; then a host that is SIGKILLed mid-run: both
    drives' watchdogs disarm them (IDLE, WATCHDOG_TIMER_EXPIRED in their heartbeats), the
    emulator logs the silence, and stays up for the next host."""
    bus = _need(REALTIME_CH)
    rate = float(RT_RATE)
    with (
        _emulator(bus, "realtime", results / "emulator.log") as drive,
        _listen(REALTIME_CH) as heard,
    ):
        run = results / "run"
        run.mkdir(exist_ok=True)
        t_run = time.time()
        res = _play(run, "--attach", *bus, "--mode", "realtime", "--duration", "4",
                    "--rate", RT_RATE)  # fmt: skip
        assert res.returncode == 0, res.stderr
        m = _metrics(run)
        assert m["mode"] == "realtime" and m["partial"] is False
        assert m["cycles"] == round(4 * rate)
        assert m["rms_cartesian_error_m"] <= 5e-3  # the udp tier's real-time bound
        assert 0.8 < m["real_time_factor"] < 1.2
        # Cyclic heartbeats while armed, every 100 ms (loosely: the VM is slow).
        for node in (0, 1):
            armed = [b.t for b in heard.since(t_run, node) if _armed(b)]
            assert len(armed) >= 10, f"node {node}: {len(armed)} armed heartbeats"
            gaps = [b - a for a, b in zip(armed, armed[1:], strict=False)]
            assert 0.05 <= statistics.median(gaps) <= 0.2, gaps

        # A host that dies: SIGKILL, no goodbye frames.
        dying = results / "killed"
        dying.mkdir(exist_ok=True)
        t_start = time.time()
        host = subprocess.Popen(
            [*CANARM, "play", "--attach", *bus, "--mode", "realtime", "--duration", "120",
             "--rate", RT_RATE, "--quiet", "--out", str(dying)],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT,
        )  # fmt: skip
        try:
            _wait(
                "both axes armed by the second host",
                lambda: all(
                    len([b for b in heard.since(t_start, n) if _armed(b)]) >= 3 for n in (0, 1)
                ),  # fmt: skip
            )
            t_kill = time.time()
            host.kill()
        finally:
            if host.poll() is None:
                host.kill()
            host.wait(60)

        def disarmed(node: int) -> bool:
            return any(
                b.state == AxisState.IDLE and b.error & AxisError.WATCHDOG_TIMER_EXPIRED
                for b in heard.since(t_kill, node)
            )

        _wait("both axes disarmed by their watchdogs", lambda: disarmed(0) and disarmed(1), 60)
        log = results / "emulator.log"
        _wait(
            "the emulator to log the silent host",
            lambda: "host silent for more than 1 s; axes disarmed" in log.read_text(),
            60,
        )
        assert drive.poll() is None  # waiting for the next host
        for node in (0, 1):
            first = next(b for b in heard.since(t_kill, node) if b.state == AxisState.IDLE)
            (results / f"watchdog-node{node}.txt").write_text(
                f"killed at {t_kill:.3f}; first IDLE heartbeat {first.t - t_kill:.3f} s later, "
                f"errors 0x{first.error:x}\n"
            )
    exit_line = log.read_text().strip().splitlines()[-1]
    assert "canarm-drive: exit (stopped by signal)" in exit_line, exit_line
