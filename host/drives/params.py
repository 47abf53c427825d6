"""The drives' configuration at bring-up, read and set by SDO where a drive offers it.

A drive the host has an endpoint table for (ODrive's ``flat_endpoints.json``) whose
fw_version and hw_version are exactly what the drive's Get_Version reports is read by RxSdo
(torque constant, current and torque limits, velocity limit, watchdog, message rates,
control mode), given the message rates and watchdog timeout the run needs (read back), and
refused, in one line naming the node, the endpoint and both values, where its configuration
contradicts the host's (a torque the host plans beyond what the drive gives, a watchdog the
host expects but the drive has off, another torque constant). A drive without a matching
table cannot be verified: the report says so and why, and nothing is written to it (another
build's IDs name other parameters). Runs before the control client (docs/drive-parameters.md).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import AbstractContextManager, contextmanager, nullcontext
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import can

from dbc import Frame
from dbc.endpoints import (
    DriveVersion,
    Endpoint,
    EndpointTable,
    EndpointTableError,
    SdoValue,
    decode_tx_sdo,
    decode_version,
    encode_read,
    encode_write,
    load_table,
    same_value,
    version_request,
)
from dbc.transport.message import frame_from_message, message_from_frame
from host.config import JointConfig
from host.errors import BusError, ConfigError, DriveError

__all__ = [
    "ACK_FROM_FW",
    "CONTROL_MODE",
    "CURRENT_SOFT_MAX",
    "DriveParamReport",
    "DriveParameterRefused",
    "DriveTargets",
    "ENABLE_WATCHDOG",
    "ENCODER_RATE",
    "HEARTBEAT_RATE",
    "ParamChange",
    "ParamsReport",
    "TORQUE_CONSTANT",
    "TORQUE_SOFT_MAX",
    "TORQUE_SOFT_MIN",
    "VEL_LIMIT",
    "WATCHDOG_TIMEOUT",
    "check_drive_parameters",
]

TORQUE_CONSTANT = "axis0.config.motor.torque_constant"
CURRENT_SOFT_MAX = "axis0.config.motor.current_soft_max"
TORQUE_SOFT_MAX = "axis0.config.torque_soft_max"
TORQUE_SOFT_MIN = "axis0.config.torque_soft_min"
VEL_LIMIT = "axis0.controller.config.vel_limit"
ENABLE_WATCHDOG = "axis0.config.enable_watchdog"
WATCHDOG_TIMEOUT = "axis0.config.watchdog_timeout"
ENCODER_RATE = "axis0.config.can.encoder_msg_rate_ms"
HEARTBEAT_RATE = "axis0.config.can.heartbeat_msg_rate_ms"
CONTROL_MODE = "axis0.controller.config.control_mode"
TORQUE_MODE_VEL_LIMIT = "axis0.controller.config.enable_torque_mode_vel_limit"

_REQUIRED: Mapping[str, str] = {
    TORQUE_CONSTANT: "float",
    CURRENT_SOFT_MAX: "float",
    TORQUE_SOFT_MAX: "float",
    VEL_LIMIT: "float",
    ENABLE_WATCHDOG: "bool",
    WATCHDOG_TIMEOUT: "float",
    ENCODER_RATE: "uint32",
    HEARTBEAT_RATE: "uint32",
    CONTROL_MODE: "uint8",
}
"""What the host reads from every drive it verifies, with ODrive's types: a table without
one of them (or with another type) cannot verify the drive."""
_OPTIONAL: Mapping[str, str] = {TORQUE_SOFT_MIN: "float", TORQUE_MODE_VEL_LIMIT: "bool"}
"""Read where the table lists them."""
ACK_FROM_FW = (0, 6, 11)
"""Firmware from which a drive confirms a WRITE with a TxSdo (ODrive changelog 0.6.11)."""
_REL_TOL = 1e-6
"""Float comparisons with host values: float32 keeps 24 bits (6e-8 relative); this margin
keeps a value the host config wrote with fewer digits from counting as a contradiction."""


class DriveParameterRefused(DriveError):
    """A drive whose configuration contradicts the host's, in one line naming the value."""


@dataclass(frozen=True, slots=True)
class DriveTargets:
    """What the run needs the drives to have (None: leave as it is). ``encoder_rate_ms``:
    Get_Encoder_Estimates every so many ms (1 for a 1 kHz real-time loop);
    ``heartbeat_rate_ms``; ``watchdog_timeout_s`` written if the drive's differs;
    ``watchdog_required``: a drive with its watchdog off is refused."""

    encoder_rate_ms: int | None = 1
    heartbeat_rate_ms: int | None = 100
    watchdog_timeout_s: float | None = None
    watchdog_required: bool = True

    def writes(self) -> tuple[tuple[str, SdoValue], ...]:
        wanted = (
            (ENCODER_RATE, self.encoder_rate_ms),
            (HEARTBEAT_RATE, self.heartbeat_rate_ms),
            (WATCHDOG_TIMEOUT, self.watchdog_timeout_s),
        )
        return tuple((name, value) for name, value in wanted if value is not None)


