"""The approach segment: a joint-space quintic from where a real arm is to the reference's
start, matching its position, velocity and acceleration.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from host.arm.model import ArmParams, FloatArray
from host.arm.trajectories.samples import ReferenceSamples
from host.errors import TrajectoryError

__all__ = ["with_approach"]


def _quintic(
    x0: FloatArray, x1: FloatArray, v1: FloatArray, a1: FloatArray, big_t: float, t: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per-joint quintic from rest at x0 to (x1, v1, a1) at time T; rows are samples."""
    d = x1 - x0
    c3 = (20.0 * d - 8.0 * v1 * big_t + a1 * big_t**2) / (2.0 * big_t**3)
    c4 = (-30.0 * d + 14.0 * v1 * big_t - 2.0 * a1 * big_t**2) / (2.0 * big_t**4)
    c5 = (12.0 * d - 6.0 * v1 * big_t + a1 * big_t**2) / (2.0 * big_t**5)
    tt = t[:, None]
    q = x0 + tt**3 * (c3 + tt * (c4 + tt * c5))
    dq = tt**2 * (3.0 * c3 + tt * (4.0 * c4 + tt * 5.0 * c5))
    ddq = tt * (6.0 * c3 + tt * (12.0 * c4 + tt * 20.0 * c5))
    return q, dq, ddq


def with_approach(
    arm: ArmParams, q_start: npt.ArrayLike, ref: ReferenceSamples, duration_s: float
) -> ReferenceSamples:
    """``ref`` preceded by a joint-space quintic from rest at ``q_start`` to ``ref``'s start.

    For real arms, which are where they are: the approach joins the reference with matching
    position, velocity and acceleration, so the controller never sees a step. The returned
    samples keep ``ref``'s spacing and are shifted by ``duration_s``.
    """
    if not duration_s > 0.0:
        raise TrajectoryError(f"approach duration must be positive, got {duration_s}")
    if ref.t.size < 2:
        raise TrajectoryError("the reference needs at least two samples")
    step = float(ref.t[1] - ref.t[0])
    n = int(round(duration_s / step))
    ta = np.arange(n, dtype=np.float64) * step
    q, dq, ddq = _quintic(
        np.asarray(q_start, dtype=np.float64), ref.q[0], ref.dq[0], ref.ddq[0], n * step, ta
    )
    return ReferenceSamples(
        t=np.concatenate([ta, ref.t + n * step]),
        q=np.concatenate([q, ref.q]),
        dq=np.concatenate([dq, ref.dq]),
        ddq=np.concatenate([ddq, ref.ddq]),
        p=np.concatenate([arm.forward_kinematics(q), ref.p]),
    )
