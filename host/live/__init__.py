"""The live view of a run while it plays: Foxglove over its WebSocket protocol, and a local
web page."""