@dataclass(frozen=True, slots=True)
class ParamChange:
    """An endpoint the host set: what it read, wrote, and read back."""

    name: str
    before: SdoValue
    written: SdoValue
    after: SdoValue


@dataclass(frozen=True, slots=True)
class DriveParamReport:
    """One drive: verified (values read, changes made, checks passed) or not, and why."""

    node_id: int
    verified: bool
    reason: str | None = None
    """Why the drive's configuration cannot be verified (None when verified)."""
    fw_version: str | None = None
    hw_version: str | None = None
    table: str | None = None
    values: tuple[tuple[str, SdoValue], ...] = ()
    """Every endpoint read, as in force after the changes."""
    changes: tuple[ParamChange, ...] = ()
    checks: tuple[str, ...] = ()
    sdo_retries: int = 0
    """Requests sent again for a lost answer (Get_Version, reads, writes)."""

    def line(self) -> str:
        if not self.verified:
            return (
                f"node {self.node_id}: cannot verify the drive's configuration ({self.reason}): "
                "relying on plausibility checks"
            )
        changed = ", ".join(
            f"{c.name.rsplit('.', 1)[-1]} {c.before}->{c.after}" for c in self.changes
        )
        return (
            f"node {self.node_id}: configuration verified by SDO (firmware {self.fw_version}, "
            f"hardware {self.hw_version}; {len(self.values)} values read, "
            f"{'set ' + changed if changed else 'nothing to set'})"
        )

    def as_dict(self) -> dict[str, Any]:
        return {
            "node_id": self.node_id,
            "verified": self.verified,
            "reason": self.reason,
            "fw_version": self.fw_version,
            "hw_version": self.hw_version,
            "table": self.table,
            "values": {k: _json_value(v) for k, v in self.values},
            "changes": [
                {"endpoint": c.name, "before": _json_value(c.before)}
                | {"written": _json_value(c.written), "after": _json_value(c.after)}
                for c in self.changes
            ],
            "checks": list(self.checks),
            "sdo_retries": self.sdo_retries,
        }


@dataclass(frozen=True, slots=True)
class ParamsReport:
    """Every drive's :class:`DriveParamReport`, in the joints' order (metrics.json:
    ``as_dict``; the run's summary: ``lines``)."""

    drives: tuple[DriveParamReport, ...] = ()

    @property
    def verified(self) -> bool:
        return all(d.verified for d in self.drives)

    def lines(self) -> list[str]:
        return [d.line() for d in self.drives]

    def as_dict(self) -> dict[str, Any]:
        return {"verified": self.verified, "drives": [d.as_dict() for d in self.drives]}


def _json_value(v: SdoValue) -> SdoValue | str:
    return v if not isinstance(v, float) or math.isfinite(v) else repr(v)


class _Unverifiable(Exception):
    """This drive cannot be verified: the reason, as the report gives it."""


@dataclass(slots=True)
class _Sdo:
    """Requests and their answers on the bus, each retried a bounded number of times."""

    bus: can.BusABC
    log: Callable[[can.Message], None] | None
    timeout_s: float
    attempts: int
    lock: AbstractContextManager[Any]
    retries: int = 0

    def send(self, frame: Frame) -> None:
        msg = message_from_frame(frame)
        msg.timestamp = time.time()
        try:
            with self.lock:
                self.bus.send(msg)
        except can.CanError as exc:
            raise BusError(f"sending a frame failed: {exc}") from exc
        if self.log is not None:
            self.log(msg)

    def drain(self) -> None:
        """Take what is already received (a late answer must not pass for the next one)."""
        while self._recv(0.0) is not None:
            pass

    def _recv(self, timeout: float) -> Frame | None:
        try:
            msg = self.bus.recv(timeout)
        except can.CanError as exc:
            raise BusError(f"receiving from the bus failed: {exc}") from exc
        if msg is None:
            return None
        if self.log is not None:
            self.log(msg)
        return frame_from_message(msg)

    def wait(self, match: Callable[[Frame], Any | None]) -> Any | None:
        deadline = time.monotonic() + self.timeout_s
        while (left := deadline - time.monotonic()) > 0.0:
            frame = self._recv(left)
            if frame is None:
                break
            found = match(frame)
            if found is not None:
                return found
        return None

    def ask(self, frame: Frame, match: Callable[[Frame], Any | None]) -> Any | None:
        """Send ``frame`` and wait for the answer ``match`` finds, ``attempts`` times."""
        for attempt in range(self.attempts):
            if attempt:
                self.retries += 1
            self.drain()
            self.send(frame)
            found = self.wait(match)
            if found is not None:
                return found
        return None

    def read(self, node: int, endpoint: Endpoint) -> SdoValue:
        value = self.ask(encode_read(node, endpoint), lambda f: decode_tx_sdo(f, node, endpoint))
        if value is None:
            raise _Unverifiable(
                f"no TxSdo answer to a read of {endpoint.name} in {self.attempts} tries"
            )
        return value


