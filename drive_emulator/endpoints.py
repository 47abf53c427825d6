"""The drive's endpoints for SDO access (CANSimple RxSdo/TxSdo), named and numbered as ODrive's.

ODrive 0.6 exposes its object tree as numbered endpoints, listed per firmware build in a
``flat_endpoints.json``; RxSdo reads or writes one by ID. The table (:mod:`.endpoint_table`)
serves every AxisConfig value of the firmware model (in ODrive's units: turns, turn/s,
Nm/(turn/s), A), the axis's state, the drive's CAN settings and identity, and its functions.
Here: reading and writing them against a drive, as raw little-endian bytes, with an error for
an unknown ID, a read-only endpoint, a short value and a value the model refuses; staging a
saved configuration over a scenario's; and the ``flat_endpoints.json`` document. Pure: the
files of save/erase are :mod:`.persist`'s, done by the caller.
"""

from __future__ import annotations

import binascii
import dataclasses
import json
import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from dbc.endpoints import VALUE_TYPES
from firmware_model import Axis, AxisConfig
from firmware_model.config import AxisConfigError

from .endpoint_table import (
    CANARM_ID_BASE,
    CONFIG,
    FUNCTION,
    TABLE,
    CanSettings,
    Endpoint,
    Value,
    Values,
)
from .identity import DriveIdentity
from .scenario_values import RANGES

__all__ = [
    "CANARM_ID_BASE",
    "CanSettings",
    "DriveRecord",
    "Endpoint",
    "EndpointError",
    "UnknownEndpointError",
    "EndpointAccessError",
    "EndpointValueError",
    "FunctionCall",
    "GPIO_COUNT",
    "adc_voltage",
    "available_endpoints",
    "by_name",
    "config_values",
    "flat_endpoints",
    "flat_endpoints_text",
    "read",
    "stage_configuration",
    "write",
]

_FORMATS = VALUE_TYPES  # ODrive's value types and their struct formats (dbc.endpoints)
_FIELDS = frozenset(f.name for f in fields(AxisConfig))


class EndpointError(ValueError):
    """An SDO access the drive refuses: one line naming the endpoint."""


class UnknownEndpointError(EndpointError):
    """No endpoint has this ID (or name)."""


class EndpointAccessError(EndpointError):
    """A write to a read-only endpoint, or a read of a function."""


class EndpointValueError(EndpointError):
    """A value too short, out of the type's range, or refused by the firmware model."""


@dataclass(slots=True)
class DriveRecord:
    """One emulated drive as its endpoints see it (the frame handler holds one per drive).

    Mutable on purpose: a write to ``axis0.config.can.*`` replaces ``can`` (the frame handler
    reads the node ID and message rates from it), one to the axis's configuration goes
    through ``axis.configure``."""

    axis: Axis
    can: CanSettings
    identity: DriveIdentity


GPIO_COUNT = 8
"""The GPIOs ``get_adc_voltage`` knows: 0..7, as the ODrive Micro's ``flat_endpoints.json``
has ``config.gpio0_mode`` .. ``config.gpio7_mode``. None is wired to anything analog."""


def adc_voltage(gpio: int) -> float:
    """``get_adc_voltage(gpio)``: 0.0 V on a GPIO of the board (nothing drives an emulated
    pin), NaN for a number the board has no GPIO for (docs/endpoints.md)."""
    return 0.0 if 0 <= gpio < GPIO_COUNT else math.nan


@dataclass(frozen=True, slots=True)
class FunctionCall:
    """A function endpoint written to (called), with its inputs (ODrive's types, in order).
    ``clear_errors`` and ``get_adc_voltage`` are done by :func:`write` (``result``: the
    outputs' bytes); ``save_configuration``, ``erase_configuration`` and ``reboot`` act
    outside the axis (files, the emulator's state) and are the caller's to carry out
    (``caller_acts``). ``enter_dfu_mode2`` is refused: it returns ``ok = False`` (the
    emulator has no bootloader)."""

    name: str
    caller_acts: bool
    arguments: tuple[Value, ...] = ()
    result: bytes = b""

    def outputs(self, success: bool = True) -> bytes:
        """The function's outputs as the TxSdo reply carries them (ODrive's types)."""
        if self.name == "save_configuration":
            return bytes([1 if success else 0])
        if self.name == "enter_dfu_mode2":
            return b"\x00"
        return self.result


