"""One run of a study through the bench, and the status and metric columns of its row:
shared by ``compare``, ``faults`` and ``sweep``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from host.arm.model import ArmParams
from host.config import HostConfig, check_joint_limits
from host.run.loop import RunRecord, RunSettings
from host.run.metrics import compute_metrics, hf_power_fraction
from host.run.plan import plan_run
from host.run.session import BusChoice, SessionResult, run_session

__all__ = [
    "BATCH_STEP_WAIT_S",
    "UNSTABLE_ERROR_M",
    "WINDOW_S",
    "record_metrics",
    "run_through_bench",
]

BATCH_STEP_WAIT_S = 120.0
"""A batch run's longest wait for one lockstep step (a step takes about a millisecond; a
paused or starved emulator is waited for, one that is wedged ends its run as an error)."""

WINDOW_S = (8.0, 10.0)
"""The paper's evaluation window (s): the windowed metrics are taken over it."""
UNSTABLE_ERROR_M = 0.5
"""A run whose Cartesian error passes this is called unstable (the paper's arm is 2 m long;
on another arm the studies scale it by its reach over 2 m)."""


def _combined_hf(tau: np.ndarray, fs: float) -> float:
    """Share of torque power above 10 Hz, both joints together (power-weighted)."""
    var = np.var(tau, axis=0)
    if not np.all(np.isfinite(var)) or var.sum() <= 0:
        return math.nan
    fractions = np.array([hf_power_fraction(tau[:, j], fs) for j in range(tau.shape[1])])
    return float(np.sum(fractions * var) / var.sum())


def record_metrics(
    rec: RunRecord,
    arm: ArmParams,
    wall: float,
    window: tuple[float, float] = WINDOW_S,
    unstable_error_m: float = UNSTABLE_ERROR_M,
) -> dict[str, Any]:
    """A run's status and metric columns: over the whole run (``*_full_m``) and, when the run
    covered all of it, over ``window`` (s); unstable past ``unstable_error_m``. Shared by
    ``compare`` and ``sweep``."""
    row: dict[str, Any] = {
        "cycles": rec.cycles,
        "wall_time_s": round(wall, 3),
        "stop_reason": rec.stop_reason,
        "step_time_us_median": float(np.median(rec.step_time_us)) if rec.cycles else math.nan,
    }
    finite = rec.cycles >= 2 and bool(np.isfinite(rec.q).all() and np.isfinite(rec.tau).all())
    if finite:
        full = compute_metrics(rec.t, rec.q_ref, rec.q, rec.tau, arm)
        row.update(
            rms_cartesian_error_full_m=full.rms_cartesian_error_m,
            max_cartesian_error_full_m=full.max_cartesian_error_m,
        )
        if not rec.partial and rec.t[-1] > window[1] - 0.01:  # the whole window ran
            w = compute_metrics(rec.t, rec.q_ref, rec.q, rec.tau, arm, window=window)
            mask = (rec.t >= window[0]) & (rec.t <= window[1])
            tau_w = rec.tau[mask]
            row.update(
                rms_cartesian_error_m=w.rms_cartesian_error_m,
                max_cartesian_error_m=w.max_cartesian_error_m,
                rms_joint_error_rad=w.rms_joint_error_norm_rad,
                max_joint_error_rad=w.max_joint_error_norm_rad,
                torque_tv_rate_nm_s=w.torque_tv_rate_nm_s,
                hf_torque_power_fraction=_combined_hf(tau_w, 1.0 / float(rec.t[1] - rec.t[0])),
                rms_torque_nm=float(np.sqrt(np.mean(np.sum(tau_w**2, axis=1)))),
                peak_torque_nm=w.peak_torque_nm,
            )
            layer = rec.diagnostics.get("in_boundary_layer")
            if layer is not None:
                row["in_boundary_layer_fraction"] = float(np.mean(layer[mask]))
    if rec.partial and "drive fault" in rec.stop_reason:
        row["status"] = "drive-fault"
    elif rec.partial:
        row["status"] = "stopped"
    elif not finite or row.get("max_cartesian_error_full_m", math.inf) > unstable_error_m:
        row["status"] = "unstable"
    else:
        row["status"] = "ok"
    return row


def run_through_bench(
    controller: str,
    preset: str,
    overrides: Mapping[str, str],
    model_error: float,
    trajectory: str,
    settings: RunSettings,
    scenario: str,
    work: Path,
    initial_error: tuple[float, float],
    seed: int = 0,
    host: HostConfig | None = None,
    interpolation: str | None = None,
) -> SessionResult:
    """One full bench session (emulator process on a private udp_multicast bus, lockstep)
    with controller diagnostics recorded; ``work`` gets the emulator's log. ``host``: the
    arm and joints (default: the default host config), whose joint limits the reference
    (plus ``initial_error``) must keep, as ``canarm play``'s. Raises CanarmError when the
    run cannot start. Shared by ``compare``, ``faults`` and ``sweep``."""
    host = host or HostConfig()
    if settings.max_step_wait_s is None:  # no worker waits for ever on a wedged emulator
        settings = replace(settings, max_step_wait_s=BATCH_STEP_WAIT_S)
    plan = plan_run(
        host,
        settings,
        controller,
        preset,
        overrides,
        trajectory,
        model_error,
        interpolation=interpolation,
    )
    check_joint_limits(host, plan.ref.t, plan.ref.q + np.asarray(initial_error))
    work.mkdir(parents=True, exist_ok=True)
    return run_session(
        plan.controller,
        plan.ref,
        settings,
        host,
        BusChoice(scenario=scenario, seed=seed),
        work,
        initial_error=initial_error,
        record_diagnostics=True,
        log_bus=False,
    )