def check_drive_parameters(
    bus: can.BusABC,
    joints: Sequence[JointConfig],
    tables: Mapping[int, Path | str],
    targets: DriveTargets | None = None,
    *,
    torque_constants_nm_per_a: Mapping[int, float] | None = None,
    log: Callable[[can.Message], None] | None = None,
    send_lock: AbstractContextManager[Any] | None = None,
    timeout_s: float = 0.1,
    attempts: int = 3,
) -> ParamsReport:
    """Read, check and set each joint's drive on ``bus`` (drives present, the control client
    not yet bringing them up). ``tables``: node ID -> its ``flat_endpoints.json`` (a node
    without one cannot be verified). ``torque_constants_nm_per_a``: node -> the torque
    constant the host assumes, where it assumes one. ``log`` gets every frame sent and
    received (the bus log); ``send_lock`` is held around each send (another thread sends on
    the bus too). An answer not heard within ``timeout_s`` is asked for again, ``attempts``
    times in all.

    Every drive is read and checked before anything is written to any of them, so a refusal
    leaves every drive as it was. Raises DriveParameterRefused (one line: node, endpoint,
    both values), ConfigError for a table file that cannot be used, BusError."""
    if attempts < 1 or not timeout_s > 0.0:
        raise ValueError(f"attempts must be >= 1 and timeout_s > 0, got {attempts}, {timeout_s}")
    targets = targets if targets is not None else DriveTargets()
    expected_kt = torque_constants_nm_per_a or {}
    sdo = _Sdo(bus, log, timeout_s, attempts, send_lock or nullcontext())
    loaded: dict[str, EndpointTable] = {}
    drives = [_Drive(joint) for joint in joints]
    for d in drives:  # versions and tables first: every drive's, before any read
        path = tables.get(d.node)
        if path is not None and str(path) not in loaded:
            try:
                loaded[str(path)] = load_table(path)
            except EndpointTableError as exc:
                raise ConfigError(f"node {d.node}: endpoints_json: {exc}") from None
        d.table = None if path is None else loaded[str(path)]
        if d.table is None:  # nothing to match a version against: not asked
            d.reason = "no endpoint table (endpoints_json) for this node"
            continue
        with d.counting(sdo):
            d.version = sdo.ask(version_request(d.node), partial(decode_version, node_id=d.node))
        if d.version is None:
            d.reason = f"no Get_Version reply in {attempts} tries"
        else:
            d.reason = d.table.mismatch(d.version)
    for d in drives:  # read and check all: a refusal leaves every drive as it was
        if d.reason is None:
            assert d.table is not None
            try:
                with d.counting(sdo):
                    d.values = _read_all(sdo, d.node, d.table)
            except _Unverifiable as exc:
                d.reason = str(exc)
                continue
            d.checks = _check(d.joint, d.values, targets, expected_kt.get(d.node))
    for d in drives:
        if d.reason is None:
            assert d.table is not None and d.version is not None
            with d.counting(sdo):
                d.changes = _apply(sdo, d.node, d.table, d.version, d.values, targets)
    return ParamsReport(tuple(d.report() for d in drives))


@dataclass(slots=True)
class _Drive:
    """One drive while it is checked (what its report is made of)."""

    joint: JointConfig
    table: EndpointTable | None = None
    version: DriveVersion | None = None
    reason: str | None = None
    values: dict[str, SdoValue] = field(default_factory=dict)
    checks: tuple[str, ...] = ()
    changes: tuple[ParamChange, ...] = ()
    retries: int = 0

    @property
    def node(self) -> int:
        return self.joint.node_id

    @contextmanager
    def counting(self, sdo: _Sdo) -> Iterator[None]:
        start = sdo.retries
        try:
            yield
        finally:
            self.retries += sdo.retries - start

    def report(self) -> DriveParamReport:
        v, verified = self.version, self.reason is None
        return DriveParamReport(
            self.node,
            verified,
            self.reason,
            v.fw_version if v else None,
            v.hw_version if v else None,
            self.table.source if self.table else None,
            tuple(self.values.items()) if verified else (),
            self.changes,
            self.checks,
            self.retries,
        )


