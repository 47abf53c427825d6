"""A controller of your own that commands the drives' velocity loops (docs/controllers.md).

    canarm play circle --controller docs/examples/drive_velocity_controller.py:DriveVelocity \\
        --scenario docs/examples/drive_gains/scenario.toml

``command = "velocity"``: each cycle it sends, per joint, the velocity setpoint
dq_ref + kp·(q_ref − q) (kp in 1/s: the host closes the position loop) and the model's
inverse-dynamics torque at the reference as the torque feed-forward; the drive's own velocity
loop (its vel_gain and vel_integrator_gain) does the rest. Set_Input_Vel carries the
feed-forward as a float, so unlike Set_Input_Pos's int16 it holds any torque the host allows.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from host.controllers.base import DriveSetpoint, JointState, Reference


class DriveVelocity:
    """Velocity setpoints with a host-side position loop (kp 1/s), inverse-dynamics feed-forward."""

    command = "velocity"

    def __init__(self, model: Any, kp: Any = 20.0) -> None:
        self.model = model
        self.kp = np.broadcast_to(np.asarray(kp, dtype=np.float64), (2,))

    def reset(self) -> None:
        """Nothing to forget: the velocity loop's state is the drives'."""

    def step(self, ref: Reference, meas: JointState, dt: float) -> DriveSetpoint:
        velocity = ref.dq + self.kp * (ref.q - meas.q)
        tau_ff = self.model.inverse_dynamics(ref.q, ref.dq, ref.ddq)
        return DriveSetpoint(None, velocity, tau_ff)
