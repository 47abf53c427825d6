"""Computed-torque PD(+I) controller, registry name ``ctpd``.

    τ = M̂(q)·(q̈_d − K_d·ė − K_p·e − K_i·∫e dt) + Ĉ(q, q̇)·q̇ + ĝ(q),   e = q − q_d,

with M̂, Ĉ, ĝ from the host's :class:`~host.arm.model.ArmParams` (which may be deliberately
wrong, e.g. ``ROD.scaled(0.9)``). With an exact model and continuous time the error obeys
ë + K_d·ė + K_p·e + K_i·∫e = 0 on each joint, stable iff K_d·K_p > K_i (Routh).

The integral is a rectangle rule, ∫e += e·dt each step, clamped per joint to
±``integral_limit_rad_s`` (rad·s) as anti-windup.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from host.arm.model import ArmParams, FloatArray
from host.controllers.base import JointState, Reference
from host.errors import ConfigError

__all__ = ["ComputedTorqueConfig", "ComputedTorque", "PRESETS", "DEFAULT_PRESET"]


@dataclass(frozen=True, slots=True)
class ComputedTorqueConfig:
    """Gains of the computed-torque law, the same on both joints.

    kp_per_s2 = ω_n², kd_per_s = 2ζω_n for the PD part; ki_per_s3 ≥ 0 is the integral gain
    (0 disables the integrator); integral_limit_rad_s bounds |∫e dt| per joint, in rad·s.
    """

    kp_per_s2: float
    kd_per_s: float
    ki_per_s3: float = 0.0
    integral_limit_rad_s: float = 0.0

    def __post_init__(self) -> None:
        for key in ("kp_per_s2", "kd_per_s", "ki_per_s3", "integral_limit_rad_s"):
            value = getattr(self, key)
            if not math.isfinite(value) or value < 0.0:
                raise ConfigError(f"ctpd: {key} must be finite and >= 0, got {value!r}")
        if self.kp_per_s2 <= 0.0 or self.kd_per_s <= 0.0:
            raise ConfigError("ctpd: kp_per_s2 and kd_per_s must be > 0")
        if self.ki_per_s3 >= self.kp_per_s2 * self.kd_per_s:
            raise ConfigError(
                f"ctpd: ki_per_s3 = {self.ki_per_s3} makes the error dynamics unstable; it must "
                f"be below kp_per_s2·kd_per_s = {self.kp_per_s2 * self.kd_per_s}"
            )

    @classmethod
    def critically_damped(
        cls, omega_n_rad_s: float, integral_limit_rad_s: float
    ) -> ComputedTorqueConfig:
        """kp = ω², kd = 2ω (ζ = 1), ki = ω³/8 (Routh margin kp·kd/ki = 16)."""
        w = omega_n_rad_s
        return cls(
            kp_per_s2=w * w,
            kd_per_s=2.0 * w,
            ki_per_s3=w**3 / 8.0,
            integral_limit_rad_s=integral_limit_rad_s,
        )


PRESETS: dict[str, ComputedTorqueConfig] = {
    # ω_n = 20 rad/s: kp = 400, kd = 40, ki = ω³/8 = 1000. The characteristic polynomial
    # s³ + 40s² + 400s + 1000 has real roots −26.2, −10.0, −3.8 rad/s (no oscillatory mode,
    # Routh margin kp·kd/ki = 16). The slow integral pole (≈ 0.26 s) removes the steady error
    # left by unmodelled Coulomb friction (~1 N·m, ~1 rad/s² through M⁻¹) and by model
    # mismatch: in a 1 kHz RK4 check (circle, δ_m = 0.3, F_c = 1 N·m, d = 2.285·sin πt) it cut
    # the 8–10 s max Cartesian error from 15 mm (ki = 0) to 6 mm with |∫e| ≤ 0.005 rad·s, so
    # the clamp of 0.02 rad·s (≤ 20 rad/s² of integral action) leaves 4× headroom.
    "default": ComputedTorqueConfig.critically_damped(20.0, integral_limit_rad_s=0.02),
    # ω_n = 40 rad/s: kp = 1600, kd = 80, ki = 8000 (roots −52.4, −20, −7.6); the same shape at
    # twice the bandwidth; the clamp keeps the same 40 rad/s²-ish authority (8000 × 0.005).
    "stiff": ComputedTorqueConfig.critically_damped(40.0, integral_limit_rad_s=0.005),
    # `tuned`: chosen by scripts/tune.py (docs/tuning.md): the same 4 x 4 grid and selection
    # rule for every controller, on case 1, a2, model error 0.1, through the bench.
    "tuned": ComputedTorqueConfig(400.0, 40.0, 2000.0, integral_limit_rad_s=0.02),
}
DEFAULT_PRESET = "default"


class ComputedTorque:
    """Computed-torque PD(+I) controller; see the module docstring for the law."""

    __slots__ = ("config", "model", "_i1", "_i2")

    name: ClassVar[str] = "ctpd"

    def __init__(self, config: ComputedTorqueConfig, model: ArmParams) -> None:
        self.config = config
        self.model = model
        self._i1 = 0.0
        self._i2 = 0.0

    @property
    def integral_rad_s(self) -> tuple[float, float]:
        """Current ∫e dt per joint, rad·s."""
        return self._i1, self._i2

    def reset(self) -> None:
        self._i1 = 0.0
        self._i2 = 0.0

    def step(self, ref: Reference, meas: JointState, dt: float) -> FloatArray:
        cfg = self.config
        q1, q2 = meas.q.tolist()
        dq1, dq2 = meas.dq.tolist()
        r1, r2 = ref.q.tolist()
        dr1, dr2 = ref.dq.tolist()
        a1, a2 = ref.ddq.tolist()
        e1 = q1 - r1
        e2 = q2 - r2
        de1 = dq1 - dr1
        de2 = dq2 - dr2
        ki = cfg.ki_per_s3
        if ki > 0.0:
            lim = cfg.integral_limit_rad_s
            self._i1 = min(lim, max(-lim, self._i1 + e1 * dt))
            self._i2 = min(lim, max(-lim, self._i2 + e2 * dt))
        kp = cfg.kp_per_s2
        kd = cfg.kd_per_s
        v1 = a1 - kd * de1 - kp * e1 - ki * self._i1
        v2 = a2 - kd * de2 - kp * e2 - ki * self._i2
        t1, t2 = self.model.inverse_dynamics_floats(q1, q2, dq1, dq2, v1, v2)
        return np.array([t1, t2])
