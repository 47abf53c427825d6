"""The host's own configuration: which drives move which joint, and what it believes the arm is.

Nothing here is read from the emulator's scenario: a host configured for real drives must
work unchanged when real drives replace the emulator. The arm is described with the
scenario's own vocabulary (the same tables, key names and units, parsed here: the host never
imports the emulator), starting from a preset of the paper's arm. A host config is a small
TOML file (docs/host-config.md)::

    arm_preset = "rod"          # where the arm starts from (rod, pm, com); tables override it
    [arm]
    payload_kg = 0.0            # a point mass at the tip
    [arm.link1]                 # [arm.link2] alike; every key optional over the preset
    mass_kg = 15.0
    length_m = 1.0
    com_m = 0.5                 # joint to centre of mass
    inertia_com_kgm2 = 1.25     # about the centre of mass
    viscous_friction_nm_s_per_rad = 0.0
    coulomb_friction_nm = 0.0
    [[joint]]                   # one per joint, in joint order (joint 1 first)
    node_id = 0
    gear_ratio = 1.0            # motor revolutions per joint revolution
    direction = 1               # +1: motor and joint turn the same way
    zero_offset_rad = 0.0       # motor shaft angle (rad) when the joint is at 0
    torque_limit_nm = inf       # joint torque the host never commands beyond
    q_min_rad = -3.14159        # joint limits: a trajectory that leaves them is refused
    q_max_rad = 3.14159
    endpoints_json = "flat_endpoints.json"  # optional: the drive's endpoint table, for the
                                # bring-up check of its configuration (docs/drive-parameters.md)

Conversions (per joint): ``q = (motor - zero_offset) / (direction * gear)``,
``motor_torque = joint_torque / (direction * gear)``.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from host.arm.model import DEFAULT_ARM_PRESET, ArmParams, arm_preset
from host.errors import ConfigError, TrajectoryError

__all__ = [
    "JointConfig",
    "HostConfig",
    "load_host_config",
    "check_joint_limits",
    "check_hardware_config",
]


@dataclass(frozen=True, slots=True)
class JointConfig:
    node_id: int
    gear_ratio: float = 1.0
    direction: int = 1
    zero_offset_rad: float = 0.0
    torque_limit_nm: float = math.inf
    q_min_rad: float = -math.pi
    q_max_rad: float = math.pi

    def __post_init__(self) -> None:
        if not 0 <= self.node_id <= 0x3F:
            raise ConfigError(f"joint node_id {self.node_id} is outside 0..63")
        if not (self.gear_ratio > 0 and math.isfinite(self.gear_ratio)):
            raise ConfigError(f"joint gear_ratio must be a positive number, got {self.gear_ratio}")
        if self.direction not in (1, -1):
            raise ConfigError(f"joint direction must be 1 or -1, got {self.direction}")
        if not self.torque_limit_nm > 0:
            raise ConfigError(f"joint torque_limit_nm must be positive, got {self.torque_limit_nm}")
        if not self.q_min_rad < self.q_max_rad:
            raise ConfigError(
                f"joint limits must satisfy q_min_rad < q_max_rad, got "
                f"[{self.q_min_rad}, {self.q_max_rad}]"
            )

    @property
    def _k(self) -> float:
        return self.direction * self.gear_ratio

    def joint_angle_rad(self, motor_rad: float) -> float:
        return (motor_rad - self.zero_offset_rad) / self._k

    def joint_velocity_rad_s(self, motor_rad_s: float) -> float:
        return motor_rad_s / self._k

    def motor_torque_nm(self, joint_torque_nm: float) -> float:
        return joint_torque_nm / self._k

    def motor_angle_rad(self, joint_rad: float) -> float:
        """The motor shaft angle at joint angle ``joint_rad`` (the inverse of
        :meth:`joint_angle_rad`)."""
        return joint_rad * self._k + self.zero_offset_rad


@dataclass(frozen=True, slots=True)
class HostConfig:
    joints: tuple[JointConfig, ...] = (JointConfig(0), JointConfig(1))
    arm: ArmParams = field(default_factory=lambda: arm_preset(DEFAULT_ARM_PRESET))
    arm_preset: str = DEFAULT_ARM_PRESET
    commissioned: Mapping[str, Any] | None = None
    """The ``[commissioned]`` table ``canarm commission --write`` puts in the file it writes
    (``by``, ``at``, ``mode``, ``residual_nm``); None for a config written by hand."""
    endpoint_tables: Mapping[int, Path] = field(default_factory=dict)
    """Node ID -> the ``flat_endpoints.json`` of that joint's drive (``endpoints_json``): the
    host reads and checks the drive's configuration by SDO at bring-up only with one."""

    def __post_init__(self) -> None:
        if len(self.joints) != 2:
            raise ConfigError(f"the arm has 2 joints, the host config lists {len(self.joints)}")
        nodes = [j.node_id for j in self.joints]
        if len(set(nodes)) != len(nodes):
            raise ConfigError(f"two joints share a node_id: {nodes}")


