"""Frame faults and the real-time delay line: what the I/O runner does to the frames it
sends and receives (drop, duplicate, reorder, corrupt, short DLC; delay and jitter of wall
time). Each has a seeded generator of its own, so a run with faults repeats exactly.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from dbc import Frame

from .spec import FaultSpec, new_counts

__all__ = ["DelayLine", "FaultInjector"]

# --- frame faults -----------------------------------------------------------------------------


class FaultInjector:
    """Applies a :class:`FaultSpec`'s frame faults to the frames one emulator sends and
    receives; also holds the counts of every fault (the other injectors add to them)."""

    def __init__(self, spec: FaultSpec, seed: int, counts: dict[str, int] | None = None) -> None:
        self.spec = spec
        # A generator of its own: faults never shift the scenario's other random streams.
        self._rng = np.random.default_rng([seed, 0xFA17])
        self._held: Frame | None = None
        self.counts: dict[str, int] = counts if counts is not None else new_counts()

    def accept(self, frame: Frame) -> bool:
        """Whether a received frame gets through."""
        s = self.spec
        if s.drop_in and self._rng.random() < s.drop_in:
            self.counts["drop_in"] += 1
            return False
        return True

    def outgoing(self, frames: list[Frame]) -> list[Frame]:
        """The frames that actually go out, in the order they go out."""
        s = self.spec
        if not (s.drop or s.duplicate or s.reorder or s.corrupt or s.short_dlc or self._held):
            return frames
        rng = self._rng
        out: list[Frame] = []
        for frame in frames:
            if s.drop and rng.random() < s.drop:
                self.counts["drop"] += 1
                continue
            if s.corrupt and frame.data and not frame.is_extended and rng.random() < s.corrupt:
                bit = int(rng.integers(0, 8 * len(frame.data)))
                data = bytearray(frame.data)
                data[bit // 8] ^= 1 << (bit % 8)
                frame = Frame(frame.arbitration_id, bytes(data), frame.is_extended, frame.is_remote)
                self.counts["corrupt"] += 1
            if s.short_dlc and frame.data and rng.random() < s.short_dlc:
                cut = int(rng.integers(0, len(frame.data)))
                frame = Frame(
                    frame.arbitration_id, frame.data[:cut], frame.is_extended, frame.is_remote
                )
                self.counts["short_dlc"] += 1
            if self._held is None and s.reorder and rng.random() < s.reorder:
                self._held = frame
                self.counts["reorder"] += 1
                continue
            out.append(frame)
            if self._held is not None:
                out.append(self._held)
                self._held = None
            if s.duplicate and rng.random() < s.duplicate:
                out.append(frame)
                self.counts["duplicate"] += 1
        return out

    def flush(self) -> list[Frame]:
        """A frame still held back (sent at the end of a batch so nothing waits forever)."""
        held, self._held = self._held, None
        return [] if held is None else [held]


# --- timing -----------------------------------------------------------------------------------


class DelayLine:
    """Real time: every frame is released ``delay ± jitter`` seconds after it was queued
    (wall time, seeded uniform jitter), first in, first out."""

    def __init__(self, delay_s: float, jitter_s: float, seed: int, counts: dict[str, int]) -> None:
        self.delay_s = delay_s
        self.jitter_s = jitter_s
        self._rng = np.random.default_rng([seed, 0xDE1A])
        self._queue: deque[tuple[float, Frame]] = deque()
        self._last = -math.inf
        self._counts = counts

    def push(self, frames: list[Frame], now: float) -> None:
        for frame in frames:
            lag = self.delay_s
            if self.jitter_s:
                lag += self.jitter_s * (2.0 * float(self._rng.random()) - 1.0)
            release = max(self._last, now + max(0.0, lag))
            self._last = release
            self._queue.append((release, frame))
            self._counts["delay"] += 1

    def due(self, now: float) -> list[Frame]:
        q = self._queue
        out: list[Frame] = []
        while q and q[0][0] <= now:
            out.append(q.popleft()[1])
        return out

    @property
    def next_release(self) -> float | None:
        return self._queue[0][0] if self._queue else None

    def __len__(self) -> int:
        return len(self._queue)
