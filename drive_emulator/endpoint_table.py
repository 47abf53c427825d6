"""The endpoint table: each endpoint the emulated drive serves, its ODrive name, ID and type,
and how it reads and writes the firmware model's values (AxisConfig's SI units <-> ODrive's).

IDs: those of ODrive's published ``flat_endpoints.json`` for the ODrive Micro X4, firmware
0.6.10, hardware 6.2.0 (github SlimeVR/SlimeVR-Testing-Gyro ``apps/gyro-server/
flat_endpoints.json`` @ 72cb28b04eb02c004d39e6fa91fe6ce070eb47bc), for every name that file
has. Values ODrive has no endpoint for are canarm's own, under ``axis0.config.canarm.``, with
IDs from :data:`CANARM_ID_BASE` (above every ID of that file, whose highest is 639). Units:
ODrive configures in turns (one turn = 2*pi rad), so an angle, a speed or an acceleration is
the SI value divided by 2*pi, a gain per turn (Nm/(turn/s), Nm/turn, Nm/(turn/s^2)) the SI
value times 2*pi.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from firmware_model import Axis, AxisStatus

from .identity import DriveIdentity

__all__ = [
    "CANARM_ID_BASE",
    "CONFIG",
    "STATE",
    "FUNCTION",
    "TURN",
    "TABLE",
    "CanSettings",
    "Endpoint",
    "Value",
    "Values",
]

CANARM_ID_BASE = 1000
CONFIG, STATE, FUNCTION = "config", "state", "function"
"""Configuration (read/write, kept by save_configuration), state (read-only but for
``axis0.requested_state``), function (written to: called)."""
TURN = 2.0 * math.pi
Value = float | int | bool
NODE_ID_UNADDRESSED = 0x3F
INPUT_SCALE = 1000
"""``axis0.config.can.input_vel_scale`` / ``input_torque_scale``: Set_Input_Pos's 16-bit
feed-forwards are value * scale; the codec decodes them with the DBC's fixed factor 0.001."""


@dataclass(frozen=True, slots=True)
class CanSettings:
    """A drive's ``axis0.config.can``: its node ID and cyclic message periods (ms, 0 = off),
    defaulting to what ODrive ships (heartbeat 100 ms, encoder estimates 10 ms, others off)."""

    node_id: int = NODE_ID_UNADDRESSED
    version_msg_rate_ms: int = 0
    heartbeat_msg_rate_ms: int = 100
    encoder_msg_rate_ms: int = 10
    iq_msg_rate_ms: int = 0
    error_msg_rate_ms: int = 0
    temperature_msg_rate_ms: int = 0
    bus_voltage_msg_rate_ms: int = 0
    torques_msg_rate_ms: int = 0
    powers_msg_rate_ms: int = 0


class Values:
    """What an endpoint reads and a write changes: AxisConfig's values by field name (with
    the run-time limits and modes), the CAN settings, and (live drives only) the axis's
    status, identity and axis. Writes are staged in ``changed`` / ``can_changed``."""

    __slots__ = ("current", "changed", "can", "can_changed", "_status", "_identity", "_axis")

    def __init__(
        self,
        current: dict[str, Any],
        can: CanSettings,
        status: AxisStatus | None = None,
        identity: DriveIdentity | None = None,
        axis: Axis | None = None,
    ) -> None:
        self.current = current
        self.changed: dict[str, Any] = {}
        self.can = can
        self.can_changed: dict[str, int] = {}
        self._status, self._identity, self._axis = status, identity, axis

    def __getitem__(self, name: str) -> Any:
        return self.changed.get(name, self.current[name])

    def set(self, name: str, value: Any) -> None:
        self.changed[name] = value

    def can_value(self, name: str) -> int:
        value: int = self.can_changed.get(name, getattr(self.can, name))
        return value

    @property
    def status(self) -> AxisStatus:
        assert self._status is not None, "state endpoints are read from a live drive"
        return self._status

    @property
    def identity(self) -> DriveIdentity:
        assert self._identity is not None, "identity endpoints are read from a live drive"
        return self._identity

    @property
    def axis(self) -> Axis:
        assert self._axis is not None, "state endpoints are written to a live drive"
        return self._axis


def _no_value(values: Values) -> Value:
    raise AssertionError("a function has no value")


