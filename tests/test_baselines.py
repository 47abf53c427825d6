"""Tests of the baseline controllers (spec §9) and their shared pieces.

- fractional operators (host/controllers/fractional.py) against closed forms: Grünwald–
  Letnikov's known first-order error term, exact integer orders, the short-memory sum, and
  Oustaloup's frequency response;
- the sliding-mode laws (host/controllers/sliding.py) against computed torque and their
  formulas;
- smc, smc-sat and nns-smc in closed loop with an exact model, where the loop must obey
  ṡ = −K_v∘s − u_r, so the reaching phase has closed-form predictions;
- fpid (Table 4) on the ROD arm with gravity, model-free.

The closed loops integrate the arm here by RK4 of ArmParams.forward_dynamics_floats at
1e-4 s, with the controller at 1e-3 s and its torque held in between (zero-order hold).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np
import pytest
from scipy import signal
from scipy.optimize import fsolve
from scipy.special import binom, gammaln

from host.arm.model import ROD, ArmParams
from host.arm.trajectories import JointSineTrajectory, Trajectory, load_trajectory
from host.controllers import CONTROLLERS, Controller, JointState, Reference, make_controller
from host.controllers.computed_torque import ComputedTorque, ComputedTorqueConfig
from host.controllers.fpid import PRESETS as FPID_PRESETS
from host.controllers.fpid import FpidConfig, FractionalMethod, FractionalPid
from host.controllers.fractional import (
    GrunwaldLetnikov,
    Oustaloup,
    gl_weights,
    oustaloup_state_space,
    oustaloup_zpk,
)
from host.controllers.nns_smc import NnsSmcConfig, NormNormalisedSmc
from host.controllers.sliding import (
    acceleration_law,
    sat,
    sliding_variable,
    torque_level_law,
)
from host.controllers.smc import (
    SAT_PRESETS,
    ConventionalSmc,
    SaturatedSmc,
    SmcConfig,
    SmcSatConfig,
)
from host.errors import ConfigError

DT = 1e-3
LAM, KV, KMU, PSI = 0.9, 1.67, 5.0, 0.05  # the paper presets (spec §8)


# ---------------------------------------------------------------------- plant and loop


def rk4(arm: ArmParams, x: list[float], t1: float, t2: float, h: float) -> list[float]:
    """One RK4 step of [q1, q2, q̇1, q̇2] under a constant torque (t1, t2)."""
    f = arm.forward_dynamics_floats
    q1, q2, w1, w2 = x
    a1, a2 = f(q1, q2, w1, w2, t1, t2)
    v1, v2 = w1 + 0.5 * h * a1, w2 + 0.5 * h * a2
    b1, b2 = f(q1 + 0.5 * h * w1, q2 + 0.5 * h * w2, v1, v2, t1, t2)
    u1, u2 = w1 + 0.5 * h * b1, w2 + 0.5 * h * b2
    c1, c2 = f(q1 + 0.5 * h * v1, q2 + 0.5 * h * v2, u1, u2, t1, t2)
    z1, z2 = w1 + h * c1, w2 + h * c2
    d1, d2 = f(q1 + h * u1, q2 + h * u2, z1, z2, t1, t2)
    return [
        q1 + h / 6.0 * (w1 + 2.0 * v1 + 2.0 * u1 + z1),
        q2 + h / 6.0 * (w2 + 2.0 * v2 + 2.0 * u2 + z2),
        w1 + h / 6.0 * (a1 + 2.0 * b1 + 2.0 * c1 + d1),
        w2 + h / 6.0 * (a2 + 2.0 * b2 + 2.0 * c2 + d2),
    ]


def closed_loop(
    controller: Controller,
    duration_s: float,
    e0: tuple[float, float],
    de0: tuple[float, float],
    trajectory: str | Trajectory = "circle",
    dt: float = DT,
    substeps: int = 10,
    plant: ArmParams = ROD,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """t (N+1,), e, ė (N+1, 2) at the samples and τ (N, 2), starting at q_d + e0, q̇_d + ė0."""
    traj = load_trajectory(trajectory, plant) if isinstance(trajectory, str) else trajectory
    n = round(duration_s / dt)
    t = np.arange(n + 1) * dt
    ref = traj.sample(t)
    x = (np.concatenate([ref.q[0] + e0, ref.dq[0] + de0])).tolist()
    controller.reset()
    e = np.empty((n + 1, 2))
    de = np.empty((n + 1, 2))
    tau = np.empty((n, 2))
    h = dt / substeps
    for k in range(n + 1):
        e[k] = (x[0] - ref.q[k, 0], x[1] - ref.q[k, 1])
        de[k] = (x[2] - ref.dq[k, 0], x[3] - ref.dq[k, 1])
        if k == n:
            break
        out = controller.step(
            Reference(ref.q[k], ref.dq[k], ref.ddq[k]),
            JointState(np.array(x[:2]), np.array(x[2:])),
            dt,
        )
        assert out.shape == (2,) and out.dtype == np.float64
        tau[k] = out
        t1, t2 = out.tolist()
        for _ in range(substeps):
            x = rk4(plant, x, t1, t2, h)
    return t, e, de, tau


def reaching_norm(s0: float, t: np.ndarray, kv: float = KV, kmu: float = KMU) -> np.ndarray:
    """|s(t)| of ṡ = −k_v·s − k_μ·sgn(s) before it reaches 0:
    (|s0| + k_μ/k_v)·e^(−k_v·t) − k_μ/k_v."""
    return (abs(s0) + kmu / kv) * np.exp(-kv * t) - kmu / kv


def reaching_time(s0: float, kv: float = KV, kmu: float = KMU) -> float:
    """When that |s(t)| reaches 0: ln(1 + k_v|s0|/k_μ)/k_v (≤ |s0|/k_μ since ln(1+x) ≤ x)."""
    return math.log1p(kv * abs(s0) / kmu) / kv


def first_sign_change(s: np.ndarray) -> int:
    """Index of the first sample whose sign differs from s[0]'s."""
    idx = np.flatnonzero(np.sign(s) != np.sign(s[0]))
    assert idx.size, "s never changed sign"
    return int(idx[0])


