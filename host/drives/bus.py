"""The host's bus: the bench's ``open_bus`` (``dbc.transport``), its failures as host errors."""

from __future__ import annotations

from collections.abc import Sequence

import can

from dbc.transport import settings
from host.errors import BusError

__all__ = ["BusSettingsError", "node_filters", "open_bus"]


class BusSettingsError(BusError):
    """The bus settings are unusable (unknown interface, unsafe group, open failure)."""


def node_filters(node_ids: Sequence[int]) -> list[dict[str, object]]:
    """python-can receive filters passing canarm's frames for these drives, and no others."""
    try:
        return settings.node_filters(node_ids)
    except settings.BusSettingsError as exc:
        raise BusSettingsError(str(exc)) from None


def open_bus(
    interface: str | None = None,
    channel: str | None = None,
    bitrate: int | None = None,
    port: int | None = None,
    node_ids: Sequence[int] | None = None,
) -> can.BusABC:
    """The bus from explicit options, then python-can's settings, else the local udp group."""
    try:
        return settings.open_bus(interface, channel, bitrate, port, node_ids, program="canarm")
    except settings.BusSettingsError as exc:
        raise BusSettingsError(str(exc)) from exc
