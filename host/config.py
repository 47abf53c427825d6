"""The host's own configuration: which drives move which joint, and what it believes the arm is.

Nothing here is read from the emulator's scenario: a host configured for real drives must
work unchanged when real drives replace the emulator. A host config is a small TOML file::

    arm_preset = "rod"          # the host's model of the arm (rod, pm, com)
    payload_kg = 0.0
    [[joint]]                   # one per joint, in joint order (joint 1 first)
    node_id = 0
    gear_ratio = 1.0            # motor revolutions per joint revolution
    direction = 1               # +1: motor and joint turn the same way
    zero_offset_rad = 0.0       # motor shaft angle (rad) when the joint is at 0
    torque_limit_nm = inf       # joint torque the host never commands beyond
    q_min_rad = -3.14159        # joint limits: a trajectory that leaves them is refused
    q_max_rad = 3.14159

Conversions (per joint): ``q = (motor - zero_offset) / (direction * gear)``,
``motor_torque = joint_torque / (direction * gear)``.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from host.arm.model import DEFAULT_ARM_PRESET, ArmParams, arm_preset
from host.errors import ConfigError, TrajectoryError

__all__ = ["JointConfig", "HostConfig", "load_host_config", "check_joint_limits"]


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


@dataclass(frozen=True, slots=True)
class HostConfig:
    joints: tuple[JointConfig, ...] = (JointConfig(0), JointConfig(1))
    arm: ArmParams = field(default_factory=lambda: arm_preset(DEFAULT_ARM_PRESET))
    arm_preset: str = DEFAULT_ARM_PRESET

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
        if key not in _JOINT_KEYS:
            raise ConfigError(
                f"{where}: unknown key '{key}' (allowed: {', '.join(sorted(_JOINT_KEYS))})"
            )
    if "node_id" not in table:
        raise ConfigError(f"{where}: missing required key 'node_id'")
    values: dict[str, Any] = {}
    for key, value in table.items():
        want_int = key in ("node_id", "direction")
        ok = isinstance(value, int) if want_int else isinstance(value, int | float)
        if isinstance(value, bool) or not ok:
            raise ConfigError(
                f"{where}.{key}: expected {'an integer' if want_int else 'a number'}, got {value!r}"
            )
        values[key] = value if want_int else float(value)
    return JointConfig(**values)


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
    allowed = {"arm_preset", "payload_kg", "joint"}
    for key in data:
        if key not in allowed:
            raise ConfigError(
                f"host config {path}: unknown key '{key}' (allowed: {', '.join(sorted(allowed))})"
            )
    preset = data.get("arm_preset", DEFAULT_ARM_PRESET)
    if not isinstance(preset, str):
        raise ConfigError(f"host config {path}: arm_preset must be a string")
    arm = arm_preset(preset)
    payload = data.get("payload_kg", 0.0)
    if isinstance(payload, bool) or not isinstance(payload, int | float) or payload < 0:
        raise ConfigError(f"host config {path}: payload_kg must be a non-negative number")
    if payload:
        arm = arm.with_payload(float(payload))
    raw = data.get("joint")
    if raw is None:
        joints = HostConfig().joints
    elif not isinstance(raw, list):
        raise ConfigError(f"host config {path}: 'joint' must be an array of tables ([[joint]])")
    else:
        joints = tuple(_joint(t, f"host config {path}: joint[{i}]") for i, t in enumerate(raw))
    return HostConfig(joints=joints, arm=arm, arm_preset=preset)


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
