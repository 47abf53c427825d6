"""The host's own analytic model of the 2-link planar arm (controller spec, section 1).

This is what the host *believes* about the arm: the controllers use it for their model terms
(M̂, Ĉ, ĝ) and the trajectories for kinematics. It is deliberately independent of the drive
emulator's physics; a mismatch between the two is a feature of the bench (``scaled``).

Conventions (as in the paper):

- q1 is measured from the horizontal, q2 relative to link 1, both counter-clockwise positive;
  gravity acts along −y.
- M(q)q̈ + C(q, q̇)q̇ + g(q) = τ, with the spec's C, for which Ṁ − 2C is skew-symmetric.
- A point payload at the tip of link 2 is folded into effective link-2 parameters
  (mass, centre of mass, inertia about the centre of mass) by the parallel-axis theorem.

Speed: the dynamics functions take one state, shape (2,), and use plain float math, because
they are called every control cycle. The kinematics functions (``forward_kinematics``,
``jacobian``, ``jacobian_dot``, ``inverse_kinematics``, ``is_reachable``) also accept arrays
of shape (..., 2) so that a whole reference or trace is mapped in one call.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from host.errors import ConfigError, TrajectoryError

__all__ = [
    "FloatArray",
    "ArmParams",
    "ROD",
    "PM",
    "COM",
    "ARM_PRESETS",
    "DEFAULT_ARM_PRESET",
    "arm_preset",
    "IK_BOUNDARY_MARGIN_M",
]

FloatArray = npt.NDArray[np.float64]

IK_BOUNDARY_MARGIN_M = 1e-3
"""Points closer than this to either workspace boundary circle are treated as unreachable.

