"""Norm-normalised sign SMC of ref. [51] (spec §9.3), registry name ``nns-smc``.

The acceleration-level law of spec §5.1 with the norm-normalised switching term

    u_r = k_μ·⌊s⌉,   ⌊s⌉ = s / max(‖s‖₂, 1e-9)   (so ⌊0⌉ = 0),

and no low-pass filter. With an exact model and no disturbance the loop is
ṡ = −K_v∘s − k_μ·s/‖s‖. With K_v = k_v·I the direction of s is preserved and ‖s‖ obeys
d‖s‖/dt = −k_v·‖s‖ − k_μ, so *both* components reach zero together at
T = ln(1 + k_v·‖s(0)‖/k_μ)/k_v ≤ ‖s(0)‖/k_μ (the time-synchronised property; with a
disturbance w, ‖s‖ still reaches 0 by ‖s(0)‖/(k_μ − sup‖w‖)). At a sample time dt the norm
then chatters in a band of about k_μ·dt.

k_μ is a scalar on purpose: a per-joint k_μ (or unequal k_v) would rotate s and break the
synchronisation that defines this law. The definition is reconstructed from [51]'s title and
abstract (spec §9.3), not from the paper itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Real
from typing import ClassVar

import numpy as np

from host.arm.model import ArmParams, FloatArray
from host.controllers.base import JointState, Reference
from host.controllers.sliding import acceleration_law, as_array, gain_pair, sliding_variable
from host.errors import ConfigError

__all__ = ["NnsSmcConfig", "NormNormalisedSmc", "PRESETS", "DEFAULT_PRESET", "NORM_FLOOR"]

NORM_FLOOR = 1e-9
"""‖s‖ below this (rad/s) is treated as this, so ⌊s⌉ → 0 continuously as s → 0."""


@dataclass(frozen=True, slots=True)
class NnsSmcConfig:
    """Λ > 0 and k_v ≥ 0 per joint in s⁻¹ (scalar or pair), k_μ ≥ 0 in rad/s² (scalar)."""

    lambda_per_s: tuple[float, float]
    kv_per_s: tuple[float, float]
    k_mu_rad_s2: float

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "lambda_per_s", gain_pair("nns-smc", "lambda_per_s", self.lambda_per_s))
        set_(self, "kv_per_s", gain_pair("nns-smc", "kv_per_s", self.kv_per_s, allow_zero=True))
        k = self.k_mu_rad_s2
        if isinstance(k, bool) or not isinstance(k, Real) or not math.isfinite(k) or k < 0.0:
            raise ConfigError(f"nns-smc: k_mu_rad_s2 must be a finite scalar >= 0, got {k!r}")
        set_(self, "k_mu_rad_s2", float(k))


PRESETS: dict[str, NnsSmcConfig] = {
    # [P] Table 3 read as spec §8: Λ = 0.9, k_v = 1.67 s⁻¹, k_μ = 5 rad/s².
    "paper": NnsSmcConfig(lambda_per_s=(0.9, 0.9), kv_per_s=(1.67, 1.67), k_mu_rad_s2=5.0),
    # `tuned`: chosen by scripts/tune.py (docs/tuning.md): the same 4 x 4 grid and selection
    # rule for every controller, on case 1, a2, model error 0.1, through the bench.
    # No grid point met the torque-variation budget; this is the smoothest one.
    "tuned": NnsSmcConfig(lambda_per_s=(10.0, 10.0), kv_per_s=(5.0, 5.0), k_mu_rad_s2=5.0),
}
DEFAULT_PRESET = "paper"


class NormNormalisedSmc:
    """Norm-normalised sign SMC; see the module docstring for the law."""

    __slots__ = ("config", "model", "_lam", "_kv", "_kmu", "_s", "_u_r")

    name: ClassVar[str] = "nns-smc"

    def __init__(self, config: NnsSmcConfig, model: ArmParams) -> None:
        self.config = config
        self.model = model
        self._lam = as_array(config.lambda_per_s)
        self._kv = as_array(config.kv_per_s)
        self._kmu = config.k_mu_rad_s2
        self._s: FloatArray = np.zeros(2)
        self._u_r: FloatArray = np.zeros(2)

    def reset(self) -> None:
        self._s = np.zeros(2)
        self._u_r = np.zeros(2)

    def step(self, ref: Reference, meas: JointState, dt: float) -> FloatArray:
        _, de, s = sliding_variable(ref, meas, self._lam)
        s1, s2 = s.tolist()
        # max(norm, floor) keeps a NaN norm NaN (max returns its first argument on NaN).
        u_r = (self._kmu / max(math.hypot(s1, s2), NORM_FLOOR)) * s
        self._s = s
        self._u_r = u_r
        return acceleration_law(self.model, ref, meas, self._lam, de, self._kv, s, u_r)

    def diagnostics(self) -> dict[str, float | np.ndarray]:
        """Last step's s (rad/s), ‖s‖ (rad/s) and u_r (rad/s²); do not modify the arrays."""
        s1, s2 = self._s.tolist()
        return {"s": self._s, "s_norm": math.hypot(s1, s2), "u_r": self._u_r}
