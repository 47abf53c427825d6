"""ODrive's ``flat_endpoints.json`` and typed SDO access over CANSimple RxSdo / TxSdo.

An ODrive 0.6 numbers its parameters per firmware build; the build's ``flat_endpoints.json``
(``fw_version``, ``hw_version``, ``endpoints``: name -> ``id``, ``type``, a function's
``inputs`` / ``outputs``) says which ID is which. A client may use a table only for a drive
whose Get_Version reports exactly that table's versions: another build's IDs name other
parameters, and a write through them changes the wrong value.

Here: loading and validating such a table, the Get_Version request and its reply, and the
frames of ODrive's ``can_param_access.py``: a READ as a DLC-4 RxSdo, a WRITE as DLC 4 + the
type's size, the TxSdo value at byte 4 (little-endian). Pure (stdlib and ``dbc.ids``): no
python-can, so the host and the emulator alike may use it.
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from .ids import CMD_GET_VERSION, CMD_RX_SDO, CMD_TX_SDO, arbitration_id
from .messages import Frame

__all__ = [
    "FUNCTION",
    "OPCODE_READ",
    "OPCODE_WRITE",
    "VALUE_TYPES",
    "DriveVersion",
    "Endpoint",
    "EndpointTable",
    "EndpointTableError",
    "SdoValue",
    "SdoValueError",
    "decode_tx_sdo",
    "decode_version",
    "encode_read",
    "encode_write",
    "float32",
    "load_table",
    "parse_table",
    "same_value",
    "version_request",
]

OPCODE_READ, OPCODE_WRITE = 0, 1
FUNCTION = "function"
VALUE_TYPES: Mapping[str, str] = {
    "float": "<f",
    "bool": "<B",
    "uint8": "<B",
    "uint16": "<H",
    "uint32": "<I",
    "int32": "<i",
    "uint64": "<Q",
    "int64": "<q",
}
"""ODrive's value types and their little-endian struct formats. Others a table may list
(``endpoint_ref``, ``function``) are kept but have no value to read or write here."""
_HEADER = struct.Struct("<BHB")  # opcode / reserved, endpoint ID, reserved
_TX_VALUE_BYTES = 4  # a TxSdo carries at most 4 value bytes (bytes 4..7)
_VERSION = struct.Struct("<8B")

SdoValue = float | int | bool


class EndpointTableError(ValueError):
    """A ``flat_endpoints.json`` that cannot be used: one line naming the file and why."""


class SdoValueError(ValueError):
    """A value an endpoint's type cannot carry, or an endpoint with no value over SDO."""


@dataclass(frozen=True, slots=True)
class Endpoint:
    """One entry of the table. ``inputs`` / ``outputs``: a function's, as (name, type)."""

    name: str
    id: int
    type: str
    inputs: tuple[tuple[str, str], ...] = ()
    outputs: tuple[tuple[str, str], ...] = ()

    @property
    def is_function(self) -> bool:
        return self.type == FUNCTION

    @property
    def size_bytes(self) -> int | None:
        """The value's size, None for a type without a value here."""
        fmt = VALUE_TYPES.get(self.type)
        return None if fmt is None else struct.calcsize(fmt)

    @property
    def sdo_readable(self) -> bool:
        """A value type whose bytes fit a TxSdo (uint64 / int64 do not)."""
        size = self.size_bytes
        return size is not None and size <= _TX_VALUE_BYTES


@dataclass(frozen=True, slots=True)
class DriveVersion:
    """A Get_Version reply as ``flat_endpoints.json`` writes versions: firmware
    ``major.minor.revision``, hardware ``major.minor.variant``; ``unreleased`` nonzero for a
    development build."""

    node_id: int
    fw_version: str
    hw_version: str
    unreleased: int = 0

    @property
    def fw_tuple(self) -> tuple[int, ...]:
        """The firmware version as integers, for comparisons (``(0, 6, 11)``)."""
        return tuple(int(part) for part in self.fw_version.split("."))


