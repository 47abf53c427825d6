"""Joint-space references: the joint sine."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from host.arm.model import ArmParams
from host.arm.trajectories.samples import ReferenceSamples, _joint_samples, _times

__all__ = ["JointSineTrajectory"]


@dataclass(frozen=True, slots=True)
class JointSineTrajectory:
    """q_i = q0_i + A_i·sin(2π·f_i·t), a joint-space reference.

    Defaults: q0 = (0.2, 1.4) rad, A = (0.5, 0.4) rad, f = (0.25, 0.5) Hz, so joint 1 swings
    between −0.3 and 0.7 rad, joint 2 between 1.0 and 1.8 rad (well away from the q2 = 0
    singularity), and the common period is 4 s.
    """

    arm: ArmParams
    q0_rad: tuple[float, float] = (0.2, 1.4)
    amplitude_rad: tuple[float, float] = (0.5, 0.4)
    frequency_hz: tuple[float, float] = (0.25, 0.5)
    name: str = "joint-sine"
    duration_s: float | None = None

    @property
    def period_s(self) -> float | None:
        """The common period if f2/f1 is a ratio of small integers, else None."""
        f1, f2 = self.frequency_hz
        if f1 == 0.0 and f2 == 0.0:
            return None
        if f1 == 0.0 or f2 == 0.0:
            return 1.0 / max(f1, f2)
        for n1 in range(1, 17):
            n2 = n1 * f2 / f1
            if abs(n2 - round(n2)) < 1e-9:
                return n1 / f1
        return None

    def sample(self, t: npt.ArrayLike) -> ReferenceSamples:
        ta = _times(t)
        w = 2.0 * math.pi * np.asarray(self.frequency_hz, dtype=np.float64)
        a = np.asarray(self.amplitude_rad, dtype=np.float64)
        phase = ta[:, None] * w
        s, c = np.sin(phase), np.cos(phase)
        q = np.asarray(self.q0_rad, dtype=np.float64) + a * s
        return _joint_samples(self.arm, ta, q, a * w * c, -a * w * w * s)
