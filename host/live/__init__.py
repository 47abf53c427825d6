"""The live view of a run while it plays: Foxglove over its WebSocket protocol and a local web
page (``host.live.view``, which loads foxglove-sdk; ``host.live.mailbox``, the loop's observer)."""

__all__: list[str] = []