def available_endpoints() -> tuple[Endpoint, ...]:
    """The endpoints this firmware model serves, in ID order: the table's, less those whose
    AxisConfig field the model does not have (yet)."""
    return _AVAILABLE


def by_name(name: str) -> Endpoint:
    try:
        return _BY_NAME[name]
    except KeyError:
        raise UnknownEndpointError(f"no endpoint named {name!r}") from None


def _lookup(endpoint_id: int) -> Endpoint:
    try:
        return _BY_ID[endpoint_id]
    except KeyError:
        raise UnknownEndpointError(f"no endpoint has ID {endpoint_id}") from None


def _live(drive: DriveRecord) -> Values:
    """The drive's values as endpoints read them: the configuration, with the run-time
    velocity and current limits and modes (Set_Limits and Set_Controller_Mode write ODrive's
    configuration, the model's run-time values)."""
    axis = drive.axis
    cfg = axis.config
    status = axis.status
    current = {name: getattr(cfg, name) for name in _FIELDS}
    current.update(
        vel_limit_rad_s=status.vel_limit_rad_s,
        current_limit_a=status.current_limit_a,
        control_mode=int(status.control_mode),
        input_mode=int(status.input_mode),
    )
    return Values(current, drive.can, status, drive.identity, drive.axis)


def read(drive: DriveRecord, endpoint_id: int) -> tuple[str, bytes]:
    """(ODrive type name, the value's little-endian bytes) of an endpoint of ``drive``."""
    endpoint = _lookup(endpoint_id)
    if endpoint.kind == FUNCTION:
        raise EndpointAccessError(
            f"{endpoint.name} (ID {endpoint_id}) is a function: write to call it"
        )
    return endpoint.type, _pack(endpoint, endpoint.get(_live(drive)))


def write(drive: DriveRecord, endpoint_id: int, data: bytes) -> FunctionCall | None:
    """Write ``data`` (the value's little-endian bytes; bytes beyond the type's size, such as
    a DLC-8 frame's zero padding, are ignored) to an endpoint of ``drive``, or call a
    function endpoint with ``data`` as its inputs, concatenated in order (ODrive's
    ``can_param_access.py`` packs them so)."""
    endpoint = _lookup(endpoint_id)
    if endpoint.kind == FUNCTION:
        return _call(drive, endpoint, _arguments(endpoint, data))
    if endpoint.put is None:
        raise EndpointAccessError(f"{endpoint.name} (ID {endpoint_id}) is read-only")
    value = _unpack(endpoint, data)
    values = _live(drive)
    _put(endpoint, values, value)
    if values.changed:
        try:
            dataclasses.replace(drive.axis.config, **values.changed)  # AxisConfig's own rules
            _within_ranges(values.changed)
            drive.axis.configure(**values.changed)
        except AxisConfigError as exc:
            raise _refused(endpoint, value, exc) from None
    if values.can_changed:
        drive.can = dataclasses.replace(drive.can, **values.can_changed)
    return None


def _call(drive: DriveRecord, endpoint: Endpoint, args: tuple[Value, ...]) -> FunctionCall:
    name = endpoint.name
    if name == "clear_errors":
        drive.axis.clear_errors()
        return FunctionCall(name, False, args)
    if name == "get_adc_voltage":
        return FunctionCall(name, False, args, struct.pack("<f", adc_voltage(int(args[0]))))
    if name == "enter_dfu_mode2":
        return FunctionCall(name, False, args)
    return FunctionCall(name, True, args)


