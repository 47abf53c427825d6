"""Scenario values: the accepted range of every numeric key (one table) and the strict
readers of one key, which refuse a wrong type, NaN or a value outside its range.

Finite is not enough: ``payload_kg = 1e300`` or a 1e9 m link loads as a number and then drives
the physics to inf/NaN. Each key has a physically justified range, generous enough for any real
arm bench (links of a centimetre to a hundred metres, a gram to ten tonnes, torques up to a
meganewton-metre, rates up to the physics substep ceiling). Bounds are inclusive; a range with
``infinite`` set also accepts that one infinity, where AxisConfig gives it a meaning
(``torque_limit_nm = inf``: no limit). Keys are table paths without array indices or link
numbers (``drive.firmware.current_limit_a``, ``arm.link.mass_kg``); docs/scenarios.md lists
the same ranges. Also here: the drives' version strings (what Get_Version reports) and the
load warning for firmware limits left at ODrive's factory defaults.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

__all__ = [
    "DEFAULT_FW_VERSION",
    "DEFAULT_HW_VERSION",
    "FACTORY_LIMITS",
    "Range",
    "RANGES",
    "SEED_MAX",
    "SUBSTEP_HZ_MIN",
    "SUBSTEP_HZ_MAX",
    "ScenarioError",
    "at_key",
    "check_keys",
    "factory_limit_warning",
    "integer",
    "number",
    "number_text",
    "pair",
    "range_for",
    "table_of",
    "version",
    "version_numbers",
]

SEED_MAX = 2**32 - 1
"""Seeds are 0..SEED_MAX, as the host's ``--seed`` and Sim_Reset's 32-bit Seed field."""

SUBSTEP_HZ_MIN = 5000.0
SUBSTEP_HZ_MAX = 1_000_000.0
"""The physics substep rate's ceiling, 1 MHz: there one simulated millisecond already costs
more than a millisecond of CPU (real-time mode falls behind, lockstep runs slower than real
time); far above it one step takes so long that the host gives up waiting for its feedback
("no complete feedback within 1 s")."""


class ScenarioError(ValueError):
    """A scenario file is missing, malformed, or names a key or value we do not accept."""


_TORQUE_MAX_NM = 1.0e6
"""The largest torque (and friction, brake, disturbance) any arm bench has: 1 MN*m."""


@dataclass(frozen=True, slots=True)
class Range:
    """Inclusive bounds of one key, its unit for messages, and the one infinity it accepts."""

    low: float
    high: float
    unit: str = ""
    infinite: float | None = None
    integer: bool = False

    def accepts(self, value: float) -> bool:
        return self.low <= value <= self.high or value == self.infinite

    def describe(self) -> str:
        """``0.01..100 m``, ``0..1e+06 N*m, or inf``: the form messages and the docs use."""
        text = f"{number_text(self.low)}..{number_text(self.high)}"
        if self.unit:
            text += f" {self.unit}"
        if self.infinite is not None:
            text += ", or -inf" if self.infinite < 0 else ", or inf"
        return text


def number_text(value: float) -> str:
    """Short and exact: ``1e+09``, ``0.01``, ``4294967295``; repr when ``g`` would round."""
    if isinstance(value, int) or (
        math.isfinite(value) and value == int(value) and abs(value) < 1e5
    ):
        return str(int(value))
    short = f"{value:g}"
    return short if float(short) == value else repr(value)


RANGES: dict[str, Range] = {
    "seed": Range(0, SEED_MAX, integer=True),
    "physics.substep_hz": Range(SUBSTEP_HZ_MIN, SUBSTEP_HZ_MAX, "Hz"),
    # a substep's cost grows with the iterations (the built-ins use 30); Chipmunk holds a C int
    "physics.solver_iterations": Range(1, 1000, integer=True),
    "physics.gravity_m_s2": Range(-100.0, 100.0, "m/s^2"),  # 10 g either way along -y
    # periods below 1 ms exceed the bus ceiling (two drives' frames at 1 kHz already)
    "timing.encoder_period_s": Range(0.001, 1.0, "s"),
    "timing.heartbeat_period_s": Range(0.001, 10.0, "s"),
    "arm.payload_kg": Range(0.0, 1.0e4, "kg"),
    "arm.link.mass_kg": Range(1.0e-3, 1.0e4, "kg"),
    "arm.link.length_m": Range(0.01, 100.0, "m"),
    "arm.link.com_m": Range(0.0, 100.0, "m"),
    # a 1 g, 1 cm rod has 8e-9 kg*m^2 about its centre; 10 t over 100 m, 8e6
    "arm.link.inertia_com_kgm2": Range(1.0e-9, 1.0e8, "kg*m^2"),
    "arm.link.viscous_friction_nm_s_per_rad": Range(0.0, _TORQUE_MAX_NM, "N*m*s/rad"),
    "arm.link.coulomb_friction_nm": Range(0.0, _TORQUE_MAX_NM, "N*m"),
    "initial.q_rad": Range(-1000.0, 1000.0, "rad"),  # some 160 turns
    "initial.dq_rad_s": Range(-1.0e4, 1.0e4, "rad/s"),  # some 100,000 rpm
    "drive.node_id": Range(0, 63, integer=True),  # CANSimple's 6-bit node ID
    "drive.serial_number": Range(1, 2**48 - 1, integer=True),  # Address's 48 bits
    "drive.gear_ratio": Range(1.0e-3, 1.0e4),
    "drive.encoder_offset_rad": Range(-1.0e4, 1.0e4, "rad"),
    "drive.encoder_noise_counts_rms": Range(0.0, 1.0e6, "counts"),
    "drive.brake_torque_nm": Range(0.0, _TORQUE_MAX_NM, "N*m"),
    # [drive.firmware]: AxisConfig's own checks (signs, cross-field) still apply
    "drive.firmware.torque_constant_nm_per_a": Range(1.0e-4, 1.0e3, "N*m/A"),
    "drive.firmware.current_limit_a": Range(1.0e-3, 1.0e6, "A"),
    "drive.firmware.current_limit_margin_a": Range(0.0, 1.0e6, "A", math.inf),
    "drive.firmware.torque_limit_nm": Range(0.0, _TORQUE_MAX_NM, "N*m", math.inf),
    # above 2*pi times the substep ceiling a first-order loop is as good as ideal (inf)
    "drive.firmware.current_bandwidth_rad_s": Range(1.0, 1.0e7, "rad/s", math.inf),
    "drive.firmware.encoder_cpr": Range(1, 2**32, integer=True),  # 32-bit absolute, the finest
    # ODrive's dt * 2 * bandwidth < 1: beyond 5e5 rad/s no substep rate is fast enough
    "drive.firmware.encoder_pll_bandwidth_rad_s": Range(1.0e-3, 1.0e6, "rad/s"),
    "drive.firmware.pos_gain_per_s": Range(0.0, 1.0e6, "1/s"),
    "drive.firmware.vel_gain_nm_s_per_rad": Range(0.0, _TORQUE_MAX_NM, "N*m*s/rad"),
    "drive.firmware.vel_integrator_gain_nm_per_rad": Range(0.0, 1.0e9, "N*m/rad"),
    "drive.firmware.vel_integrator_limit_nm": Range(0.0, _TORQUE_MAX_NM, "N*m", math.inf),
    "drive.firmware.vel_limit_rad_s": Range(0.0, 1.0e5, "rad/s", math.inf),
    "drive.firmware.vel_limit_tolerance": Range(0.0, 1000.0, "", math.inf),
    "drive.firmware.vel_ramp_rate_rad_s2": Range(0.0, 1.0e9, "rad/s^2", math.inf),
    "drive.firmware.torque_ramp_rate_nm_s": Range(0.0, 1.0e9, "N*m/s", math.inf),
    "drive.firmware.input_filter_bandwidth_rad_s": Range(0.0, 1.0e6, "rad/s"),
    # 0 and inf: a watchdog left off (AxisConfig wants positive and finite once enabled)
    "drive.firmware.watchdog_timeout_s": Range(0.0, 1.0e5, "s", math.inf),
    "drive.firmware.bus_voltage_v": Range(0.1, 1.0e4, "V"),
    "drive.firmware.absurd_torque_nm": Range(1.0e-6, 10.0 * _TORQUE_MAX_NM, "N*m", math.inf),
    # the motor shaft: the joint's 1000 rad through a gear of up to 1e4
    "drive.firmware.pos_min_rad": Range(-1.0e7, 1.0e7, "rad", -math.inf),
    "drive.firmware.pos_max_rad": Range(-1.0e7, 1.0e7, "rad", math.inf),
    # the trapezoidal planner (TRAP_TRAJ): 1e5 rad/s is the velocity limit's own ceiling
    "drive.firmware.trap_vel_limit_rad_s": Range(1.0e-6, 1.0e5, "rad/s"),
    "drive.firmware.trap_accel_limit_rad_s2": Range(1.0e-6, 1.0e9, "rad/s^2"),
    "drive.firmware.trap_decel_limit_rad_s2": Range(1.0e-6, 1.0e9, "rad/s^2"),
    # a motor-side inertia of up to 1e6 kg*m^2 (the arm's links stop at 1e8 at the joint)
    "drive.firmware.inertia_nm_s2_per_rad": Range(0.0, 1.0e6, "N*m*s^2/rad"),
    # simulated seconds: an hour is longer than any real calibration
    "drive.firmware.motor_calibration_duration_s": Range(0.0, 3600.0, "s"),
    "drive.firmware.encoder_offset_calibration_duration_s": Range(0.0, 3600.0, "s"),
    # N*m for kind "joint_torque", N for "tip_force"
    "disturbance.amplitude": Range(-_TORQUE_MAX_NM, _TORQUE_MAX_NM, "N*m or N"),
    "disturbance.offset": Range(-_TORQUE_MAX_NM, _TORQUE_MAX_NM, "N*m or N"),
    # half the substep ceiling; the loader also holds it under half this scenario's substep_hz
    "disturbance.frequency_hz": Range(0.0, SUBSTEP_HZ_MAX / 2.0, "Hz"),
    "disturbance.phase_rad": Range(-1000.0, 1000.0, "rad"),
}


def range_for(schema: str, key: str) -> Range:
    """The range of ``key`` in the table at ``schema`` (``""`` for the top level)."""
    return RANGES[f"{schema}.{key}" if schema else key]


# --- strict readers of one key ------------------------------------------------------------


def check_keys(table: Mapping[str, Any], allowed: set[str], where: str) -> None:
    for key in table:
        if key not in allowed:
            raise ScenarioError(
                f"{where}: unknown key '{key}' (allowed: {', '.join(sorted(allowed))})"
            )


def table_of(data: Mapping[str, Any], key: str, where: str) -> Mapping[str, Any]:
    value = data.get(key, {})
    if not isinstance(value, Mapping):
        raise ScenarioError(f"{where}: '{key}' must be a table")
    return value


def at_key(where: str, key: str) -> str:
    """``src: arm.link1`` + ``mass_kg`` -> ``src: arm.link1.mass_kg``; a top-level ``src:``
    + ``seed`` -> ``src: seed``."""
    return f"{where} {key}" if where.endswith(":") else f"{where}.{key}"


def _within(value: float, at: str, accepted: Range) -> None:
    if not accepted.accepts(value):
        raise ScenarioError(
            f"{at}: {number_text(value)} is outside the accepted range {accepted.describe()}"
        )


def number(
    table: Mapping[str, Any],
    key: str,
    where: str,
    default: float | None = None,
    *,
    schema: str,
) -> float:
    """A number in the range of ``schema``'s ``key`` (NaN refused; inf unless the range has it)."""
    if key not in table:
        if default is None:
            raise ScenarioError(f"{where}: missing required key '{key}'")
        return default
    value = table[key]
    at = at_key(where, key)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ScenarioError(f"{at}: expected a number, got {value!r}")
    if math.isnan(value):
        raise ScenarioError(f"{at}: NaN is not allowed")
    accepted = range_for(schema, key)
    if math.isinf(value) and accepted.infinite is None:
        raise ScenarioError(f"{at}: must be a finite number, got {value!r}")
    _within(value, at, accepted)
    return float(value)


