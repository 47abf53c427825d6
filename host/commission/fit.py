"""The mapping from the hold torques: which direction, gear and zero offset explain them.

Physics (a planar two-link arm, gravity in its plane; the host's model, ``ArmParams``): the
joint torque that holds a pose is ``G1 = g1 cos q1 + g2 cos(q1 + q2)``, ``G2 = g2 cos(q1 +
q2)`` (``gravity_coefficients_nm``; q = 0 is horizontal). A drive holding its motor still
needs ``tau_j = G_j(q) / k_j`` at the motor, with ``k_j = direction_j * gear_j`` and ``q_j =
(m_j - offset_j) / k_j``. Moving one motor at a time traces ``tau_j`` against ``m_j``: a
sinusoid in ``m_j / k_j`` whose level, slope and curvature give ``|k_j|`` (its amplitude is
known from the model) and its phase the joint's angle, hence the offset.

The fit: joint 2 alone first (its amplitude is ``g2``, its phase the outer link's absolute
angle), then joint 1 given that angle, then all four parameters together by least squares,
for each of the four direction hypotheses. The arm's mirror image (both directions flipped,
``q1 -> pi - q1``, ``q2 -> -q2``) needs the same torques: that pair fits equally and is told
apart by the host config's nominal values (``choose``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

__all__ = ["Hypothesis", "Samples", "fit_mapping", "gear_bounds"]


@dataclass(frozen=True, slots=True)
class Samples:
    """Torques read during slow constant-speed sweeps: ``moved[i]`` is the joint (0 or 1)
    that moved, ``motor_rad[i]`` both motors' angles then, ``torque_nm[i]`` the moved
    joint's motor torque, which includes its friction ``sign[i] * F_j`` (fitted)."""

    moved: np.ndarray
    motor_rad: np.ndarray
    torque_nm: np.ndarray
    sign: np.ndarray
    """+1 read while the moved motor turned forward, -1 backward."""


@dataclass(frozen=True, slots=True)
class Hypothesis:
    """One fitted mapping: ``k`` = direction * gear and ``offset_rad`` per joint, with their
    1-sigma uncertainties from the fit's covariance, and the torque residual."""

    k: tuple[float, float]
    offset_rad: tuple[float, float]
    k_sigma: tuple[float, float]
    offset_sigma_rad: tuple[float, float]
    residual_rms_nm: float
    friction_nm: tuple[float, float] = (0.0, 0.0)
    """Each joint's fitted friction at the motor at the sweep's speed (Coulomb + viscous)."""

    def q_at(self, motor_rad: Sequence[float]) -> tuple[float, float]:
        """The joint angles this mapping gives to these motor angles."""
        return (
            (motor_rad[0] - self.offset_rad[0]) / self.k[0],
            (motor_rad[1] - self.offset_rad[1]) / self.k[1],
        )


def _gravity(g: tuple[float, float], q1: np.ndarray, q2: np.ndarray) -> tuple[np.ndarray, ...]:
    outer = g[1] * np.cos(q1 + q2)
    return g[0] * np.cos(q1) + outer, outer


def _sinusoid_k(c0: float, c1: float, amplitude: float) -> float:
    """``|k|`` of ``tau = (B/k) cos(phi + dm/k)`` from its level ``c0`` and slope ``c1`` at
    dm = 0 and its amplitude ``B``: ``c0^2 + c1^2 k^2 = B^2 / k^2`` solved for ``k^2``."""
    u = (c0 * c0 + math.sqrt(c0**4 + 4.0 * amplitude**2 * c1 * c1)) / (2.0 * amplitude**2)
    return 1.0 / math.sqrt(u) if u > 0 else math.inf


def _level_slope(dm: np.ndarray, tau: np.ndarray, sign: np.ndarray) -> tuple[float, float]:
    """Level and slope at dm = 0 of ``tau = c0 + c1 dm + c2 dm^2 + F sign`` (friction out)."""
    cols = [np.ones_like(dm), dm, dm * dm, sign]
    coef, *_ = np.linalg.lstsq(np.column_stack(cols), tau, rcond=None)
    return float(coef[0]), float(coef[1])


def gear_bounds(joint: int, s: Samples, g: tuple[float, float]) -> tuple[float, float]:
    """The range of ``|k|`` that one joint's own samples allow (its other joint unknown): for
    joint 2 the amplitude is ``g2``; for joint 1 it lies in ``[|g1 - g2|, g1 + g2]``."""
    dm, tau, sign, _ = _start_of(s, joint)
    c0, c1 = _level_slope(dm, tau, sign)
    if joint == 1:
        return _sinusoid_k(c0, c1, g[1]), _sinusoid_k(c0, c1, g[1])
    return _sinusoid_k(c0, c1, abs(g[0] - g[1])), _sinusoid_k(c0, c1, g[0] + g[1])


def _residuals(p: np.ndarray, s: Samples, g: tuple[float, float]) -> np.ndarray:
    k1, o1, k2, o2, f1, f2 = p
    q1 = (s.motor_rad[:, 0] - o1) / k1
    q2 = (s.motor_rad[:, 1] - o2) / k2
    G1, G2 = _gravity(g, q1, q2)
    model = np.where(s.moved == 0, G1 / k1 + f1 * s.sign, G2 / k2 + f2 * s.sign)
    return model - s.torque_nm


