"""``run.mcap``: one MCAP file per run, everything Foxglove or PlotJuggler needs to look at it.

Written after the run from its record and its bus log (so it costs the control loop
nothing), zstd chunks, every channel JSON with a JSON schema (each field's unit in its
description). Each frame of the bus log is one message: on its decoded DBC topic
(host.run.can_topics: the frame's fields and its signals), or on ``/can/frames`` if it does
not decode; the MCAP ``sequence`` of these is the frame's place in the bus log, which
python-can's ``.mcap`` reader (dbc.transport.mcap) follows to give bus.log back. Then the
per-cycle topics of host.run.channels (``/arm/state`` ...), the controller's diagnostics
(``/controller/NAME``, a ``SUB/field`` diagnostic on ``/controller/NAME/SUB`` at the cycles
it was recorded), ``/drives/state`` at each heartbeat, ``/faults`` (the emulator's summary)
and ``/run/info``, their ``sequence`` 0 (unused); the run's metadata also as MCAP Metadata.

Timelines: log_time is simulated time, anchored at the wall clock of the run's first cycle
(log_time = wall_t[0] + t_sim, ns); publish_time is the wall clock at which the host sent,
received or recorded it. A bus frame's simulated time comes from its wall timestamp through
the cycles' wall clocks (``RunRecord.wall_t``): in cycle k, t_k + min(wall - wall_t[k],
0.999 period); before the first cycle or after the last, its offset from that cycle.
"""

from __future__ import annotations

import contextlib
import heapq
import json
import math
import os
import platform
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import can
import mcap.writer as mcap_writer
import numpy as np
from mcap.writer import CompressionType, IndexType, Writer

from dbc.transport.mcap import (
    FRAME_SCHEMA,
    FRAME_SCHEMA_NAME,
    FRAMES_TOPIC,
    frame_json,
    frame_members,
)
from host.run import channels
from host.run.can_topics import DecodedTopics, decoded_schema
from host.run.loop import RunRecord

__all__ = [
    "FAULTS_TOPIC",
    "RUN_INFO_TOPIC",
    "RUN_MCAP",
    "Timeline",
    "library_versions",
    "write_run_mcap",
]

RUN_MCAP = "run.mcap"
FAULTS_TOPIC = "/faults"
RUN_INFO_TOPIC = "/run/info"

_CHUNK_BYTES = 256 * 1024
"""Uncompressed chunk size: zstd's default level compressed a 60 s run's file 1.3 % smaller
in 256 KiB chunks than in the writer's default 1 MiB (and larger in 4 MiB ones)."""
ZSTD_LEVEL = 9
"""zstd level of run.mcap's chunks: a 60 s run's file 9 % smaller than at zstd's default 3
for about 5 s more of writing (docs/run-logs.md)."""
_INDEXES = IndexType.ALL & ~IndexType.MESSAGE
"""No Message Index records (optional in MCAP): 16 uncompressed bytes a message would make
them the file's largest part; readers find messages through the chunk indexes."""

# One item to write: (log_time ns, order, publish_time ns, topic, schema maker, data,
# sequence: a frame's place in the bus log, else 0).
_Item = tuple[int, int, int, str, Any, bytes, int]


@dataclass(frozen=True, slots=True)
class Timeline:
    """The run's two clocks: simulated time (t_k, s) and each cycle's wall clock (s)."""

    t: np.ndarray
    wall: np.ndarray
    period_s: float
    anchor_ns: int
    """log_time of simulated time 0: the first cycle's wall clock (to the µs), ns."""

    @classmethod
    def of(cls, rec: RunRecord, period_s: float, fallback_wall_s: float) -> Timeline:
        n = rec.cycles
        wall = np.asarray(rec.wall_t[:n], dtype=float)
        t = np.asarray(rec.t[:n], dtype=float)
        known = bool(n) and bool(np.isfinite(wall).all())
        start = float(wall[0] - t[0]) if known else fallback_wall_s
        if not known:  # no cycles' wall clocks: the frames' offsets from the anchor
            wall = wall[:0]
            t = t[:0]
        return cls(t, wall, period_s, round(start * 1e6) * 1000)  # to the µs

    def log_ns(self, t_sim_s: float) -> int:
        return self.anchor_ns + round(t_sim_s * 1e9)

    def sim_times(self, walls_s: np.ndarray) -> np.ndarray:
        """Simulated times (s) of wall-clock instants (s), by the cycle each falls in."""
        n = len(self.wall)
        if n == 0:
            return walls_s - self.anchor_ns * 1e-9
        k = np.searchsorted(self.wall, walls_s, side="right") - 1
        kk = np.clip(k, 0, n - 1)
        off = walls_s - self.wall[kk]
        free = (k < 0) | (k >= n - 1)
        return np.asarray(self.t[kk] + np.where(free, off, np.minimum(off, 0.999 * self.period_s)))