# ---------------------------------------------------------------------- GL operators


def run_operator(op: GrunwaldLetnikov | Oustaloup, x: np.ndarray, dt: float) -> np.ndarray:
    """Feed a (n,) signal through a one-channel bank: (n, n_orders)."""
    return np.array([op.step(np.array([v]), dt)[0] for v in x])


def test_gl_weights_are_signed_binomials() -> None:
    """w_j = (−1)^j·C(α, j), the coefficients of (1 − z)^α."""
    j = np.arange(200)
    for alpha in (0.5, 0.428, -0.946, 1.5):
        expected = (-1.0) ** j * binom(alpha, j)
        np.testing.assert_allclose(gl_weights(alpha, 200), expected, rtol=1e-12, atol=1e-300)
    assert gl_weights(1.0, 5).tolist() == [1.0, -1.0, 0.0, 0.0, 0.0]
    assert gl_weights(-1.0, 4).tolist() == [1.0, 1.0, 1.0, 1.0]


@pytest.mark.parametrize("k", [1, 2])
@pytest.mark.parametrize("alpha", [0.5, 0.428, 0.556, -0.946])
def test_gl_of_power_law_has_the_known_first_order_error(k: int, alpha: float) -> None:
    """D^α t^k = Γ(k+1)/Γ(k+1−α)·t^(k−α) (Riemann–Liouville, zero history before 0).

    GL's generating function ((1 − e^(−z))/z)^α = 1 − αz/2 + O(z²) gives the error
    GL_dt f − D^α f = −(α·dt/2)·D^(α+1) f + O(dt²), here −(α·dt/2)·Γ(k+1)/Γ(k−α)·t^(k−α−1).
    So the error must (a) match that coefficient (to 0.2 % at dt = 1 ms; measured ≤ 0.03 %),
    (b) halve when dt halves. The window covers the whole history here (no truncation).
    """
    t_end = 1.0
    errors = []
    for dt in (1e-3, 5e-4):
        n = round(t_end / dt)
        t = np.arange(n + 1) * dt
        out = run_operator(GrunwaldLetnikov([[alpha]], memory_samples=n + 1), t**k, dt)[:, 0]
        exact = math.gamma(k + 1) / math.gamma(k + 1 - alpha) * t ** (k - alpha)
        coef = -alpha / 2.0 * math.gamma(k + 1) / math.gamma(k - alpha)
        for tk in (0.5, 1.0):
            i = round(tk / dt)
            predicted = coef * dt * tk ** (k - alpha - 1.0)
            assert out[i] - exact[i] == pytest.approx(predicted, rel=2e-3)
        # Uniformly small away from t = 0 (relative to the value itself).
        m = t >= 0.1
        assert np.abs(out[m] - exact[m]).max() <= 1.01 * abs(coef) * dt * 0.1 ** min(
            0.0, k - alpha - 1.0
        )
        errors.append(out[-1] - exact[-1])
    assert errors[0] / errors[1] == pytest.approx(2.0, abs=0.01)