_JOINT_KEYS = {
    "node_id",
    "gear_ratio",
    "direction",
    "zero_offset_rad",
    "torque_limit_nm",
    "q_min_rad",
    "q_max_rad",
}


def _joint(table: Mapping[str, Any], where: str) -> JointConfig:
    for key in table:
        if key not in _JOINT_KEYS and key != "endpoints_json":
            raise ConfigError(
                f"{where}: unknown key '{key}' (allowed: "
                f"{', '.join(sorted(_JOINT_KEYS | {'endpoints_json'}))})"
            )
    if "node_id" not in table:
        raise ConfigError(f"{where}: missing required key 'node_id'")
    values: dict[str, Any] = {}
    for key, value in table.items():
        if key == "endpoints_json":
            continue  # not the joint's: read by _endpoint_table
        want_int = key in ("node_id", "direction")
        ok = isinstance(value, int) if want_int else isinstance(value, int | float)
        if isinstance(value, bool) or not ok:
            raise ConfigError(
                f"{where}.{key}: expected {'an integer' if want_int else 'a number'}, got {value!r}"
            )
        values[key] = value if want_int else float(value)
    return JointConfig(**values)


_LINK_KEYS = {
    "mass_kg": "m{n}_kg",
    "length_m": "l{n}_m",
    "com_m": "lc{n}_m",
    "inertia_com_kgm2": "ic{n}_kgm2",
    "viscous_friction_nm_s_per_rad": "fv{n}_nm_s_per_rad",
    "coulomb_friction_nm": "fc{n}_nm",
}
"""A scenario's ``[arm.linkN]`` key -> the :class:`ArmParams` field of link N."""

_ARM_KEYS = {"payload_kg", "gravity_m_s2", "link1", "link2"}


def _number(value: Any, where: str, *, positive: bool = False) -> float:
    """A finite number (>= 0, or > 0 with ``positive``), or ConfigError naming ``where``."""
    ok = not isinstance(value, bool) and isinstance(value, int | float) and math.isfinite(value)
    if not ok or value < 0 or (positive and value == 0):
        want = "a positive number" if positive else "a non-negative number"
        raise ConfigError(f"{where}: expected {want}, got {value!r}")
    return float(value)


def _arm(data: Mapping[str, Any], where: str) -> tuple[ArmParams, str]:
    """The host's arm: the preset ``arm_preset`` (default rod), then the ``[arm]`` tables'
    keys over it, then the top-level ``payload_kg``."""
    preset = data.get("arm_preset", DEFAULT_ARM_PRESET)
    if not isinstance(preset, str):
        raise ConfigError(f"{where}: arm_preset must be a string")
    arm = arm_preset(preset)
    table = data.get("arm", {})
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where}: 'arm' must be a table ([arm])")
    values: dict[str, float] = {}
    for key, value in table.items():
        if key not in _ARM_KEYS:
            allowed = ", ".join(sorted(_ARM_KEYS))
            raise ConfigError(f"{where}: arm: unknown key '{key}' (allowed: {allowed})")
        if key in ("link1", "link2"):
            values.update(_link(value, key[-1], f"{where}: arm.{key}"))
        elif key == "payload_kg":
            values["payload_kg"] = _number(value, f"{where}: arm.payload_kg")
        else:
            ok = not isinstance(value, bool) and isinstance(value, int | float)
            if not ok or not math.isfinite(value):
                raise ConfigError(f"{where}: arm.gravity_m_s2: expected a number, got {value!r}")
            values["g_m_s2"] = float(value)
    if "payload_kg" in data:
        if "payload_kg" in table:
            raise ConfigError(f"{where}: payload_kg is given twice (top level and [arm])")
        values["payload_kg"] = _number(data["payload_kg"], f"{where}: payload_kg")
    for n in ("1", "2"):
        com, length = (values.get(f"{k}{n}_m", getattr(arm, f"{k}{n}_m")) for k in ("lc", "l"))
        if com > length:
            raise ConfigError(
                f"{where}: arm.link{n}: com_m = {com:g} m lies beyond the link's length_m = "
                f"{length:g} m (keys not given keep preset '{preset}'s values)"
            )
    return (dataclasses.replace(arm, **values) if values else arm), preset


def _link(table: Any, n: str, where: str) -> dict[str, float]:
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where}: must be a table")
    out: dict[str, float] = {}
    for key, value in table.items():
        field_name = _LINK_KEYS.get(key)
        if field_name is None:
            allowed = ", ".join(_LINK_KEYS)
            raise ConfigError(f"{where}: unknown key '{key}' (allowed: {allowed})")
        positive = key in ("mass_kg", "length_m")
        out[field_name.format(n=n)] = _number(value, f"{where}.{key}", positive=positive)
    return out