@dataclass(frozen=True, slots=True)
class Endpoint:
    """One endpoint. ``fields``: the AxisConfig fields it is *the* endpoint of (it is served
    only if the model's AxisConfig has them); ``unit``: ODrive's unit of its value."""

    name: str
    id: int
    type: str
    kind: str
    get: Callable[[Values], Value] = field(compare=False, repr=False)
    put: Callable[[Values, Value], None] | None = field(default=None, compare=False, repr=False)
    fields: tuple[str, ...] = ()
    unit: str = ""
    inputs: tuple[tuple[str, str], ...] = ()
    outputs: tuple[tuple[str, str], ...] = ()

    @property
    def canarm(self) -> bool:
        """A canarm-only endpoint (no such name in ODrive's table)."""
        return self.id >= CANARM_ID_BASE


def _to_odrive(x: Any, turns: int) -> Any:
    return x / TURN if turns == 1 else x * TURN if turns == -1 else x


def _to_si(x: Any, turns: int) -> Any:
    return x * TURN if turns == 1 else x / TURN if turns == -1 else x


_CAST: dict[str, Callable[[Any], Value]] = {"float": float, "bool": bool}


def _cfg(name: str, eid: int, kind: str, fname: str, unit: str = "", turns: int = 0) -> Endpoint:
    """A configuration endpoint of one AxisConfig field: ODrive value = SI / (2*pi)**turns."""
    cast = _CAST.get(kind, int)

    def get(v: Values) -> Value:
        return cast(_to_odrive(v[fname], turns))

    def put(v: Values, x: Value) -> None:
        v.set(fname, _to_si(x, turns))

    return Endpoint(name, eid, kind, CONFIG, get, put, (fname,), unit)


def _put_soft_max(v: Values, x: Value) -> None:
    # ODrive's current_hard_max stays where it is; the model trips at limit + margin.
    hard = v["current_limit_a"] + v["current_limit_margin_a"]
    if x > hard:
        raise ValueError(f"above axis0.config.motor.current_hard_max ({hard} A)")
    v.set("current_limit_a", x)
    v.set("current_limit_margin_a", hard - x)


def _can(name: str, eid: int) -> Endpoint:
    def put(v: Values, x: Value) -> None:
        if name == "node_id" and not 0 <= int(x) <= NODE_ID_UNADDRESSED:
            raise ValueError("node IDs are 0..63 (63: unaddressed)")
        v.can_changed[name] = int(x)

    return Endpoint(
        f"axis0.config.can.{name}",
        eid,
        "uint32",
        CONFIG,
        lambda v: v.can_value(name),
        put,
        unit="" if name == "node_id" else "ms",
    )


def _fixed(name: str, eid: int, value: int) -> Endpoint:
    def put(v: Values, x: Value) -> None:
        if x != value:
            raise ValueError(f"only {value} is emulated")

    return Endpoint(name, eid, "uint32", CONFIG, lambda v: value, put)


def _state(
    name: str, eid: int, kind: str, get: Callable[[Values], Value], unit: str = ""
) -> Endpoint:
    return Endpoint(name, eid, kind, STATE, get, unit=unit)


def _function(
    name: str,
    eid: int,
    outputs: tuple[tuple[str, str], ...] = (),
    inputs: tuple[tuple[str, str], ...] = (),
) -> Endpoint:
    """A function: its (name, type) inputs and outputs are ODrive's; it takes the IDs
    ``eid .. eid + len(inputs) + len(outputs)`` (the inputs', then the outputs')."""
    return Endpoint(name, eid, "function", FUNCTION, _no_value, inputs=inputs, outputs=outputs)


def _version(which: str, index: int) -> Callable[[Values], Value]:
    def get(v: Values) -> Value:
        version: tuple[int, int, int] = getattr(v.identity, which)
        return version[index]

    return get


def _request_state(v: Values, x: Value) -> None:
    v.axis.request_state(int(x))


_C = CANARM_ID_BASE
_MOTOR = "axis0.config.motor."
_CTRL = "axis0.controller.config."
_TRAJ = "axis0.trap_traj.config."
_OWN = "axis0.config.canarm."