def integer(
    table: Mapping[str, Any],
    key: str,
    where: str,
    default: int | None = None,
    *,
    schema: str | None,
) -> int:
    """An integer in the range of ``schema``'s ``key`` (None: a choice the caller checks)."""
    if key not in table:
        if default is None:
            raise ScenarioError(f"{where}: missing required key '{key}'")
        return default
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, int):
        raise ScenarioError(f"{at_key(where, key)}: expected an integer, got {value!r}")
    if schema is not None:
        _within(value, at_key(where, key), range_for(schema, key))
    return value


def pair(table: Mapping[str, Any], key: str, where: str, *, schema: str) -> tuple[float, float]:
    value = table.get(key, [0.0, 0.0])
    at = at_key(where, key)
    if (
        not isinstance(value, list)
        or len(value) != 2
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
    ):
        raise ScenarioError(f"{at}: expected a list of two numbers, got {value!r}")
    if not all(math.isfinite(v) for v in value):
        raise ScenarioError(f"{at}: expected two finite numbers, got {value!r}")
    accepted = range_for(schema, key)
    for i, v in enumerate(value):
        _within(v, f"{at}[{i}]", accepted)
    return (float(value[0]), float(value[1]))


# --- the drive's version (Get_Version) -----------------------------------------------------

DEFAULT_FW_VERSION = "0.6.11"
"""The firmware an emulated drive reports: ODrive's latest 0.6 release (2025-04-14)."""
DEFAULT_HW_VERSION = "6.2.0"
"""The board an emulated drive reports: the ODrive Micro, the board whose published 0.6.10
flat_endpoints.json ("hw_version": "6.2.0") the endpoint table follows (docs/cansimple.md)."""


