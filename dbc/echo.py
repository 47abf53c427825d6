"""Recognising one's own frames when the interface hands them back (udp_multicast does).

A sender records each frame it sends; a received frame equal to one still outstanding is
that frame's echo. Lookups are O(1) (a multiset), and only the newest ``capacity`` sent
frames are remembered, so on an interface that never echoes nothing grows.
"""

from __future__ import annotations

from collections import Counter, deque

__all__ = ["EchoFilter"]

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