@dataclass(frozen=True, slots=True)
class EndpointTable:
    """A loaded ``flat_endpoints.json``. ``source`` names it in messages."""

    fw_version: str
    hw_version: str
    endpoints: tuple[Endpoint, ...]
    source: str = "flat_endpoints.json"
    _by_name: dict[str, Endpoint] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "_by_name", {e.name: e for e in self.endpoints})

    def get(self, name: str) -> Endpoint | None:
        return self._by_name.get(name)

    def __contains__(self, name: object) -> bool:
        return name in self._by_name

    def __len__(self) -> int:
        return len(self.endpoints)

    def mismatch(self, version: DriveVersion) -> str | None:
        """Why this table does not describe the drive that sent ``version`` (None: it does).
        Exact comparison, as ODrive's ``can_restore_config.py`` makes; a development build
        (``unreleased``) matches no released table."""
        drive = f"firmware {version.fw_version}, hardware {version.hw_version}"
        if version.unreleased:
            return f"the drive runs an unreleased build ({drive}, unreleased {version.unreleased})"
        if (version.fw_version, version.hw_version) != (self.fw_version, self.hw_version):
            return (
                f"the drive reports {drive}; {self.source} is for firmware {self.fw_version}, "
                f"hardware {self.hw_version}"
            )
        return None


def load_table(path: Path | str) -> EndpointTable:
    """Read and validate a ``flat_endpoints.json``; EndpointTableError naming it."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise EndpointTableError(f"{source}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise EndpointTableError(f"{source}: not UTF-8 text") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise EndpointTableError(f"{source}: not JSON: {exc}") from None
    return parse_table(doc, source)


def parse_table(doc: object, source: str = "flat_endpoints.json") -> EndpointTable:
    """Validate ODrive's structure (``fw_version``, ``hw_version``, ``endpoints`` with an
    integer ``id`` 0..65535 and a ``type`` each, IDs unique, functions' ``inputs`` and
    ``outputs`` lists of ``{name, type}``); other keys (``crc``) are ignored."""

    def bad(what: str) -> EndpointTableError:
        return EndpointTableError(f"{source}: {what}")

    if not isinstance(doc, dict):
        raise bad("not a flat_endpoints.json (the top level is no object)")
    for key in ("fw_version", "hw_version"):
        if not isinstance(doc.get(key), str):
            raise bad(f"{key!r} missing or not a string")
    entries = doc.get("endpoints")
    if not isinstance(entries, dict) or not entries:
        raise bad("'endpoints' missing, empty or not an object")
    seen: dict[int, str] = {}
    endpoints = []
    for name, entry in entries.items():
        if not isinstance(entry, dict):
            raise bad(f"endpoint {name!r} is not an object")
        eid, kind = entry.get("id"), entry.get("type")
        if not isinstance(eid, int) or isinstance(eid, bool) or not 0 <= eid <= 0xFFFF:
            raise bad(f"endpoint {name!r}: 'id' must be an integer 0..65535, got {eid!r}")
        if not isinstance(kind, str):
            raise bad(f"endpoint {name!r}: 'type' must be a string, got {kind!r}")
        if eid in seen:
            raise bad(f"endpoints {seen[eid]!r} and {name!r} share ID {eid}")
        seen[eid] = name
        args = (
            (_args(entry, "inputs", name, bad), _args(entry, "outputs", name, bad))
            if kind == FUNCTION
            else ((), ())
        )
        endpoints.append(Endpoint(name, eid, kind, *args))
    endpoints.sort(key=lambda e: e.id)
    return EndpointTable(doc["fw_version"], doc["hw_version"], tuple(endpoints), source)


def _args(
    entry: dict[str, object], key: str, name: str, bad: Callable[[str], EndpointTableError]
) -> tuple[tuple[str, str], ...]:
    raw = entry.get(key, [])
    problem = f"function {name!r}: {key!r} must be a list of {{name, type}}"
    if not isinstance(raw, list):
        raise bad(problem)
    out = []
    for arg in raw:
        if not (
            isinstance(arg, dict)
            and isinstance(arg.get("name"), str)
            and isinstance(arg.get("type"), str)
        ):
            raise bad(problem)
        out.append((arg["name"], arg["type"]))
    return tuple(out)


# --- frames ------------------------------------------------------------------------------


def version_request(node_id: int) -> Frame:
    """Get_Version asked by RTR (DLC 8), as the host asks every Get_*: an ODrive answers it
    as it answers ``can_param_access.py``'s DLC-0 data frame, and a bus log's data frames
    all decode by the DBC."""
    return Frame(arbitration_id(node_id, CMD_GET_VERSION), b"", is_remote=True, dlc=8)


def decode_version(frame: Frame, node_id: int) -> DriveVersion | None:
    """``node_id``'s Get_Version reply (a DLC-8 data frame), else None (a request, an
    echo of ours, another node's frame)."""
    if (
        frame.is_extended
        or frame.is_remote
        or frame.arbitration_id != arbitration_id(node_id, CMD_GET_VERSION)
        or len(frame.data) != _VERSION.size
    ):
        return None
    _, hw_major, hw_minor, hw_variant, fw_major, fw_minor, fw_rev, unreleased = _VERSION.unpack(
        frame.data
    )
    return DriveVersion(
        node_id,
        f"{fw_major}.{fw_minor}.{fw_rev}",
        f"{hw_major}.{hw_minor}.{hw_variant}",
        unreleased,
    )


