"""Open a bench bus from python-can's ordinary settings.

Explicit options win, then python-can's own sources (``CAN_INTERFACE``/``CAN_CHANNEL``
environment variables, ``~/.canrc``). With nothing configured anywhere, the bus is canarm's
interface-local udp_multicast group. ``udp_multicast`` (or ``canarm_udp``) opens a
``BenchUdpBus``, ``socketcan`` a ``BenchSocketcanBus``; any other interface is python-can's.

``node_ids`` narrows what is received to canarm's frames for those drives: their CANSimple
ids (``node << 5 | cmd``, any cmd) and the simulation range; on socketcan the kernel applies
the filters, elsewhere python-can does.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import can

from dbc.ids import MAX_NODE_ID, SIM_BASE, SIM_ID_MASK
from dbc.transport.udp import DEFAULT_UDP_GROUP, DEFAULT_UDP_PORT, BenchUdpBus, check_udp_group

__all__ = ["BusSettingsError", "node_filters", "open_bus"]

_UDP = ("udp_multicast", "canarm_udp")


class BusSettingsError(ValueError):
    """The bus settings are unusable (unknown interface, unsafe group, open failure)."""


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


def _config(
    interface: str | None, channel: str | None, bitrate: int | None, port: int | None
) -> dict[str, Any]:
    given: dict[str, Any] = {
        k: v
        for k, v in (("interface", interface), ("channel", channel), ("bitrate", bitrate))
        if v is not None
    }
    default = {"interface": "udp_multicast", "channel": channel or DEFAULT_UDP_GROUP}
    try:
        config: dict[str, Any] = dict(can.util.load_config(config=given))
    except can.CanInterfaceNotImplementedError as exc:
        if "interface" in given:
            raise BusSettingsError(str(exc)) from exc
        config = default
    if config.get("interface") is None:
        config = default
    if config["interface"] in _UDP:
        if config.get("channel") is None:
            config["channel"] = DEFAULT_UDP_GROUP
        try:
            check_udp_group(config["channel"])
        except ValueError as exc:
            raise BusSettingsError(str(exc)) from exc
        config["port"] = port if port is not None else int(config.get("port", DEFAULT_UDP_PORT))
        config["fd"] = False
        config.pop("bitrate", None)
    elif port is not None:
        raise BusSettingsError("--port only applies to the udp_multicast interface")
    return config


def open_bus(
    interface: str | None = None,
    channel: str | None = None,
    bitrate: int | None = None,
    port: int | None = None,
    node_ids: Sequence[int] | None = None,
    program: str = "canarm",
) -> can.BusABC:
    """The bus these settings name; ``program`` names the bus's owner in its warnings."""
    config = _config(interface, channel, bitrate, port)
    if node_ids is not None:
        config["can_filters"] = node_filters(node_ids)
    options = {k: v for k, v in config.items() if k != "interface"}
    try:
        if config["interface"] == "socketcan":
            from dbc.transport.socketcan import BenchSocketcanBus

            return BenchSocketcanBus(program=program, **options)
        if config["interface"] in _UDP:
            return BenchUdpBus(**options)
        return can.Bus(**config)
    except (can.CanError, OSError, ValueError, TypeError, ImportError) as exc:
        raise BusSettingsError(
            f"cannot open {config['interface']} bus on channel {config.get('channel')!r}: {exc}"
        ) from exc
