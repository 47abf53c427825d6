"""The bench's python-can buses: the one part of ``dbc`` that imports python-can.

``import dbc`` does not load this package. Both programs open their buses here:
``open_bus`` from python-can's settings; ``BenchUdpBus`` (interface ``canarm_udp``) and
``BenchSocketcanBus`` (``canarm_socketcan``) are registered as python-can interface plugins.
"""

from dbc.transport.gcpause import CollectorPause
from dbc.transport.message import (
    BenchMessage,
    echoes_own_frames,
    frame_from_message,
    message_from_frame,
)
from dbc.transport.settings import BusSettingsError, node_filters, open_bus
from dbc.transport.udp import (
    DEFAULT_UDP_GROUP,
    DEFAULT_UDP_PORT,
    BenchUdpBus,
    lockstep_spin_s,
    no_spin_in_this_process_tree,
    spin_fits,
    use_lockstep_spin,
)

__all__ = [
    "DEFAULT_UDP_GROUP",
    "DEFAULT_UDP_PORT",
    "BenchMessage",
    "BenchUdpBus",
    "BusSettingsError",
    "CollectorPause",
    "echoes_own_frames",
    "frame_from_message",
    "lockstep_spin_s",
    "message_from_frame",
    "no_spin_in_this_process_tree",
    "node_filters",
    "open_bus",
    "spin_fits",
    "use_lockstep_spin",
]