def _format(endpoint: Endpoint) -> str:
    fmt = VALUE_TYPES.get(endpoint.type)
    if fmt is None:
        raise SdoValueError(f"{endpoint.name} is a {endpoint.type}: no value to read or write")
    return fmt


def encode_read(node_id: int, endpoint: Endpoint) -> Frame:
    """RxSdo READ of ``endpoint``: DLC 4 (opcode 0, ID, reserved), as ODrive's scripts."""
    fmt = _format(endpoint)
    if struct.calcsize(fmt) > _TX_VALUE_BYTES:
        raise SdoValueError(
            f"{endpoint.name} is a {endpoint.type}: wider than a TxSdo's 4 value bytes"
        )
    return Frame(arbitration_id(node_id, CMD_RX_SDO), _HEADER.pack(OPCODE_READ, endpoint.id, 0))


def encode_write(node_id: int, endpoint: Endpoint, value: SdoValue) -> Frame:
    """RxSdo WRITE of ``value`` to ``endpoint``: DLC 4 + the type's size. SdoValueError for a
    value the type cannot carry (a bool other than 0/1, an integer out of range, a float
    for an integer type)."""
    fmt = _format(endpoint)
    kind = endpoint.type
    if kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise SdoValueError(f"{endpoint.name} is a float, got {value!r}")
        payload = struct.pack(fmt, float32(float(value)))
    else:
        if isinstance(value, float) or not isinstance(value, int):
            raise SdoValueError(f"{endpoint.name} is a {kind}, got {value!r}")
        if kind == "bool" and value not in (0, 1):
            raise SdoValueError(f"{endpoint.name} is a bool (0 or 1), got {value!r}")
        try:
            payload = struct.pack(fmt, int(value))
        except struct.error:
            raise SdoValueError(f"{endpoint.name}: {value!r} is out of a {kind}'s range") from None
    header = _HEADER.pack(OPCODE_WRITE, endpoint.id, 0)
    return Frame(arbitration_id(node_id, CMD_RX_SDO), header + payload)


def decode_tx_sdo(frame: Frame, node_id: int, endpoint: Endpoint) -> SdoValue | None:
    """``endpoint``'s value from ``node_id``'s TxSdo (bytes 4.. little-endian), or None if
    the frame is no TxSdo of that node and endpoint or too short for the type. A bool reads
    as ``value != 0``."""
    if (
        frame.is_extended
        or frame.is_remote
        or frame.arbitration_id != arbitration_id(node_id, CMD_TX_SDO)
    ):
        return None
    fmt = _format(endpoint)
    data = frame.data
    if len(data) < _HEADER.size + struct.calcsize(fmt):
        return None
    if _HEADER.unpack_from(data)[1] != endpoint.id:
        return None
    (raw,) = struct.unpack_from(fmt, data, _HEADER.size)
    if endpoint.type == "bool":
        return bool(raw)
    return float(raw) if endpoint.type == "float" else int(raw)


_F32_MAX = struct.unpack("<f", b"\xff\xff\x7f\x7f")[0]


def float32(x: float) -> float:
    """``x`` rounded to float32 as a drive stores it (beyond float32's range: infinite)."""
    if math.isfinite(x) and abs(x) > _F32_MAX:
        return math.copysign(math.inf, x)
    value: float = struct.unpack("<f", struct.pack("<f", x))[0]
    return value


def same_value(endpoint: Endpoint, written: SdoValue, read: SdoValue) -> bool:
    """Whether ``read`` is ``written`` as the drive stores it (float32 rounding; NaN equals
    NaN, as ``can_restore_config.py`` accepts)."""
    if endpoint.type == "float":
        a, b = float32(float(written)), float(read)
        return a == b or (math.isnan(a) and math.isnan(b))
    if endpoint.type == "bool":
        return bool(written) == bool(read)
    return int(written) == int(read)
