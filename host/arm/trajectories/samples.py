"""Sampled references and what the runner needs of a trajectory, with the shared helpers.

A trajectory maps an array of times to joint references (q_d, q̇_d, q̈_d) and the Cartesian
position of the reference, all at once: the runner samples a whole run in one vectorised
call before it starts. Cartesian references are mapped to joint space on a fixed elbow
branch with θ_d = IK(p_d), θ̇_d = J⁻¹ṗ_d, θ̈_d = J⁻¹(p̈_d − J̇θ̇_d), using analytic ṗ_d and p̈_d.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from host.arm.model import IK_BOUNDARY_MARGIN_M, ArmParams, FloatArray
from host.errors import TrajectoryError

__all__ = ["ReferenceSamples", "Trajectory"]


@dataclass(frozen=True, slots=True)
class ReferenceSamples:
    """A sampled reference: t (N,) s; q (N, 2) rad; dq (N, 2) rad/s; ddq (N, 2) rad/s²;
    p (N, 2) m, the tip position of the reference, FK(q)."""

    t: FloatArray
    q: FloatArray
    dq: FloatArray
    ddq: FloatArray
    p: FloatArray


class Trajectory(Protocol):
    """What the runner needs from a reference.

    ``duration_s`` is None for periodic/unbounded references; ``period_s`` is the period of a
    closed curve (for per-cycle metrics) or None.
    """

    @property
    def name(self) -> str: ...

    @property
    def duration_s(self) -> float | None: ...

    @property
    def period_s(self) -> float | None: ...

    def sample(self, t: npt.ArrayLike) -> ReferenceSamples:
        """The reference at each time in t (shape (N,)), vectorised."""
        ...


def _times(t: npt.ArrayLike) -> FloatArray:
    ta = np.atleast_1d(np.asarray(t, dtype=np.float64))
    if ta.ndim != 1:
        raise ValueError(f"t must be one-dimensional, got shape {ta.shape}")
    return ta


def _solve2(a: FloatArray, b: FloatArray) -> FloatArray:
    """Solve a x = b for stacks of 2x2 matrices a (..., 2, 2) and vectors b (..., 2)."""
    a11, a12 = a[..., 0, 0], a[..., 0, 1]
    a21, a22 = a[..., 1, 0], a[..., 1, 1]
    det = a11 * a22 - a12 * a21
    out = np.empty(b.shape, dtype=np.float64)
    out[..., 0] = (a22 * b[..., 0] - a12 * b[..., 1]) / det
    out[..., 1] = (a11 * b[..., 1] - a21 * b[..., 0]) / det
    return out


def _cartesian_to_joint(
    arm: ArmParams,
    t: FloatArray,
    p: FloatArray,
    dp: FloatArray,
    ddp: FloatArray,
    elbow: int,
    label: str,
) -> ReferenceSamples:
    ok = arm.is_reachable(p, IK_BOUNDARY_MARGIN_M)
    if not np.all(ok):
        i = int(np.argmin(ok))
        raise TrajectoryError(
            f"{label}: point ({p[i, 0]:.6g}, {p[i, 1]:.6g}) m at t = {t[i]:.6g} s is "
            f"unreachable (outside the workspace or within {IK_BOUNDARY_MARGIN_M * 1e3:g} mm "
            "of its boundary)"
        )
    q = arm.inverse_kinematics(p, elbow)
    jac = arm.jacobian(q)
    dq = _solve2(jac, dp)
    jdot_dq = np.einsum("...ij,...j->...i", arm.jacobian_dot(q, dq), dq)
    ddq = _solve2(jac, ddp - jdot_dq)
    return ReferenceSamples(t=t, q=q, dq=dq, ddq=ddq, p=arm.forward_kinematics(q))


def _joint_samples(
    arm: ArmParams, t: FloatArray, q: FloatArray, dq: FloatArray, ddq: FloatArray
) -> ReferenceSamples:
    return ReferenceSamples(t=t, q=q, dq=dq, ddq=ddq, p=arm.forward_kinematics(q))