On the boundary sin q2 = 0 and det J = l1·l2·sin q2 vanishes, so θ̇_d = J⁻¹ṗ_d blows up.
With l1 = l2 = 1 m a margin of 1 mm keeps |sin q2| ≥ 0.063 (|q2| ≥ 3.6° from straight),
which bounds ‖J⁻¹‖ at about 16 for the outer boundary.
"""


_FRICTION = ("fv1_nm_s_per_rad", "fv2_nm_s_per_rad", "fc1_nm", "fc2_nm")


def _as_state(x: npt.ArrayLike, what: str) -> tuple[float, float]:
    a = np.asarray(x, dtype=np.float64)
    if a.shape != (2,):
        raise ValueError(f"{what} must have shape (2,), got {a.shape}")
    return float(a[0]), float(a[1])


@dataclass(frozen=True, slots=True)
class ArmParams:
    """Rigid-body parameters of the 2-link arm (SI units, as named).

    ``ic1_kgm2``/``ic2_kgm2`` are inertias about each link's centre of mass; ``lc*_m`` are the
    distances from a link's proximal joint to its centre of mass. ``payload_kg`` is a point
    mass at the tip of link 2 (distance ``l2_m`` from joint 2). ``fv*``/``fc*`` are each
    joint's viscous and Coulomb friction as the host believes them: carried for controllers
    that compensate friction, never part of M, C or g.
    """

    m1_kg: float
    m2_kg: float
    l1_m: float
    l2_m: float
    lc1_m: float
    lc2_m: float
    ic1_kgm2: float
    ic2_kgm2: float
    g_m_s2: float = 9.81
    payload_kg: float = 0.0
    fv1_nm_s_per_rad: float = 0.0
    fv2_nm_s_per_rad: float = 0.0
    fc1_nm: float = 0.0
    fc2_nm: float = 0.0
    # Derived constants, computed once in __post_init__ (not part of equality or repr).
    _p1: float = field(init=False, repr=False, compare=False, default=0.0)
    _p2: float = field(init=False, repr=False, compare=False, default=0.0)
    _p3: float = field(init=False, repr=False, compare=False, default=0.0)
    _g1: float = field(init=False, repr=False, compare=False, default=0.0)
    _g2: float = field(init=False, repr=False, compare=False, default=0.0)

    def __post_init__(self) -> None:
        values = {
            "m1_kg": self.m1_kg,
            "m2_kg": self.m2_kg,
            "l1_m": self.l1_m,
            "l2_m": self.l2_m,
            "lc1_m": self.lc1_m,
            "lc2_m": self.lc2_m,
            "ic1_kgm2": self.ic1_kgm2,
            "ic2_kgm2": self.ic2_kgm2,
            "g_m_s2": self.g_m_s2,
            "payload_kg": self.payload_kg,
            "fv1_nm_s_per_rad": self.fv1_nm_s_per_rad,
            "fv2_nm_s_per_rad": self.fv2_nm_s_per_rad,
            "fc1_nm": self.fc1_nm,
            "fc2_nm": self.fc2_nm,
        }
        for key, value in values.items():
            if not math.isfinite(value):
                raise ConfigError(f"arm parameter {key} must be finite, got {value!r}")
        for key in ("l1_m", "l2_m"):
            if values[key] <= 0.0:
                raise ConfigError(f"arm parameter {key} must be > 0, got {values[key]!r}")
        for key in ("m1_kg", "m2_kg", "ic1_kgm2", "ic2_kgm2", "payload_kg", *_FRICTION):
            if values[key] < 0.0:
                raise ConfigError(f"arm parameter {key} must be >= 0, got {values[key]!r}")
        m2e, lc2e, ic2e = self.effective_link2()
        p1 = self.ic1_kgm2 + ic2e + self.m1_kg * self.lc1_m**2 + m2e * (self.l1_m**2 + lc2e**2)
        p2 = m2e * self.l1_m * lc2e
        p3 = ic2e + m2e * lc2e**2
        # det M = p1·p3 − p3² − p2²·cos²q2 >= p1·p3 − p3² − p2²; M must be positive definite
        # for every q2.
        if p3 <= 0.0 or p1 * p3 - p3 * p3 - p2 * p2 <= 0.0:
            raise ConfigError(
                f"arm parameters give a singular inertia matrix (p1={p1}, p2={p2}, p3={p3})"
            )
        object.__setattr__(self, "_p1", p1)
        object.__setattr__(self, "_p2", p2)
        object.__setattr__(self, "_p3", p3)
        object.__setattr__(self, "_g1", (self.m1_kg * self.lc1_m + m2e * self.l1_m) * self.g_m_s2)
        object.__setattr__(self, "_g2", m2e * lc2e * self.g_m_s2)

    # ------------------------------------------------------------------ parameters

    def as_record(self) -> dict[str, float]:
        """The parameters by field name, as a run's record keeps them (run.mcap, sweeps)."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.init}

    @classmethod
    def from_record(cls, record: Mapping[str, Any]) -> ArmParams:
        """The arm of a record :meth:`as_record` wrote (fields it lacks: their defaults);
        TypeError, ValueError or ConfigError for one that holds no valid arm."""
        names = [f.name for f in dataclasses.fields(cls) if f.init]
        return cls(**{k: float(record[k]) for k in names if k in record})

    @classmethod
    def rod(cls) -> ArmParams:
        """Preset ROD (default): Table 2 read as two uniform rods (lc = l/2, Ic = m·l²/12)."""
        return ROD

    @classmethod
    def point_masses(cls) -> ArmParams:
        """Preset PM: point masses at the link tips ([P] Eqs. 3, 5)."""
        return PM

    @classmethod
    def com(cls) -> ArmParams:
        """Preset COM: Table 2's I1, I2 read as inertias about the centres of mass."""
        return COM

    def effective_link2(self) -> tuple[float, float, float]:
        """Link 2 with the tip payload folded in: (mass kg, COM distance m, inertia kg·m²).

        The combined centre of mass is the mass-weighted mean of the link's COM and the tip;
        the inertia about it follows from the parallel-axis theorem applied to both bodies.
        """
        mp = self.payload_kg
        m2 = self.m2_kg
        m2e = m2 + mp
        if m2e == 0.0:
            return 0.0, 0.0, self.ic2_kgm2
        lc2e = (m2 * self.lc2_m + mp * self.l2_m) / m2e
        ic2e = self.ic2_kgm2 + m2 * (self.lc2_m - lc2e) ** 2 + mp * (self.l2_m - lc2e) ** 2
        return m2e, lc2e, ic2e

    @property
    def p1(self) -> float:
        """Ic1 + Ic2 + m1·lc1² + m2·(l1² + lc2²), kg·m² (payload folded in)."""
        return self._p1

    @property
    def p2(self) -> float:
        """m2·l1·lc2, kg·m² (payload folded in)."""
        return self._p2

    @property
    def p3(self) -> float:
        """Ic2 + m2·lc2², kg·m² (payload folded in)."""
        return self._p3

    @property
    def gravity_coefficients_nm(self) -> tuple[float, float]:
        """((m1·lc1 + m2·l1)·g0, m2·lc2·g0) in N·m (payload folded in)."""
        return self._g1, self._g2

    @property
    def reach_m(self) -> tuple[float, float]:
        """Inner and outer radius of the workspace annulus, (|l1 − l2|, l1 + l2)."""
        return abs(self.l1_m - self.l2_m), self.l1_m + self.l2_m

    def scaled(self, factor: float) -> ArmParams:
        """These parameters with every mass and inertia multiplied by ``factor``.

        Scaled: m1, m2, Ic1, Ic2 and the payload. Not scaled: lengths, COM distances and g.
        So p1, p2, p3 and both gravity coefficients scale by exactly ``factor``, and M, C, g
        do too. A model error δ_m is ``scaled(1 − δ_m)``. Friction is not scaled.
        """
        if not math.isfinite(factor) or factor <= 0.0:
            raise ConfigError(f"model scale factor must be finite and > 0, got {factor!r}")
        return dataclasses.replace(
            self,
            m1_kg=self.m1_kg * factor,
            m2_kg=self.m2_kg * factor,
            ic1_kgm2=self.ic1_kgm2 * factor,
            ic2_kgm2=self.ic2_kgm2 * factor,
            payload_kg=self.payload_kg * factor,
        )

    def with_payload(self, payload_kg: float) -> ArmParams:
        """These parameters with a different tip payload."""
        return dataclasses.replace(self, payload_kg=payload_kg)

    # ------------------------------------------------------------------ dynamics (one state)

    def mass_matrix(self, q: npt.ArrayLike) -> FloatArray:
        """M(q), shape (2, 2), kg·m²."""
        _, q2 = _as_state(q, "q")
        b = self._p2 * math.cos(q2)
        m12 = self._p3 + b
        return np.array([[self._p1 + 2.0 * b, m12], [m12, self._p3]])

    def coriolis_matrix(self, q: npt.ArrayLike, dq: npt.ArrayLike) -> FloatArray:
        """C(q, q̇) = p2·sin q2·[[−q̇2, −(q̇1 + q̇2)], [q̇1, 0]], shape (2, 2), kg·m²/s."""
        _, q2 = _as_state(q, "q")
        dq1, dq2 = _as_state(dq, "dq")
        h = self._p2 * math.sin(q2)
        return np.array([[-h * dq2, -h * (dq1 + dq2)], [h * dq1, 0.0]])

    def gravity(self, q: npt.ArrayLike) -> FloatArray:
        """g(q), shape (2,), N·m."""
        q1, q2 = _as_state(q, "q")
        c12 = self._g2 * math.cos(q1 + q2)
        return np.array([self._g1 * math.cos(q1) + c12, c12])

    def inverse_dynamics_floats(
        self, q1: float, q2: float, dq1: float, dq2: float, ddq1: float, ddq2: float
    ) -> tuple[float, float]:
        """Float fast path of :meth:`inverse_dynamics`: returns (τ1, τ2) in N·m."""
        c2 = math.cos(q2)
        h = self._p2 * math.sin(q2)
        b = self._p2 * c2
        m12 = self._p3 + b
        gc12 = self._g2 * math.cos(q1 + q2)
        tau1 = (
            (self._p1 + 2.0 * b) * ddq1
            + m12 * ddq2
            - h * (2.0 * dq1 + dq2) * dq2
            + self._g1 * math.cos(q1)
            + gc12
        )
        tau2 = m12 * ddq1 + self._p3 * ddq2 + h * dq1 * dq1 + gc12
        return tau1, tau2

    def inverse_dynamics(
        self, q: npt.ArrayLike, dq: npt.ArrayLike, ddq: npt.ArrayLike
    ) -> FloatArray:
        """τ = M(q)q̈ + C(q, q̇)q̇ + g(q), shape (2,), N·m."""
        q1, q2 = _as_state(q, "q")
        dq1, dq2 = _as_state(dq, "dq")
        a1, a2 = _as_state(ddq, "ddq")
        t1, t2 = self.inverse_dynamics_floats(q1, q2, dq1, dq2, a1, a2)
        return np.array([t1, t2])

    def forward_dynamics_floats(
        self, q1: float, q2: float, dq1: float, dq2: float, tau1: float, tau2: float
    ) -> tuple[float, float]:
        """Float fast path of :meth:`forward_dynamics`: returns (q̈1, q̈2) in rad/s²."""
        c2 = math.cos(q2)
        h = self._p2 * math.sin(q2)
        b = self._p2 * c2
        m11 = self._p1 + 2.0 * b
        m12 = self._p3 + b
        m22 = self._p3
        gc12 = self._g2 * math.cos(q1 + q2)
        r1 = tau1 + h * (2.0 * dq1 + dq2) * dq2 - self._g1 * math.cos(q1) - gc12
        r2 = tau2 - h * dq1 * dq1 - gc12
        det = m11 * m22 - m12 * m12
        return (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det

    def forward_dynamics(
        self, q: npt.ArrayLike, dq: npt.ArrayLike, tau: npt.ArrayLike
    ) -> FloatArray:
        """q̈ = M(q)⁻¹(τ − C(q, q̇)q̇ − g(q)), shape (2,), rad/s²."""
        q1, q2 = _as_state(q, "q")
        dq1, dq2 = _as_state(dq, "dq")
        t1, t2 = _as_state(tau, "tau")
        a1, a2 = self.forward_dynamics_floats(q1, q2, dq1, dq2, t1, t2)
        return np.array([a1, a2])

    # ------------------------------------------------------------------ kinematics (..., 2)

    def forward_kinematics(self, q: npt.ArrayLike) -> FloatArray:
        """Tip position p = [l1·c1 + l2·c12, l1·s1 + l2·s12], m; q of shape (..., 2)."""
        qa = np.asarray(q, dtype=np.float64)
        q1 = qa[..., 0]
        q12 = q1 + qa[..., 1]
        out = np.empty(qa.shape, dtype=np.float64)
        out[..., 0] = self.l1_m * np.cos(q1) + self.l2_m * np.cos(q12)
        out[..., 1] = self.l1_m * np.sin(q1) + self.l2_m * np.sin(q12)
        return out

    def jacobian(self, q: npt.ArrayLike) -> FloatArray:
        """J(q) = ∂p/∂q, shape (..., 2, 2), m/rad; det J = l1·l2·sin q2."""
        qa = np.asarray(q, dtype=np.float64)
        q1 = qa[..., 0]
        q12 = q1 + qa[..., 1]
        a_s12 = self.l2_m * np.sin(q12)
        a_c12 = self.l2_m * np.cos(q12)
        out = np.empty(qa.shape + (2,), dtype=np.float64)
        out[..., 0, 0] = -self.l1_m * np.sin(q1) - a_s12
        out[..., 0, 1] = -a_s12
        out[..., 1, 0] = self.l1_m * np.cos(q1) + a_c12
        out[..., 1, 1] = a_c12
        return out

    def jacobian_dot(self, q: npt.ArrayLike, dq: npt.ArrayLike) -> FloatArray:
        """J̇(q, q̇) = dJ/dt along q̇, shape (..., 2, 2), m/(rad·s)."""
        qa = np.asarray(q, dtype=np.float64)
        dqa = np.asarray(dq, dtype=np.float64)
        q1 = qa[..., 0]
        q12 = q1 + qa[..., 1]
        w1 = dqa[..., 0]
        w12 = w1 + dqa[..., 1]
        c1w = self.l1_m * np.cos(q1) * w1
        s1w = self.l1_m * np.sin(q1) * w1
        c12w = self.l2_m * np.cos(q12) * w12
        s12w = self.l2_m * np.sin(q12) * w12
        out = np.empty(np.broadcast_shapes(qa.shape, dqa.shape) + (2,), dtype=np.float64)
        out[..., 0, 0] = -c1w - c12w
        out[..., 0, 1] = -c12w
        out[..., 1, 0] = -s1w - s12w
        out[..., 1, 1] = -s12w
        return out

    def is_reachable(
        self, p: npt.ArrayLike, margin_m: float = IK_BOUNDARY_MARGIN_M
    ) -> npt.NDArray[np.bool_]:
        """Whether each point of p, shape (..., 2), lies inside the annulus shrunk by margin.

        Reachable means |l1 − l2| + margin ≤ r ≤ l1 + l2 − margin (r = ‖p‖), with NaN
        points unreachable.
        """
        pa = np.asarray(p, dtype=np.float64)
        r = np.hypot(pa[..., 0], pa[..., 1])
        r_in, r_out = self.reach_m
        result: npt.NDArray[np.bool_] = (r >= r_in + margin_m) & (r <= r_out - margin_m)
        return result

    def inverse_kinematics(
        self, p: npt.ArrayLike, elbow: int = 1, margin_m: float = IK_BOUNDARY_MARGIN_M
    ) -> FloatArray:
        """Joint angles reaching tip position(s) p, shape (..., 2), on one elbow branch.

        ``elbow=+1`` gives q2 ∈ [0, π] (q2 ≥ 0), ``elbow=-1`` gives q2 ∈ [−π, 0]; q1 is
        wrapped into [−π, π). Points outside the workspace annulus, or within ``margin_m`` of
        either boundary circle (where J is singular, see ``IK_BOUNDARY_MARGIN_M``), raise
        TrajectoryError naming the first such point.
        """
        if elbow not in (1, -1):
            raise ConfigError(f"elbow must be +1 or -1, got {elbow!r}")
        pa = np.asarray(p, dtype=np.float64)
        if pa.shape[-1:] != (2,):
            raise ValueError(f"p must have shape (..., 2), got {pa.shape}")
        ok = self.is_reachable(pa, margin_m)
        if not np.all(ok):
            bad = np.argwhere(~ok)[0]
            bx, by = (float(v) for v in pa[tuple(bad)])
            r_in, r_out = self.reach_m
            raise TrajectoryError(
                f"point ({bx:.6g}, {by:.6g}) m is unreachable: r = {math.hypot(bx, by):.6g} m is "
                f"outside the workspace {r_in + margin_m:.6g} m <= r <= {r_out - margin_m:.6g} m"
            )
        x = pa[..., 0]
        y = pa[..., 1]
        l1, l2 = self.l1_m, self.l2_m
        c2 = np.clip((x * x + y * y - l1 * l1 - l2 * l2) / (2.0 * l1 * l2), -1.0, 1.0)
        q2 = elbow * np.arccos(c2)
        q1 = np.arctan2(y, x) - np.arctan2(l2 * np.sin(q2), l1 + l2 * c2)
        q1 = (q1 + math.pi) % (2.0 * math.pi) - math.pi
        out = np.empty(pa.shape, dtype=np.float64)
        out[..., 0] = q1
        out[..., 1] = q2
        return out


def _uniform_rods(m1: float, m2: float, l1: float, l2: float) -> ArmParams:
    return ArmParams(
        m1_kg=m1,
        m2_kg=m2,
        l1_m=l1,
        l2_m=l2,
        lc1_m=l1 / 2.0,
        lc2_m=l2 / 2.0,
        ic1_kgm2=m1 * l1 * l1 / 12.0,
        ic2_kgm2=m2 * l2 * l2 / 12.0,
    )


# Table 2 of [P]: m1 = 15 kg, m2 = 6 kg, l1 = l2 = 1 m, I1 = 5, I2 = 2 kg·m².
ROD = _uniform_rods(15.0, 6.0, 1.0, 1.0)
"""Default plant: p1, p2, p3 = 13, 3, 2 kg·m²; gravity coefficients 132.4, 29.4 N·m."""

PM = ArmParams(
    m1_kg=15.0, m2_kg=6.0, l1_m=1.0, l2_m=1.0, lc1_m=1.0, lc2_m=1.0, ic1_kgm2=0.0, ic2_kgm2=0.0
)
"""Point masses at the tips: p1, p2, p3 = 27, 6, 6 kg·m²; gravity 206.0, 58.9 N·m."""

COM = ArmParams(
    m1_kg=15.0, m2_kg=6.0, l1_m=1.0, l2_m=1.0, lc1_m=0.5, lc2_m=0.5, ic1_kgm2=5.0, ic2_kgm2=2.0
)
"""Table 2's I about the COM: p1, p2, p3 = 18.25, 3, 3.5 kg·m²; gravity 132.4, 29.4 N·m."""

ARM_PRESETS: dict[str, ArmParams] = {"rod": ROD, "pm": PM, "com": COM}
DEFAULT_ARM_PRESET = "rod"


def arm_preset(name: str) -> ArmParams:
    """The preset called ``name`` (case-insensitive), or ConfigError listing the valid ones."""
    try:
        return ARM_PRESETS[name.lower()]
    except KeyError:
        known = ", ".join(ARM_PRESETS)
        raise ConfigError(f"unknown arm preset {name!r}; known presets: {known}") from None
