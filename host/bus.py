"""Open the host's CAN bus from python-can's ordinary settings.

Explicit options win, then python-can's own sources (``CAN_INTERFACE``/``CAN_CHANNEL``
environment variables, ``~/.canrc``). With nothing configured anywhere, the host talks
on canarm's interface-local udp_multicast group. A udp_multicast group that could leave this
machine is refused: only IPv6 interface-local scope (``ffx1::``) is allowed, and IPv4 only
with hop limit 0.

``node_ids`` narrows what is received to canarm's frames for those drives: their CANSimple
ids (``node << 5 | cmd``, any cmd) and the simulation range. On socketcan the filters are
the kernel's (``CAN_RAW_FILTER``: other traffic never wakes the process), elsewhere
python-can applies them. A socketcan bus is canarm's ``BenchSocketcanBus``: error frames are
counted and never read as data, and a full transmit queue (``ENOBUFS``) is retried briefly,
then the frame dropped and counted (see ``_socketcan``). A udp_multicast bus is
``_udpbus.BenchUdpBus``: python-can's, with a kernel filter dropping the process's own
frames that multicast loopback would hand back.
"""

from __future__ import annotations

import ipaddress
from collections.abc import Sequence
from typing import Any

import can

from dbc.ids import MAX_NODE_ID, SIM_BASE, SIM_ID_MASK

from ._udpbus import BenchUdpBus
from .errors import BusError

__all__ = ["DEFAULT_UDP_GROUP", "DEFAULT_UDP_PORT", "BusSettingsError", "node_filters", "open_bus"]

DEFAULT_UDP_GROUP = "ff11::c4a2:1"
DEFAULT_UDP_PORT = 43113


class BusSettingsError(BusError):
    """The bus settings are unusable (unknown interface, unsafe group, open failure)."""


def _check_udp_group(config: dict[str, Any]) -> None:
    try:
        group = ipaddress.ip_address(str(config.get("channel")))
    except ValueError as exc:
        raise BusSettingsError(
            f"udp_multicast channel {config.get('channel')!r} is not an IP address"
        ) from exc
    if not group.is_multicast:
        raise BusSettingsError(f"udp_multicast channel {group} is not a multicast group")
    if group.version == 6:
        if group.packed[1] & 0x0F != 1:
            raise BusSettingsError(
                f"udp_multicast group {group} is not interface-local (ff11::/16): "
                "it could leave this machine"
            )
    else:
        config["hop_limit"] = 0


def node_filters(node_ids: Sequence[int]) -> list[dict[str, Any]]:
    """python-can receive filters passing canarm's frames for these drives, and no others."""
    nodes = list(node_ids)
    if not nodes or any(not 0 <= n <= MAX_NODE_ID for n in nodes):
        raise BusSettingsError(f"node IDs must be in 0..{MAX_NODE_ID}, got {nodes}")
    filters: list[dict[str, Any]] = [
        {"can_id": n << 5, "can_mask": 0x7E0, "extended": False} for n in nodes
    ]
    filters.append({"can_id": SIM_BASE, "can_mask": SIM_ID_MASK, "extended": True})
    return filters


def open_bus(
    interface: str | None = None,
    channel: str | None = None,
    bitrate: int | None = None,
    port: int | None = None,
    node_ids: Sequence[int] | None = None,
) -> can.BusABC:
    given: dict[str, Any] = {
        k: v
        for k, v in (("interface", interface), ("channel", channel), ("bitrate", bitrate))
        if v is not None
    }
    try:
        config: dict[str, Any] = dict(can.util.load_config(config=given))
    except can.CanInterfaceNotImplementedError as exc:
        if "interface" in given:
            raise BusSettingsError(str(exc)) from exc
        config = {"interface": "udp_multicast", "channel": channel or DEFAULT_UDP_GROUP}
    if config.get("interface") is None:
        config = {"interface": "udp_multicast", "channel": channel or DEFAULT_UDP_GROUP}
    if config["interface"] == "udp_multicast":
        if config.get("channel") is None:
            config["channel"] = DEFAULT_UDP_GROUP
        _check_udp_group(config)
        config["port"] = port if port is not None else int(config.get("port", DEFAULT_UDP_PORT))
        config["fd"] = False
        config.pop("bitrate", None)
    elif port is not None:
        raise BusSettingsError("--port only applies to the udp_multicast interface")
    if node_ids is not None:
        config["can_filters"] = node_filters(node_ids)
    try:
        if config["interface"] == "socketcan":
            from ._socketcan import BenchSocketcanBus

            options = {k: v for k, v in config.items() if k != "interface"}
            return BenchSocketcanBus(program="canarm", **options)
        if config["interface"] == "udp_multicast":
            options = {k: v for k, v in config.items() if k != "interface"}
            return BenchUdpBus(**options)
        return can.Bus(**config)
    except (can.CanError, OSError, ValueError, TypeError, ImportError) as exc:
        raise BusSettingsError(
            f"cannot open {config['interface']} bus on channel {config.get('channel')!r}: {exc}"
        ) from exc
