"""CAN frames in MCAP: python-can's ``.mcap`` log format, and the frame encoding canarm's
``run.mcap`` shares.

Frames are JSON messages (schema encoding ``jsonschema``) on the topic ``/can/frames``; each
holds every field of ``can.Message`` (``timestamp`` as the exact float python-can had, so a
file converts back to any other log format unchanged). The writer sets log_time and
publish_time to the timestamp in ns and ``sequence`` to a running count; the reader yields
the frames of ``/can/frames`` of any MCAP (other topics ignored) in sequence order. Both are
registered with python-can (pyproject.toml's ``can.io.message_writer`` / ``_reader``):
``can.Logger("x.mcap")``, ``can.LogReader("x.mcap")``, ``python -m can.logconvert``.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any, BinaryIO, cast

import can
from can.io.generic import BinaryIOMessageReader, BinaryIOMessageWriter
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

__all__ = [
    "FRAME_SCHEMA",
    "FRAME_SCHEMA_NAME",
    "FRAMES_TOPIC",
    "McapReader",
    "McapWriter",
    "frame_json",
    "message_from_json",
]

FRAMES_TOPIC = "/can/frames"
FRAME_SCHEMA_NAME = "canarm.can.Frame"

_BOOL = {"type": "boolean"}
FRAME_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": FRAME_SCHEMA_NAME,
    "description": "One CAN frame as python-can's can.Message holds it.",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "number",
            "description": "s, python-can's Message.timestamp (the host's wall clock for canarm's "
            "logs), exactly",
        },
        "arbitration_id": {"type": "integer", "description": "CAN identifier"},
        "is_extended_id": {**_BOOL, "description": "29-bit identifier"},
        "is_remote_frame": {**_BOOL, "description": "remote transmission request (RTR)"},
        "is_error_frame": {**_BOOL, "description": "error frame"},
        "is_rx": {**_BOOL, "description": "received (true) or sent (false) by the logger"},
        "dlc": {"type": "integer", "description": "data length code (bytes)"},
        "data": {"type": "string", "description": "payload, hex (lower case), 2 digits a byte"},
        "channel": {
            "type": ["string", "integer", "null"],
            "description": "python-can channel (can0, 1, ...), null if none",
        },
        "is_fd": {**_BOOL, "description": "CAN FD frame"},
        "bitrate_switch": {**_BOOL, "description": "CAN FD bitrate switch"},
        "error_state_indicator": {**_BOOL, "description": "CAN FD error state indicator"},
    },
    "required": [
        "timestamp", "arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame",
        "is_rx", "dlc", "data", "channel", "is_fd", "bitrate_switch", "error_state_indicator",
    ],
}  # fmt: skip


def frame_json(msg: can.Message) -> bytes:
    """The JSON of one frame (``FRAME_SCHEMA``)."""
    channel = msg.channel
    if channel is not None and not isinstance(channel, str | int):
        channel = str(channel)
    return json.dumps(
        {
            "timestamp": float(msg.timestamp),
            "arbitration_id": msg.arbitration_id,
            "is_extended_id": bool(msg.is_extended_id),
            "is_remote_frame": bool(msg.is_remote_frame),
            "is_error_frame": bool(msg.is_error_frame),
            "is_rx": bool(msg.is_rx),
            "dlc": msg.dlc,
            "data": bytes(msg.data).hex(),
            "channel": channel,
            "is_fd": bool(msg.is_fd),
            "bitrate_switch": bool(msg.bitrate_switch),
            "error_state_indicator": bool(msg.error_state_indicator),
        },
        separators=(",", ":"),
    ).encode()


def message_from_json(data: bytes) -> can.Message:
    """The ``can.Message`` of one frame's JSON (``FRAME_SCHEMA``)."""
    d = json.loads(data)
    return can.Message(
        timestamp=d["timestamp"],
        arbitration_id=d["arbitration_id"],
        is_extended_id=d["is_extended_id"],
        is_remote_frame=d["is_remote_frame"],
        is_error_frame=d["is_error_frame"],
        is_rx=d["is_rx"],
        dlc=d["dlc"],
        data=bytes.fromhex(d["data"]),
        channel=d["channel"],
        is_fd=d.get("is_fd", False),
        bitrate_switch=d.get("bitrate_switch", False),
        error_state_indicator=d.get("error_state_indicator", False),
        check=False,
    )


def _library() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return f"canarm {version('canarm')}"
    except PackageNotFoundError:
        return "canarm"


class McapWriter(BinaryIOMessageWriter):
    """python-can's writer of ``.mcap`` files: every frame on ``/can/frames``, zstd chunks."""

    def __init__(self, file: str | Path | BinaryIO, **kwargs: Any) -> None:
        super().__init__(file, mode="wb")
        self._writer = Writer(cast(IO[Any], self.file), compression=CompressionType.ZSTD)
        self._writer.start(profile="", library=_library())
        schema_id = self._writer.register_schema(
            FRAME_SCHEMA_NAME, "jsonschema", json.dumps(FRAME_SCHEMA).encode()
        )
        self._channel = self._writer.register_channel(FRAMES_TOPIC, "json", schema_id)
        self._sequence = 0
        self._finished = False

    def on_message_received(self, msg: can.Message) -> None:
        ns = round(float(msg.timestamp) * 1e9)
        self._writer.add_message(self._channel, ns, frame_json(msg), ns, self._sequence)
        self._sequence += 1

    def file_size(self) -> int:
        return int(self.file.tell())

    def stop(self) -> None:
        if not self._finished:
            self._finished = True
            self._writer.finish()
        super().stop()


class McapReader(BinaryIOMessageReader):
    """python-can's reader of ``.mcap`` files: the frames of ``/can/frames``, in sequence
    order (file order where sequences tie; canarm's files write them in that order)."""

    def __init__(self, file: str | Path | BinaryIO, **kwargs: Any) -> None:
        super().__init__(file, mode="rb")

    def __iter__(self) -> Iterator[can.Message]:
        reader = make_reader(cast(IO[bytes], self.file))
        records: list[tuple[int, bytes]] = []
        ordered = True
        last = -1
        try:
            for _schema, _channel, message in reader.iter_messages(
                topics=[FRAMES_TOPIC], log_time_order=False
            ):
                if message.sequence < last:
                    ordered = False
                last = message.sequence
                records.append((message.sequence, message.data))
        except Exception as exc:  # mcap's own errors: a truncated or foreign file
            raise ValueError(f"not a readable MCAP file: {exc}") from None
        if not ordered:
            records.sort(key=lambda r: r[0])  # stable: ties keep the file's order
        for _seq, data in records:
            yield message_from_json(data)
        self.stop()
