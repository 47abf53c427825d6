"""A PD controller with gravity compensation: a complete canarm controller of your own.

    canarm play --controller docs/examples/pd_controller.py:PD --set kp=2000,500

Per joint, in N·m: tau = kp·(q_ref − q) + kd·(dq_ref − dq) + g(q), with kp in N·m/rad, kd in
N·m·s/rad (one value for both joints, or one per joint) and g(q) the gravity torque of the
host's arm model, which canarm passes in as ``model`` (docs/controllers.md).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from host.controllers.base import JointState, Reference


class PD:
    """PD with gravity compensation (kp N·m/rad, kd N·m·s/rad)."""

    def __init__(self, model: Any, kp: Any = (2000.0, 500.0), kd: Any = (300.0, 70.0)) -> None:
        self.model = model
        self.kp = np.broadcast_to(np.asarray(kp, dtype=np.float64), (2,))
        self.kd = np.broadcast_to(np.asarray(kd, dtype=np.float64), (2,))

    def reset(self) -> None:
        """Nothing to forget: this law has no internal state."""

    def step(self, ref: Reference, meas: JointState, dt: float) -> np.ndarray:
        """Joint torques (2,) in N·m for the next ``dt`` seconds."""
        gravity = self.model.gravity(meas.q)
        return self.kp * (ref.q - meas.q) + self.kd * (ref.dq - meas.dq) + gravity
