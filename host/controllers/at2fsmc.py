"""AT2FSMC: adaptive interval type-2 fuzzy sliding mode control (controller-spec §4-8).

Per joint i, every cycle:

* sliding variable s = ė + Λe, and a filtered estimate of ṡ (§4.2):
  ṡ_f ← a_d·ṡ_f + (1 − a_d)·(s − s_prev)/dt, a_d = exp(−ω_d·dt);
* the IT2 fuzzy switching term γ_i = IT2FLS(sat(s/ψ), sat(ṡ_f/(β·ψ))) with Table 1's 25 rules
  and adaptive consequents q̂_i (§6), a "fuzzy sat(s/ψ)" of amplitude k_μ;
* the low-pass filter Q(s) = λ_f/(s + λ_f) on the robust term (§4.1, default placement),
  ZOH pole: ū ← α·ū + (1 − α)·u, α = exp(−λ_f·dt);
* the corrected Eq. 12 (§5.1): τ = M̂(q)[q̈_d − Λė − K_v s − ū_r] + Ĉ(q,q̇)q̇ + ĝ(q), with the
  host's own (possibly deliberately wrong) model; or the Slotine–Li torque-level law (§5.3);
* adaptation with dead zone and projection (§7.1): q̂̇ = η·s_Δ·ξ, s_Δ = s − ψ·sat(s/ψ),
  |q̂| ≤ q_max = 4·k_μ, forward Euler;
* the boundary layer (Eq. 20, §7.2): ψ̇ = a·K̄ − b·ψ with K̄ = max_j |q̂_ij|, ψ(0) = a·k_μ/b,
  forward Euler, ψ ≥ ψ_min = 5·k_μ·dt.

Options (config fields): ``reducer`` (eiasc, km, ekm, nie-tan), ``blur`` = 0 for the type-1
ablation, ``filter`` (robust, none, torque), ``law`` (acceleration, torque), ``adapt`` and
``adaptive_psi`` off for the "no adaptation" and "fixed ψ" ablations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from host.arm.model import ArmParams, FloatArray
from host.controllers.base import JointState, Reference
from host.controllers.fuzzy import (
    IT2FLS,
    InputPartition,
    blurred_triangle_sets,
    paper_rule_base,
)
from host.controllers.sliding import acceleration_law, torque_level_law
from host.errors import ConfigError

__all__ = ["AT2FSMCConfig", "AT2FSMC", "PRESETS"]

Pair = tuple[float, float]


@dataclass(frozen=True, slots=True)
class AT2FSMCConfig:
    lambda_per_s: Pair = (0.9, 0.9)
    kv_per_s: Pair = (1.67, 1.67)
    k_mu_rad_s2: Pair = (5.0, 5.0)
    eta: Pair = (0.004, 0.004)
    q_max_factor: float = 4.0
    a_psi: Pair = (0.25, 0.25)
    b_psi_per_s: Pair = (1.0, 1.0)
    lambda_f_rad_s: float = 50.0
    omega_d_rad_s: float = 30.0
    beta_per_s: float = 5.0
    blur: float = 0.2
    lower_height: float = 1.0
    reducer: str = "eiasc"
    filter: str = "robust"
    law: str = "acceleration"
    adapt: bool = True
    adaptive_psi: bool = True

    def __post_init__(self) -> None:
        for name in ("lambda_per_s", "kv_per_s", "k_mu_rad_s2", "a_psi", "b_psi_per_s"):
            value = getattr(self, name)
            if len(value) != 2 or not all(v > 0 and math.isfinite(v) for v in value):
                raise ConfigError(f"at2fsmc: {name} must be two positive numbers, got {value}")
        if len(self.eta) != 2 or not all(v >= 0 for v in self.eta):
            raise ConfigError(f"at2fsmc: eta must be two non-negative numbers, got {self.eta}")
        if not (0.0 <= self.blur < 1.0 and 0.0 < self.lower_height <= 1.0):
            raise ConfigError("at2fsmc: blur must be in [0, 1) and lower_height in (0, 1]")
        if self.filter not in ("robust", "none", "torque"):
            raise ConfigError(
                f"at2fsmc: filter must be robust, none or torque, got {self.filter!r}"
            )
        if self.law not in ("acceleration", "torque"):
            raise ConfigError(f"at2fsmc: law must be acceleration or torque, got {self.law!r}")
        if self.reducer not in ("eiasc", "km", "ekm", "nie-tan", "exhaustive"):
            raise ConfigError(f"at2fsmc: unknown type reducer {self.reducer!r}")
        for name in ("lambda_f_rad_s", "omega_d_rad_s", "beta_per_s", "q_max_factor"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"at2fsmc: {name} must be positive")


class AT2FSMC:
    """The controller; ``step`` runs the whole §4-7 pipeline once per control period.

    Per-joint arithmetic runs on Python floats, elementwise the same operations as numpy
    on (2,) arrays (so the same numbers); the fuzzy system, the adaptation and K̄ run in
    one compiled call for both joints (``IT2FLS.evaluate_adapt``) when the system is
    compiled (reducers eiasc and exhaustive), else on numpy (``compiled=False`` forces
    that: the reference the tests compare against).

    State: ``q_hat`` (2, 25) is the live consequent array, updated in place (copy it to
    keep a snapshot; assigning it copies the value in); ``psi``, ``s``, ``u_r`` and
    ``in_boundary_layer`` are fresh (2,) arrays on every read.
    """

    def __init__(self, config: AT2FSMCConfig, model: ArmParams, *, compiled: bool = True) -> None:
        self.config = config
        self.model = model
        partition = InputPartition(
            blurred_triangle_sets(blur=config.blur, lower_height=config.lower_height)
        )
        antecedents, self._labels = paper_rule_base()
        self.fls = IT2FLS(
            [partition, partition], antecedents, reducer=config.reducer, compiled=compiled
        )
        self.fls.warm_up()  # compile now, not in the first control cycle
        self._lam = np.array(config.lambda_per_s)
        self._kv = np.array(config.kv_per_s)
        self._k_mu = np.array(config.k_mu_rad_s2)
        self._eta = np.array(config.eta)
        self._a = np.array(config.a_psi)
        self._b = np.array(config.b_psi_per_s)
        self._q_max = config.q_max_factor * self._k_mu
        # Buffers of the compiled step (owned here, never handed out).
        n = self.fls.n_rules
        self._x = np.zeros((2, 2))
        self._gain = np.zeros(2)
        self._bound = self._q_max.copy() if config.adapt else np.full(2, math.inf)
        self._y = np.zeros(2)
        self._basis = np.zeros((2, n))
        self._k_bar = np.zeros(2)
        self.reset()

    @property
    def name(self) -> str:
        return "at2fsmc"

    @property
    def q_hat(self) -> FloatArray:
        """The adaptive consequents (2, 25), live (updated in place by ``step``)."""
        return self._q_hat

    @q_hat.setter
    def q_hat(self, value: npt.ArrayLike) -> None:
        q = np.array(value, dtype=np.float64, order="C")  # a private, writable copy
        if q.shape != (2, self.fls.n_rules):
            raise ValueError(f"q_hat must be (2, {self.fls.n_rules}), got {q.shape}")
        self._q_hat = q

    @property
    def psi(self) -> FloatArray:
        """Boundary layer ψ (2,) in rad/s."""
        return np.array(self._psi)

    @property
    def s(self) -> FloatArray:
        """The last cycle's sliding variable s (2,)."""
        return np.array(self._s)

    @property
    def u_r(self) -> FloatArray:
        """The last cycle's robust term (after Q(s) when ``filter == "robust"``)."""
        return np.array(self._u)

    @property
    def in_boundary_layer(self) -> npt.NDArray[np.bool_]:
        """Whether |s| <= ψ held in the last cycle (ψ before its update)."""
        return np.array(self._layer)

    def reset(self) -> None:
        self._q_hat = self._k_mu[:, None] * self._labels[None, :]
        a1, a2 = self._a.tolist()
        b1, b2 = self._b.tolist()
        k1, k2 = np.max(np.abs(self._q_hat), axis=1).tolist()
        self._psi = (a1 * k1 / b1, a2 * k2 / b2)
        self._s_prev: tuple[float, float] | None = None
        self._sdot_f = (0.0, 0.0)
        self._u_f = (0.0, 0.0)
        self._tau_f: FloatArray | None = None
        self._u = (0.0, 0.0)
        self._s = (0.0, 0.0)
        self._layer = (True, True)
        self._dt: float | None = None
        self._diag_calls = 0

    def _coefficients(self, dt: float) -> None:
        self._dt = dt
        self._a_d = math.exp(-self.config.omega_d_rad_s * dt)
        self._alpha = math.exp(-self.config.lambda_f_rad_s * dt)
        self._psi_min = tuple((5.0 * self._k_mu * dt).tolist())
        self._eta_dt = tuple((dt * self._eta).tolist())

    def step(self, ref: Reference, meas: JointState, dt: float) -> FloatArray:
        if dt != self._dt:
            self._coefficients(dt)
        cfg = self.config
        # s = ė + Λe (spec §4), as host.controllers.sliding.sliding_variable, in floats
        qd1, qd2 = ref.q.tolist()
        vd1, vd2 = ref.dq.tolist()
        q1, q2 = meas.q.tolist()
        w1, w2 = meas.dq.tolist()
        l1, l2 = self._lam.tolist()
        d1 = w1 - vd1
        d2 = w2 - vd2
        s1 = d1 + l1 * (q1 - qd1)
        s2 = d2 + l2 * (q2 - qd2)
        p1, p2 = (s1, s2) if self._s_prev is None else self._s_prev
        a_d = self._a_d
        f1, f2 = self._sdot_f
        f1 = a_d * f1 + (1.0 - a_d) * (s1 - p1) / dt
        f2 = a_d * f2 + (1.0 - a_d) * (s2 - p2) / dt
        self._sdot_f = (f1, f2)
        self._s_prev = (s1, s2)
        psi1, psi2 = self._psi
        beta = cfg.beta_per_s
        x11 = min(max(s1 / psi1, -1.0), 1.0)  # sat, as sliding.sat
        x21 = min(max(s2 / psi2, -1.0), 1.0)
        x12 = min(max(f1 / (beta * psi1), -1.0), 1.0)
        x22 = min(max(f2 / (beta * psi2), -1.0), 1.0)
        # adaptation gain outside the boundary layer only (s_delta = 0 inside it)
        e1, e2 = self._eta_dt
        g1 = e1 * (s1 - psi1 * x11) if cfg.adapt else 0.0
        g2 = e2 * (s2 - psi2 * x21) if cfg.adapt else 0.0
        x = self._x
        x[0, 0], x[0, 1], x[1, 0], x[1, 1] = x11, x12, x21, x22
        gain = self._gain
        gain[0], gain[1] = g1, g2
        if self.fls.evaluate_adapt(
            x, self._q_hat, gain, self._bound, self._y, self._basis, self._k_bar
        ):
            u1, u2 = self._y.tolist()
            k_bar = self._k_bar
        else:  # numpy: the reference, and every reducer the kernel does not serve
            out = self.fls.evaluate_reference(x, self._q_hat)
            u1, u2 = out.y.tolist()
            if cfg.adapt:
                self._q_hat = np.clip(
                    self._q_hat + gain[:, None] * out.basis,
                    -self._q_max[:, None],
                    self._q_max[:, None],
                )
            k_bar = np.max(np.abs(self._q_hat), axis=1)
        if cfg.filter == "robust":
            alpha = self._alpha
            uf1, uf2 = self._u_f
            u1 = alpha * uf1 + (1.0 - alpha) * u1
            u2 = alpha * uf2 + (1.0 - alpha) * u2
            self._u_f = (u1, u2)
        de = np.array((d1, d2))
        s = np.array((s1, s2))
        u = np.array((u1, u2))
        if cfg.law == "acceleration":
            tau = acceleration_law(self.model, ref, meas, self._lam, de, self._kv, s, u)
        else:
            tau = torque_level_law(self.model, ref, meas, self._lam, de, self._kv, s, u)
        if cfg.filter == "torque":
            tf = (
                tau
                if self._tau_f is None
                else self._alpha * self._tau_f + (1.0 - self._alpha) * tau
            )
            self._tau_f = tau = tf
        if cfg.adaptive_psi:
            kb1, kb2 = k_bar.tolist()
            a1, a2 = self._a.tolist()
            b1, b2 = self._b.tolist()
            m1, m2 = self._psi_min
            self._psi = (
                max(psi1 + dt * (a1 * kb1 - b1 * psi1), m1),
                max(psi2 + dt * (a2 * kb2 - b2 * psi2), m2),
            )
        self._u = (u1, u2)
        self._s = (s1, s2)
        self._layer = (abs(s1) <= psi1, abs(s2) <= psi2)
        return tau

    FUZZY_EVERY = 20
    """Every this many ``diagnostics()`` calls (cycles) it also gives the fuzzy system's
    per-rule signals (``fuzzy/...``): 50 Hz at 1 kHz, within run.mcap's size budget."""
    diagnostics_every = {"fuzzy": FUZZY_EVERY}
    """The run record stores the ``fuzzy/`` signals once per FUZZY_EVERY cycles
    (``RunRecord.diagnostics_every``)."""

    def diagnostics(self) -> dict[str, np.ndarray]:
        """The last cycle's internal signals (called after ``step`` when a run records them;
        computed here only, so ``step`` pays nothing): s, ṡ_f, ψ, u_r, K̄ per joint; every
        ``FUZZY_EVERY``-th call also, under ``fuzzy/``, the inputs x (joint, input), the
        rules' lower/upper firing strengths f_lo/f_hi (joint, rule), the consequents q_hat
        (joint, rule) and the type-reduced interval y_l/y_r with the consequents after
        the cycle's adaptation."""
        out = {
            "psi": self.psi,
            "k_bar": np.max(np.abs(self._q_hat), axis=1),
            "u_r": self.u_r,
            "s": self.s,
            "sdot_f": np.array(self._sdot_f),
        }
        calls = self._diag_calls
        self._diag_calls = calls + 1
        if calls % self.FUZZY_EVERY == 0:
            x = np.array(self._x)
            f_lo, f_hi = self.fls.firing(x)
            fls_out = self.fls.evaluate(x, self._q_hat)
            out["fuzzy/x"] = x
            out["fuzzy/f_lo"] = np.asarray(f_lo)
            out["fuzzy/f_hi"] = np.asarray(f_hi)
            out["fuzzy/q_hat"] = np.array(self._q_hat)
            out["fuzzy/y_l"] = np.asarray(fls_out.y_l, dtype=float)
            out["fuzzy/y_r"] = np.asarray(fls_out.y_r, dtype=float)
        return out


PRESETS: dict[str, AT2FSMCConfig] = {
    # Table 3 read as spec §8: Λ = 0.9, k_v = 1.67, k_μ = 5, η = 0.004 ("q"), A_ψ = 0.25 ("M"),
    # B_ψ = I (literal: not given by the paper), so ψ0 = 1.25 rad/s.
    "paper": AT2FSMCConfig(),
    # `tuned`: chosen by scripts/tune.py (docs/tuning.md): the same 4 x 4 grid and selection
    # rule for every controller, on case 1, a2, model error 0.1, through the bench.
    # Lambda = 40 and k_v = 10 with the spec's B_psi = 25 (psi0 = 0.25 * 5 / 25 = 0.05 rad/s);
    # everything else as `paper`.
    "tuned": AT2FSMCConfig(
        lambda_per_s=(40.0, 40.0), kv_per_s=(10.0, 10.0), b_psi_per_s=(25.0, 25.0)
    ),
}