def test_gl_integer_orders_are_exact() -> None:
    """D^0 = identity, D^1 = backward difference, D^(−1) = dt·cumsum (rectangle rule), with
    x_{−1} = 0 and dt = 2^−10 so that dt^(∓1) is exact; L = 64 < n exercises the ring."""
    dt = 2.0**-10
    rng = np.random.default_rng(1)
    x = rng.standard_normal(50)
    out = run_operator(GrunwaldLetnikov([[0.0, 1.0, -1.0]], memory_samples=64), x, dt)
    assert np.array_equal(out[:, 0], x)
    assert np.array_equal(out[:, 1], np.diff(x, prepend=0.0) / dt)
    np.testing.assert_allclose(out[:, 2], np.cumsum(x) * dt, rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("alpha", [0.428, 0.5, -0.946])
def test_gl_short_memory_constant_is_the_truncated_sum(alpha: float) -> None:
    """For a constant c the window sees c for every j < L once k ≥ L − 1, so from then on
    D^α c = c·dt^(−α)·Σ_{j<L} w_j, a constant; the partial sums of (−1)^j C(α, j) are
    (−1)^n C(α−1, n), i.e. Σ_{j<L} w_j = Γ(L−α)/(Γ(1−α)·Γ(L)). Before that, the partial
    sums of the untruncated operator (zero history before the start)."""
    mem, c, dt = 100, 0.7, 1e-3
    op = GrunwaldLetnikov([[alpha]], memory_samples=mem)
    out = run_operator(op, np.full(3 * mem, c), dt)[:, 0]
    partial = c * dt**-alpha * np.cumsum(gl_weights(alpha, mem))
    np.testing.assert_allclose(out[:mem], partial, rtol=1e-12)
    closed = c * dt**-alpha * math.exp(gammaln(mem - alpha) - gammaln(1 - alpha) - gammaln(mem))
    assert out[mem - 1] == pytest.approx(closed, rel=1e-11)
    assert np.all(out[mem - 1 :] == out[mem - 1])  # truncated: frozen, bit for bit
    # ... unlike the full-memory operator, which keeps evolving (t^(−α)/Γ(1−α) for a step).
    full = run_operator(
        GrunwaldLetnikov([[alpha]], memory_samples=3 * mem), np.full(3 * mem, c), dt
    )
    assert abs(full[-1, 0] - out[-1]) > 1e-3 * abs(out[-1])


def test_gl_bank_channels_and_reset() -> None:
    """Orders are applied per channel; reset restores the zero history."""
    rng = np.random.default_rng(2)
    x = rng.standard_normal((40, 2))
    bank = GrunwaldLetnikov([[-0.946, 0.428], [-0.972, 0.556]], memory_samples=16)
    y = np.array([bank.step(row, DT) for row in x])
    for c, orders in enumerate(([-0.946, 0.428], [-0.972, 0.556])):
        single = run_operator(GrunwaldLetnikov([orders], memory_samples=16), x[:, c], DT)
        np.testing.assert_allclose(y[:, c, :], single, rtol=1e-13, atol=1e-15)
    bank.reset()
    np.testing.assert_array_equal(bank.step(x[0], DT), y[0])


# ---------------------------------------------------------------------- Oustaloup


def bank_response(op: Oustaloup, w: np.ndarray, dt: float) -> np.ndarray:
    """H(e^{jω·dt}) of a one-channel, one-order bank from its own state-space matrices."""
    a, b, c, d = op.state_space()
    eye = np.eye(a.shape[0])
    return np.array(
        [(c @ np.linalg.solve(np.exp(1j * wk * dt) * eye - a, b) + d)[0, 0] for wk in w]
    )


@pytest.mark.parametrize("alpha", [0.428, 0.556, -0.946, -0.972])
def test_oustaloup_frequency_response_matches_the_fractional_power(alpha: float) -> None:
    """The discrete bank (N = 5, [1e-3, 1e3] rad/s, Tustin at 1 ms) against (jω)^α.

    Tolerances, from the continuous approximation itself (it falls off towards the band
    edges; Tustin's warping at ≤ 100 rad/s and 1 ms is ≤ 0.1 % in frequency):
    - on [ω_b·10, ω_h/10] = [1e-2, 1e2] rad/s: ≤ 0.05 dB and ≤ 6°·|α| (measured 0.04 dB,
      5.7°·|α|, both at the ends);
    - on [1e-1, 1e1] rad/s: ≤ 0.01 dB and ≤ 2°·|α| (measured 0.005 dB, 1.8°·|α|).
    """
    op = Oustaloup([[alpha]])
    op.step(np.zeros(1), DT)  # designs at dt
    for (lo, hi), db_tol, deg_tol in (((1e-2, 1e2), 0.05, 6.0), ((1e-1, 1e1), 0.01, 2.0)):
        w = np.logspace(math.log10(lo), math.log10(hi), 81)
        ratio = bank_response(op, w, DT) / (1j * w) ** alpha
        assert np.abs(20.0 * np.log10(np.abs(ratio))).max() <= db_tol
        assert np.degrees(np.abs(np.angle(ratio))).max() <= deg_tol * abs(alpha)


def test_oustaloup_is_the_tustin_discretisation_of_its_zpk() -> None:
    """Cross-check against scipy: zeros/poles of the recursive formula, bilinear_zpk, and the
    per-step filter output against sosfilt of the same discrete system."""
    alpha, dt = 0.428, DT
    z, p, k = oustaloup_zpk(alpha)
    n = 5
    kk = np.arange(-n, n + 1)
    np.testing.assert_allclose(-z, 1e-3 * 1e6 ** ((kk + n + (1 - alpha) / 2) / 11), rtol=1e-13)
    np.testing.assert_allclose(-p, 1e-3 * 1e6 ** ((kk + n + (1 + alpha) / 2) / 11), rtol=1e-13)
    assert k == pytest.approx(1e3**alpha)
    zd, pd, kd = signal.bilinear_zpk(z, p, k, fs=1.0 / dt)
    w = np.logspace(-2, 3, 60)
    _, h_ref = signal.freqz_zpk(zd, pd, kd, worN=w * dt)
    a, b, c, d = oustaloup_state_space(alpha, dt)
    h = np.array([c @ np.linalg.solve(np.exp(1j * wk * dt) * np.eye(11) - a, b) + d for wk in w])
    np.testing.assert_allclose(h, h_ref, rtol=1e-9)
    # Time domain, through step(): a random signal, against an independent SOS filter.
    x = np.random.default_rng(3).standard_normal(3000)
    y = run_operator(Oustaloup([[alpha]]), x, dt)[:, 0]
    y_ref = signal.sosfilt(signal.zpk2sos(zd, pd, kd), x)
    np.testing.assert_allclose(y, y_ref, rtol=1e-9, atol=1e-9 * np.abs(y_ref).max())


def test_oustaloup_limits_omega_h_to_2_over_dt_and_never_raises_on_bad_dt() -> None:
    op = Oustaloup([[0.5]])
    assert math.isnan(op.omega_h_effective_rad_s)
    op.step(np.ones(1), 1e-3)
    assert op.omega_h_effective_rad_s == 1e3  # 2/dt = 2000 ≥ ω_h
    op.step(np.ones(1), 1e-2)
    assert op.omega_h_effective_rad_s == pytest.approx(200.0)  # lowered to 2/dt
    for bad in (0.0, -1e-3):
        assert np.isnan(op.step(np.ones(1), bad)).all()
        assert np.isnan(GrunwaldLetnikov([[0.5]]).step(np.ones(1), bad)).all()


# ---------------------------------------------------------------------- sliding pieces


def random_states(n: int, seed: int) -> list[tuple[Reference, JointState]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        ref = Reference(rng.uniform(-3, 3, 2), rng.uniform(-2, 2, 2), rng.uniform(-5, 5, 2))
        out.append((ref, JointState(rng.uniform(-3, 3, 2), rng.uniform(-2, 2, 2))))
    return out


def test_sliding_variable_and_sat() -> None:
    ref = Reference(np.array([0.1, 0.2]), np.array([1.0, -1.0]), np.zeros(2))
    meas = JointState(np.array([0.3, 0.1]), np.array([0.5, -0.5]))
    e, de, s = sliding_variable(ref, meas, np.array([0.9, 2.0]))
    np.testing.assert_allclose(e, [0.2, -0.1], rtol=1e-15)
    np.testing.assert_allclose(de, [-0.5, 0.5])
    np.testing.assert_allclose(s, [-0.5 + 0.9 * 0.2, 0.5 - 2.0 * 0.1], rtol=1e-15)
    assert not np.shares_memory(e, meas.q) and not np.shares_memory(de, meas.dq)
    np.testing.assert_array_equal(sat(np.array([-3.0, -1.0, 0.25, 1.0, 7.0])), [-1, -1, 0.25, 1, 1])
    assert np.isnan(sat(np.array([math.nan, 0.0])))[0]


@pytest.mark.parametrize(("lam", "kv"), [(0.9, 1.67), (20.0, 20.0)])
def test_acceleration_law_without_robust_term_is_computed_torque(lam: float, kv: float) -> None:
    """u_r = 0: q̈_d − Λė − K_v(ė + Λe) = q̈_d − (Λ + k_v)ė − k_vΛ·e, i.e. ctpd with
    k_d = Λ + k_v and k_p = k_v·Λ (same model, exact model terms)."""
    for model in (ROD, ROD.scaled(0.9).with_payload(1.5)):
        ct = ComputedTorque(ComputedTorqueConfig(kp_per_s2=kv * lam, kd_per_s=lam + kv), model)
        lam2, kv2 = np.full(2, lam), np.full(2, kv)
        for ref, meas in random_states(50, seed=4):
            _, de, s = sliding_variable(ref, meas, lam2)
            tau = acceleration_law(model, ref, meas, lam2, de, kv2, s, np.zeros(2))
            np.testing.assert_allclose(tau, ct.step(ref, meas, DT), rtol=1e-12, atol=1e-10)


def test_acceleration_and_torque_level_laws_match_their_formulas() -> None:
    """Both laws on random states with per-joint gains, against M, C, g as matrices."""
    rng = np.random.default_rng(5)
    model = ROD.scaled(1.1).with_payload(0.7)
    for ref, meas in random_states(100, seed=6):
        lam, kv, u_r = rng.uniform(0.5, 30, 2), rng.uniform(0, 30, 2), rng.uniform(-9, 9, 2)
        e, de, s = sliding_variable(ref, meas, lam)
        m = model.mass_matrix(meas.q)
        c = model.coriolis_matrix(meas.q, meas.dq)
        g = model.gravity(meas.q)
        expected = m @ (ref.ddq - lam * de - kv * s - u_r) + c @ meas.dq + g
        got = acceleration_law(model, ref, meas, lam, de, kv, s, u_r)
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-10)
        dq_r = ref.dq - lam * e
        ddq_r = ref.ddq - lam * de
        expected = m @ ddq_r + c @ dq_r + g - kv * s - u_r
        got = torque_level_law(model, ref, meas, lam, de, kv, s, u_r)
        np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-10)