def _read_all(sdo: _Sdo, node: int, table: EndpointTable) -> dict[str, SdoValue]:
    wanted: list[Endpoint] = []
    for name, kind in (*_REQUIRED.items(), *_OPTIONAL.items()):
        endpoint = table.get(name)
        if endpoint is None and name in _OPTIONAL:
            continue
        if endpoint is None or endpoint.type != kind:
            how = "has no" if endpoint is None else f"lists as {endpoint.type}, not {kind},"
            raise _Unverifiable(f"{table.source} {how} {name}")
        wanted.append(endpoint)
    return {e.name: sdo.read(node, e) for e in wanted}


def _fmt(x: SdoValue) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x).lower()


def _check(
    joint: JointConfig,
    values: Mapping[str, SdoValue],
    targets: DriveTargets,
    torque_constant: float | None,
) -> tuple[str, ...]:
    """Refuse a contradiction (DriveParameterRefused); else what was checked, one line each."""
    node, gear = joint.node_id, joint.gear_ratio
    kt = float(values[TORQUE_CONSTANT])
    checks: list[str] = []
    if torque_constant is not None:
        if not math.isclose(kt, torque_constant, rel_tol=_REL_TOL):
            raise DriveParameterRefused(
                f"node {node}: {TORQUE_CONSTANT} = {_fmt(kt)} N.m/A, the host assumes "
                f"{_fmt(torque_constant)} N.m/A: refused"
            )
        checks.append(f"{TORQUE_CONSTANT} = {_fmt(kt)} N.m/A as the host assumes")
    current = float(values[CURRENT_SOFT_MAX])
    by_current = kt * current
    limits = [(TORQUE_SOFT_MAX, float(values[TORQUE_SOFT_MAX]))]
    if TORQUE_SOFT_MIN in values:
        limits.append((TORQUE_SOFT_MIN, -float(values[TORQUE_SOFT_MIN])))
    wanted = joint.torque_limit_nm
    if math.isfinite(wanted):
        for name, magnitude in limits:
            # the drive gives the smaller of its torque limit and torque constant x current limit
            if by_current < magnitude:
                motor = by_current
                what = f"{CURRENT_SOFT_MAX} = {_fmt(current)} A (x {_fmt(kt)} N.m/A "
            else:
                motor = magnitude
                what = f"{name} = {_fmt(values[name])} N.m ("
            at_joint = motor * gear
            if at_joint < wanted * (1.0 - _REL_TOL):
                raise DriveParameterRefused(
                    f"node {node}: {what}x gear {_fmt(gear)} = {_fmt(at_joint)} N.m at the "
                    f"joint) is below the host's torque_limit_nm = {_fmt(wanted)} N.m: the host "
                    "cannot get the torque it plans: refused (lower torque_limit_nm or raise "
                    "the drive's limit)"
                )
        checks.append(
            f"the drive gives the host's torque_limit_nm {_fmt(wanted)} N.m "
            f"(torque limit {_fmt(values[TORQUE_SOFT_MAX])} N.m, "
            f"{_fmt(current)} A x {_fmt(kt)} N.m/A, gear {_fmt(gear)})"
        )
    if targets.watchdog_required:
        if not values[ENABLE_WATCHDOG]:
            raise DriveParameterRefused(
                f"node {node}: {ENABLE_WATCHDOG} = false, the host expects the drive's watchdog "
                "on (true): refused"
            )
        checks.append(f"{ENABLE_WATCHDOG} = true as the host expects")
    return tuple(checks)


def _apply(
    sdo: _Sdo,
    node: int,
    table: EndpointTable,
    version: DriveVersion,
    values: dict[str, SdoValue],
    targets: DriveTargets,
) -> tuple[ParamChange, ...]:
    """Write each target the drive does not have already; each read back, written again
    (``attempts`` times in all) until it reads as written. ``values`` is updated."""
    confirms = version.fw_tuple >= ACK_FROM_FW
    changes: list[ParamChange] = []
    for name, target in targets.writes():
        endpoint = table.get(name)
        assert endpoint is not None  # a required endpoint: read already
        before = values[name]
        if same_value(endpoint, target, before):
            continue
        after: SdoValue | None = None
        answer = partial(decode_tx_sdo, node_id=node, endpoint=endpoint)
        for attempt in range(sdo.attempts):
            if attempt:
                sdo.retries += 1
            sdo.drain()
            sdo.send(encode_write(node, endpoint, target))
            if confirms:  # 0.6.11's confirmation: awaited, so it is not taken for the read's
                sdo.wait(answer)
            after = sdo.ask(encode_read(node, endpoint), answer)
            if after is not None and same_value(endpoint, target, after):
                break
        else:
            got = "no answer to a read" if after is None else f"it reads {_fmt(after)}"
            raise DriveParameterRefused(
                f"node {node}: wrote {name} = {_fmt(target)} (it was {_fmt(before)}), {got} "
                f"({sdo.attempts} tries): the drive does not take the value the host needs: refused"
            )
        assert after is not None
        values[name] = after
        changes.append(ParamChange(name, before, target, after))
    return tuple(changes)
