"""Tracking, chattering and effort metrics over a recorded run (controller spec, section 10).

Pure functions over arrays: t (N,) s, q_ref and q_true (N, 2) rad, tau (N, 2) N·m, sampled
at the control rate (uniformly; torque is the value held over the following cycle).
Everything is evaluated on a window t0 ≤ t ≤ t1 (inclusive; default: the whole run).

Definitions (e = q_true − q_ref, e_x = ‖FK(q_true) − FK(q_ref)‖ with the arm's link lengths):

- RMS/max joint error per joint, and "norm" versions over ‖e‖₂ (RMS of ‖e‖, max of ‖e‖).
- IAE = ∫|e_i| dt and ITAE = ∫(t − t0)|e_i| dt, trapezoidal rule; time in ITAE is measured
  from the start of the window.
- Torque total variation TV_i = Σ_k |τ_i[k] − τ_i[k−1]| over consecutive samples inside the
  window; its rate is TV_i / (t_last − t_first).
- RMS and peak |τ_i|; ∫‖τ‖² dt by the trapezoidal rule.
- High-frequency torque power fraction: the power of τ_i above f_c (10 Hz by default) from a
  Welch PSD (scipy.signal.welch: Hann window, 1 s segments or the whole window if shorter,
  50 % overlap, mean removed per segment; 1 Hz resolution), divided by the variance of τ_i
  over the window (see :func:`hf_power_fraction`). A constant torque gets 0; if f_c is at
  or above the Nyquist frequency the fraction is NaN.
- Per-cycle Cartesian error for periodic references: laps are [kT, (k+1)T) in run time
  (the reference starts its period at t = 0), intersected with the window; a lap only
  partly inside the window is reported with ``complete=False``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np
import numpy.typing as npt

from host.arm.model import ArmParams, FloatArray

__all__ = [
    "CycleError",
    "RunMetrics",
    "compute_metrics",
    "per_cycle_cartesian_error",
    "cartesian_error_m",
    "torque_total_variation_nm",
    "hf_power_fraction",
    "HF_CUTOFF_HZ",
]

HF_CUTOFF_HZ = 10.0


@dataclass(frozen=True, slots=True)
class CycleError:
    """Cartesian error over one lap of a periodic reference."""

    index: int
    t_start_s: float
    t_end_s: float
    complete: bool
    max_cartesian_error_m: float
    rms_cartesian_error_m: float


@dataclass(frozen=True, slots=True)
class RunMetrics:
    """Scalar metrics of one run on one window (units in the names; j1/j2 = joint 1/2)."""

    window_start_s: float
    window_end_s: float
    n_samples: int
    rms_joint_error_j1_rad: float
    rms_joint_error_j2_rad: float
    rms_joint_error_norm_rad: float
    max_joint_error_j1_rad: float
    max_joint_error_j2_rad: float
    max_joint_error_norm_rad: float
    iae_j1_rad_s: float
    iae_j2_rad_s: float
    itae_j1_rad_s2: float
    itae_j2_rad_s2: float
    rms_cartesian_error_m: float
    max_cartesian_error_m: float
    torque_total_variation_j1_nm: float
    torque_total_variation_j2_nm: float
    torque_total_variation_nm: float
    torque_tv_rate_j1_nm_s: float
    torque_tv_rate_j2_nm_s: float
    torque_tv_rate_nm_s: float
    rms_torque_j1_nm: float
    rms_torque_j2_nm: float
    peak_torque_j1_nm: float
    peak_torque_j2_nm: float
    peak_torque_nm: float
    torque_squared_integral_nm2_s: float
    hf_torque_power_fraction_j1: float
    hf_torque_power_fraction_j2: float
    hf_cutoff_hz: float
    cycles: tuple[CycleError, ...] = ()

    @property
    def worst_cycle_max_cartesian_error_m(self) -> float:
        """Largest per-lap max Cartesian error (NaN without laps)."""
        if not self.cycles:
            return math.nan
        return max(c.max_cartesian_error_m for c in self.cycles)

    def scalars(self) -> dict[str, float]:
        """All scalar metrics as a flat dict (per-cycle details left out)."""
        d = asdict(self)
        d.pop("cycles")
        return {k: float(v) for k, v in d.items()}


def _check(t: FloatArray, *arrays: tuple[str, FloatArray]) -> None:
    if t.ndim != 1 or t.size < 2:
        raise ValueError(f"t must have shape (N,) with N >= 2, got {t.shape}")
    for name, a in arrays:
        if a.shape != (t.size, 2):
            raise ValueError(f"{name} must have shape ({t.size}, 2), got {a.shape}")


def _window_mask(t: FloatArray, window: tuple[float, float] | None) -> npt.NDArray[np.bool_]:
    if window is None:
        return np.ones(t.shape, dtype=bool)
    t0, t1 = window
    if not t0 < t1:
        raise ValueError(f"window must have t0 < t1, got {window}")
    mask = (t >= t0) & (t <= t1)
    if np.count_nonzero(mask) < 2:
        raise ValueError(f"window {window} holds fewer than 2 samples")
    return mask


def cartesian_error_m(arm: ArmParams, q_ref: npt.ArrayLike, q_true: npt.ArrayLike) -> FloatArray:
    """‖FK(q_true) − FK(q_ref)‖ per sample, m."""
    d = arm.forward_kinematics(q_true) - arm.forward_kinematics(q_ref)
    result: FloatArray = np.hypot(d[..., 0], d[..., 1])
    return result


def torque_total_variation_nm(tau: npt.ArrayLike) -> FloatArray:
    """Σ_k |τ[k] − τ[k−1]| along axis 0 (per column), N·m."""
    result: FloatArray = np.sum(np.abs(np.diff(np.asarray(tau, dtype=np.float64), axis=0)), axis=0)
    return result


def hf_power_fraction(
    x: npt.ArrayLike, fs_hz: float, cutoff_hz: float = HF_CUTOFF_HZ, segment_s: float = 1.0
) -> float:
    """Fraction of the fluctuating power of x that lies above ``cutoff_hz``.

    Numerator: the Welch PSD (Hann window, segments of ``segment_s`` or the whole signal if
    shorter, 50 % overlap, mean removed per segment, density scaling) integrated over the
    bins strictly above the cutoff. Denominator: the variance of x over the whole signal.
    The denominator is not taken from the same PSD because a component within two bins of
    DC (e.g. a 0.25 Hz gravity torque) is largely removed by the per-segment mean and would
    otherwise be under-counted. The result is clipped to [0, 1]; it is 0 for a constant
    signal and NaN if the cutoff is at or above the Nyquist frequency.
    """
    xa = np.asarray(x, dtype=np.float64)
    if cutoff_hz >= fs_hz / 2.0:
        return math.nan
    # A constant signal has no fluctuating power; mean removal would leave only rounding
    # noise, whose spectrum is meaningless.
    if xa.size < 2 or float(np.ptp(xa)) <= 1e-12 * max(1.0, float(np.max(np.abs(xa)))):
        return 0.0
    from scipy.signal import welch  # here, not at import: scipy.signal takes ~0.4 s to load

    nperseg = int(min(xa.size, max(16, round(segment_s * fs_hz))))
    f, p = welch(xa, fs=fs_hz, nperseg=nperseg, detrend="constant", scaling="density")
    high = float(np.sum(p[f > cutoff_hz])) * float(f[1] - f[0])
    return min(1.0, max(0.0, high / float(np.var(xa))))


def per_cycle_cartesian_error(
    t: npt.ArrayLike,
    q_ref: npt.ArrayLike,
    q_true: npt.ArrayLike,
    arm: ArmParams,
    period_s: float,
    window: tuple[float, float] | None = None,
) -> tuple[CycleError, ...]:
    """Max and RMS Cartesian error per lap [kT, (k+1)T) of a periodic reference."""
    ta = np.asarray(t, dtype=np.float64)
    qr = np.asarray(q_ref, dtype=np.float64)
    qt = np.asarray(q_true, dtype=np.float64)
    _check(ta, ("q_ref", qr), ("q_true", qt))
    if not period_s > 0.0:
        raise ValueError(f"period_s must be > 0, got {period_s}")
    mask = _window_mask(ta, window)
    tw = ta[mask]
    ex = cartesian_error_m(arm, qr[mask], qt[mask])
    # Small tolerance so that samples at exact multiples of T land in the lap they start.
    lap = np.floor(tw / period_s + 1e-9).astype(np.int64)
    w0 = float(tw[0]) if window is None else window[0]
    w1 = float(tw[-1]) if window is None else window[1]
    dt = float(np.median(np.diff(ta)))
    out: list[CycleError] = []
    for k in np.unique(lap):
        sel = lap == k
        start, end = k * period_s, (k + 1) * period_s
        # A lap is complete if the window covers it up to the last sample before its end.
        complete = bool(w0 <= start + 1e-9 and w1 >= end - dt - 1e-9)
        e = ex[sel]
        out.append(
            CycleError(
                index=int(k),
                t_start_s=float(start),
                t_end_s=float(end),
                complete=complete,
                max_cartesian_error_m=float(np.max(e)),
                rms_cartesian_error_m=float(np.sqrt(np.mean(e * e))),
            )
        )
    return tuple(out)


def compute_metrics(
    t: npt.ArrayLike,
    q_ref: npt.ArrayLike,
    q_true: npt.ArrayLike,
    tau: npt.ArrayLike,
    arm: ArmParams,
    window: tuple[float, float] | None = None,
    period_s: float | None = None,
    hf_cutoff_hz: float = HF_CUTOFF_HZ,
) -> RunMetrics:
    """All scalar metrics of a run on ``window`` (see the module docstring for definitions).

    ``period_s`` (a periodic reference's period) adds per-lap Cartesian errors in ``cycles``.
    """
    ta = np.asarray(t, dtype=np.float64)
    qr = np.asarray(q_ref, dtype=np.float64)
    qt = np.asarray(q_true, dtype=np.float64)
    ua = np.asarray(tau, dtype=np.float64)
    _check(ta, ("q_ref", qr), ("q_true", qt), ("tau", ua))
    if np.any(np.diff(ta) <= 0.0):
        raise ValueError("t must be strictly increasing")
    mask = _window_mask(ta, window)
    tw, e, u = ta[mask], (qt - qr)[mask], ua[mask]
    span = float(tw[-1] - tw[0])
    fs = (tw.size - 1) / span
    abs_e = np.abs(e)
    e_norm = np.hypot(e[:, 0], e[:, 1])
    ex = cartesian_error_m(arm, qr[mask], qt[mask])
    rel_t = tw - tw[0]
    iae = np.trapezoid(abs_e, tw, axis=0)
    itae = np.trapezoid(rel_t[:, None] * abs_e, tw, axis=0)
    tv = torque_total_variation_nm(u)
    rms_e = np.sqrt(np.mean(e * e, axis=0))
    rms_u = np.sqrt(np.mean(u * u, axis=0))
    peak_u = np.max(np.abs(u), axis=0)
    cycles = per_cycle_cartesian_error(ta, qr, qt, arm, period_s, window) if period_s else ()
    return RunMetrics(
        window_start_s=float(tw[0]),
        window_end_s=float(tw[-1]),
        n_samples=int(tw.size),
        rms_joint_error_j1_rad=float(rms_e[0]),
        rms_joint_error_j2_rad=float(rms_e[1]),
        rms_joint_error_norm_rad=float(np.sqrt(np.mean(e_norm * e_norm))),
        max_joint_error_j1_rad=float(np.max(abs_e[:, 0])),
        max_joint_error_j2_rad=float(np.max(abs_e[:, 1])),
        max_joint_error_norm_rad=float(np.max(e_norm)),
        iae_j1_rad_s=float(iae[0]),
        iae_j2_rad_s=float(iae[1]),
        itae_j1_rad_s2=float(itae[0]),
        itae_j2_rad_s2=float(itae[1]),
        rms_cartesian_error_m=float(np.sqrt(np.mean(ex * ex))),
        max_cartesian_error_m=float(np.max(ex)),
        torque_total_variation_j1_nm=float(tv[0]),
        torque_total_variation_j2_nm=float(tv[1]),
        torque_total_variation_nm=float(tv[0] + tv[1]),
        torque_tv_rate_j1_nm_s=float(tv[0] / span),
        torque_tv_rate_j2_nm_s=float(tv[1] / span),
        torque_tv_rate_nm_s=float((tv[0] + tv[1]) / span),
        rms_torque_j1_nm=float(rms_u[0]),
        rms_torque_j2_nm=float(rms_u[1]),
        peak_torque_j1_nm=float(peak_u[0]),
        peak_torque_j2_nm=float(peak_u[1]),
        peak_torque_nm=float(np.max(peak_u)),
        torque_squared_integral_nm2_s=float(np.trapezoid(np.sum(u * u, axis=1), tw)),
        hf_torque_power_fraction_j1=hf_power_fraction(u[:, 0], fs, hf_cutoff_hz),
        hf_torque_power_fraction_j2=hf_power_fraction(u[:, 1], fs, hf_cutoff_hz),
        hf_cutoff_hz=float(hf_cutoff_hz),
        cycles=cycles,
    )
