"""What every controller is: an explicit-state step function (python-control style).

A controller holds its gains in a frozen config object and its internal state (integrators,
filters, adaptive parameters) in itself. The runner calls :meth:`Controller.reset` before a
run and :meth:`Controller.step` once per control cycle with the reference, the measurement
and the cycle time ``dt`` (time enters only as ``dt``; controllers never read a clock).

Most controllers output joint torques. One that declares ``command = "position"`` or
``"velocity"`` outputs a :class:`DriveSetpoint` instead, for the drives' own position and
velocity loops (their gains are the drives'); the host converts it to the motor side.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final, Literal, Protocol

import numpy as np

from host.arm.model import FloatArray

__all__ = [
    "COMMAND_INTERFACES",
    "CommandInterface",
    "Controller",
    "DriveSetpoint",
    "JointState",
    "Reference",
    "command_interface",
]

CommandInterface = Literal["torque", "velocity", "position"]
COMMAND_INTERFACES: Final = ("torque", "velocity", "position")
"""What a controller's ``step`` commands: joint torques (the default), or a
:class:`DriveSetpoint` for the drives' velocity or position loops."""


@dataclass(frozen=True, slots=True)
class JointState:
    """Measured joint state: q (2,) rad, dq (2,) rad/s."""

    q: FloatArray
    dq: FloatArray


@dataclass(frozen=True, slots=True)
class Reference:
    """Desired joint state for one cycle: q (2,) rad, dq (2,) rad/s, ddq (2,) rad/s²."""

    q: FloatArray
    dq: FloatArray
    ddq: FloatArray

    @classmethod
    def at_rest(cls, q: FloatArray) -> Reference:
        """Hold position q with zero velocity and acceleration."""
        return cls(q=np.asarray(q, dtype=np.float64), dq=np.zeros(2), ddq=np.zeros(2))


@dataclass(frozen=True, slots=True)
class DriveSetpoint:
    """A setpoint for the drives' own loops, joint side, for one cycle.

    ``q_rad`` (2,) rad: the position setpoint (position control; None for velocity
    control); ``dq_rad_s`` (2,) rad/s: the velocity setpoint, or the velocity feed-forward
    in position control; ``tau_ff_nm`` (2,) N·m: the torque feed-forward, clipped by the
    host to each joint's ``torque_limit_nm`` like any torque it commands."""

    q_rad: FloatArray | None
    dq_rad_s: FloatArray
    tau_ff_nm: FloatArray


def command_interface(controller: object) -> str:
    """What ``controller`` commands: its ``command`` attribute, ``"torque"`` without one
    (the value is checked by the caller against :data:`COMMAND_INTERFACES`)."""
    command = getattr(controller, "command", "torque")
    return command if isinstance(command, str) else repr(command)


class Controller(Protocol):
    """A controller for the 2-link arm: joint torques, or with ``command`` set to
    ``"position"``/``"velocity"`` a :class:`DriveSetpoint` (see the module docstring)."""

    @property
    def name(self) -> str:
        """Registry name, e.g. ``"ctpd"``."""
        ...

    def reset(self) -> None:
        """Forget all internal state (integrators, filters, adaptation) before a run."""
        ...

    def step(self, ref: Reference, meas: JointState, dt: float) -> FloatArray | DriveSetpoint:
        """Joint torques τ (2,) in N·m to hold over the next ``dt`` seconds (a
        :class:`DriveSetpoint` from a position or velocity controller)."""
        ...