# ---------------------------------------------------------------------- SMC closed loops

# A large initial velocity error, so that the reaching phase lasts ~100–200 samples:
# s0 = ė0 + Λe0 ≈ (1.045, −0.545) rad/s on the circle.
E0 = (0.05, -0.05)
DE0 = (1.0, -0.5)


def test_sgn_smc_reaches_each_component_at_its_predicted_time() -> None:
    """Exact model, no disturbance: ṡ_i = −k_v·s_i − k_μ·sgn(s_i), decoupled per joint.

    - Before reaching, |s_i(t)| follows the closed form to within one sample's worth of
      change, (k_μ + k_v|s_i(0)|)·dt (the held torque shifts the trajectory by < 1 sample;
      measured ≤ 2.6e-3 rad/s against a bound of 6.7e-3).
    - s_i changes sign within 2 samples of T_i = ln(1 + k_v|s_i(0)|/k_μ)/k_v (0.179 s and
      0.100 s here), which is below the cruder bound |s_i(0)|/k_μ.
    - Afterwards it chatters: one sample moves s by dt·(k_v|s| + k_μ), so |s_i| stays within
      about k_μ·dt = 5 mrad/s (bound 1.2·k_μ·dt; measured 4.8e-3).
    """
    t, e, de, tau = closed_loop(make_controller("smc", "paper", ROD), 0.4, E0, DE0)
    s = de + LAM * e
    crossings = []
    for i in range(2):
        s0 = float(s[0, i])
        big_t = reaching_time(s0)
        assert big_t < abs(s0) / KMU
        before = t < big_t - 2 * DT
        dev = np.abs(np.abs(s[before, i]) - reaching_norm(s0, t[before])).max()
        assert dev <= (KMU + KV * abs(s0)) * DT
        k = first_sign_change(s[:, i])
        assert abs(t[k] - big_t) <= 2 * DT
        assert np.abs(s[t > big_t + 2 * DT, i]).max() <= 1.2 * KMU * DT
        crossings.append(t[k])
    # The components are not synchronised (contrast with nns-smc below).
    assert crossings[0] - crossings[1] > 0.05


