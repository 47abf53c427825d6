"""Recognising one's own frames when the interface hands them back (udp_multicast does).

A sender records each frame it sends; a received frame equal to one still outstanding is
that frame's echo. Lookups are O(1) (a multiset), and only the newest ``capacity`` sent
frames are remembered, so on an interface that never echoes nothing grows.
"""

from __future__ import annotations

from collections import Counter, deque
from typing import Any

__all__ = ["EchoFilter", "echoes_own_frames"]

EchoKey = tuple[int, bytes, bool]


class EchoFilter:
    def __init__(self, capacity: int = 512) -> None:
        self._order: deque[EchoKey] = deque()
        self._count: Counter[EchoKey] = Counter()
        self._capacity = capacity

    def sent(self, arbitration_id: int, data: bytes, is_remote: bool = False) -> None:
        key = (arbitration_id, data, is_remote)
        self._order.append(key)
        self._count[key] += 1
        if len(self._order) > self._capacity:
            old = self._order.popleft()
            self._forget(old)

    def is_echo(self, arbitration_id: int, data: bytes, is_remote: bool = False) -> bool:
        """True (and the echo consumed) if this frame is one we sent and have not yet seen."""
        key = (arbitration_id, data, is_remote)
        if not self._count.get(key):
            return False
        self._forget(key)
        self._order.remove(key)  # rare path: one echo per sent frame, usually at the front
        return True

    def _forget(self, key: EchoKey) -> None:
        n = self._count[key] - 1
        if n:
            self._count[key] = n
        else:
            del self._count[key]


def echoes_own_frames(bus: Any) -> bool:
    """Whether this bus may hand a sender its own frames back (True unless known not to).

    False for canarm's udp_multicast bus with its kernel echo filter in place
    (``dbc.udp.BenchUdpBus``) and for python-can's ``virtual`` bus without
    ``receive_own_messages``; a wrapper bus can say so with a ``canarm_echoes`` attribute.
    Where it is False a sender need not record what it sends.
    """
    declared = getattr(bus, "canarm_echoes", None)
    if declared is not None:
        return bool(declared)
    if getattr(bus, "kernel_echo_filter", False):
        return False
    from can.interfaces.virtual import VirtualBus  # only here: the codec needs no python-can

    if isinstance(bus, VirtualBus):
        return bool(bus.receive_own_messages)
    return True
