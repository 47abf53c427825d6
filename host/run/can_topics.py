"""The bus's frames as decoded topics for ``run.mcap``: one topic per node and DBC message
(``/can/axis0/Get_Encoder_Estimates``, ``/can/sim/Step``, ``/can/sim/axis1/Truth``), each
message the frame itself (dbc.transport.mcap's frame fields, so the file holds each frame
once) and its signals, each a field in its DBC unit (the unit in the schema's description),
an enum as its number and its name (``Axis_State`` and ``Axis_State_name``).

A node the DBC does not list decodes with node 0's layout (as canarm.dbc says); a remote
frame, an id the DBC does not know and a payload that does not decode are not decoded
(``DecodedTopics.counts``). Decoding is cantools', on the database canarm's codec loads.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import can
from cantools.database import Database
from cantools.database.can import Message as DbcMessage

from dbc import AxisState, is_sim_id, load_database
from dbc.ids import CMD_HEARTBEAT, MAX_NODE_ID, cmd_id_of, node_id_of
from dbc.transport.mcap import FRAME_FIELDS, FRAME_MARK, FRAME_PROPERTIES

__all__ = ["DecodedFrame", "DecodedTopics", "decoded_schema", "topic_of"]

_FLOAT32_DIGITS = "{:.9g}"  # a float32 signal's value, exactly, in few digits


def topic_of(name: str, node: int | None = None) -> str:
    """The topic of a DBC message name: ``Axis0_Heartbeat`` -> ``/can/axis0/Heartbeat``
    (``node`` replaces the DBC's node number), ``Sim_Axis1_Truth`` -> ``/can/sim/axis1/Truth``,
    ``Sim_Step`` -> ``/can/sim/Step``."""
    parts = name.split("_")
    prefix = "/can"
    if parts[0] == "Sim":
        prefix += "/sim"
        parts = parts[1:]
    if parts and parts[0].startswith("Axis") and parts[0][4:].isdigit():
        number = int(parts[0][4:]) if node is None else node
        prefix += f"/axis{number}"
        parts = parts[1:]
    return prefix + "/" + "_".join(parts)


def decoded_schema(message: DbcMessage, topic: str) -> dict[str, Any]:
    """The JSON schema of a decoded topic: the frame's fields, then its signals with their
    units and comments; marked as carrying frames (``FRAME_MARK``)."""
    props: dict[str, Any] = {
        "t": {
            "type": "number",
            "description": "s, simulated time of the frame, to the µs (its wall clock is the "
            "message's publish_time and its timestamp)",
        },
        **FRAME_PROPERTIES,
    }
    for sig in message.signals:
        unit = sig.unit or "no unit"
        doc = f"{unit}; {sig.comment}" if sig.comment else unit
        props[sig.name] = {"type": ["number", "null"], "description": doc}
        if sig.choices:
            props[sig.name + "_name"] = {
                "type": ["string", "null"],
                "description": f"{sig.name} by name (DBC VAL_), null for a value not named",
            }
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "canarm" + topic.replace("/", "."),
        "description": f"DBC message {message.name} (frame id 0x{message.frame_id:X}): the "
        "frame (its MCAP sequence its place in the bus log) and its signals, decoded",
        FRAME_MARK: True,
        "type": "object",
        "properties": props,
        "required": list(props),
    }


_RESERVED = frozenset({"t", *FRAME_FIELDS})
"""Field names a signal cannot have (a DBC signal is CamelCase: ``Pos_Estimate``)."""


@dataclass(frozen=True, slots=True)
class DecodedFrame:
    topic: str
    message: DbcMessage
    json_fields: str
    """The signal fields as JSON object members (no braces), to follow ``t`` and friends."""
    n_signals: int
    heartbeat: tuple[int, AxisState | int] | None
    """A heartbeat's node and axis state."""


@dataclass(slots=True)
class DecodedTopics:
    """Decodes frames by the DBC, counting what it cannot decode."""

    database: Database = field(default_factory=load_database)
    counts: dict[str, int] = field(
        default_factory=lambda: {"decoded": 0, "remote": 0, "unknown_id": 0, "undecodable": 0}
    )
    signals: int = 0
    _formats: dict[int, list[tuple[str, Callable[[Any], str], bool]]] = field(default_factory=dict)
    _found: dict[tuple[int, bool], tuple[DbcMessage, int | None, str] | None] = field(
        default_factory=dict
    )

    def decode(self, msg: can.Message) -> DecodedFrame | None:
        if msg.is_remote_frame or msg.is_error_frame:
            self.counts["remote"] += 1
            return None
        key = (msg.arbitration_id, bool(msg.is_extended_id))
        if key in self._found:
            found = self._found[key]
        else:
            hit = self._lookup(*key)
            found = self._found[key] = (
                None if hit is None else (*hit, topic_of(hit[0].name, hit[1]))
            )
        if found is None:
            self.counts["unknown_id"] += 1
            return None
        message, node, topic = found
        try:
            decoded: Any = message.decode(bytes(msg.data), decode_choices=True)
            values: dict[str, Any] = dict(decoded)
        except Exception:  # cantools raises several kinds for a payload that does not fit
            self.counts["undecodable"] += 1
            return None
        parts = []
        for name, fmt, choices in self._format(message):
            v = values[name]
            if choices and hasattr(v, "name"):
                parts.append(f'"{name}":{int(v.value)},"{name}_name":"{v.name}"')
            elif choices:
                parts.append(f'"{name}":{fmt(v)},"{name}_name":null')
            else:
                parts.append(f'"{name}":{fmt(v)}')
        self.counts["decoded"] += 1
        self.signals += len(parts)
        beat: tuple[int, AxisState | int] | None = None
        if node is not None and cmd_id_of(message.frame_id) == CMD_HEARTBEAT:
            raw = values["Axis_State"]
            number = int(getattr(raw, "value", raw))
            try:
                beat = (node, AxisState(number))
            except ValueError:
                beat = (node, number)
        return DecodedFrame(topic, message, ",".join(parts), len(parts), beat)

    def _lookup(self, arbitration_id: int, extended: bool) -> tuple[DbcMessage, int | None] | None:
        db = self.database
        try:
            message = db.get_message_by_frame_id(arbitration_id)
        except KeyError:
            message = None
        if extended:
            if message is None or not is_sim_id(arbitration_id):
                return None
            return message, None
        node = node_id_of(arbitration_id)
        if message is None and node <= MAX_NODE_ID:  # node 0's layout (canarm.dbc's rule)
            try:
                message = db.get_message_by_frame_id(cmd_id_of(arbitration_id))
            except KeyError:
                return None
        return (message, node) if message is not None else None

    def _format(self, message: DbcMessage) -> list[tuple[str, Callable[[Any], str], bool]]:
        fmts = self._formats.get(message.frame_id)
        if fmts is None:
            fmts = []
            for sig in message.signals:
                if sig.name in _RESERVED or sig.name.removesuffix("_name") in _RESERVED:
                    raise ValueError(f"DBC signal {message.name}.{sig.name}: a frame field's name")
                if sig.is_float and sig.length == 32:
                    fmt: Callable[[Any], str] = _float32
                elif sig.is_float or sig.scale != int(sig.scale) or sig.offset != int(sig.offset):
                    fmt = _number
                else:
                    fmt = _integer
                fmts.append((sig.name, fmt, bool(sig.choices)))
            self._formats[message.frame_id] = fmts
        return fmts


def _float32(v: Any) -> str:
    return _FLOAT32_DIGITS.format(v) if v == v and abs(v) != float("inf") else "null"


def _number(v: Any) -> str:
    f = float(v)
    return repr(f) if f == f and abs(f) != float("inf") else "null"


def _integer(v: Any) -> str:
    return str(int(v))