def library_versions() -> dict[str, str]:
    """The versions of canarm and the packages a run's numbers depend on."""
    out = {"python": platform.python_version()}
    for name in ("canarm", "python-can", "numpy", "pymunk", "cantools", "mcap"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = "not installed"
    return out


def write_run_mcap(
    path: Path,
    rec: RunRecord,
    *,
    bus_log: Path | None,
    metadata: Mapping[str, Mapping[str, Any]],
    emulator_summary: Mapping[str, Any] | None,
    node_ids: Sequence[int],
    controller: str,
    period_s: float,
) -> dict[str, Any]:
    """Write ``path`` (atomically: a partial file never stays); returns what it holds
    (counts, also written as its ``run_mcap`` metadata). ``metadata``: name -> record of
    the MCAP Metadata records (values made strings), also the ``/run/info`` message.
    Raises OSError (the file cannot be written) or ValueError (the bus log cannot be read)."""
    frames = _read_bus_log(bus_log) if bus_log is not None else []
    first_frame = float(frames[0].timestamp) if frames else 0.0
    line = Timeline.of(rec, period_s, first_frame)
    decoder = DecodedTopics()
    counts: dict[str, Any] = {"frames": len(frames), "cycles": rec.cycles}
    sources = [
        _frame_items(frames, line, decoder, node_ids),
        _cycle_items(rec, line, controller),
        _fault_items(emulator_summary, line),
        _info_items(metadata, line),
    ]
    part = path.with_name(path.name + ".part")
    try:
        with open(part, "wb") as fh:
            writer = Writer(
                fh, _CHUNK_BYTES, compression=CompressionType.ZSTD, index_types=_INDEXES
            )
            writer.start(profile="", library=_library())
            with _zstd_level(ZSTD_LEVEL):
                items = heapq.merge(*sources, key=lambda x: (x[0], x[1]))
                per_topic = _write_items(writer, items)
            counts.update(decoder.counts)
            counts["decoded_signals"] = decoder.signals
            counts["messages"] = sum(per_topic.values())
            counts["topics"] = len(per_topic)
            for name, record in metadata.items():
                writer.add_metadata(name, {str(k): _text(v) for k, v in record.items()})
            writer.add_metadata("run_mcap", {k: _text(v) for k, v in counts.items()})
            with _zstd_level(ZSTD_LEVEL):
                writer.finish()
        os.replace(part, path)
    except BaseException:
        part.unlink(missing_ok=True)
        raise
    return counts


def _library() -> str:
    try:
        return f"canarm {version('canarm')}"
    except PackageNotFoundError:
        return "canarm"


def _text(value: Any) -> str:
    return value if isinstance(value, str) else json.dumps(value, default=str)


def _read_bus_log(path: Path) -> list[can.Message]:
    try:
        with can.LogReader(str(path)) as reader:
            return list(reader)
    except (OSError, ValueError) as exc:
        raise ValueError(f"cannot read the bus log {path.name}: {exc}") from None


def _write_items(writer: Writer, items: Iterable[_Item]) -> dict[str, int]:
    """Register each topic as it first comes; returns each topic's message count."""
    ids: dict[str, int] = {}
    count: dict[str, int] = {}
    add = writer.add_message
    for log_ns, _order, pub_ns, topic, schema, data, seq in items:
        cid = ids.get(topic)
        if cid is None:
            title, body = schema() if callable(schema) else schema
            sid = writer.register_schema(title, "jsonschema", json.dumps(body).encode())
            cid = ids[topic] = writer.register_channel(topic, "json", sid)
            count[topic] = 0
        add(cid, log_ns, data, pub_ns, seq)
        count[topic] += 1
    return count


@contextlib.contextmanager
def _zstd_level(level: int) -> Iterator[None]:
    """mcap's Writer compresses its chunks with ``zstandard.compress`` (zstd's default level)
    and has no option for another: while this is open, the one function it calls is a
    compressor at ``level`` (mcap's own module, this thread's write only: canarm writes
    run.mcap in one thread). Where mcap's module differs, its own default stays."""
    module = getattr(mcap_writer, "zstandard", None)
    if module is None or not hasattr(module, "ZstdCompressor"):
        yield
        return
    compressor = module.ZstdCompressor(level=level)

    class _AtLevel:
        compress = staticmethod(compressor.compress)

    mcap_writer.zstandard = _AtLevel  # type: ignore[assignment]
    try:
        yield
    finally:
        mcap_writer.zstandard = module


def _dumps(obj: Any) -> bytes:
    return json.dumps(obj, separators=(",", ":"), allow_nan=False).encode()


def _dumps_short(obj: Mapping[str, Any]) -> bytes:
    """A flat message with its floats (``t`` aside) to 9 significant digits (relative
    error at most 5e-9: 1e-8 rad on an angle, far below any encoder's count), where the 17
    digits of an exact double would only fill the file; trace.csv keeps them exact."""
    parts = []
    for key, v in obj.items():
        if v is None:
            text = "null"
        elif isinstance(v, float) and key != "t":
            text = _SHORT.format(v)
        else:
            text = json.dumps(v)
        parts.append(f'"{key}":{text}')
    return ("{" + ",".join(parts) + "}").encode()


_SHORT = "{:.9g}"
_US = 1000  # ns: publish times to the µs (the bus log's resolution)


def _wall_ns(wall_s: float) -> int:
    return round(wall_s * 1e6) * _US


def _frame_items(
    frames: list[can.Message], line: Timeline, decoder: DecodedTopics, node_ids: Sequence[int]
) -> Iterator[_Item]:
    """Each frame on its decoded topic (or ``/can/frames``), sequence its place in the
    bus log; ``/drives/state`` at each heartbeat."""
    if not frames:
        return
    walls = np.array([float(m.timestamp) for m in frames])
    sims = np.round(line.sim_times(walls), 6)  # to the µs, the bus log's resolution
    frame_schema = (FRAME_SCHEMA_NAME, FRAME_SCHEMA)
    drives_schema = ("canarm.drives.state", channels.drives_schema(node_ids))
    states: dict[int, Any] = {node: None for node in node_ids}
    for i, msg in enumerate(frames):
        t = float(sims[i])
        log_ns = line.log_ns(t)
        pub_ns = _wall_ns(float(walls[i]))
        decoded = decoder.decode(msg)
        if decoded is None:
            yield log_ns, 0, pub_ns, FRAMES_TOPIC, frame_schema, frame_json(msg), i
            continue
        signals = "," + decoded.json_fields if decoded.json_fields else ""
        body = f'{{"t":{t!r},{frame_members(msg)}{signals}}}'.encode()
        message, topic = decoded.message, decoded.topic
        yield (
            log_ns, 0, pub_ns, topic,
            lambda m=message, tp=topic: ("canarm" + tp.replace("/", "."), decoded_schema(m, tp)),
            body, i,
        )  # fmt: skip
        if decoded.heartbeat is not None and decoded.heartbeat[0] in states:
            states[decoded.heartbeat[0]] = decoded.heartbeat[1]
            yield (
                log_ns, 0, pub_ns, channels.TOPIC_DRIVES, drives_schema,
                _dumps(channels.drives_message(t, states)), 0,
            )  # fmt: skip


def _cycle_items(rec: RunRecord, line: Timeline, controller: str) -> Iterator[_Item]:
    """The per-cycle topics and the controller's diagnostics, cycle by cycle."""
    cycle_schemas = {tp: (f"canarm{tp.replace('/', '.')}", channels.schema(tp)) for tp in
                     channels.CYCLE_TOPICS}  # fmt: skip
    groups = _diagnostic_groups(rec.diagnostics, rec.diagnostics_every, controller)
    for k in range(rec.cycles):
        t = float(rec.t[k])
        log_ns = line.log_ns(t)
        wall = float(rec.wall_t[k])
        pub_ns = _wall_ns(wall) if np.isfinite(wall) else log_ns
        for topic, msg in channels.cycle_messages(rec, k).items():
            data = _dumps_short(msg)
            yield log_ns, 1, pub_ns, topic, cycle_schemas[topic], data, 0
        for topic, (schema, rows, recorded, m) in groups.items():
            if k % m == 0 and recorded[k // m]:
                row = f'{{"t":{t!r},{rows[k // m]}}}'.encode()
                yield log_ns, 1, pub_ns, topic, schema, row, 0


_Group = tuple[tuple[str, dict[str, Any]], list[str], np.ndarray, int]


def _diagnostic_groups(
    diagnostics: Mapping[str, np.ndarray], every: Mapping[str, int], controller: str
) -> dict[str, _Group]:
    """Topic -> (schema, each row's fields as JSON members, which rows were recorded, the
    cycles per row) of the diagnostics (``channels.controller_message``'s fields, floats to
    9 significant digits): ``SUB/name`` keys go to ``/controller/NAME/SUB``, written only at
    the cycles the controller recorded them (not all NaN; one row per ``every[key]``
    cycles, ``RunRecord.diagnostics_every``)."""
    by_topic: dict[str, dict[str, np.ndarray]] = {}
    stride: dict[str, int] = {}
    for key, arr in diagnostics.items():
        sub, _, name = key.rpartition("/")
        topic = channels.controller_topic(controller) + (f"/{sub}" if sub else "")
        by_topic.setdefault(topic, {})[name] = np.asarray(arr, dtype=float)
        stride[topic] = max(stride.get(topic, 1), int(every.get(key, 1)))
    out: dict[str, _Group] = {}
    for topic, values in by_topic.items():
        shapes = {name: tuple(np.shape(arr)[1:]) for name, arr in values.items()}
        label = topic.removeprefix("/controller/").replace("/", ".")
        schema = channels.controller_schema(label, shapes)
        sub_topic = topic != channels.controller_topic(controller)
        if sub_topic:
            schema["description"] = f"{label}: at the cycles the controller recorded it"
        names = list(schema["properties"])[1:]  # after t: the flattened fields, in order
        n = len(next(iter(values.values())))
        matrix = np.column_stack([arr.reshape(n, -1) for arr in values.values()])
        finite = np.isfinite(matrix)
        heads = [f'"{name}":' for name in names]
        short = _SHORT.format
        rows = [
            ",".join(
                h + (short(v) if abs(v) < math.inf else "null")  # NaN fails it too: null
                for h, v in zip(heads, row, strict=True)
            )
            for row in matrix.tolist()
        ]
        recorded = finite.any(axis=1) if sub_topic else np.ones(n, dtype=bool)
        out[topic] = ((schema["title"], schema), rows, recorded, stride[topic])
    return out


def _fault_items(summary: Mapping[str, Any] | None, line: Timeline) -> Iterator[_Item]:
    """``/faults``: at t = 0 the faults configured and how many of each were injected; one
    message per disarm (the emulator's summary, ``emulator.json``)."""
    if not summary:
        return
    schema = ("canarm.faults", _faults_schema())
    configured = summary.get("faults") or {}
    counts = summary.get("fault_counts") or {}
    first = {
        "t": 0.0,
        "event": "summary",
        "configured": json.dumps(configured, sort_keys=True),
        **{f"count_{k}": int(v) for k, v in counts.items() if isinstance(v, int | float)},
    }
    items: list[_Item] = [(line.log_ns(0.0), 2, line.log_ns(0.0), FAULTS_TOPIC, schema,
                           _dumps(first), 0)]  # fmt: skip
    for d in summary.get("disarms") or []:
        t = float(d.get("t_s") or 0.0)
        body = {"t": t, "event": "disarm", "node": d.get("node"), "errors": d.get("errors"),
                "reason": str(d.get("reason", ""))}  # fmt: skip
        items.append((line.log_ns(t), 2, line.log_ns(t), FAULTS_TOPIC, schema, _dumps(body), 0))
    yield from sorted(items, key=lambda x: x[0])


def _faults_schema() -> dict[str, Any]:
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "canarm.faults",
        "description": "The emulator's injected faults (its summary): a 'summary' event at "
        "t = 0 with the faults configured and count_KIND, how many of each it injected in "
        "the run; a 'disarm' event when an axis disarmed.",
        "type": "object",
        "properties": {
            "t": {"type": "number", "description": "s, simulated time"},
            "event": {"type": "string", "description": "summary or disarm"},
            "configured": {"type": "string", "description": "faults configured, JSON"},
            "node": {"type": ["integer", "null"], "description": "disarm: the axis's node"},
            "errors": {"type": ["integer", "null"], "description": "disarm: its error bits"},
            "reason": {"type": "string", "description": "disarm: why"},
        },
        "patternProperties": {"^count_": {"type": "integer", "description": "injected"}},
        "required": ["t", "event"],
    }


def _info_items(metadata: Mapping[str, Mapping[str, Any]], line: Timeline) -> Iterator[_Item]:
    props = {
        name: {"type": "object", "description": f"the run's {name} (also a Metadata record)"}
        for name in metadata
    }
    schema = {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "canarm.run.info",
        "type": "object",
        "properties": {"t": {"type": "number", "description": "s, simulated time"}, **props},
        "required": ["t", *props],
    }
    body = {"t": 0.0, **{name: dict(record) for name, record in metadata.items()}}
    data = json.dumps(_jsonable(body), separators=(",", ":"), default=str).encode()
    info = ("canarm.run.info", schema)
    yield line.log_ns(0.0), -1, line.log_ns(0.0), RUN_INFO_TOPIC, info, data, 0


def _jsonable(value: Any) -> Any:
    if isinstance(value, float):
        return value if np.isfinite(value) else None
    if isinstance(value, np.generic):
        return _jsonable(value.item())
    if isinstance(value, Mapping):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value
