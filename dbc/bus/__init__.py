"""The bus side of the bench that host and emulator share: the pieces that use python-can.

The codec (``dbc``) never imports python-can; these do:

* ``dbc.bus.udp``: ``BenchUdpBus``, python-can's udp_multicast bus whose own frames the
  kernel drops, and the lockstep active wait;
* ``dbc.bus.message``: ``BenchMessage``, a ``can.Message`` that is cheap to make and copy;
* ``echoes_own_frames``: whether a bus hands a sender its frames back.
"""

from __future__ import annotations

from typing import Any

from can.interfaces.virtual import VirtualBus

from .message import BenchMessage
from .udp import (
    BenchUdpBus,
    lockstep_spin_s,
    no_spin_in_this_process_tree,
    spin_fits,
    use_lockstep_spin,
)

__all__ = [
    "BenchMessage",
    "BenchUdpBus",
    "echoes_own_frames",
    "lockstep_spin_s",
    "no_spin_in_this_process_tree",
    "spin_fits",
    "use_lockstep_spin",
]


def echoes_own_frames(bus: Any) -> bool:
    """Whether this bus may hand a sender its own frames back (True unless known not to).

    False for canarm's udp_multicast bus with its kernel echo filter in place
    (``dbc.bus.udp.BenchUdpBus``) and for python-can's ``virtual`` bus without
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