def _refine(p0: np.ndarray, s: Samples, g: tuple[float, float]) -> tuple[np.ndarray, float]:
    sol = least_squares(_residuals, p0, args=(s, g), method="lm", x_scale="jac")
    return sol.x, float(np.sum(sol.fun**2))


def _hypothesis(p: np.ndarray, s: Samples, g: tuple[float, float]) -> Hypothesis:
    r = _residuals(p, s, g)
    n, dof = len(r), max(1, len(r) - 6)
    eps = 1e-7 * np.maximum(1.0, np.abs(p))
    jac = np.empty((n, 6))
    for i in range(6):
        dp = np.zeros(6)
        dp[i] = eps[i]
        jac[:, i] = (_residuals(p + dp, s, g) - _residuals(p - dp, s, g)) / (2 * eps[i])
    s2 = float(np.sum(r**2)) / dof
    try:
        cov = np.linalg.inv(jac.T @ jac) * s2
        sig = np.sqrt(np.abs(np.diag(cov)))
    except np.linalg.LinAlgError:
        sig = np.full(6, math.inf)
    return Hypothesis(
        k=(float(p[0]), float(p[2])),
        offset_rad=(float(p[1]), float(p[3])),
        k_sigma=(float(sig[0]), float(sig[2])),
        offset_sigma_rad=(float(sig[1]), float(sig[3])),
        residual_rms_nm=math.sqrt(float(np.mean(r**2))),
        friction_nm=(float(p[4]), float(p[5])),
    )


def _start_of(s: Samples, joint: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One joint's samples: its motor angles relative to the middle of its sweeps, the
    torques, the signs, and that pose (the other motor as it was held)."""
    mine = s.moved == joint
    home = np.median(s.motor_rad[mine], axis=0)
    return s.motor_rad[mine][:, joint] - home[joint], s.torque_nm[mine], s.sign[mine], home


def _initial(s: Samples, g: tuple[float, float], sign1: int, sign2: int) -> list[np.ndarray]:
    """Starting points for the four-parameter fit under directions ``(sign1, sign2)``."""
    dm2, tau2, sg2, home2 = _start_of(s, 1)
    dm1, tau1, sg1, home1 = _start_of(s, 0)
    # Joint 2: tau2 = (g2/k2) cos(theta2 + dm2/k2), theta2 = q1 + q2 at the start.
    c0, c1 = _level_slope(dm2, tau2, sg2)
    k2 = sign2 * _sinusoid_k(c0, c1, g[1])
    theta2 = math.atan2(-c1 * k2 * k2 / g[1], c0 * k2 / g[1])

    def one(p: np.ndarray) -> np.ndarray:
        k, theta, f = p
        return g[1] * np.cos(theta + dm2 / k) / k + f * sg2 - tau2

    k2, theta2, f2 = least_squares(one, [k2, theta2, 0.0], method="lm").x
    # Joint 1 given theta2: tau1 = (g1 cos(q1 + x) + g2 cos(theta2' + x)) / k1, x = dm1/k1,
    # theta2' the outer link's angle at joint 1's home (joint 2 may sit a little elsewhere).
    theta2_1 = theta2 + (home1[1] - home2[1]) / k2
    c0, c1 = _level_slope(dm1, tau1, sg1)
    starts = []
    for q1 in np.linspace(-math.pi, math.pi, 24, endpoint=False):
        amp = math.hypot(g[0] + g[1] * math.cos(theta2_1 - q1), g[1] * math.sin(theta2_1 - q1))
        k1 = sign1 * _sinusoid_k(c0, c1, amp)
        if not math.isfinite(k1):
            continue

        def two(p: np.ndarray) -> np.ndarray:
            k, qq, f = p
            x = dm1 / k
            return (g[0] * np.cos(qq + x) + g[1] * np.cos(theta2_1 + x)) / k + f * sg1 - tau1

        sol = least_squares(two, [k1, q1, 0.0], method="lm")
        k1f, q1f, f1 = sol.x
        if k1f * sign1 <= 0:
            continue
        q1_at_2 = q1f + (home2[0] - home1[0]) / k1f
        q2_at_2 = theta2 - q1_at_2
        starts.append(
            (
                float(np.sum(sol.fun**2)),
                np.array([k1f, home1[0] - k1f * q1f, k2, home2[1] - k2 * q2_at_2, f1, f2]),
            )
        )
    starts.sort(key=lambda t: t[0])
    return [p for _, p in starts[:3]]


def fit_mapping(s: Samples, g: tuple[float, float]) -> list[Hypothesis]:
    """Every direction hypothesis's best fit, best (smallest residual) first."""
    out: list[Hypothesis] = []
    for sign1 in (1, -1):
        for sign2 in (1, -1):
            best: tuple[float, np.ndarray] | None = None
            for p0 in _initial(s, g, sign1, sign2):
                p, rss = _refine(p0, s, g)
                if p[0] * sign1 > 0 and p[2] * sign2 > 0 and (best is None or rss < best[0]):
                    best = (rss, p)
            if best is not None:
                out.append(_hypothesis(best[1], s, g))
    out.sort(key=lambda h: h.residual_rms_nm)
    return out