def nns_run(dt: float) -> tuple[np.ndarray, np.ndarray]:
    t, e, de, _ = closed_loop(
        make_controller("nns-smc", "paper", ROD), 0.4, E0, DE0, dt=dt, substeps=round(1e-2 / dt)
    )
    return t, de + LAM * e


def test_nns_smc_reaches_with_both_components_together_along_a_fixed_direction() -> None:
    """Exact model, K_v = k_v·I: ṡ = −k_v·s − k_μ·s/‖s‖, so s keeps its direction and
    d‖s‖/dt = −k_v‖s‖ − k_μ: ‖s‖ follows the sgn closed form with ‖s0‖ and both components
    reach 0 together at T = ln(1 + k_v‖s0‖/k_μ)/k_v (0.199 s here).

    - ‖s‖ within one sample's change, (k_μ + k_v‖s0‖)·dt, of the closed form before T;
    - both components change sign within 2 samples of T (and of each other);
    - the direction drifts only by O(dt): the largest angle error while ‖s‖ > 0.05 rad/s
      (10·k_μ·dt) is < 1e-2 rad (measured 4.5e-3) and halves with dt;
    - afterwards ‖s‖ chatters within about k_μ·dt.
    """
    t, s = nns_run(DT)
    n0 = float(np.linalg.norm(s[0]))
    big_t = reaching_time(n0)
    norm = np.linalg.norm(s, axis=1)
    before = t < big_t - 2 * DT
    assert np.abs(norm[before] - reaching_norm(n0, t[before])).max() <= (KMU + KV * n0) * DT
    k1, k2 = first_sign_change(s[:, 0]), first_sign_change(s[:, 1])
    assert abs(k1 - k2) <= 2
    assert abs(t[k1] - big_t) <= 2 * DT and abs(t[k2] - big_t) <= 2 * DT
    assert norm[t > big_t + 2 * DT].max() <= 1.2 * KMU * DT

    def angle_drift(tt: np.ndarray, ss: np.ndarray) -> float:
        ang = np.arctan2(ss[:, 1], ss[:, 0])
        big = np.linalg.norm(ss, axis=1) > 10 * KMU * DT
        return float(np.abs(ang[big] - ang[0]).max())

    drift = angle_drift(t, s)
    assert drift < 1e-2
    t_half, s_half = nns_run(DT / 2)
    assert drift / angle_drift(t_half, s_half) == pytest.approx(2.0, rel=0.1)