def _arguments(endpoint: Endpoint, data: bytes) -> tuple[Value, ...]:
    """A function's inputs from ``data`` (concatenated, little-endian; bytes past the last
    input ignored), or EndpointValueError naming the function if ``data`` is too short."""
    fmt = "<" + "".join(_FORMATS[kind][1:] for _, kind in endpoint.inputs)
    size = struct.calcsize(fmt)
    if len(data) < size:
        raise EndpointValueError(f"{endpoint.name} takes {size} byte(s) of inputs, got {len(data)}")
    raw = struct.unpack_from(fmt, data)
    args: list[Value] = []
    for (arg, kind), x in zip(endpoint.inputs, raw, strict=True):
        if kind == "bool" and x > 1:
            raise EndpointValueError(f"{endpoint.name}: {arg} is a bool (0 or 1), got {x}")
        args.append(bool(x) if kind == "bool" else float(x) if kind == "float" else int(x))
    return tuple(args)


def config_values(drive: DriveRecord) -> dict[str, Value]:
    """Every configuration endpoint's value (ODrive's units, full precision), by name: what
    ``save_configuration`` keeps."""
    values = _live(drive)
    return {e.name: e.get(values) for e in _AVAILABLE if e.kind == CONFIG}


def stage_configuration(
    config: AxisConfig, can: CanSettings, saved: Mapping[str, object]
) -> tuple[AxisConfig, CanSettings]:
    """``config`` and ``can`` with ``saved`` (configuration endpoint names -> values in
    ODrive's units) written over them, all at once (so the order of the values does not
    matter) and validated once. A value equal to what the endpoint reads already is left
    alone, so a configuration saved unchanged loads back bit for bit. EndpointError naming
    the endpoint for an unknown name, a state endpoint, a value of the wrong type or one
    the model refuses."""
    values = Values({name: getattr(config, name) for name in _FIELDS}, can)
    for name, raw in saved.items():
        endpoint = by_name(name)
        if endpoint.kind != CONFIG:
            raise EndpointAccessError(f"{name} is no configuration value")
        value = _checked(endpoint, raw)
        if _same(endpoint.get(values), value):
            continue
        _put(endpoint, values, value)
    try:
        staged = dataclasses.replace(config, **values.changed)
        _within_ranges(values.changed)
    except AxisConfigError as exc:
        raise EndpointValueError(f"{_field_endpoint(exc.field)} {exc.reason}") from None
    return staged, dataclasses.replace(can, **values.can_changed)


def _same(a: Value, b: Value) -> bool:
    return type(a) is type(b) and (
        a == b or (isinstance(a, float) and math.isnan(a) and math.isnan(b))
    )


def _put(endpoint: Endpoint, values: Values, value: Value) -> None:
    assert endpoint.put is not None
    try:
        endpoint.put(values, value)
    except ValueError as exc:  # the table's own checks (node ID range, fixed values)
        raise EndpointValueError(f"{endpoint.name} = {value!r}: {exc}") from None


def _within_ranges(changed: Mapping[str, Any]) -> None:
    """AxisConfigError for a number outside the range a scenario may give that field
    (docs/scenarios.md): a bus voltage of 1e-41 V is no more a drive's over SDO than in a
    scenario file (it would overflow the bus current a Get_Bus_Voltage_Current reports)."""
    for name, value in changed.items():
        bounds = RANGES.get(f"drive.firmware.{name}")
        number = isinstance(value, int | float) and not isinstance(value, bool)
        if bounds is not None and number and not bounds.accepts(value):
            raise AxisConfigError(name, f"must be in {bounds.describe()} (SI), got {value!r}")


def _refused(endpoint: Endpoint, value: Value, exc: AxisConfigError) -> EndpointValueError:
    return EndpointValueError(
        f"{endpoint.name} = {value!r} refused: {_field_endpoint(exc.field)} {exc.reason}"
    )


