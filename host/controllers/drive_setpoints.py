"""Controllers that leave the feedback to the drives' own loops (``command = "position"``).

``drive-pos`` sends each cycle the reference position and velocity as the drives' position
setpoint and velocity feed-forward, and the model's inverse-dynamics torque
τ = M(q_ref)q̈_ref + C(q_ref, q̇_ref)q̇_ref + g(q_ref) as their torque feed-forward: what
an ODrive-style drive in POSITION_CONTROL / PASSTHROUGH tracks with its own cascade
(pos_gain, vel_gain, vel_integrator_gain: the drive's configuration, not the host's). With
``feedforward`` off it sends the position and velocity alone.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType
from typing import Final

import numpy as np

from host.arm.model import ArmParams
from host.controllers.base import DriveSetpoint, JointState, Reference

__all__ = ["DrivePosConfig", "DrivePosition", "PRESETS"]


@dataclass(frozen=True, slots=True)
class DrivePosConfig:
    feedforward: bool = True
    """Send the model's inverse-dynamics torque as the torque feed-forward (else zero)."""
    velocity_feedforward: bool = True
    """Send the reference velocity as the velocity feed-forward (else zero)."""


PRESETS: Final = MappingProxyType(
    {
        "default": DrivePosConfig(),
        "no-ff": DrivePosConfig(feedforward=False),
    }
)


class DrivePosition:
    """Reference position and velocity to the drives, inverse dynamics as feed-forward."""

    command: Final = "position"

    def __init__(self, config: DrivePosConfig, model: ArmParams) -> None:
        self.config = config
        self._model = model
        self._zero = np.zeros(2)

    @property
    def name(self) -> str:
        return "drive-pos"

    def reset(self) -> None:
        """Nothing to forget: the feedback state is the drives'."""

    def step(self, ref: Reference, meas: JointState, dt: float) -> DriveSetpoint:
        cfg = self.config
        tau = (
            self._model.inverse_dynamics(ref.q, ref.dq, ref.ddq) if cfg.feedforward else self._zero
        )
        dq = np.array(ref.dq, dtype=np.float64) if cfg.velocity_feedforward else self._zero
        return DriveSetpoint(np.array(ref.q, dtype=np.float64), dq, tau)
