"""``BenchMessage``: a ``can.Message`` that is cheap to make and to deep-copy.

python-can's ``virtual`` bus deep-copies every frame it sends, once per receiver, and
``can.Message.__deepcopy__`` goes through the full constructor and ``copy.deepcopy`` of the
payload: ~4 us, half of all the virtual bus costs per frame. A ``BenchMessage`` is a
``can.Message`` in every respect (same slots, same behaviour everywhere python-can or a log
writer looks at it); only its deep copy sets the slots directly, copying the one mutable
field (``data``, a bytearray), and ``make`` builds one the same way without the
constructor's argument handling. Both ends of the bench send these.
"""

from __future__ import annotations

from typing import Any

import can

__all__ = ["BenchMessage"]


class BenchMessage(can.Message):
    __slots__ = ()

    @classmethod
    def make(
        cls,
        arbitration_id: int,
        data: bytes | bytearray,
        is_extended_id: bool,
        is_remote_frame: bool,
        dlc: int,
        channel: str | int | None = None,
        timestamp: float = 0.0,
        is_rx: bool = False,
    ) -> BenchMessage:
        """What ``can.Message(..., check=False)`` with these fields builds (a frame to send
        unless ``is_rx``)."""
        m = object.__new__(cls)
        m.timestamp = timestamp
        m.arbitration_id = arbitration_id
        m.is_extended_id = is_extended_id
        m.is_remote_frame = is_remote_frame
        m.is_error_frame = False
        m.channel = channel
        m.dlc = dlc
        m.data = bytearray(data)
        m.is_fd = False
        m.is_rx = is_rx
        m.bitrate_switch = False
        m.error_state_indicator = False
        return m

    def __deepcopy__(self, memo: dict[int, Any] | None) -> BenchMessage:
        m = object.__new__(BenchMessage)
        m.timestamp = self.timestamp
        m.arbitration_id = self.arbitration_id
        m.is_extended_id = self.is_extended_id
        m.is_remote_frame = self.is_remote_frame
        m.is_error_frame = self.is_error_frame
        m.channel = self.channel  # str, int or None: immutable
        m.dlc = self.dlc
        m.data = bytearray(self.data)
        m.is_fd = self.is_fd
        m.is_rx = self.is_rx
        m.bitrate_switch = self.bitrate_switch
        m.error_state_indicator = self.error_state_indicator
        return m
