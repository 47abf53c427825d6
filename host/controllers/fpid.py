"""Fractional-order PID of ref. [49] (spec §9.2), registry name ``fpid``.

Per joint, PI^λD^μ with no model (model-free: no gravity compensation, no feedforward):

    τ_i = −(k_p,i·e_i + k_i,i·I^λ_i e_i + k_d,i·D^μ_i e_i),   e = q − q_d,

with the fractional operators of :mod:`host.controllers.fractional`: Grünwald–Letnikov with
a short-memory window of L samples (default, L = 2000 = 2 s at 1 ms) or Oustaloup's
approximation (``method="oustaloup"``, N = 5 on [1e-3, 1e3] rad/s, Tustin at dt). Both see
zero history before the first cycle, so an initial error e(0) acts as a step: the first
D^μ term is k_d·e(0)·dt^(−μ) (the first torque is −872 N·m on joint 1 for e(0) = 0.05 rad
at the paper gains, dt = 1 ms; it decays like t^(−μ)).

Units: k_p in N·m/rad, k_i in N·m/(rad·s^λ), k_d in N·m·s^μ/rad (the field names carry the
integer-order units, which they become at λ = μ = 1).

With the short memory, I^λ of a constant error saturates after L samples at
e·(L·dt)^λ/Γ(1+λ) (about 1.97·e for λ = 0.946), so the "integral" does not remove a
steady-state error: against gravity the arm settles where the static balance
k_p·e + k_i·I^λe + k_d·D^μe ≈ −g(q) holds (GL's D^μ of a constant does not vanish either):
about (−0.205, −0.015) rad holding (0.2, 1.4) rad on ROD. Spec §9.2's [PROTO] found the
paper's gains stable on ROD, with errors of tenths of a metre.

[49]'s fuzzy layer cannot be recovered from [P]; Table 4's five numbers per link match a
PI^λD^μ law, which is what this is (spec INTERP-8). The Das et al. FO-fuzzy PID option of the
spec is not implemented.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np

from host.arm.model import ArmParams, FloatArray
from host.controllers.base import JointState, Reference
from host.controllers.fractional import (
    DEFAULT_MEMORY_SAMPLES,
    FractionalOperator,
    GrunwaldLetnikov,
    Oustaloup,
)
from host.errors import ConfigError

__all__ = ["FpidConfig", "FractionalPid", "PRESETS", "DEFAULT_PRESET", "FractionalMethod"]

FractionalMethod = Literal["gl", "oustaloup"]


def _pair(key: str, value: object, *, lo: float, hi: float, lo_open: bool) -> tuple[float, float]:
    a = np.asarray(value, dtype=np.float64)
    if a.shape == ():
        a = np.array([a, a])
    if a.shape != (2,):
        raise ConfigError(f"fpid: {key} must be a scalar or a pair, got shape {a.shape}")
    out = (float(a[0]), float(a[1]))
    for v in out:
        ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and v < hi
        if not ok:
            bound = f"{'>' if lo_open else '>='} {lo:g}" + (
                f" and < {hi:g}" if hi < math.inf else ""
            )
            raise ConfigError(f"fpid: {key} must be finite and {bound}, got {value!r}")
    return out


@dataclass(frozen=True, slots=True)
class FpidConfig:
    """Per-joint PI^λD^μ gains and orders (scalars or pairs), and the operator settings.

    kp ≥ 0, ki ≥ 0, kd ≥ 0 (units in the module docstring); 0 < λ_I, μ_D < 2 (Oustaloup is
    an approximation meant for orders up to 1). ``memory_samples`` is the GL window L;
    ``oustaloup_n`` and the band apply only to ``method="oustaloup"``.
    """

    kp_nm_per_rad: tuple[float, float]
    ki_nm_per_rad_s: tuple[float, float]
    kd_nm_s_per_rad: tuple[float, float]
    integral_order: tuple[float, float]
    derivative_order: tuple[float, float]
    method: FractionalMethod = "gl"
    memory_samples: int = DEFAULT_MEMORY_SAMPLES
    oustaloup_n: int = 5
    omega_b_rad_s: float = 1e-3
    omega_h_rad_s: float = 1e3

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        inf = math.inf
        for key in ("kp_nm_per_rad", "ki_nm_per_rad_s", "kd_nm_s_per_rad"):
            set_(self, key, _pair(key, getattr(self, key), lo=0.0, hi=inf, lo_open=False))
        for key in ("integral_order", "derivative_order"):
            set_(self, key, _pair(key, getattr(self, key), lo=0.0, hi=2.0, lo_open=True))
        if self.method not in ("gl", "oustaloup"):
            raise ConfigError(f"fpid: method must be 'gl' or 'oustaloup', got {self.method!r}")
        for key, least in (("memory_samples", 1), ("oustaloup_n", 0)):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < least:
                raise ConfigError(f"fpid: {key} must be an integer >= {least}, got {v!r}")
        wb, wh = self.omega_b_rad_s, self.omega_h_rad_s
        if not (math.isfinite(wb) and math.isfinite(wh) and 0.0 < wb < wh):
            raise ConfigError(f"fpid: need 0 < omega_b_rad_s < omega_h_rad_s, got {wb!r}, {wh!r}")

    def orders(self) -> FloatArray:
        """The operator bank's orders: [[−λ1, μ1], [−λ2, μ2]] (row = joint)."""
        lam, mu = self.integral_order, self.derivative_order
        return np.array([[-lam[0], mu[0]], [-lam[1], mu[1]]])

    def make_operators(self) -> FractionalOperator:
        """A fresh bank computing [[I^λ1 e1, D^μ1 e1], [I^λ2 e2, D^μ2 e2]]."""
        if self.method == "oustaloup":
            return Oustaloup(
                self.orders(), self.oustaloup_n, self.omega_b_rad_s, self.omega_h_rad_s
            )
        return GrunwaldLetnikov(self.orders(), self.memory_samples)