def load_host_config(path: Path | None) -> HostConfig:
    """The default host config, or the one in ``path`` (strict: unknown keys are errors)."""
    if path is None:
        return HostConfig()
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"host config {path} does not exist") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read host config {path}: {exc}") from exc
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"host config {path}: not valid TOML: {exc}") from exc
    allowed = {"arm_preset", "payload_kg", "arm", "joint", "commissioned"}
    for key in data:
        if key not in allowed:
            raise ConfigError(
                f"host config {path}: unknown key '{key}' (allowed: {', '.join(sorted(allowed))})"
            )
    arm, preset = _arm(data, f"host config {path}")
    raw = data.get("joint")
    if raw is None:
        joints = HostConfig().joints
    elif not isinstance(raw, list):
        raise ConfigError(f"host config {path}: 'joint' must be an array of tables ([[joint]])")
    else:
        joints = tuple(_joint(t, f"host config {path}: joint[{i}]") for i, t in enumerate(raw))
    tables: dict[int, Path] = {}
    for i, (t, joint) in enumerate(zip(raw or [], joints, strict=False)):
        if "endpoints_json" in t:
            tables[joint.node_id] = _endpoint_table(t["endpoints_json"], Path(path), i)
    commissioned = _commissioned(data.get("commissioned"), path)
    return HostConfig(
        joints=joints,
        arm=arm,
        arm_preset=preset,
        commissioned=commissioned,
        endpoint_tables=tables,
    )


_COMMISSIONED_KEYS = {"by": str, "at": str, "mode": str, "residual_nm": float}


def _commissioned(table: Any, path: Path) -> Mapping[str, Any] | None:
    """``[commissioned]``: who found the mapping, when, how (strict keys and types)."""
    if table is None:
        return None
    where = f"host config {path}: commissioned"
    if not isinstance(table, Mapping):
        raise ConfigError(f"{where}: must be a table ([commissioned])")
    for key, value in table.items():
        want = _COMMISSIONED_KEYS.get(key)
        if want is None:
            allowed = ", ".join(sorted(_COMMISSIONED_KEYS))
            raise ConfigError(f"{where}: unknown key '{key}' (allowed: {allowed})")
        ok = isinstance(value, int | float) and not isinstance(value, bool)
        if not (ok if want is float else isinstance(value, want)):
            raise ConfigError(f"{where}.{key}: expected a {want.__name__}, got {value!r}")
    return dict(table)


def _endpoint_table(value: Any, path: Path, i: int) -> Path:
    """A joint's ``endpoints_json``: a file name, relative to the host config's folder."""
    if not isinstance(value, str) or not value:
        raise ConfigError(
            f"host config {path}: joint[{i}].endpoints_json: expected a file name, got {value!r}"
        )
    table = path.parent / value
    if not table.is_file():
        raise ConfigError(f"host config {path}: joint[{i}].endpoints_json: no file {table}")
    return table


def check_hardware_config(config: HostConfig) -> None:
    """Refuse, for real drives, a host config whose joints have no finite torque limit: the
    host clips every torque it commands (gravity holds included) to ``torque_limit_nm``, and
    with none a wrong mapping or a diverging controller commands what the drive's own
    limit allows, whatever that is."""
    for j, joint in enumerate(config.joints):
        if not math.isfinite(joint.torque_limit_nm):
            raise ConfigError(
                f"joint {j + 1} (node {joint.node_id}) has no finite torque_limit_nm: real "
                "drives need one in the host config (joint side, N.m)"
            )


def uncommissioned_warning(config: HostConfig) -> str | None:
    """For real drives: the line to print when the config's mapping was not found by
    ``canarm commission`` (None when it was). The arming check stops a wrong gear or
    direction; a wrong zero offset changes the gravity hold too little for it to see."""
    if config.commissioned is not None:
        return None
    return (
        "the host config was not written by canarm commission: a wrong gear or direction is "
        "stopped at arming, a wrong zero_offset_rad is not (canarm commission --check "
        "verifies one, docs/commission.md)"
    )


def check_joint_limits(config: HostConfig, t: np.ndarray, q: np.ndarray) -> None:
    """Refuse, before anything moves, a reference that leaves a joint's limits."""
    for j, joint in enumerate(config.joints):
        outside = (q[:, j] < joint.q_min_rad) | (q[:, j] > joint.q_max_rad)
        if outside.any():
            k = int(np.argmax(outside))
            raise TrajectoryError(
                f"the trajectory leaves joint {j + 1}'s limits [{joint.q_min_rad:g}, "
                f"{joint.q_max_rad:g}] rad at t = {t[k]:.3f} s (q{j + 1} = {q[k, j]:.4f} rad)"
            )
