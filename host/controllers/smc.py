"""Conventional sliding-mode baselines (spec §9.1), registry names ``smc`` and ``smc-sat``.

Both use the acceleration-level law of spec §5.1
(:func:`~host.controllers.sliding.acceleration_law`),

    τ = M̂(q)[q̈_d − Λ∘ė − K_v∘s − u_r] + Ĉ(q, q̇)q̇ + ĝ(q),   s = ė + Λ∘e,

with no low-pass filter Q(s) on u_r (spec §4.1: the filter alone cuts torque total variation
~33×, so the conventional baseline must run without it):

- ``smc``: u_r = k_μ∘sgn(s), no boundary layer. With an exact model the loop is
  ṡ_i = −k_v,i·s_i − k_μ,i·sgn(s_i) per joint, so |s_i| = (|s_i(0)| + k_μ/k_v)·e^(−k_v·t) − k_μ/k_v
  reaches 0 at T_i = ln(1 + k_v·|s_i(0)|/k_μ)/k_v ≤ |s_i(0)|/k_μ. At a sample time dt (torque
  held) it then chatters across s = 0 in a band of about k_μ·dt (5 mrad/s at the paper gains).
- ``smc-sat``: u_r = k_μ∘sat(s/ψ) with a fixed boundary layer ψ. Outside the layer it is the
  sgn law; inside it is linear, ṡ = −(k_v + k_μ/ψ)∘s. Spec §5.4: keep
  (k_v + k_μ/ψ)·dt ≲ 0.2 (see :attr:`SmcSatConfig.layer_gain_per_s`).

Units: Λ and k_v in s⁻¹, k_μ in rad/s² (it enters through M̂), ψ in rad/s (the units of s).

The ``paper`` presets read [P]'s Table 3 as spec §8 does (Λ = 0.9, k_v = 1.67, k_μ = 5). [P]
has no saturated SMC; the ``smc-sat`` preset's ψ = 0.05 rad/s is the spec's choice, the tuned
AT2FSMC's initial boundary layer ψ0 = a·k_μ/b = 0.25·5/25 (spec §8, B_ψ = 25·I), so that the
two differ only in the switching function.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import numpy.typing as npt

from host.arm.model import ArmParams, FloatArray
from host.controllers.base import JointState, Reference
from host.controllers.sliding import acceleration_law, as_array, gain_pair, sat, sliding_variable

__all__ = [
    "SmcConfig",
    "SmcSatConfig",
    "ConventionalSmc",
    "SaturatedSmc",
    "PRESETS",
    "SAT_PRESETS",
    "DEFAULT_PRESET",
]


@dataclass(frozen=True, slots=True)
class SmcConfig:
    """Gains of the sgn-SMC, per joint: Λ > 0 and k_v ≥ 0 in s⁻¹, k_μ ≥ 0 in rad/s².

    Each field also accepts a scalar (the same on both joints) or any length-2 sequence; it
    is stored as a tuple of floats.
    """

    lambda_per_s: tuple[float, float]
    kv_per_s: tuple[float, float]
    k_mu_rad_s2: tuple[float, float]

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "lambda_per_s", gain_pair("smc", "lambda_per_s", self.lambda_per_s))
        set_(self, "kv_per_s", gain_pair("smc", "kv_per_s", self.kv_per_s, allow_zero=True))
        set_(
            self,
            "k_mu_rad_s2",
            gain_pair("smc", "k_mu_rad_s2", self.k_mu_rad_s2, allow_zero=True),
        )


@dataclass(frozen=True, slots=True)
class SmcSatConfig:
    """Gains of the fixed-boundary-layer SMC: those of :class:`SmcConfig` plus ψ > 0 in rad/s."""

    lambda_per_s: tuple[float, float]
    kv_per_s: tuple[float, float]
    k_mu_rad_s2: tuple[float, float]
    psi_rad_s: tuple[float, float]

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "lambda_per_s", gain_pair("smc-sat", "lambda_per_s", self.lambda_per_s))
        set_(self, "kv_per_s", gain_pair("smc-sat", "kv_per_s", self.kv_per_s, allow_zero=True))
        set_(
            self,
            "k_mu_rad_s2",
            gain_pair("smc-sat", "k_mu_rad_s2", self.k_mu_rad_s2, allow_zero=True),
        )
        set_(self, "psi_rad_s", gain_pair("smc-sat", "psi_rad_s", self.psi_rad_s))

    @property
    def layer_gain_per_s(self) -> tuple[float, float]:
        """k_v + k_μ/ψ per joint, s⁻¹: the linear loop gain inside the layer (spec §5.4 wants
        it times dt ≲ 0.2; 101.67 s⁻¹ for the paper preset, 0.10 at dt = 1 ms)."""
        return (
            self.kv_per_s[0] + self.k_mu_rad_s2[0] / self.psi_rad_s[0],
            self.kv_per_s[1] + self.k_mu_rad_s2[1] / self.psi_rad_s[1],
        )


PRESETS: dict[str, SmcConfig] = {
    # [P] Table 3 read as spec §8: Λ = diag(0.9, 0.9), K_v = 1.67·I, k_μ = diag(5, 5).
    "paper": SmcConfig(lambda_per_s=(0.9, 0.9), kv_per_s=(1.67, 1.67), k_mu_rad_s2=(5.0, 5.0)),
    # `tuned`: chosen by scripts/tune.py (docs/tuning.md): the same 4 x 4 grid and selection
    # rule for every controller, on case 1, a2, model error 0.1, through the bench.
    # No grid point met the torque-variation budget; this is the smoothest one.
    "tuned": SmcConfig(lambda_per_s=(20.0, 20.0), kv_per_s=(5.0, 5.0), k_mu_rad_s2=(5.0, 5.0)),
}
SAT_PRESETS: dict[str, SmcSatConfig] = {
    # Table 3's gains; ψ = 0.05 rad/s is the spec's (tuned AT2FSMC ψ0), not [P]'s.
    "paper": SmcSatConfig(
        lambda_per_s=(0.9, 0.9),
        kv_per_s=(1.67, 1.67),
        k_mu_rad_s2=(5.0, 5.0),
        psi_rad_s=(0.05, 0.05),
    ),
    # `tuned`: chosen by scripts/tune.py (docs/tuning.md): the same 4 x 4 grid and selection
    # rule for every controller, on case 1, a2, model error 0.1, through the bench.
    # No grid point met the torque-variation budget; this is the smoothest one.
    "tuned": SmcSatConfig(
        lambda_per_s=(5.0, 5.0),
        kv_per_s=(5.0, 5.0),
        k_mu_rad_s2=(5.0, 5.0),
        psi_rad_s=(0.05, 0.05),
    ),
}
DEFAULT_PRESET = "paper"


class ConventionalSmc:
    """sgn-SMC, registry name ``smc``: u_r = k_μ∘sgn(s) in the §5.1 law (module docstring)."""

    __slots__ = ("config", "model", "_lam", "_kv", "_kmu", "_s", "_u_r")

    name: ClassVar[str] = "smc"

    def __init__(self, config: SmcConfig, model: ArmParams) -> None:
        self.config = config
        self.model = model
        self._lam = as_array(config.lambda_per_s)
        self._kv = as_array(config.kv_per_s)
        self._kmu = as_array(config.k_mu_rad_s2)
        self._s: FloatArray = np.zeros(2)
        self._u_r: FloatArray = np.zeros(2)

    def reset(self) -> None:
        self._s = np.zeros(2)
        self._u_r = np.zeros(2)

    def step(self, ref: Reference, meas: JointState, dt: float) -> FloatArray:
        _, de, s = sliding_variable(ref, meas, self._lam)
        u_r = self._kmu * np.sign(s)
        self._s = s
        self._u_r = u_r
        return acceleration_law(self.model, ref, meas, self._lam, de, self._kv, s, u_r)

    def diagnostics(self) -> dict[str, float | np.ndarray]:
        """Last step's s (rad/s) and u_r (rad/s²); fresh arrays each step, do not modify."""
        return {"s": self._s, "u_r": self._u_r}


