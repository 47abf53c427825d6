"""Scenarios: TOML files describing the emulator's world (arm, drives, disturbances, timing).

A scenario is everything the *emulator* knows; the host's beliefs about the arm live in the
host's own configuration, so a controller can be tested against a plant it does not know
exactly. Built-ins ship as package data in ``drive_emulator/scenarios/`` and are selected by
name; anything else is read as a path. Loading is strict: an unknown key, a missing required
key, a wrong type, NaN, or a number outside the key's accepted range (``scenario_values``:
finite and physically sensible, inf only where AxisConfig gives it a meaning) is a
:class:`ScenarioError` naming the key, so a typo never falls back to a default and an absurd
value never reaches the physics. Every table and key, its default and its range:
docs/scenarios.md.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from firmware_model import AxisConfig
from firmware_model.config import AxisConfigError

from .arm import ArmSpec, ArmState, LinkSpec
from .faults import FaultSpec, parse_faults
from .scenario_values import (
    DEFAULT_FW_VERSION,
    DEFAULT_HW_VERSION,
    SEED_MAX,
    SUBSTEP_HZ_MAX,
    SUBSTEP_HZ_MIN,
    ScenarioError,
    at_key,
    check_keys,
    factory_limit_warning,
    integer,
    number,
    number_text,
    pair,
    table_of,
    version,
)

__all__ = [
    "SEED_MAX",
    "SUBSTEP_HZ_MAX",
    "SUBSTEP_HZ_MIN",
    "ScenarioError",
    "DriveSpec",
    "Disturbance",
    "Scenario",
    "BUILTIN_SCENARIOS",
    "builtin_scenario_names",
    "load_scenario",
    "parse_scenario",
]


@dataclass(frozen=True, slots=True)
class DriveSpec:
    """One servo drive: its CAN node, the joint it moves, its transmission and firmware."""

    node_id: int
    joint: int
    gear_ratio: float = 1.0
    direction: int = 1
    encoder_offset_rad: float = 0.0
    encoder_noise_counts_rms: float = 0.0
    brake_torque_nm: float = 0.0
    """Holding brake at the joint, engaged whenever the axis is not armed (0: no brake)."""
    firmware: AxisConfig = field(default_factory=AxisConfig)
    fw_version: str = DEFAULT_FW_VERSION
    """What Get_Version reports: firmware "major.minor.revision", hardware (the board)
    "major.minor.variant" (docs/cansimple.md)."""
    hw_version: str = DEFAULT_HW_VERSION
    serial_number: int | None = None
    """What Address discovery reports (48 bits); None: derived from the scenario
    (``identity.derived_serial_number``)."""

    def motor_angle_rad(self, joint_angle_rad: float) -> float:
        """Motor shaft angle for a joint angle (the transmission, backlash-free)."""
        return self.direction * self.gear_ratio * joint_angle_rad + self.encoder_offset_rad

    def joint_torque_nm(self, motor_torque_nm: float) -> float:
        """Joint torque produced by a motor torque through the gear (lossless)."""
        return self.direction * self.gear_ratio * motor_torque_nm


@dataclass(frozen=True, slots=True)
class Disturbance:
    """A sinusoidal external load: value(t) = offset + amplitude * sin(2*pi*f*t + phase)."""

    kind: str
    amplitude: float = 0.0
    frequency_hz: float = 0.0
    phase_rad: float = 0.0
    offset: float = 0.0
    joint: int = 0
    axis: str = ""

    def value(self, t_s: float) -> float:
        return self.offset + self.amplitude * math.sin(
            2.0 * math.pi * self.frequency_hz * t_s + self.phase_rad
        )


@dataclass(frozen=True, slots=True)
class Scenario:
    name: str
    description: str
    seed: int
    arm: ArmSpec
    initial: ArmState
    drives: tuple[DriveSpec, ...]
    disturbances: tuple[Disturbance, ...] = ()
    substep_hz: float = 8000.0
    solver_iterations: int = 30
    encoder_period_s: float = 0.001
    heartbeat_period_s: float = 0.1
    faults: FaultSpec = FaultSpec()
    warnings: tuple[str, ...] = ()
    """What loading found worth a word but not an error (the emulator prints each line)."""

    def drive_for_node(self, node_id: int) -> DriveSpec | None:
        for drive in self.drives:
            if drive.node_id == node_id:
                return drive
        return None


BUILTIN_SCENARIOS = ("ideal", "default", "case1", "case2", "odrive-factory")
UNADDRESSED_NODE_ID = 0x3F
"""A drive's node ID before it is assigned one (ODrive 0.6.9+'s default): drives may share it."""


def builtin_scenario_names() -> tuple[str, ...]:
    return BUILTIN_SCENARIOS


def load_scenario(spec: str | Path) -> Scenario:
    """Load a built-in scenario by name, or a scenario TOML file by path.

    A file may start from another scenario with ``base = "default"`` (a built-in name, or a
    path relative to the file): its tables are merged key by key over the base's; its n-th
    ``[[drive]]`` is merged key by key (``[drive.firmware]`` too) over the base's n-th drive,
    so a drive keeps every key the file does not set; ``[[disturbance]]`` replaces the base's.
    """
    notes: list[str] = []
    data, source = _load_raw(spec, relative_to=None, seen=(), notes=notes)
    world = parse_scenario(data, source)
    if not notes:
        return world
    return dataclasses.replace(world, warnings=(*notes, *world.warnings))


def _read(spec: str | Path, relative_to: Path | None) -> tuple[str, str, Path | None]:
    if isinstance(spec, str) and spec in BUILTIN_SCENARIOS:
        resource = importlib.resources.files("drive_emulator") / "scenarios" / f"{spec}.toml"
        return resource.read_text(encoding="utf-8"), f"built-in scenario '{spec}'", None
    path = Path(spec)
    if relative_to is not None and not path.is_absolute():
        path = relative_to / path
    if not path.is_file():
        known = ", ".join(BUILTIN_SCENARIOS)
        raise ScenarioError(
            f"scenario '{spec}' is neither a built-in ({known}) nor a readable file"
        )
    try:
        return path.read_text(encoding="utf-8"), str(path), path.parent
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"cannot read scenario file {path}: {exc}") from exc


def _load_raw(
    spec: str | Path, relative_to: Path | None, seen: tuple[str, ...], notes: list[str]
) -> tuple[dict[str, Any], str]:
    """The file's tables merged over its base chain's; ``notes`` gets the merge's warnings
    (the deepest base's first)."""
    text, source, folder = _read(spec, relative_to)
    if source in seen:
        raise ScenarioError(f"{source}: 'base' chain loops back to itself")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: not valid TOML: {exc}") from exc
    base = data.pop("base", None)
    if base is None:
        return data, source
    if not isinstance(base, str):
        raise ScenarioError(f"{source}: 'base' must be a scenario name or path")
    base_data, _ = _load_raw(base, folder, (*seen, source), notes)
    note = _renumbered_drives(base_data.get("drive"), data.get("drive"), source, base)
    if note is not None:
        notes.append(note)
    if folder is not None:  # a file on its base: its own name, not the base's, unless given
        data.setdefault("name", Path(source).stem)
        data.setdefault("description", f"{base_data.get('name', base)} with {Path(source).name}")
    return _merge(base_data, data), source


def _merge(base: dict[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = _merge(dict(out[key]), value)
        elif key == "drive" and isinstance(value, list) and isinstance(out.get(key), list):
            out[key] = _merge_drives(out[key], value)
        else:
            out[key] = value
    return out


def _merge_drives(base: list[Any], over: list[Any]) -> list[Any]:
    """Drive by drive, in order: the file's n-th over the base's n-th (a table over a table,
    key by key); the base's further drives stay, the file's further drives are new."""
    merged = [
        _merge(dict(b), o) if isinstance(b, Mapping) and isinstance(o, Mapping) else o
        for b, o in zip(base, over, strict=False)
    ]
    return merged + list(over[len(base) :]) + list(base[len(over) :])


def _renumbered_drives(base: Any, over: Any, source: str, base_name: str) -> str | None:
    """One line naming each of the file's drives that sets a ``node_id`` or ``joint`` unlike
    the base's drive at its position, which it is merged over (the user probably meant
    another drive: drives merge by position, not by node)."""
    if not isinstance(base, list) or not isinstance(over, list):
        return None
    parts = []
    for i, (b, o) in enumerate(zip(base, over, strict=False)):
        if not isinstance(b, Mapping) or not isinstance(o, Mapping):
            continue
        moved = [
            f"{key} = {o[key]!r} over the base's {b[key]!r}"
            for key in ("node_id", "joint")
            if key in o and key in b and o[key] != b[key]
        ]
        if moved:
            parts.append(f"drive[{i}] {', '.join(moved)}")
    if not parts:
        return None
    return (
        f"{source}: [[drive]] tables merge by position over base '{base_name}': "
        + "; ".join(parts)
        + " (list the drives in the base's order to change a drive, not renumber it)"
    )


def _link(table: Mapping[str, Any], where: str) -> LinkSpec:
    keys = {
        "mass_kg",
        "length_m",
        "com_m",
        "inertia_com_kgm2",
        "viscous_friction_nm_s_per_rad",
        "coulomb_friction_nm",
    }
    check_keys(table, keys, where)
    try:
        return LinkSpec(
            mass_kg=number(table, "mass_kg", where, schema="arm.link"),
            length_m=number(table, "length_m", where, schema="arm.link"),
            com_m=number(table, "com_m", where, schema="arm.link"),
            inertia_com_kgm2=number(table, "inertia_com_kgm2", where, schema="arm.link"),
            viscous_friction_nm_s_per_rad=number(
                table, "viscous_friction_nm_s_per_rad", where, 0.0, schema="arm.link"
            ),
            coulomb_friction_nm=number(table, "coulomb_friction_nm", where, 0.0, schema="arm.link"),
        )
    except ValueError as exc:
        if isinstance(exc, ScenarioError):
            raise
        raise ScenarioError(f"{where}: {exc}") from exc


_FIRMWARE_FIELDS = {f.name: f for f in dataclasses.fields(AxisConfig)}
_FIRMWARE_CHOICES = frozenset({"control_mode", "input_mode"})
"""Integer fields that are choices, not ranges: AxisConfig refuses a mode it does not emulate."""


def _firmware(table: Mapping[str, Any], where: str) -> AxisConfig:
    check_keys(table, set(_FIRMWARE_FIELDS), where)
    defaults = AxisConfig()
    values: dict[str, Any] = {}
    for key, raw in table.items():
        current = getattr(defaults, key)
        if isinstance(current, bool):
            if not isinstance(raw, bool):
                raise ScenarioError(f"{where}.{key}: expected true or false, got {raw!r}")
            values[key] = raw
        elif isinstance(current, int):
            schema = None if key in _FIRMWARE_CHOICES else "drive.firmware"
            values[key] = integer(table, key, where, schema=schema)
        else:
            values[key] = number(table, key, where, schema="drive.firmware")
    try:
        return AxisConfig(**values)
    except AxisConfigError as exc:  # the firmware's own checks, pinned on the field
        raise ScenarioError(f"{at_key(where, exc.field)}: {exc.reason}") from exc
    except (TypeError, ValueError) as exc:
        raise ScenarioError(f"{where}: {exc}") from exc


def _drive(table: Mapping[str, Any], where: str) -> DriveSpec:
    keys = {
        "node_id",
        "joint",
        "gear_ratio",
        "direction",
        "encoder_offset_rad",
        "encoder_noise_counts_rms",
        "brake_torque_nm",
        "firmware",
        "fw_version",
        "hw_version",
        "serial_number",
    }
    check_keys(table, keys, where)
    node_id = integer(table, "node_id", where, schema="drive")
    joint = integer(table, "joint", where, schema=None)
    if joint not in (1, 2):
        raise ScenarioError(f"{where}.joint: must be 1 or 2, got {joint}")
    gear = number(table, "gear_ratio", where, 1.0, schema="drive")
    direction = integer(table, "direction", where, 1, schema=None)
    if direction not in (1, -1):
        raise ScenarioError(f"{where}.direction: must be 1 or -1, got {direction}")
    noise = number(table, "encoder_noise_counts_rms", where, 0.0, schema="drive")
    brake = number(table, "brake_torque_nm", where, 0.0, schema="drive")
    return DriveSpec(
        node_id=node_id,
        brake_torque_nm=brake,
        joint=joint,
        gear_ratio=gear,
        direction=direction,
        encoder_offset_rad=number(table, "encoder_offset_rad", where, 0.0, schema="drive"),
        encoder_noise_counts_rms=noise,
        firmware=_firmware(table_of(table, "firmware", where), f"{where}.firmware"),
        fw_version=version(table, "fw_version", where, DEFAULT_FW_VERSION),
        hw_version=version(table, "hw_version", where, DEFAULT_HW_VERSION),
        serial_number=(
            integer(table, "serial_number", where, schema="drive")
            if "serial_number" in table
            else None
        ),
    )


def _disturbance(table: Mapping[str, Any], where: str) -> Disturbance:
    check_keys(
        table,
        {"kind", "joint", "axis", "amplitude", "frequency_hz", "phase_rad", "offset"},
        where,
    )
    kind = table.get("kind")
    amplitude = number(table, "amplitude", where, 0.0, schema="disturbance")
    frequency_hz = number(table, "frequency_hz", where, 0.0, schema="disturbance")
    phase_rad = number(table, "phase_rad", where, 0.0, schema="disturbance")
    offset = number(table, "offset", where, 0.0, schema="disturbance")
    if kind == "joint_torque":
        if "axis" in table:
            raise ScenarioError(f"{where}: 'axis' belongs to kind 'tip_force', not 'joint_torque'")
        joint = integer(table, "joint", where, schema=None)
        if joint not in (1, 2):
            raise ScenarioError(f"{where}.joint: must be 1 or 2, got {joint}")
        return Disturbance(kind, amplitude, frequency_hz, phase_rad, offset, joint=joint)
    if kind == "tip_force":
        if "joint" in table:
            raise ScenarioError(f"{where}: 'joint' belongs to kind 'joint_torque', not 'tip_force'")
        axis = table.get("axis")
        if axis not in ("x", "y"):
            raise ScenarioError(f'{where}.axis: must be "x" or "y", got {axis!r}')
        return Disturbance(kind, amplitude, frequency_hz, phase_rad, offset, axis=axis)
    raise ScenarioError(f'{where}.kind: must be "joint_torque" or "tip_force", got {kind!r}')


def parse_scenario(data: Mapping[str, Any], source: str = "scenario") -> Scenario:
    """Build a :class:`Scenario` from parsed TOML, strictly."""
    check_keys(
        data,
        {
            "name",
            "description",
            "seed",
            "physics",
            "timing",
            "arm",
            "initial",
            "drive",
            "disturbance",
            "faults",
        },
        source,
    )
    physics = table_of(data, "physics", source)
    check_keys(physics, {"substep_hz", "solver_iterations", "gravity_m_s2"}, f"{source}: physics")
    timing = table_of(data, "timing", source)
    check_keys(timing, {"encoder_period_s", "heartbeat_period_s"}, f"{source}: timing")
    arm_t = table_of(data, "arm", source)
    check_keys(arm_t, {"payload_kg", "link1", "link2"}, f"{source}: arm")
    initial_t = table_of(data, "initial", source)
    check_keys(initial_t, {"q_rad", "dq_rad_s"}, f"{source}: initial")

    default_arm = ArmSpec()
    link1 = (
        _link(table_of(arm_t, "link1", source), f"{source}: arm.link1")
        if "link1" in arm_t
        else default_arm.link1
    )
    link2 = (
        _link(table_of(arm_t, "link2", source), f"{source}: arm.link2")
        if "link2" in arm_t
        else default_arm.link2
    )
    payload = number(arm_t, "payload_kg", f"{source}: arm", 0.0, schema="arm")
    gravity = number(physics, "gravity_m_s2", f"{source}: physics", 9.81, schema="physics")
    try:
        arm = ArmSpec(link1=link1, link2=link2, payload_kg=payload, gravity_m_s2=gravity)
    except ValueError as exc:
        raise ScenarioError(f"{source}: arm: {exc}") from exc

    q0 = pair(initial_t, "q_rad", f"{source}: initial", schema="initial")
    dq0 = pair(initial_t, "dq_rad_s", f"{source}: initial", schema="initial")

    raw_drives = data.get("drive", [])
    if not isinstance(raw_drives, list) or not raw_drives:
        raise ScenarioError(f"{source}: needs at least one [[drive]] table")
    drives = tuple(_drive(d, f"{source}: drive[{i}]") for i, d in enumerate(raw_drives))
    warning = factory_limit_warning(raw_drives, source)
    nodes = [d.node_id for d in drives]
    addressed = [n for n in nodes if n != UNADDRESSED_NODE_ID]  # 0x3F: many may wait there
    if len(set(addressed)) != len(addressed):
        raise ScenarioError(f"{source}: two drives share a node_id ({nodes})")
    serials = [d.serial_number for d in drives if d.serial_number is not None]
    if len(set(serials)) != len(serials):
        raise ScenarioError(f"{source}: two drives share a serial_number ({serials})")
    joints = [d.joint for d in drives]
    if len(set(joints)) != len(joints):
        raise ScenarioError(f"{source}: two drives move the same joint ({joints})")

    substep_hz = number(physics, "substep_hz", f"{source}: physics", 8000.0, schema="physics")
    iterations = integer(physics, "solver_iterations", f"{source}: physics", 30, schema="physics")
    encoder_period = number(timing, "encoder_period_s", f"{source}: timing", 0.001, schema="timing")
    heartbeat_period = number(
        timing, "heartbeat_period_s", f"{source}: timing", 0.1, schema="timing"
    )

    raw_dist = data.get("disturbance", [])
    if not isinstance(raw_dist, list):
        raise ScenarioError(f"{source}: 'disturbance' must be an array of tables")
    disturbances = tuple(
        _disturbance(d, f"{source}: disturbance[{i}]") for i, d in enumerate(raw_dist)
    )
    nyquist_hz = substep_hz / 2.0
    for i, d in enumerate(disturbances):
        if d.frequency_hz > nyquist_hz:
            raise ScenarioError(
                f"{source}: disturbance[{i}].frequency_hz: {number_text(d.frequency_hz)} Hz is "
                f"above half the substep rate ({number_text(nyquist_hz)} Hz): the physics "
                "cannot represent it"
            )

    try:
        faults = parse_faults(table_of(data, "faults", source), f"{source}: faults")
    except ValueError as exc:
        raise ScenarioError(str(exc)) from None
    problem = faults.node_problem(nodes)
    if problem is not None:
        raise ScenarioError(f"{source}: faults: {problem}")
    name = data.get("name", Path(source).stem)
    description = data.get("description", "")
    if not isinstance(name, str) or not isinstance(description, str):
        raise ScenarioError(f"{source}: 'name' and 'description' must be strings")
    seed = integer(data, "seed", f"{source}:", 0, schema="")
    return Scenario(
        name=name,
        description=description,
        seed=seed,
        arm=arm,
        initial=ArmState(q0[0], q0[1], dq0[0], dq0[1]),
        drives=drives,
        disturbances=disturbances,
        substep_hz=substep_hz,
        solver_iterations=iterations,
        encoder_period_s=encoder_period,
        heartbeat_period_s=heartbeat_period,
        faults=faults,
        warnings=(warning,) if warning is not None else (),
    )