def test_smc_sat_is_linear_with_gain_k_mu_over_psi_inside_the_layer() -> None:
    """Starting inside the layer (|s_i| < ψ), u_r = (k_μ/ψ)·s and ṡ = −(k_v + k_μ/ψ)·s =
    −101.67·s. With the torque held, each sample advances s by the law evaluated at the
    sample, s_{k+1} ≈ (1 − a·dt)·s_k, a = k_v + k_μ/ψ (the O(dt²) remainder is what is left:
    ≤ 1 % of |s0|, measured 0.16 %; the continuous e^(−a·t) is 2 % off at this a·dt = 0.10)."""
    ctl = make_controller("smc-sat", "paper", ROD)
    assert isinstance(ctl, SaturatedSmc)
    a = KV + KMU / PSI
    assert a * DT <= 0.2  # spec §5.4
    assert ctl.config.layer_gain_per_s == pytest.approx((a, a))
    for scale in (1.0, 0.5):
        e0 = (0.01 * scale, -0.01 * scale)
        de0 = (0.031 * scale, -0.021 * scale)
        t, e, de, _ = closed_loop(ctl, 0.05, e0, de0)
        s = de + LAM * e
        assert np.all(np.abs(s) < PSI)
        k = np.arange(t.size)[:, None]
        predicted = s[0] * (1.0 - a * DT) ** k
        assert np.abs(s - predicted).max() <= 1e-2 * np.abs(s[0]).max()
        assert ctl.in_boundary_layer.all()
        diag = ctl.diagnostics()
        np.testing.assert_allclose(diag["u_r"], KMU / PSI * np.asarray(diag["s"]), rtol=1e-12)


def test_smc_sat_enters_the_layer_at_the_predicted_time_and_stays() -> None:
    """From outside, smc-sat is the sgn law until |s_i| = ψ, at
    T_ψ = ln((|s0| + k_μ/k_v)/(ψ + k_μ/k_v))/k_v; it then never leaves (inside, the loop is
    a stable linear one)."""
    ctl = make_controller("smc-sat", "paper", ROD)
    t, e, de, _ = closed_loop(ctl, 0.2, (0.05, -0.05), (0.3, -0.2))
    s = de + LAM * e
    for i in range(2):
        s0 = abs(float(s[0, i]))
        t_psi = math.log((s0 + KMU / KV) / (PSI + KMU / KV)) / KV
        k = int(np.argmax(np.abs(s[:, i]) <= PSI))
        assert abs(t[k] - t_psi) <= 2 * DT
        assert np.all(np.abs(s[k:, i]) <= PSI)


# ---------------------------------------------------------------------- FPID


def test_fpid_first_step_is_the_fractional_pid_of_a_step() -> None:
    """Zero history: at k = 0, I^λe = dt^λ·e0 and D^μe = dt^(−μ)·e0 (w_0 = 1)."""
    cfg = FPID_PRESETS["paper"]
    ctl = FractionalPid(cfg, ROD)
    e0 = np.array([0.05, -0.05])
    q_d = np.array([0.2, 1.4])
    tau = ctl.step(Reference.at_rest(q_d), JointState(q_d + e0, np.zeros(2)), DT)
    for i in range(2):
        lam, mu = cfg.integral_order[i], cfg.derivative_order[i]
        expected = -e0[i] * (
            cfg.kp_nm_per_rad[i]
            + cfg.ki_nm_per_rad_s[i] * DT**lam
            + cfg.kd_nm_s_per_rad[i] * DT**-mu
        )
        assert tau[i] == pytest.approx(expected, rel=1e-12)
    assert tau[0] == pytest.approx(-872.46, abs=0.01)  # the derivative kick of a step


def test_fpid_integer_orders_reduce_to_a_discrete_pid() -> None:
    """λ = μ = 1: τ = −(k_p e + k_i·dt·Σe + k_d·(e_k − e_{k−1})/dt), e_{−1} = 0."""
    cfg = FpidConfig((100.0, 50.0), (10.0, 5.0), (20.0, 8.0), (1.0, 1.0), (1.0, 1.0))
    ctl = FractionalPid(cfg, ROD)
    rng = np.random.default_rng(7)
    es = rng.uniform(-0.1, 0.1, (30, 2))
    q_d = np.array([0.3, 1.0])
    got = np.array(
        [ctl.step(Reference.at_rest(q_d), JointState(q_d + e, np.zeros(2)), DT) for e in es]
    )
    kp, ki, kd = (
        np.array(g) for g in (cfg.kp_nm_per_rad, cfg.ki_nm_per_rad_s, cfg.kd_nm_s_per_rad)
    )
    expected = -(
        kp * es + ki * DT * np.cumsum(es, axis=0) + kd * np.diff(es, axis=0, prepend=0.0) / DT
    )
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("method", ["gl", "oustaloup"])
def test_fpid_paper_gains_are_stable_on_the_rod_arm(method: FractionalMethod) -> None:
    """Table 4 on ROD with gravity, no model, circle from e0 = (0.05, −0.05) rad.

    Bounded, not divergent: gravity (up to 132 N·m on joint 1) against k_p ≈ 195 N·m/rad and
    a bounded integral leaves errors of about 0.1–0.2 rad (measured max 0.18 rad on joint 1;
    max Cartesian error 0.30 m, in line with the spec's [PROTO] 0.31 m with a disturbance).
    Over the first 5 s (the spec's claim) the error stays below 0.25 rad and, after the
    initial transient (≤ 1 s), the rate error below 0.05 rad/s and the torque within
    ±150 N·m (gravity plus the tracking terms). Run on to 10 s, the loop is periodic with the
    circle (4 s): e(t) and e(t − 4 s) agree to 2e-2 rad on [8, 10] s, which a divergent loop
    could not do (measured 3e-3 for GL; 1.0e-2 for Oustaloup, whose I^λ has a 1/ω_b = 1000 s
    memory and keeps drifting slowly, by ~1 mrad per lap).
    """
    cfg = replace(FPID_PRESETS["paper"], method=method)
    t, e, de, tau = closed_loop(FractionalPid(cfg, ROD), 10.0, (0.05, -0.05), (0.0, 0.0))
    assert np.all(np.isfinite(e)) and np.all(np.isfinite(tau))
    first = t <= 5.0
    assert np.abs(e[first]).max() < 0.25
    late = (t >= 1.0) & first
    assert np.abs(de[late]).max() < 0.05
    assert np.abs(tau[late[:-1]]).max() < 150.0
    lap = round(4.0 / DT)
    last = t >= 8.0
    assert np.abs(e[last] - e[np.flatnonzero(last) - lap]).max() < 2e-2