class SaturatedSmc:
    """Fixed-boundary-layer SMC, registry name ``smc-sat``: u_r = k_μ∘sat(s/ψ)."""

    __slots__ = (
        "config",
        "model",
        "_lam",
        "_kv",
        "_kmu",
        "_psi",
        "_inv_psi",
        "_s",
        "_u_r",
        "_stepped",
    )

    name: ClassVar[str] = "smc-sat"

    def __init__(self, config: SmcSatConfig, model: ArmParams) -> None:
        self.config = config
        self.model = model
        self._lam = as_array(config.lambda_per_s)
        self._kv = as_array(config.kv_per_s)
        self._kmu = as_array(config.k_mu_rad_s2)
        self._psi = as_array(config.psi_rad_s)
        self._inv_psi = 1.0 / self._psi
        self._s: FloatArray = np.zeros(2)
        self._u_r: FloatArray = np.zeros(2)
        self._stepped = False

    @property
    def in_boundary_layer(self) -> npt.NDArray[np.bool_]:
        """Whether |s_i| ≤ ψ_i at the last step, bool (2,) (all False before the first step)."""
        if not self._stepped:
            return np.zeros(2, dtype=np.bool_)
        inside: npt.NDArray[np.bool_] = np.abs(self._s) <= self._psi
        return inside

    def reset(self) -> None:
        self._s = np.zeros(2)
        self._u_r = np.zeros(2)
        self._stepped = False

    def step(self, ref: Reference, meas: JointState, dt: float) -> FloatArray:
        _, de, s = sliding_variable(ref, meas, self._lam)
        u_r = self._kmu * sat(s * self._inv_psi)
        self._s = s
        self._u_r = u_r
        self._stepped = True
        return acceleration_law(self.model, ref, meas, self._lam, de, self._kv, s, u_r)

    def diagnostics(self) -> dict[str, float | np.ndarray]:
        """Last step's s (rad/s), u_r (rad/s²) and the (fixed) ψ (rad/s); do not modify."""
        return {"s": self._s, "u_r": self._u_r, "psi_rad_s": self._psi}
