"""Pace frames at wire time: what a real CAN bus at a given bitrate would allow.

The local buses (udp_multicast, virtual, vcan) carry a frame in microseconds whatever its
length. A real bus carries one frame at a time, each for its exact bit count (stuff bits and
intermission included, :func:`dbc.wire.frame_bits`) divided by the bitrate. With pacing on,
the emulator keeps one virtual wire for the whole bus: every frame it sends, and every host
frame it receives, occupies the wire for its transmission time, one after the other; a frame
is released (sent, or handed to the firmware) only when its transmission would have ended.
So a real-time schedule that does not fit the bitrate falls behind visibly (late feedback,
emulator overruns), and a lockstep cycle takes at least the wire time of its frames.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass

from dbc import Frame, ids
from dbc.wire import frame_bits, frame_bits_bounds

__all__ = ["WirePacer", "WireStats", "sleep_until"]


def sleep_until(deadline: float, clock: Callable[[], float] = time.monotonic) -> None:
    """Sleep until ``clock()`` reaches ``deadline`` (never early; late by a sleep's overshoot).

    No spinning: a paced emulator shares its machine with the host it paces.
    """
    while (left := deadline - clock()) > 0:
        time.sleep(left)


@dataclass(slots=True)
class WireStats:
    frames: int = 0
    bits: int = 0
    busy_s: float = 0.0
    waited_s: float = 0.0
    """Total time frames were held back, waiting for the wire or their own transmission."""


class WirePacer:
    """One CAN wire at ``bitrate`` bit/s, shared by every frame the emulator sends or hears.

    Only frames a real bus would carry are paced: the simulation's own frames (``Sim_*`` and the
    truth frames, extended ids in ``dbc.ids``' simulation range) are the simulator's side channel
    and pass at once, so the wire holds exactly the CANSimple traffic real drives would see.

    Arbitration is first come, first served (who reached the wire first), not by identifier:
    with one frame in flight per direction at a time, as in this protocol, that is the same.
    """

    def __init__(
        self,
        bitrate: int,
        clock: Callable[[], float] = time.monotonic,
        wait_until: Callable[[float], None] | None = None,
    ) -> None:
        if not 10_000 <= bitrate <= 1_000_000:
            raise ValueError(f"bitrate {bitrate} is outside classic CAN's 10 kbit/s .. 1 Mbit/s")
        self.bitrate = bitrate
        self._clock = clock
        self._wait_until = wait_until or (lambda deadline: sleep_until(deadline, clock))
        self._free_at = 0.0
        self.stats = WireStats()

    def occupy(self, frame: Frame, ready_at: float | None = None) -> float:
        """Reserve the wire for ``frame`` after what is already on it; return the clock time
        its transmission ends. ``ready_at``: when the frame was ready to go (a received
        frame's arrival time), if earlier than now."""
        try:
            bits = frame_bits(
                frame.arbitration_id, frame.data, frame.is_extended, frame.is_remote, frame.dlc
            )
        except ValueError:  # no real bus carries it (say, 9 data bytes): the longest frame
            bits = frame_bits_bounds(8, frame.is_extended)[1]
        now = self._clock()
        ready = now if ready_at is None or ready_at > now else ready_at
        start = self._free_at if self._free_at > ready else ready
        end = start + bits / self.bitrate
        self._free_at = end
        stats = self.stats
        stats.frames += 1
        stats.bits += bits
        stats.busy_s += end - start
        if end > now:
            stats.waited_s += end - now
        return end

    def received(self, frame: Frame, arrived_at: float) -> None:
        """Hold a received frame until its transmission, begun when it was ready, has ended
        (at once for a simulation frame).

        ``arrived_at`` (this pacer's clock) lets frames that queued up while we were busy
        occupy the wire back to back, as they would have, instead of from when we read them.
        """
        if not _simulation_only(frame):
            self._wait_until(self.occupy(frame, arrived_at))

    def paced(self, frames: Iterable[Frame]) -> Iterator[Frame]:
        """Yield each frame once its transmission has ended, queued back to back
        (simulation frames at once, in their place in the burst).

        The whole burst is put on the wire first, so a late wake-up delays one frame's
        release but never shifts the frames behind it.
        """
        ends = [(None if _simulation_only(f) else self.occupy(f), f) for f in frames]
        for end, frame in ends:
            if end is not None:
                self._wait_until(end)
            yield frame


def _simulation_only(frame: Frame) -> bool:
    return frame.is_extended and ids.is_sim_id(frame.arbitration_id)
