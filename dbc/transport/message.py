"""``can.Message`` for the bench: cheap to make and to copy, and the one conversion to and
from the codec's ``dbc.Frame``.

python-can's ``virtual`` bus deep-copies every frame once per receiver, and
``can.Message.__deepcopy__`` runs the full constructor; ``BenchMessage`` is a ``can.Message``
in every respect but sets its slots directly when made or copied. Both programs send these.
"""

from __future__ import annotations

from typing import Any

import can
from can.interfaces.virtual import VirtualBus

from dbc.messages import Frame

__all__ = ["BenchMessage", "echoes_own_frames", "frame_from_message", "message_from_frame"]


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



def frame_from_message(msg: can.Message) -> Frame:
    """The codec's view of a received message."""
    return Frame(
        msg.arbitration_id, bytes(msg.data), msg.is_extended_id, msg.is_remote_frame, msg.dlc
    )


def message_from_frame(frame: Frame) -> BenchMessage:
    """A message to send carrying ``frame``."""
    return BenchMessage.make(
        frame.arbitration_id,
        frame.data,
        frame.is_extended,
        frame.is_remote,
        frame.dlc if frame.dlc is not None else len(frame.data),
    )


def echoes_own_frames(bus: Any) -> bool:
    """Whether this bus may hand a sender its own frames back (True unless known not to).

    False for canarm's udp_multicast bus with its kernel echo filter in place
    (``BenchUdpBus``) and for python-can's ``virtual`` bus without
    ``receive_own_messages``; a wrapper bus can say so with a ``canarm_echoes`` attribute.
    Where it is False a sender need not record what it sends.
    """
    declared = getattr(bus, "canarm_echoes", None)
    if declared is not None:
        return bool(declared)
    if getattr(bus, "kernel_echo_filter", False):
        return False
    if isinstance(bus, VirtualBus):
        return bool(bus.receive_own_messages)
    return True