TABLE: tuple[Endpoint, ...] = (
    # --- the axis's configuration: every AxisConfig field -----------------------------
    _cfg(_MOTOR + "torque_constant", 259, "float", "torque_constant_nm_per_a", "Nm/A"),
    Endpoint(
        _MOTOR + "current_soft_max",
        271,
        "float",
        CONFIG,
        lambda v: float(v["current_limit_a"]),
        _put_soft_max,
        ("current_limit_a",),
        "A",
    ),
    Endpoint(
        _MOTOR + "current_hard_max",
        272,
        "float",
        CONFIG,
        lambda v: float(v["current_limit_a"] + v["current_limit_margin_a"]),
        lambda v, x: v.set("current_limit_margin_a", x - v["current_limit_a"]),
        ("current_limit_margin_a",),
        "A",
    ),
    _cfg("axis0.config.torque_soft_max", 252, "float", "torque_limit_nm", "Nm"),
    # the model's torque limit is symmetric: torque_soft_min is minus torque_soft_max
    Endpoint(
        "axis0.config.torque_soft_min",
        251,
        "float",
        CONFIG,
        lambda v: -float(v["torque_limit_nm"]),
        lambda v, x: v.set("torque_limit_nm", -x),
        unit="Nm",
    ),
    _cfg(_MOTOR + "current_control_bandwidth", 261, "float", "current_bandwidth_rad_s", "rad/s"),
    _cfg("inc_encoder0.config.cpr", 550, "uint32", "encoder_cpr", "counts/turn"),
    _cfg("axis0.config.encoder_bandwidth", 243, "float", "encoder_pll_bandwidth_rad_s", "rad/s"),
    _cfg(_CTRL + "control_mode", 382, "uint8", "control_mode", "ControlMode"),
    _cfg(_CTRL + "input_mode", 383, "uint8", "input_mode", "InputMode"),
    _cfg(_CTRL + "pos_gain", 384, "float", "pos_gain_per_s", "(turn/s)/turn"),
    _cfg(_CTRL + "vel_gain", 385, "float", "vel_gain_nm_s_per_rad", "Nm/(turn/s)", -1),
    _cfg(
        _CTRL + "vel_integrator_gain", 386, "float", "vel_integrator_gain_nm_per_rad", "Nm/turn", -1
    ),
    _cfg(_CTRL + "vel_integrator_limit", 387, "float", "vel_integrator_limit_nm", "Nm"),
    _cfg(_CTRL + "vel_limit", 388, "float", "vel_limit_rad_s", "turn/s", 1),
    _cfg(_CTRL + "vel_limit_tolerance", 389, "float", "vel_limit_tolerance", "ratio"),
    _cfg(_CTRL + "enable_torque_mode_vel_limit", 378, "bool", "enable_torque_mode_vel_limit"),
    _cfg(_CTRL + "vel_ramp_rate", 390, "float", "vel_ramp_rate_rad_s2", "turn/s^2", 1),
    _cfg(_CTRL + "torque_ramp_rate", 391, "float", "torque_ramp_rate_nm_s", "Nm/s"),
    _cfg(_CTRL + "input_filter_bandwidth", 401, "float", "input_filter_bandwidth_rad_s", "1/s"),
    _cfg(_CTRL + "inertia", 400, "float", "inertia_nm_s2_per_rad", "Nm/(turn/s^2)", -1),
    _cfg(_TRAJ + "vel_limit", 416, "float", "trap_vel_limit_rad_s", "turn/s", 1),
    _cfg(_TRAJ + "accel_limit", 417, "float", "trap_accel_limit_rad_s2", "turn/s^2", 1),
    _cfg(_TRAJ + "decel_limit", 418, "float", "trap_decel_limit_rad_s2", "turn/s^2", 1),
    _cfg("axis0.config.enable_watchdog", 201, "bool", "enable_watchdog"),
    _cfg("axis0.config.watchdog_timeout", 200, "float", "watchdog_timeout_s", "s"),
    _cfg("axis0.config.startup_closed_loop_control", 189, "bool", "startup_closed_loop"),
    _cfg("axis0.config.startup_motor_calibration", 186, "bool", "startup_motor_calibration"),
    _cfg(
        "axis0.config.startup_encoder_offset_calibration",
        188,
        "bool",
        "startup_encoder_offset_calibration",
    ),
    # canarm's own: no ODrive endpoint holds these
    _cfg(_OWN + "bus_voltage", _C, "float", "bus_voltage_v", "V"),
    Endpoint(
        _OWN + "absurd_torque",
        _C + 1,
        "float",
        CONFIG,
        lambda v: 0.0 if v["absurd_torque_nm"] is None else float(v["absurd_torque_nm"]),
        lambda v, x: v.set("absurd_torque_nm", None if x == 0.0 else x),
        ("absurd_torque_nm",),
        "Nm (0: derived)",
    ),
    _cfg(_OWN + "pos_min", _C + 2, "float", "pos_min_rad", "turn", 1),
    _cfg(_OWN + "pos_max", _C + 3, "float", "pos_max_rad", "turn", 1),
    _cfg(_OWN + "requires_calibration", _C + 4, "bool", "requires_calibration"),
    _cfg(_OWN + "motor_calibration_duration", _C + 5, "float", "motor_calibration_duration_s", "s"),
    _cfg(
        _OWN + "encoder_offset_calibration_duration",
        _C + 6,
        "float",
        "encoder_offset_calibration_duration_s",
        "s",
    ),
    # --- the drive's CAN settings -------------------------------------------------------
    _can("node_id", 229),
    *(
        _can(f"{message}_msg_rate_ms", 230 + i)
        for i, message in enumerate(
            (
                "version",
                "heartbeat",
                "encoder",
                "iq",
                "error",
                "temperature",
                "bus_voltage",
                "torques",
                "powers",
            )
        )
    ),
    _fixed("axis0.config.can.input_vel_scale", 239, INPUT_SCALE),
    _fixed("axis0.config.can.input_torque_scale", 240, INPUT_SCALE),
    # --- state --------------------------------------------------------------------------
    _state("vbus_voltage", 1, "float", lambda v: v.status.bus_voltage_v, "V"),
    _state("ibus", 2, "float", lambda v: v.status.bus_current_a, "A"),
    _state("serial_number", 5, "uint64", lambda v: v.identity.serial_number),
    *(
        _state(f"hw_version_{part}", 6 + i, "uint8", _version("hw_version", i))
        for i, part in enumerate(("major", "minor", "variant"))
    ),
    _state("hw_version_revision", 9, "uint8", lambda v: 0),
    *(
        _state(f"fw_version_{part}", 10 + i, "uint8", _version("fw_version", i))
        for i, part in enumerate(("major", "minor", "revision"))
    ),
    _state("fw_version_unreleased", 14, "uint8", lambda v: 0),
    _state("axis0.active_errors", 175, "uint32", lambda v: int(v.status.active_errors)),
    _state("axis0.disarm_reason", 176, "uint32", lambda v: int(v.status.disarm_reason)),
    _state("axis0.current_state", 180, "uint8", lambda v: int(v.status.axis_state)),
    # writable, as on ODrive: the request is taken up at once, so it reads UNDEFINED (0)
    Endpoint("axis0.requested_state", 181, "uint8", STATE, lambda v: 0, _request_state),
    _state("axis0.pos_estimate", 182, "float", lambda v: v.status.pos_estimate_rad / TURN, "turn"),
    _state(
        "axis0.vel_estimate", 183, "float", lambda v: v.status.vel_estimate_rad_s / TURN, "turn/s"
    ),
    _state("axis0.motor.foc.Iq_setpoint", 320, "float", lambda v: v.status.iq_setpoint_a, "A"),
    _state("axis0.motor.foc.Iq_measured", 326, "float", lambda v: v.status.iq_measured_a, "A"),
    _state(
        "axis0.motor.torque_estimate", 350, "float", lambda v: v.status.torque_estimate_nm, "Nm"
    ),
    _state(
        "axis0.controller.effective_torque_setpoint",
        373,
        "float",
        lambda v: v.status.torque_target_nm,
        "Nm",
    ),
    _state("axis0.controller.trajectory_done", 374, "bool", lambda v: v.status.trajectory_done),
    _state("axis0.procedure_result", 532, "uint8", lambda v: int(v.status.procedure_result)),
    # --- functions ----------------------------------------------------------------------
    _function("get_adc_voltage", 603, (("voltage", "float"),), (("gpio", "uint32"),)),
    _function("save_configuration", 606, (("success", "bool"),)),
    _function("erase_configuration", 608),
    _function("reboot", 609),
    _function("enter_dfu_mode2", 611, (("ok", "bool"),)),
    _function("clear_errors", 629),
)
