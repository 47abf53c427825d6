"""A babbling node: a thread in the emulator process that floods the bus with junk frames.

The fault a bench must survive when a node's firmware runs away and transmits without end.
It is a node of its own (its own bus connection, so the emulator hears it like the host
does), sends DLC-8 frames with seeded random payloads on one standard identifier at a fixed
rate of wall time, starting when the emulator's simulated time reaches ``babble_start_s``,
and is bounded twice: at most ``babble_count`` frames and ``babble_duration_s`` of wall
time (both capped in :mod:`drive_emulator.faults`). This is I/O (a thread, a clock, sleep):
the emulator's sans-IO core knows nothing of it.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from types import TracebackType

import can
import numpy as np

from .faults import FaultSpec

__all__ = ["Babbler"]

_BURST_S = 0.002
"""Wake at most every 2 ms and send what fell due meanwhile (sleep cannot pace 10 kHz)."""


class Babbler:
    """``with Babbler(open_bus, spec, seed, sim_time_us):`` floods the bus for the block.

    No interface that python-can offers between processes models arbitration, so a flood on
    0x000 costs the other nodes CPU time and receive-queue space here, not bus time as it
    would on a wire (where it would starve every frame of a higher identifier).
    """

    def __init__(
        self,
        open_bus: Callable[[], can.BusABC],
        spec: FaultSpec,
        seed: int,
        sim_time_us: Callable[[], int],
    ) -> None:
        self._open_bus = open_bus
        self.spec = spec
        self._rng = np.random.default_rng([seed, 0xBAB1])
        self._sim_time_us = sim_time_us
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.sent = 0
        self.send_errors = 0
        self.started_at: float | None = None
        """Monotonic time of the first junk frame (None: the flood never started)."""

    def __enter__(self) -> Babbler:
        self._thread = threading.Thread(target=self._run, name="babbler", daemon=True)
        self._thread.start()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)

    def _run(self) -> None:
        s = self.spec
        start_us = round(s.babble_start_s * 1e6)
        while self._sim_time_us() < start_us:
            if self._stop.wait(0.001):
                return
        bus = self._open_bus()
        try:
            self._flood(bus)
        finally:
            bus.shutdown()

    def _flood(self, bus: can.BusABC) -> None:
        s = self.spec
        period = 1.0 / s.babble_hz
        begin = time.monotonic()
        self.started_at = begin
        end = begin + s.babble_duration_s
        payloads = self._rng.integers(0, 256, size=(min(s.babble_count, 4096), 8), dtype=np.uint8)
        while not self._stop.is_set() and self.sent < s.babble_count:
            now = time.monotonic()
            if now >= end:
                return
            due = min(s.babble_count, int((now - begin) / period) + 1)
            while self.sent < due:
                data = bytes(payloads[self.sent % len(payloads)])
                msg = can.Message(arbitration_id=s.babble_id, data=data, is_extended_id=False)
                try:
                    bus.send(msg)
                except can.CanError:
                    self.send_errors += 1
                self.sent += 1
            while bus.recv(0.0) is not None:  # a node reads its bus; an unread queue only grows
                pass
            self._stop.wait(min(_BURST_S, max(0.0, end - time.monotonic())))