def test_fpid_holding_a_pose_settles_at_the_short_memory_static_balance() -> None:
    """Holding q_d = (0.2, 1.4) rad against gravity. Once the window (2 s) is full of a
    constant e*, I^λe* = e*·dt^λ·Σw(−λ) ≈ 1.97·e* and D^μe* = e*·dt^(−μ)·Σw(μ) (≈ 0.48·e*,
    0.34·e*), so the rest point solves k_p e* + k_i·1.97·e* + k_d·0.48·e* = −g(q_d + e*)
    per joint: e* ≈ (−0.205, −0.0145) rad. The loop approaches it monotonically (the gap
    about halves each second; fractional dynamics have slow tails) and is within 4 mrad of
    it at 5 s (measured 2.9 and 1.4 mrad)."""
    cfg = FPID_PRESETS["paper"]
    hold = JointSineTrajectory(ROD, amplitude_rad=(0.0, 0.0))
    t, e, de, _ = closed_loop(FractionalPid(cfg, ROD), 5.0, (0.05, -0.05), (0.0, 0.0), hold)
    q_d = np.array(hold.q0_rad)
    mem = cfg.memory_samples
    gain = []
    for i in range(2):
        lam, mu = cfg.integral_order[i], cfg.derivative_order[i]
        gain.append(
            cfg.kp_nm_per_rad[i]
            + cfg.ki_nm_per_rad_s[i] * DT**lam * gl_weights(-lam, mem).sum()
            + cfg.kd_nm_s_per_rad[i] * DT**-mu * gl_weights(mu, mem).sum()
        )
    e_star = fsolve(lambda x: np.array(gain) * x + ROD.gravity(q_d + x), np.zeros(2))
    gaps = [np.abs(e[round(tk / DT)] - e_star) for tk in (2.0, 3.0, 4.0, 5.0)]
    for a, b in zip(gaps, gaps[1:], strict=False):
        assert np.all(b < a)
    assert np.all(gaps[-1] < 4e-3)
    assert np.abs(de[-1]).max() < 5e-3  # still creeping: ≈ ln2·gap per second (2.3 mrad/s)


# ---------------------------------------------------------------------- registry, config


@pytest.mark.parametrize("name", ["smc", "smc-sat", "nns-smc", "fpid"])
def test_registered_with_a_paper_preset_and_reset_is_complete(name: str) -> None:
    entry = CONTROLLERS[name]
    assert list(entry.presets) == ["paper", "tuned"] and entry.default_preset == "paper"
    ctl = make_controller(name, "paper", ROD.scaled(0.9))
    assert ctl.name == name
    states = random_states(20, seed=8)
    first = [ctl.step(ref, meas, DT) for ref, meas in states]
    ctl.reset()
    again = [ctl.step(ref, meas, DT) for ref, meas in states]
    np.testing.assert_array_equal(np.array(first), np.array(again))
    diag = ctl.diagnostics()  # type: ignore[attr-defined]
    assert all(isinstance(v, float | np.ndarray) for v in diag.values())
    # The runner refills one pair of measurement arrays in place every cycle: a controller
    # must not keep references to them.
    ref, meas = states[-1]
    snapshot = {k: np.copy(v) for k, v in diag.items()}
    meas.q[:] = 99.0
    meas.dq[:] = -99.0
    for k, v in ctl.diagnostics().items():  # type: ignore[attr-defined]
        np.testing.assert_array_equal(v, snapshot[k])


