"""The live view's observer of the control loop: O(1) per cycle, never blocking, never raising.

``run_loop`` calls the observer after every recorded cycle. At most once per view period
(1/30 s of wall time) it notes the cycle's row and the drives' states in a one-slot mailbox
and wakes the publisher thread, which does the encoding and the sending. A view frame that
the publisher has not taken when the next one is due is replaced (counted as dropped); so
is one the observer cannot post at once. Control frames are never delayed for the view.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

__all__ = ["VIEW_PERIOD_S", "ViewFrame", "ViewObserver", "StatesSource"]

VIEW_PERIOD_S = 1.0 / 30.0
"""Wall time between two view frames: 30 updates/s (what the view costs a lockstep run is
the client's work per update: docs/live-view.md)."""


class StatesSource(Protocol):
    """What the observer asks of the loop's client (``host.drives.client.ArmClient``)."""

    def axis_states(self) -> dict[int, tuple[int, int] | None]: ...


@dataclass(frozen=True, slots=True)
class ViewFrame:
    """One view frame: the record, its complete row, the drives' (state, error) then."""

    rec: Any
    k: int
    states: dict[int, tuple[int, int] | None]


class ViewObserver:
    """The loop's observer (``observe(rec, k, client)``) feeding a one-slot mailbox.

    ``take(timeout_s)`` is the publisher's side: the newest frame, or None after the
    timeout. ``sent``/``dropped`` count frames taken and frames replaced or not posted.
    """

    def __init__(
        self,
        period_s: float = VIEW_PERIOD_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.period_s = period_s
        self._clock = clock
        self._last = -float("inf")
        self._slot: ViewFrame | None = None
        self._lock = threading.Lock()
        self._ready = threading.Event()
        self.posted = 0
        self.taken = 0
        self.dropped = 0

    def __call__(self, rec: Any, k: int, client: StatesSource) -> None:
        try:
            now = self._clock()
            if now - self._last < self.period_s:
                return
            self._last = now
            if not self._lock.acquire(blocking=False):  # the publisher is taking one
                self.dropped += 1
                return
            try:
                if self._slot is not None:
                    self.dropped += 1  # not taken in a whole view period: the newer wins
                self._slot = ViewFrame(rec, k, client.axis_states())
                self.posted += 1
            finally:
                self._lock.release()
            self._ready.set()
        except Exception:  # the view must never end a run
            self.dropped += 1

    def take(self, timeout_s: float) -> ViewFrame | None:
        """The newest frame posted (emptying the slot), or None if none came in time."""
        if not self._ready.wait(timeout_s):
            return None
        with self._lock:
            frame, self._slot = self._slot, None
            self._ready.clear()
        if frame is not None:
            self.taken += 1
        return frame

    def pending(self) -> bool:
        """A frame is posted and not yet taken."""
        return self._slot is not None
