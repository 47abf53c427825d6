"""The emulator's I/O shell: a python-can bus on one side, :class:`EmulatorCore` on the other.

Lockstep: block on the bus, hand every frame to the core, send what it returns. Real time:
a pacer wakes every encoder period on the monotonic clock, drains the bus, advances the core
by the period and sends the cyclic frames. This is the only emulator code that reads a
clock or sleeps.

A host that falls silent is noticed here: once any host frame has been seen,
``host_timeout_s`` of wall time without one disarms every axis and, with ``once``, the
emulator exits. In lockstep, where simulated time stands still while the host is busy, a
slow or paused host is not a lost one: an emulator the host started (``parent_pid``) waits
as long as that process lives and exits when it is gone; a standalone one counts the
host's keep-alives (Sim_Host_Alive) as frames, and sends its own (Sim_Emulator_Alive) from a
thread, so that a host attached to it can tell a busy emulator from a dead one.
"""

from __future__ import annotations

import contextlib
import csv
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import can

from dbc import BROADCAST_NODE_ID, EchoFilter, Frame, SimEmulatorAlive
from dbc.ids import SIM_GLOBAL_NODE, SIM_KIND_EMULATOR_ALIVE, sim_arbitration_id
from dbc.transport.gcpause import CollectorPause
from dbc.transport.message import echoes_own_frames, frame_from_message, message_from_frame
from dbc.transport.settings import node_filters
from dbc.transport.udp import use_lockstep_spin

from .core import EmulatorCore, TimeMode
from .faults import DelayLine, FaultInjector, FaultSpec
from .pacing import WirePacer

_MAX_CATCH_UP = 10
"""Real time: at most this many periods simulated in one go after falling behind."""

__all__ = [
    "EmulatorRunner",
    "default_host_timeout",
    "RunnerConfig",
    "TruthRecord",
]


def truth_line(time_us: int, frame: Frame) -> str:
    """One line of the truth record (host/run/truth.py reads them)."""
    return f"{time_us},{frame.arbitration_id:x},{frame.data.hex()}\n"


class TruthRecord:
    """The truth record of ``RunnerConfig.truth_record_path``: lines gathered during a step
    and written, flushed, after its answer has been sent (off the step's critical path; a
    killed emulator loses at most the step it was answering)."""

    def __init__(self, path: Path) -> None:
        self._file = open(path, "w", encoding="ascii")
        self._lines: list[str] = []

    def sink(self, time_us: int, frame: Frame) -> None:
        self._lines.append(truth_line(time_us, frame))

    def flush(self) -> None:
        if self._lines:
            self._file.write("".join(self._lines))
            self._lines.clear()
            self._file.flush()

    def close(self) -> None:
        self.flush()
        self._file.close()


def default_host_timeout(mode: str, drives: Sequence[Any]) -> float:
    """Host silence (s) before disarming when --host-timeout is not given: 1 s, but none in
    real time where no drive has its watchdog on (an ODrive with its watchdog off, the
    factory setting, keeps its state through any silence)."""
    if mode == "realtime" and not any(d.firmware.enable_watchdog for d in drives):
        return math.inf
    return 1.0


@dataclass(frozen=True, slots=True)
class RunnerConfig:
    host_timeout_s: float = 1.0
    idle_timeout_s: float | None = None
    once: bool = False
    parent_pid: int | None = None
    record_path: Path | None = None
    faults: FaultSpec = FaultSpec()
    pace_bitrate: int | None = None
    """Pace every frame at its wire time on a bus of this bitrate (see pacing.py)."""
    truth_record_path: Path | None = None
    """Where the truth frames a host asks to keep off the bus go (host/run/truth.py)."""
    keepalive: bool | None = None
    """Send lockstep keep-alives (Sim_Emulator_Alive); None: when standalone (no
    ``parent_pid``), as a host attached to it needs them."""
    log: Callable[[str], None] | None = None
    """Where the runner's own lines go (an axis disarmed, a host lost); None: stderr, as
    ``canarm-drive`` writes them (an emulator in a thread: drive_emulator/inprocess.py)."""
    pause_collector: bool = True
    """Keep the cyclic garbage collector out of the loop's frames while ``run`` runs
    (``gc``); False leaves the process's collector alone (an emulator in someone else's
    process)."""