def _byte_text(part: str) -> bool:
    """``"11"``: a decimal 0..255 written without sign, space or leading zero."""
    return part.isascii() and part.isdigit() and part == str(int(part)) and int(part) <= 255


def version_numbers(text: str) -> tuple[int, int, int]:
    """``"0.6.11"`` -> ``(0, 6, 11)``; ValueError unless three decimal numbers 0..255."""
    parts = text.split(".")
    if len(parts) != 3 or not all(_byte_text(p) for p in parts):
        raise ValueError(f"expected three numbers 0..255 separated by dots, got {text!r}")
    return int(parts[0]), int(parts[1]), int(parts[2])


def version(table: Mapping[str, Any], key: str, where: str, default: str) -> str:
    """A version string ``"major.minor.revision"`` (firmware) or ``"major.minor.variant"``
    (hardware), each a byte of Get_Version: a string, three numbers 0..255."""
    value = table.get(key, default)
    at = at_key(where, key)
    if not isinstance(value, str):
        raise ScenarioError(f'{at}: expected a string such as "{default}", got {value!r}')
    try:
        version_numbers(value)
    except ValueError as exc:
        raise ScenarioError(f"{at}: {exc}") from None
    return value


# --- firmware limits left at the factory's -------------------------------------------------

FACTORY_LIMITS = {
    "vel_limit_rad_s": "12.57 rad/s (2 turn/s)",
    "enable_torque_mode_vel_limit": "true (torque capped at vel_gain*(vel_limit - vel))",
    "current_limit_a": "10 A",
}
"""[drive.firmware] keys whose ODrive factory default limits motion: a drive that leaves one
unset (no base drive gives it) is named in a load warning."""


def factory_limit_warning(raw_drives: list[Any], source: str) -> str | None:
    """One line naming each drive's firmware keys left at limiting factory defaults (the
    tables are the ones the drive reader accepted)."""
    parts = []
    for i, table in enumerate(raw_drives):
        firmware = table.get("firmware", {})
        unset = [k for k in FACTORY_LIMITS if k not in firmware]
        if unset:
            keys = ", ".join(f"{k} = {FACTORY_LIMITS[k]}" for k in unset)
            parts.append(f"drive[{i}] (node {table.get('node_id')}) {keys}")
    if not parts:
        return None
    return (
        f"{source}: [drive.firmware] left at ODrive's factory defaults, which limit motion: "
        + "; ".join(parts)
        + " (set them to silence this)"
    )
