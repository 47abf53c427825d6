"""The host's side of lockstep liveness with an attached emulator: the thread that sends its
Sim_Host_Alive keep-alives while the main thread computes or waits, and when a long wait
for a step is reported. In lockstep simulated time stands still while either side is busy,
so only the peer's silence, never its slowness, ends a run.
"""

from __future__ import annotations

import queue
import threading
import time
from typing import TYPE_CHECKING

import can

from dbc.ids import SIM_GLOBAL_NODE, SIM_KIND_HOST_ALIVE, sim_arbitration_id
from dbc.transport.message import message_from_frame

if TYPE_CHECKING:
    from host.drives.client import ArmClient

__all__ = ["HOST_ALIVE_ID", "KEEPALIVE_PERIOD_S", "KeepAlive", "notice_due"]

HOST_ALIVE_ID = sim_arbitration_id(SIM_GLOBAL_NODE, SIM_KIND_HOST_ALIVE)
KEEPALIVE_PERIOD_S = 0.1
"""How often a host attached to a lockstep emulator says it is there (Sim_Host_Alive)."""
_NOTICE_AFTER_S = (2.0, 5.0, 10.0)
"""When a long wait is reported (s into it), then every ``_NOTICE_EVERY_S``."""
_NOTICE_EVERY_S = 10.0


def notice_due(notices: int) -> float:
    """How long into a wait its next notice is due, ``notices`` having been made: at 2, 5
    and 10 s, then every 10 s."""
    if notices < len(_NOTICE_AFTER_S):
        return _NOTICE_AFTER_S[notices]
    return _NOTICE_AFTER_S[-1] + _NOTICE_EVERY_S * (notices - len(_NOTICE_AFTER_S) + 1)


class KeepAlive:
    """The thread that sends a client's Sim_Host_Alive frames. It sends on the client's bus
    directly (python-can's send is safe beside the main thread's) and leaves the frames it
    sent for the main thread to log."""

    def __init__(self, client: ArmClient, period_s: float) -> None:
        self._client = client
        self._period_s = period_s
        self._halt = threading.Event()
        self.sender = client.protocol.sender_id.to_bytes(4, "little")
        """The first bytes of this host's keep-alives (Sender_Id): its echoes are dropped."""
        self._sent: queue.SimpleQueue[can.Message] = queue.SimpleQueue()
        self.send_errors = 0
        self._thread = threading.Thread(target=self._run, name="canarm keep-alive", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        client = self._client
        while not self._halt.wait(self._period_s):
            cmsg = message_from_frame(client.protocol.host_alive_frame())
            cmsg.channel = client._channel_name
            cmsg.timestamp = time.time()
            lock = client._send_lock
            try:
                if lock is None:
                    client.bus.send(cmsg)
                else:
                    with lock:
                        client.bus.send(cmsg)
            except (can.CanError, OSError):
                self.send_errors += 1  # the main thread's own sends report a broken bus
                continue
            self._sent.put(cmsg)

    def take_sent(self) -> list[can.Message]:
        sent = []
        while not self._sent.empty():
            sent.append(self._sent.get_nowait())
        return sent

    def stop(self) -> None:
        self._halt.set()
        self._thread.join(timeout=2.0)