def _field_endpoint(field: str) -> str:
    """The endpoint that writes an AxisConfig field, for messages (the field if none)."""
    for endpoint in _AVAILABLE:
        if endpoint.fields == (field,):
            return endpoint.name
    return field


def _checked(endpoint: Endpoint, raw: object) -> Value:
    """A value of the endpoint's type (a saved file's), or EndpointValueError."""
    kind = endpoint.type
    if kind == "bool":
        if isinstance(raw, bool):
            return raw
    elif kind == "float":
        if isinstance(raw, (int, float)) and not isinstance(raw, bool):
            return float(raw)
    elif isinstance(raw, int) and not isinstance(raw, bool):
        size = struct.calcsize(_FORMATS[kind])
        low, high = (
            (-(1 << (8 * size - 1)), (1 << (8 * size - 1)) - 1)
            if kind[0] == "i"
            else (
                0,
                (1 << (8 * size)) - 1,
            )
        )
        if low <= raw <= high:
            return raw
    raise EndpointValueError(f"{endpoint.name} must be a {kind}, got {raw!r}")


def _unpack(endpoint: Endpoint, data: bytes) -> Value:
    fmt = _FORMATS[endpoint.type]
    size = struct.calcsize(fmt)
    if len(data) < size:
        raise EndpointValueError(
            f"{endpoint.name} is a {endpoint.type} of {size} byte(s), got {len(data)}"
        )
    (raw,) = struct.unpack_from(fmt, data)
    if endpoint.type == "bool":
        if raw > 1:
            raise EndpointValueError(f"{endpoint.name} is a bool (0 or 1), got {raw}")
        return bool(raw)
    return float(raw) if endpoint.type == "float" else int(raw)


def _pack(endpoint: Endpoint, value: Value) -> bytes:
    fmt = _FORMATS[endpoint.type]
    if endpoint.type == "float":
        x = float(value)
        if math.isfinite(x) and abs(x) > _F32_MAX:  # beyond float32: ODrive's float saturates
            x = math.copysign(math.inf, x)
        return struct.pack(fmt, x)
    return struct.pack(fmt, int(value))


_F32_MAX = struct.unpack("<f", b"\xff\xff\x7f\x7f")[0]


def flat_endpoints(identity: DriveIdentity) -> dict[str, Any]:
    """The ``flat_endpoints.json`` document for a drive of this identity: the structure of
    ODrive's own (``fw_version``, ``hw_version``, ``crc``, ``endpoints``: name -> ``id``,
    ``type``, and a function's ``inputs`` and ``outputs``), in ID order. ``crc`` is
    canarm's own check of the endpoint set (CRC-16/CCITT-FALSE of its compact JSON):
    ODrive's algorithm is not published."""
    entries: dict[str, Any] = {}
    for endpoint in _AVAILABLE:
        entry: dict[str, Any] = {"id": endpoint.id, "type": endpoint.type}
        if endpoint.kind == FUNCTION:
            entry["inputs"] = [{"name": n, "type": t} for n, t in endpoint.inputs]
            entry["outputs"] = [{"name": n, "type": t} for n, t in endpoint.outputs]
        entries[endpoint.name] = entry
    compact = json.dumps(entries, separators=(",", ":")).encode()
    return {
        "fw_version": identity.fw_text,
        "hw_version": identity.hw_text,
        "crc": binascii.crc_hqx(compact, 0xFFFF),
        "endpoints": entries,
    }


def flat_endpoints_text(identity: DriveIdentity) -> str:
    """:func:`flat_endpoints` laid out as ODrive's file is (4-space indent, no final newline)."""
    return json.dumps(flat_endpoints(identity), indent=4)


_AVAILABLE = tuple(sorted((e for e in TABLE if set(e.fields) <= _FIELDS), key=lambda e: e.id))
_BY_ID = {e.id: e for e in _AVAILABLE}
_BY_NAME = {e.name: e for e in _AVAILABLE}