def test_paper_presets_read_table_3_and_4() -> None:
    cfg = SAT_PRESETS["paper"]
    assert (cfg.lambda_per_s, cfg.kv_per_s, cfg.k_mu_rad_s2, cfg.psi_rad_s) == (
        (0.9, 0.9),
        (1.67, 1.67),
        (5.0, 5.0),
        (0.05, 0.05),
    )
    f = FPID_PRESETS["paper"]
    assert f.kp_nm_per_rad == (195.387, 190.113) and f.ki_nm_per_rad_s == (25.11, 3.867)
    assert f.kd_nm_s_per_rad == (897.191, 549.105)
    assert f.integral_order == (0.946, 0.972) and f.derivative_order == (0.428, 0.556)
    assert (f.method, f.memory_samples) == ("gl", 2000)


def test_boundary_layer_flags() -> None:
    ctl = SaturatedSmc(SAT_PRESETS["paper"], ROD)
    assert not ctl.in_boundary_layer.any()  # before the first step
    ref = Reference.at_rest(np.array([0.2, 1.4]))
    ctl.step(ref, JointState(np.array([0.2, 1.4]), np.array([0.01, 0.2])), DT)
    assert ctl.in_boundary_layer.tolist() == [True, False]
    np.testing.assert_array_equal(ctl.diagnostics()["psi_rad_s"], [PSI, PSI])
    ctl.reset()
    assert not ctl.in_boundary_layer.any()
    assert not hasattr(
        ConventionalSmc(SmcConfig((0.9, 0.9), (1.67, 1.67), (5.0, 5.0)), ROD), "in_boundary_layer"
    )


def test_steps_never_raise_and_keep_nans_visible() -> None:
    """Finite inputs, including s = 0 exactly and huge errors, give finite (2,) torques;
    a NaN measurement gives a NaN torque (the runner stops the run), never an exception."""
    ref = Reference.at_rest(np.array([0.2, 1.4]))
    names = ["smc", "smc-sat", "nns-smc", "fpid"]
    for name in names:
        ctl = make_controller(name, "paper", ROD)
        for q, dq in (((0.2, 1.4), (0.0, 0.0)), ((1e6, -1e6), (1e6, 1e6))):
            tau = ctl.step(ref, JointState(np.array(q), np.array(dq)), DT)
            assert tau.shape == (2,) and np.all(np.isfinite(tau))
        tau = ctl.step(ref, JointState(np.array([math.nan, 1.4]), np.zeros(2)), DT)
        assert np.isnan(tau).any()
    nns = NormNormalisedSmc(NnsSmcConfig((0.9, 0.9), (1.67, 1.67), 5.0), ROD)
    nns.step(ref, JointState(np.array([0.2, 1.4]), np.zeros(2)), DT)
    np.testing.assert_array_equal(nns.diagnostics()["u_r"], [0.0, 0.0])  # ⌊0⌉ = 0


def pair(v: float) -> tuple[float, float]:
    return (v, v)


GOOD_FPID = (pair(1.0), pair(1.0), pair(1.0), pair(0.9), pair(0.5))


@pytest.mark.parametrize(
    "build",
    [
        lambda: SmcConfig((0.0, 0.9), pair(1.67), pair(5.0)),
        lambda: SmcConfig(pair(0.9), pair(-1.0), pair(5.0)),
        lambda: SmcConfig(pair(0.9), pair(1.67), (5.0, 5.0, 5.0)),  # type: ignore[arg-type]
        lambda: SmcSatConfig(pair(0.9), pair(1.67), pair(5.0), pair(0.0)),
        lambda: SmcSatConfig(pair(0.9), pair(1.67), (5.0, math.inf), pair(0.05)),
        lambda: NnsSmcConfig(pair(0.9), pair(1.67), pair(5.0)),  # type: ignore[arg-type]
        lambda: NnsSmcConfig(pair(0.9), pair(1.67), -5.0),
        lambda: FpidConfig(pair(1.0), pair(1.0), pair(1.0), pair(0.0), pair(0.5)),
        lambda: FpidConfig(pair(1.0), pair(1.0), pair(1.0), pair(0.9), (0.5, 2.0)),
        lambda: FpidConfig(pair(-1.0), pair(1.0), pair(1.0), pair(0.9), pair(0.5)),
        lambda: FpidConfig(*GOOD_FPID, method="caputo"),  # type: ignore[arg-type]
        lambda: FpidConfig(*GOOD_FPID, memory_samples=0),
        lambda: FpidConfig(*GOOD_FPID, omega_b_rad_s=1e3, omega_h_rad_s=1.0),
    ],
)
def test_invalid_configs_raise(build: Callable[[], object]) -> None:
    with pytest.raises(ConfigError):
        build()


def test_configs_normalise_scalars_and_arrays_to_float_pairs() -> None:
    a = SmcConfig(0.9, np.array([1.67, 1.67]), [5, 5])  # type: ignore[arg-type]
    assert a == SmcConfig((0.9, 0.9), (1.67, 1.67), (5.0, 5.0))
    assert hash(a) == hash(SmcConfig((0.9, 0.9), (1.67, 1.67), (5.0, 5.0)))
