"""What every controller is: an explicit-state step function (python-control style).

A controller holds its gains in a frozen config object and its internal state (integrators,
filters, adaptive parameters) in itself. The runner calls :meth:`Controller.reset` before a
run and :meth:`Controller.step` once per control cycle with the reference, the measurement
and the cycle time ``dt`` (time enters only as ``dt``; controllers never read a clock).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from host.arm.model import FloatArray

__all__ = ["JointState", "Reference", "Controller"]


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


class Controller(Protocol):
    """A joint-torque controller for the 2-link arm."""

    @property
    def name(self) -> str:
        """Registry name, e.g. ``"ctpd"``."""
        ...

    def reset(self) -> None:
        """Forget all internal state (integrators, filters, adaptation) before a run."""
        ...

    def step(self, ref: Reference, meas: JointState, dt: float) -> FloatArray:
        """Joint torques τ (2,) in N·m to hold over the next ``dt`` seconds."""
        ...
