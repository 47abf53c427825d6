"""Unit tests of host/run/metrics.py on synthetic signals with exact expectations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from host.arm.model import ROD
from host.run.metrics import (
    compute_metrics,
    hf_power_fraction,
    per_cycle_cartesian_error,
    torque_total_variation_nm,
)

DT = 1e-3
FS = 1.0 / DT


def grid(duration_s: float) -> np.ndarray:
    """Samples k·dt for k = 0..N (both ends included)."""
    return np.arange(round(duration_s / DT) + 1) * DT


def test_constant_joint_offset() -> None:
    t = grid(2.0)
    q_ref = np.zeros((t.size, 2)) + [0.3, 1.1]
    q_true = q_ref + [0.01, -0.02]
    m = compute_metrics(t, q_ref, q_true, np.zeros_like(q_ref), ROD)
    assert m.rms_joint_error_j1_rad == pytest.approx(0.01, rel=1e-12)
    assert m.rms_joint_error_j2_rad == pytest.approx(0.02, rel=1e-12)
    assert m.rms_joint_error_norm_rad == pytest.approx(math.hypot(0.01, 0.02), rel=1e-12)
    assert m.max_joint_error_j1_rad == pytest.approx(0.01, rel=1e-12)
    assert m.max_joint_error_norm_rad == pytest.approx(math.hypot(0.01, 0.02), rel=1e-12)
    # Trapezoidal rule is exact for constant and linear integrands.
    assert m.iae_j1_rad_s == pytest.approx(0.01 * 2.0, rel=1e-12)
    assert m.iae_j2_rad_s == pytest.approx(0.02 * 2.0, rel=1e-12)
    assert m.itae_j1_rad_s2 == pytest.approx(0.01 * 2.0**2 / 2, rel=1e-12)
    assert m.itae_j2_rad_s2 == pytest.approx(0.02 * 2.0**2 / 2, rel=1e-12)
    assert m.n_samples == t.size and m.window_start_s == 0.0 and m.window_end_s == 2.0


def test_cartesian_error_uses_the_link_lengths() -> None:
    t = grid(1.0)
    q_ref = np.zeros((t.size, 2))  # tip at (2, 0)
    q_true = np.zeros((t.size, 2)) + [0.0, math.pi / 2]  # tip at (1, 1)
    m = compute_metrics(t, q_ref, q_true, np.zeros_like(q_ref), ROD)
    assert m.rms_cartesian_error_m == pytest.approx(math.sqrt(2.0), rel=1e-12)
    assert m.max_cartesian_error_m == pytest.approx(math.sqrt(2.0), rel=1e-12)


def test_sawtooth_total_variation() -> None:
    # Sawtooth: rises by A/M per sample for M − 1 samples, then drops back by A·(M−1)/M.
    a, m_per = 3.0, 100
    k = np.arange(1001)
    tau1 = a * (k % m_per) / m_per
    tau = np.stack([tau1, -2.0 * tau1], axis=1)
    t = k * DT
    cycles = 10  # 1001 samples = 10 full teeth + the first sample of the 11th
    per_tooth = 2.0 * a * (m_per - 1) / m_per
    tv = torque_total_variation_nm(tau)
    assert tv == pytest.approx([cycles * per_tooth, 2.0 * cycles * per_tooth], rel=1e-12)
    z = np.zeros((t.size, 2))
    met = compute_metrics(t, z, z, tau, ROD)
    assert met.torque_total_variation_j1_nm == pytest.approx(cycles * per_tooth, rel=1e-12)
    assert met.torque_total_variation_nm == pytest.approx(3.0 * cycles * per_tooth, rel=1e-12)
    assert met.torque_tv_rate_j1_nm_s == pytest.approx(cycles * per_tooth / 1.0, rel=1e-12)
    assert met.torque_tv_rate_nm_s == pytest.approx(3.0 * cycles * per_tooth, rel=1e-12)
    assert met.peak_torque_j2_nm == pytest.approx(2.0 * a * (m_per - 1) / m_per)
    assert met.peak_torque_nm == met.peak_torque_j2_nm


def test_sine_torque_effort() -> None:
    t = np.arange(2000) * DT  # exactly two periods of 1 Hz, endpoint excluded
    tau = np.stack([5.0 * np.sin(2 * math.pi * t), np.full(t.size, 2.0)], axis=1)
    z = np.zeros((t.size, 2))
    m = compute_metrics(t, z, z, tau, ROD)
    assert m.rms_torque_j1_nm == pytest.approx(5.0 / math.sqrt(2.0), rel=1e-12)
    assert m.rms_torque_j2_nm == pytest.approx(2.0, rel=1e-12)
    assert m.peak_torque_j1_nm == pytest.approx(5.0, rel=1e-12)  # sample at t = 0.25 s
    # ∫‖τ‖² dt over [0, T], T = 1.999 s: 12.5·T − 25·sin(4πT)/(8π) + 4·T exactly; the
    # trapezoid rule's error is dt²/12·T·max|(τ²)″| = 1e-6/12·2·25·8π² ≈ 3e-4 (rel ~1e-5).
    big_t = 1.999
    exact = 12.5 * big_t - 25.0 * math.sin(4 * math.pi * big_t) / (8 * math.pi) + 4.0 * big_t
    assert m.torque_squared_integral_nm2_s == pytest.approx(exact, rel=2e-5)
    assert m.hf_torque_power_fraction_j2 == 0.0  # a constant has no fluctuating power


def test_hf_power_fraction_of_pure_sines() -> None:
    """Welch with 1 s Hann segments has 1 Hz bins and a ±2-bin main lobe, so a 1 Hz sine puts
    nothing above 10 Hz (exact up to rounding: 1e-9) and a 50 Hz sine puts everything there.
    The 50 Hz fraction is not exactly 1 because numerator (Welch, whole segments) and
    denominator (variance over all N samples) see the signal's incomplete last cycle
    differently: relative difference ≲ (samples per cycle)/N = 20/4001 ≈ 5e-3 at worst, much
    less in practice; 5e-3 is the tolerance. Off a bin centre, mean removal per segment leaks
    ~ (1/(2π·f·1 s))² of the power (≈ 1e-5 at 48.7 Hz), inside the same tolerance."""
    t = grid(4.0)
    tol = 5e-3
    assert hf_power_fraction(np.sin(2 * math.pi * 50.0 * t), FS) == pytest.approx(1.0, abs=tol)
    assert hf_power_fraction(np.sin(2 * math.pi * 1.0 * t), FS) == pytest.approx(0.0, abs=1e-9)
    assert hf_power_fraction(np.sin(2 * math.pi * 48.7 * t + 1), FS) == pytest.approx(1, abs=tol)
    assert hf_power_fraction(np.sin(2 * math.pi * 1.37 * t + 1), FS) == pytest.approx(0, abs=tol)
    # A mixture splits by power: amplitudes 1 (1 Hz) and 2 (50 Hz) → 2 / (0.5 + 2) = 0.8.
    mix = 7.0 + np.sin(2 * math.pi * t) + 2.0 * np.sin(2 * math.pi * 50.0 * t)
    assert hf_power_fraction(mix, FS) == pytest.approx(0.8, abs=tol)
    # A slow component (0.25 Hz, below the 1 Hz resolution) still counts in the denominator:
    # 0.5 / (5000 + 0.5) ≈ 1e-4, not the ~1 a PSD-only denominator would report.
    slow = 100.0 * np.sin(2 * math.pi * 0.25 * t) + np.sin(2 * math.pi * 50.0 * t)
    assert hf_power_fraction(slow, FS) == pytest.approx(0.5 / 5000.5, rel=1e-2)
    assert math.isnan(hf_power_fraction(mix, 15.0))  # cutoff above Nyquist
    assert hf_power_fraction(np.full(100, 0.1), FS) == 0.0


def test_hf_fraction_in_compute_metrics() -> None:
    t = grid(2.0)
    tau = np.stack([np.sin(2 * math.pi * 50.0 * t), 3.0 * np.sin(2 * math.pi * 1.0 * t)], 1)
    z = np.zeros((t.size, 2))
    m = compute_metrics(t, z, z, tau, ROD)
    assert m.hf_torque_power_fraction_j1 == pytest.approx(1.0, abs=1e-4)
    assert m.hf_torque_power_fraction_j2 == pytest.approx(0.0, abs=1e-4)
    assert m.hf_cutoff_hz == 10.0


def test_window_selects_samples_inclusively() -> None:
    t = grid(10.0)
    q_ref = np.zeros((t.size, 2)) + [0.2, 1.0]
    q_true = q_ref.copy()
    q_true[t < 8.0 - 1e-9] += [0.5, 0.5]  # large error outside the window only
    q_true[t >= 8.0 - 1e-9] += [0.001, 0.0]
    tau = np.zeros_like(q_ref)
    tau[t < 8.0 - 1e-9, 0] = np.arange(np.count_nonzero(t < 8.0 - 1e-9)) % 2  # chatter before
    m = compute_metrics(t, q_ref, q_true, tau, ROD, window=(8.0, 10.0))
    assert m.n_samples == 2001
    assert m.window_start_s == pytest.approx(8.0) and m.window_end_s == pytest.approx(10.0)
    assert m.max_joint_error_j1_rad == pytest.approx(0.001)
    assert m.iae_j1_rad_s == pytest.approx(0.002, rel=1e-9)
    assert m.torque_total_variation_nm == 0.0
    with pytest.raises(ValueError, match="fewer than 2 samples"):
        compute_metrics(t, q_ref, q_true, tau, ROD, window=(20.0, 30.0))


def test_per_cycle_cartesian_error() -> None:
    t = grid(10.0)
    q_ref = np.zeros((t.size, 2))  # tip at (2, 0)
    lap = np.floor(t / 4.0 + 1e-9)
    # In lap k the elbow is off by 0.01·(k + 1) rad: a tip error of 2·sin(δ/2) exactly.
    delta = 0.01 * (lap + 1)
    q_true = np.stack([np.zeros(t.size), delta], axis=1)
    cycles = per_cycle_cartesian_error(t, q_ref, q_true, ROD, period_s=4.0)
    assert [c.index for c in cycles] == [0, 1, 2]
    assert [c.complete for c in cycles] == [True, True, False]
    for c in cycles:
        d = 0.01 * (c.index + 1)
        assert c.max_cartesian_error_m == pytest.approx(2 * math.sin(d / 2), rel=1e-9)
        assert c.rms_cartesian_error_m == pytest.approx(2 * math.sin(d / 2), rel=1e-9)
        assert (c.t_start_s, c.t_end_s) == (4.0 * c.index, 4.0 * (c.index + 1))
    m = compute_metrics(t, q_ref, q_true, np.zeros_like(q_ref), ROD, period_s=4.0)
    assert m.cycles == cycles
    assert m.worst_cycle_max_cartesian_error_m == pytest.approx(2 * math.sin(0.015))
    windowed = per_cycle_cartesian_error(t, q_ref, q_true, ROD, 4.0, window=(4.0, 8.0))
    assert [(c.index, c.complete) for c in windowed] == [(1, True), (2, False)]


def test_scalars_have_units_in_their_names() -> None:
    t = grid(1.0)
    z = np.zeros((t.size, 2))
    d = compute_metrics(t, z, z + 0.01, z, ROD).scalars()
    assert all(isinstance(v, float) for v in d.values())
    unitless = {"n_samples", "hf_torque_power_fraction_j1", "hf_torque_power_fraction_j2"}
    suffixes = ("_rad", "_rad_s", "_rad_s2", "_m", "_nm", "_nm_s", "_nm2_s", "_s", "_hz")
    for key in d:
        assert key in unitless or key.endswith(suffixes), key


def test_shape_errors() -> None:
    t = grid(1.0)
    z = np.zeros((t.size, 2))
    with pytest.raises(ValueError, match="q_true"):
        compute_metrics(t, z, z[:-1], z, ROD)
    with pytest.raises(ValueError, match="strictly increasing"):
        compute_metrics(t[::-1], z, z, z, ROD)