PRESETS: dict[str, FpidConfig] = {
    # [P] Table 4 (from [49]): link 1 then link 2.
    "paper": FpidConfig(
        kp_nm_per_rad=(195.387, 190.113),
        ki_nm_per_rad_s=(25.11, 3.867),
        kd_nm_s_per_rad=(897.191, 549.105),
        integral_order=(0.946, 0.972),
        derivative_order=(0.428, 0.556),
    ),
    # `tuned`: chosen by scripts/tune.py (docs/tuning.md): the same 4 x 4 grid and selection
    # rule for every controller, on case 1, a2, model error 0.1, through the bench.
    # Table 4 with kp and kd x4 (the edge of the grid; ki, lambda, mu as Table 4).
    "tuned": FpidConfig(
        kp_nm_per_rad=(781.548, 760.452),
        ki_nm_per_rad_s=(25.11, 3.867),
        kd_nm_s_per_rad=(3588.76, 2196.42),
        integral_order=(0.946, 0.972),
        derivative_order=(0.428, 0.556),
    ),
}
DEFAULT_PRESET = "paper"


class FractionalPid:
    """PI^λD^μ per joint; see the module docstring. ``model`` is kept but never used."""

    __slots__ = ("config", "model", "_ops", "_kp", "_ki", "_kd", "_e", "_y")

    name: ClassVar[str] = "fpid"

    def __init__(self, config: FpidConfig, model: ArmParams) -> None:
        self.config = config
        self.model = model
        self._ops = config.make_operators()
        self._kp = config.kp_nm_per_rad
        self._ki = config.ki_nm_per_rad_s
        self._kd = config.kd_nm_s_per_rad
        self._e: FloatArray = np.zeros(2)
        self._y: FloatArray = np.zeros((2, 2))

    def reset(self) -> None:
        self._ops.reset()
        self._e = np.zeros(2)
        self._y = np.zeros((2, 2))

    def step(self, ref: Reference, meas: JointState, dt: float) -> FloatArray:
        e = meas.q - ref.q
        y = self._ops.step(e, dt)
        self._e = e
        self._y = y
        (i1, d1), (i2, d2) = y.tolist()
        e1, e2 = e.tolist()
        kp, ki, kd = self._kp, self._ki, self._kd
        return np.array(
            [
                -(kp[0] * e1 + ki[0] * i1 + kd[0] * d1),
                -(kp[1] * e2 + ki[1] * i2 + kd[1] * d2),
            ]
        )

    def diagnostics(self) -> dict[str, float | np.ndarray]:
        """Last step's e (rad), I^λe (rad·s^λ) and D^μe (rad/s^μ), per joint; do not modify."""
        y = self._y
        return {"e": self._e, "integral": y[:, 0], "derivative": y[:, 1]}
