"""CAN frames in MCAP: python-can's ``.mcap`` log format, and the frame encoding canarm's
``run.mcap`` shares.

A frame is a JSON message (schema encoding ``jsonschema``) holding every field of
``can.Message`` (``timestamp`` as the exact float python-can had, so a file converts back to
any other log format unchanged); its schema carries the keyword ``"canarm_frame": true``.
This module's writer puts every frame on ``/can/frames``, log and publish time the timestamp
in ns. The MCAP ``sequence`` of a frame-carrying message is the frame's place in the log, one
counter across all such topics (run.mcap puts a decoded frame on its DBC topic, with its
signals beside the frame's fields, and only the rest on ``/can/frames``). The reader yields
the frames of every topic whose schema is so marked (and of ``/can/frames``), in sequence
order. Both are registered with python-can (pyproject.toml's ``can.io.message_writer`` /
``_reader``): ``can.Logger("x.mcap")``, ``can.LogReader("x.mcap")``, ``can.logconvert``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any, BinaryIO, cast

import can
from can.io.generic import BinaryIOMessageReader, BinaryIOMessageWriter
from mcap.reader import make_reader
from mcap.records import Schema
from mcap.writer import CompressionType, Writer

__all__ = [
    "FRAME_FIELDS",
    "FRAME_MARK",
    "FRAME_PROPERTIES",
    "FRAME_SCHEMA",
    "FRAME_SCHEMA_NAME",
    "FRAMES_TOPIC",
    "McapReader",
    "McapWriter",
    "carries_frames",
    "frame_json",
    "frame_members",
    "message_from_json",
]

FRAMES_TOPIC = "/can/frames"
FRAME_SCHEMA_NAME = "canarm.can.Frame"
FRAME_MARK = "canarm_frame"
"""The schema keyword (value ``true``) of a topic whose messages are frames (and the MCAP
``sequence`` their place in the log)."""

_BOOL = {"type": "boolean"}
FRAME_PROPERTIES: dict[str, Any] = {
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
}
FRAME_FIELDS = tuple(FRAME_PROPERTIES)
FRAME_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": FRAME_SCHEMA_NAME,
    "description": "One CAN frame as python-can's can.Message holds it; the message's MCAP "
    "sequence is its place in the log.",
    FRAME_MARK: True,
    "type": "object",
    "properties": FRAME_PROPERTIES,
    "required": list(FRAME_FIELDS),
}

_CHANNELS: dict[Any, str] = {None: "null"}


def _channel_json(channel: Any) -> str:
    if isinstance(channel, bool):  # not cached: True and 1 are one key
        return json.dumps(channel)
    if channel is not None and not isinstance(channel, str | int):
        channel = str(channel)
    text = _CHANNELS.get(channel)
    if text is None:
        text = json.dumps(channel)
        if len(_CHANNELS) < 64:
            _CHANNELS[channel] = text
    return text


def _bool(flag: Any) -> str:
    return "true" if flag else "false"


def frame_members(msg: can.Message) -> str:
    """The frame's fields (``FRAME_PROPERTIES``) as JSON object members, without braces."""
    ts = float(msg.timestamp)
    stamp = repr(ts) if abs(ts) < math.inf else json.dumps(ts)
    return (
        f'"timestamp":{stamp},"arbitration_id":{int(msg.arbitration_id)},'
        f'"is_extended_id":{_bool(msg.is_extended_id)},'
        f'"is_remote_frame":{_bool(msg.is_remote_frame)},'
        f'"is_error_frame":{_bool(msg.is_error_frame)},"is_rx":{_bool(msg.is_rx)},'
        f'"dlc":{int(msg.dlc)},"data":"{bytes(msg.data).hex()}",'
        f'"channel":{_channel_json(msg.channel)},"is_fd":{_bool(msg.is_fd)},'
        f'"bitrate_switch":{_bool(msg.bitrate_switch)},'
        f'"error_state_indicator":{_bool(msg.error_state_indicator)}'
    )


def frame_json(msg: can.Message) -> bytes:
    """The JSON of one frame (``FRAME_SCHEMA``)."""
    return ("{" + frame_members(msg) + "}").encode()


def message_from_json(data: bytes) -> can.Message:
    """The ``can.Message`` of one frame's JSON (``FRAME_SCHEMA``; other fields ignored)."""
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


def carries_frames(schema: Schema | None, topic: str) -> bool:
    """Whether a channel's messages are frames: ``/can/frames``, or a JSON schema marked
    ``"canarm_frame": true``."""
    if topic == FRAMES_TOPIC:
        return True
    if schema is None or schema.encoding != "jsonschema":
        return False
    try:
        body = json.loads(schema.data)
    except ValueError:
        return False
    return isinstance(body, dict) and body.get(FRAME_MARK) is True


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
    """python-can's reader of ``.mcap`` files: the frames of every frame-carrying topic
    (``carries_frames``), in sequence order (file order where sequences tie)."""

    def __init__(self, file: str | Path | BinaryIO, **kwargs: Any) -> None:
        super().__init__(file, mode="rb")

    def __iter__(self) -> Iterator[can.Message]:
        records: list[tuple[int, bytes]] = []
        ordered = True
        last = -1
        try:
            reader = make_reader(cast(IO[bytes], self.file))
            summary = reader.get_summary()
            topics = None
            if summary is not None:  # only the frames' channels' messages
                topics = [c.topic for c in summary.channels.values()
                          if carries_frames(summary.schemas.get(c.schema_id), c.topic)]  # fmt: skip
            known: dict[int, bool] = {}
            for schema, channel, message in reader.iter_messages(
                topics=topics, log_time_order=False
            ):
                frames = known.get(channel.id)
                if frames is None:
                    frames = known[channel.id] = carries_frames(schema, channel.topic)
                if not frames:
                    continue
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
