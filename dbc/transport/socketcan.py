"""python-can's SocketCAN bus with the two rules a bench needs on a real socket.

1. **Error frames are not data.** The kernel hands error frames (bus-off, lost arbitration,
   missing ACK, controller overruns) to every socket that asks, and python-can asks: they
   arrive as messages whose ``arbitration_id`` is the error *class*, as a standard id.
   ``CAN_ERR_TX_TIMEOUT`` (0x001) then reads as a heartbeat of node 0 and
   ``CAN_ERR_LOSTARB`` (0x002) as an Estop for node 0. They are counted here
   (``error_frames``, the last one kept in ``last_error_frame``) and never returned.
2. **A full transmit queue is not a crash.** ``send`` fails with ``ENOBUFS`` when the
   interface's queueing discipline is full (a real adapter on a saturated bus, or with no
   other node to ACK). The frame is retried for up to ``tx_retry_s`` (default 1 ms: about
   seven frame times at 1 Mbit/s, one control period at 1 kHz), then dropped: a torque
   command older than that is stale, and both sides already survive a lost frame (lockstep
   retries the step, the drives' watchdogs cover real time). ``tx_queue_full`` counts the
   frames that met a full queue, ``tx_dropped`` those that were given up; other send errors
   (interface down) are raised as before.

Shutdown logs one warning line with these counts when any is non-zero. Registered as the
python-can interface ``canarm_socketcan``.
"""

from __future__ import annotations

import errno
import logging
import time
from typing import Any

import can
from can.interfaces.socketcan import SocketcanBus

__all__ = ["BenchSocketcanBus"]

_log = logging.getLogger("canarm.bus")
_QUEUE_FULL = frozenset({errno.ENOBUFS, errno.EAGAIN})
_BACKOFF_S = 1e-4


def _queue_full(exc: can.CanOperationError) -> bool:
    if exc.error_code in _QUEUE_FULL:
        return True
    # python-can's own wait for a writable socket ends in this, with no errno.
    return exc.error_code is None and "buffer full" in str(exc)


class BenchSocketcanBus(SocketcanBus):
    """``SocketcanBus`` that counts and drops error frames and rides out ``ENOBUFS``."""

    def __init__(
        self, channel: str = "", *, program: str = "canarm", tx_retry_s: float = 1e-3, **kwargs: Any
    ) -> None:
        self.program = program
        self.tx_retry_s = tx_retry_s
        self.error_frames = 0
        self.last_error_frame: can.Message | None = None
        self.tx_queue_full = 0
        self.tx_dropped = 0
        super().__init__(channel, **kwargs)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        msg, filtered = super()._recv_internal(timeout)
        if msg is not None and msg.is_error_frame:
            self.error_frames += 1
            self.last_error_frame = msg
            return None, filtered  # BusABC.recv waits on for the rest of its timeout
        return msg, filtered

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        give_up: float | None = None
        while True:
            try:
                super().send(msg, timeout)
                return
            except can.CanOperationError as exc:
                if not _queue_full(exc):
                    raise
                now = time.monotonic()
                if give_up is None:
                    self.tx_queue_full += 1
                    give_up = now + self.tx_retry_s
                if now >= give_up:
                    self.tx_dropped += 1
                    return
            time.sleep(_BACKOFF_S)

    def counters_line(self) -> str | None:
        """The shutdown summary, or None when nothing happened."""
        if not (self.error_frames or self.tx_queue_full):
            return None
        parts = []
        if self.tx_queue_full:
            parts.append(
                f"transmit queue full (ENOBUFS) for {self.tx_queue_full} frame(s), "
                f"{self.tx_dropped} dropped after {self.tx_retry_s * 1e3:g} ms of retries"
            )
        if self.error_frames:
            last = self.last_error_frame
            cls = f", last class 0x{last.arbitration_id:03x}" if last is not None else ""
            parts.append(f"{self.error_frames} error frame(s) received and ignored{cls}")
        return f"{self.program}: socketcan {self.channel}: " + "; ".join(parts)

    def shutdown(self) -> None:
        if not self._is_shutdown:
            line = self.counters_line()
            if line is not None:
                _log.warning("%s", line)
        super().shutdown()
