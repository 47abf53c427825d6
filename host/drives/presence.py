"""Waiting for the drives' first heartbeats, sans-IO: which frames to send, when to give up.

A drive is present when its heartbeat is heard, never because ``send()`` succeeded. The
client asks with RTR frames (as CANSimple allows) and also takes the cyclic heartbeats; it
gives :class:`PresenceWait` the monotonic time and sends the frames it returns.
"""

from __future__ import annotations

from collections.abc import Sequence

from dbc import Frame
from host.drives.axes import AxisView
from host.drives.protocol import DriveProtocol
from host.errors import DriveNotFound

__all__ = ["PresenceWait"]

ASK_OTHERS_AFTER_S = 1.0
"""Our own emulator silent for our nodes this long: ask every other node ID, once."""
OTHERS_ONLY_S = 1.0
"""Other nodes answering this long while ours stay silent: the node IDs are wrong."""


class PresenceWait:
    """One wait for every axis's heartbeat, started at ``now`` with no heartbeat heard.

    ``own_emulator``: the drives are an emulator this run started, on a bus of its own. That
    also ends the wait early when it answers for other nodes but not ours: it answers for all
    of its nodes at once, so ours are not among them.
    """

    def __init__(
        self, protocol: DriveProtocol, now: float, timeout_s: float, own_emulator: bool
    ) -> None:
        self._protocol = protocol
        for axis in protocol.axes:
            axis.heartbeat = None
        protocol.other_nodes.clear()
        self._start = now
        self._deadline = now + timeout_s
        self._timeout_s = timeout_s
        self._own_emulator = own_emulator
        self._asked_others = False

    def missing(self) -> list[AxisView]:
        return [a for a in self._protocol.axes if a.heartbeat is None]

    def all_present(self) -> bool:
        return all(a.heartbeat is not None for a in self._protocol.axes)

    def ask_others(self, now: float) -> list[Frame]:
        """RTRs for every other node ID, once, when our own emulator has been silent for our
        nodes for a second (its private bus: asking disturbs nobody); else none."""
        if not self._own_emulator or self._asked_others or now - self._start <= ASK_OTHERS_AFTER_S:
            return []
        self._asked_others = True
        ours = {a.node_id for a in self._protocol.axes}
        return self._protocol.heartbeat_requests(node for node in range(64) if node not in ours)

    def check(self, now: float, missing: Sequence[AxisView]) -> None:
        """DriveNotFound once the wait has timed out, or once our own emulator has answered
        for other nodes for a second but not for ``missing``."""
        others = self._protocol.other_nodes
        timed_out = now > self._deadline
        wrong_nodes = (
            self._own_emulator and bool(others) and now - min(others.values()) > OTHERS_ONLY_S
        )
        if not (timed_out or wrong_nodes):
            return
        nodes = ", ".join(str(a.node_id) for a in missing)
        waited = f"within {self._timeout_s:g} s" if timed_out else "from the emulator"
        heard = {a.node_id for a in self._protocol.axes if a.heartbeat}
        answering = sorted({*others, *heard})
        detail = (
            f"; the drives answering are node(s) {', '.join(map(str, answering))}: "
            "check the host config's node_id values against them"
            if others
            else ""
        )
        raise DriveNotFound(f"no heartbeat from node(s) {nodes} {waited}{detail}")