def _stderr_line(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


_IDLE_WAIT_S = 0.01
"""The lockstep loop's longest wait for a frame: how late it may see a stop request (at the
end of a run the host waits on it) against how often an idle loop wakes up."""


class EmulatorRunner:
    def __init__(self, bus: can.BusABC, core: EmulatorCore, config: RunnerConfig) -> None:
        self.bus = bus
        self.core = core
        self.config = config
        self._stop = False
        self._stop_reason = "stopped by signal"
        self._log = config.log or _stderr_line
        core.cansimple.on_first = self._log  # each kind of ignored frame, once, live
        core.cansimple.on_nodes_changed = self._follow_nodes
        self._record_file: IO[str] | None = None
        self._record: Any = None
        self._last_host: float | None = None
        self.send_errors = 0
        self.overruns = 0
        self.lost_periods = 0
        """Real time: periods skipped, not simulated, because the emulator fell too far behind."""
        # Interfaces such as udp_multicast hand a sender its own frames back: recognised here
        # and skipped, before decoding (and before any fault draws, so faults stay seeded).
        # canarm's udp bus has the kernel drop them instead (dbc/transport/udp.py).
        self._echo = EchoFilter() if echoes_own_frames(bus) else None
        spec = config.faults
        if spec.any:
            core.set_faults(spec)
        spec = core.faults
        self.faults = (
            FaultInjector(spec, core.seed, core.fault_counts) if spec.frame_faults else None
        )
        self._delay = (
            DelayLine(spec.delay_s, spec.jitter_s, core.seed, core.fault_counts)
            if spec.delayed and core.mode == TimeMode.REALTIME
            else None
        )
        self._disarms_logged = 0
        self._truth: TruthRecord | None = None
        if core.mode == TimeMode.LOCKSTEP:
            use_lockstep_spin(bus)  # udp: poll briefly before sleeping (dbc/transport/udp.py)
        self.pacer = WirePacer(config.pace_bitrate) if config.pace_bitrate else None
        self.gc = CollectorPause()
        """The cyclic collector runs only at ``gc.due`` points while ``run`` runs."""
        lockstep = core.mode == TimeMode.LOCKSTEP
        self._waits = lockstep and config.parent_pid is not None
        """Host silence is no loss: a lockstep host this process was started by is there as
        long as it lives (``_parent_gone``)."""
        self.keepalive: KeepAlive | None = None
        self.send_lock: threading.Lock | None = None
        """Held around every send while the keep-alive thread sends too."""

    # --- lifecycle ----------------------------------------------------------------------

    def request_stop(self, *_: object) -> None:
        """Stop at the loop's next turn (a signal handler: any arguments are ignored)."""
        self._stop = True

    def stop(self, reason: str) -> None:
        """Stop at the loop's next turn, ``run`` returning ``reason`` (from another thread)."""
        self._stop_reason = reason
        self._stop = True

    def install_signal_handlers(self) -> None:
        signal.signal(signal.SIGTERM, self.request_stop)
        signal.signal(signal.SIGINT, self.request_stop)

    def open_outputs(self) -> None:
        """Open (truncate) the files of ``record_path`` and ``truth_record_path``; ``run``
        does it first if it has not been done. A program calls it before it starts running,
        to refuse a path it cannot write as bad input. Raises ``OSError``, with nothing left
        open, if one of them cannot be opened."""
        config = self.config
        try:
            if config.record_path is not None and self._record_file is None:
                self._record_file = open(config.record_path, "w", newline="", encoding="utf-8")
                self._record = csv.writer(self._record_file)
                self._record.writerow(["t", "q1", "q2", "dq1", "dq2"])
                self.core.on_feedback = self._write_record
            if config.truth_record_path is not None and self._truth is None:
                self._truth = TruthRecord(config.truth_record_path)
                self.core.truth_sink = self._truth.sink
        except BaseException:
            self.close_outputs()
            raise

    def close_outputs(self) -> None:
        """Close what ``open_outputs`` opened (``run`` does it when it ends)."""
        if self._record_file is not None:
            self.core.on_feedback = None
            self._record_file.close()
            self._record_file = None
            self._record = None
        if self._truth is not None:
            self.core.truth_sink = None
            self._truth.close()
            self._truth = None

    def run(self) -> str:
        """Run until stopped; return why it stopped (for the exit log line)."""
        self.open_outputs()
        if self.config.pause_collector:
            self.gc.start()
        try:
            self.announce()
            if self.core.mode == TimeMode.LOCKSTEP:
                wanted = self.config.keepalive
                if wanted is None:
                    wanted = self.config.parent_pid is None
                if wanted:
                    self.send_lock = threading.Lock()
                    self.keepalive = KeepAlive(self.bus, self.core, self.send_lock)
                return self._run_lockstep()
            return self._run_realtime()
        finally:
            if self.keepalive is not None:
                self.keepalive.stop()
            self.gc.stop()
            self.core.disarm_all()
            self._log_disarms()
            if self._delay is not None:  # what is still on its way goes out now
                self._transmit(self._delay.due(float("inf")))
            self.close_outputs()

    def _follow_nodes(self, nodes: tuple[int, ...]) -> None:
        """A drive's node ID changed (Address, an SDO write, a reboot): a bus opened with
        receive filters for our nodes (``canarm-drive``'s) now passes the new ones."""
        if self.bus.filters is None:
            return
        with contextlib.suppress(can.CanError, NotImplementedError):
            self.bus.set_filters(node_filters(sorted({*nodes, BROADCAST_NODE_ID})))  # type: ignore[arg-type]
        self._log(f"canarm-drive: nodes now {','.join(map(str, nodes))}")

    def announce(self) -> None:
        """Send the power-on heartbeats (``run`` does it first)."""
        self._send(self.core.announce())

    def drain(self) -> int:
        """Handle every frame already received, without waiting; return how many.

        For a driver that runs host and emulator in one thread: instead of ``run`` in a
        thread of its own, the emulator takes its turn whenever the host waits for a frame,
        so no cycle pays for a thread hand-off.
        """
        n = 0
        while self._receive(0.0):
            n += 1
        return n

    def _log_disarms(self) -> None:
        """One line per axis that left closed loop, stamped with the monotonic clock (which
        every process on the machine shares): the emulator's own record of its safe states."""
        events = self.core.disarms
        if len(events) == self._disarms_logged:
            return
        now = time.monotonic()
        for e in events[self._disarms_logged :]:
            self._log(
                f"canarm-drive: node {e.node_id} disarmed at t = {e.time_us * 1e-6:.6f} s "
                f"(monotonic {now:.6f}): {e.reason}"
            )
        self._disarms_logged = len(events)

    def _write_record(self, time_us: int, q1: float, q2: float, dq1: float, dq2: float) -> None:
        self._record.writerow([f"{time_us * 1e-6:.6f}", repr(q1), repr(q2), repr(dq1), repr(dq2)])

    def _send(self, frames: Iterable[Frame]) -> None:
        if self.faults is not None:
            frames = self.faults.outgoing(list(frames)) + self.faults.flush()
        if self._delay is not None:
            now = time.monotonic()
            self._delay.push(list(frames), now)
            frames = self._delay.due(now)
        self._transmit(frames)

    def _transmit(self, frames: Iterable[Frame]) -> None:
        if self.pacer is not None:
            frames = self.pacer.paced(frames)
        for frame in frames:
            lock = self.send_lock
            try:
                if lock is None:
                    self.bus.send(message_from_frame(frame))
                else:
                    with lock:
                        self.bus.send(message_from_frame(frame))
            except can.CanError:
                self.send_errors += 1
                continue
            if self._echo is not None:
                self._echo.sent(frame.arbitration_id, frame.data, frame.is_remote)

    def _parent_gone(self) -> bool:
        pid = self.config.parent_pid
        if pid is None:
            return False
        if os.getppid() != pid:
            return True
        return False

    def _host_check(self, now: float, started: float) -> str | None:
        """Why to stop (or disarm) now, if at all."""
        if self._stop:
            return self._stop_reason
        if self._parent_gone():
            return "parent process exited"
        last = self._last_host
        if last is not None and now - last > self.config.host_timeout_s and not self._waits:
            return f"host silent for more than {self.config.host_timeout_s:g} s"
        idle = self.config.idle_timeout_s
        if last is None and idle is not None and now - started > idle:
            return f"no host within {idle:g} s"
        return None

    def _receive(self, timeout: float) -> bool:
        """Hand one received frame (if any) to the core; False if nothing arrived."""
        msg = self.bus.recv(timeout)
        if msg is None:
            return False
        if msg.arbitration_id == _EMULATOR_ALIVE_ID and self.keepalive is not None:
            return True  # our own keep-alive (or another emulator's): nothing for the core
        echo = self._echo
        if echo is not None and echo.is_echo(
            msg.arbitration_id, bytes(msg.data), msg.is_remote_frame
        ):
            return True
        frame = frame_from_message(msg)
        if self.faults is not None and not self.faults.accept(frame):
            return True
        if self.pacer is not None:
            # The bus stamps arrival on the wall clock; the pacer runs on the monotonic one.
            age = time.time() - msg.timestamp if msg.timestamp else 0.0
            self.pacer.received(frame, time.monotonic() - min(max(age, 0.0), 1.0))
        before = self.core.host_frames
        self._send(self.core.handle(frame))
        self.core.flush_truth()  # after the answer went out (core.flush_truth)
        if self._truth is not None:
            self._truth.flush()
        if self.core.host_frames != before:
            self._last_host = time.monotonic()
        return True

    def _on_host_loss(self, reason: str) -> str | None:
        """Make safe after a problem; return the reason if the emulator should exit."""
        self.core.disarm_all()
        self._log_disarms()
        if self._stop or self._parent_gone() or self.config.once or self._last_host is None:
            return reason  # (no host since the start or the last one left: the idle timeout)
        # A standalone emulator outlives its host: make safe, wait for the next one.
        self._log(f"canarm-drive: {reason}; axes disarmed, waiting for a host")
        self._last_host = None
        return None

    # --- lockstep -------------------------------------------------------------------------

    def _run_lockstep(self) -> str:
        started = time.monotonic()
        while True:
            # A stop request (SIGTERM) is seen only after this wait: Python resumes an
            # interrupted wait once the handler has run (and the signal may reach another
            # of the process's threads, not interrupting it at all).
            self._receive(_IDLE_WAIT_S)
            self._log_disarms()
            now = time.monotonic()
            if self.gc.due(now):  # between two frames: at most once a second
                self.gc.collect()
            reason = self._host_check(now, started)
            if reason is not None:
                if self._on_host_loss(reason) is not None:
                    return reason
                started = time.monotonic()

    # --- real time ---------------------------------------------------------------------------

    def _run_realtime(self) -> str:
        period_us = round(self.core.scenario.encoder_period_s * 1e6)
        period = period_us * 1e-6
        started = time.monotonic()
        deadline = started + period
        while True:
            while self._receive(0.0):  # drain everything that arrived
                pass
            lag = time.monotonic() - deadline
            steps = 1
            if lag > period:  # fell behind: catch up in simulated time, count the overrun
                steps += int(lag // period)
                self.overruns += 1
                if steps > _MAX_CATCH_UP:
                    # A machine too slow for real time: catching up all of it would take
                    # longer still and never end. Time is lost instead, and counted.
                    self.lost_periods += steps - _MAX_CATCH_UP
                    deadline += period * (steps - _MAX_CATCH_UP)
                    steps = _MAX_CATCH_UP
            self._send(self.core.advance(period_us * steps))
            self._log_disarms()
            deadline += period * steps
            reason = self._host_check(time.monotonic(), started)
            if reason is not None:
                if self._on_host_loss(reason) is not None:
                    return reason
                started = time.monotonic()
            now = time.monotonic()
            if self.gc.due(now) and deadline - now > 0.5 * period:
                self.gc.collect()
            # Sleep until the deadline, handing over frames that arrive meanwhile (and
            # releasing delayed frames as they fall due).
            while (left := deadline - time.monotonic()) > 0:
                delay = self._delay
                if delay is not None:
                    self._transmit(delay.due(time.monotonic()))
                    release = delay.next_release
                    if release is not None:
                        left = min(left, max(0.0, release - time.monotonic()))
                self._receive(left)


KEEPALIVE_PERIOD_S = 0.1
"""How often a standalone lockstep emulator says it is there (Sim_Emulator_Alive)."""
_EMULATOR_ALIVE_ID = sim_arbitration_id(SIM_GLOBAL_NODE, SIM_KIND_EMULATOR_ALIVE)


class KeepAlive:
    """The thread that sends a standalone lockstep emulator's Sim_Emulator_Alive frames,
    also while the main thread computes a step. It sends on the bus directly (python-can's
    send is safe beside the main thread's), past fault injection and pacing: the frames are
    the bench's, not a drive's."""

    def __init__(
        self,
        bus: can.BusABC,
        core: EmulatorCore,
        lock: threading.Lock,
        period_s: float = KEEPALIVE_PERIOD_S,
    ) -> None:
        self._bus = bus
        self._lock = lock
        self._core = core
        self._period_s = period_s
        self.sent = 0
        self.send_errors = 0
        self._halt = threading.Event()
        self._thread = threading.Thread(
            target=self._run, name="canarm-drive keep-alive", daemon=True
        )
        self._thread.start()

    def _run(self) -> None:
        codec, core = self._core.codec, self._core
        while not self._halt.wait(self._period_s):
            frame = codec.encode(SimEmulatorAlive((self.sent + 1) & 0xFFFFFFFF, core.last_step))
            try:
                with self._lock:
                    self._bus.send(message_from_frame(frame))
            except (can.CanError, OSError):
                self.send_errors += 1
                continue
            self.sent += 1

    def stop(self) -> None:
        self._halt.set()
        self._thread.join(timeout=2.0)
