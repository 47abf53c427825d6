"""``metrics.json``'s contents for one run: its figures, the shares derived from its counts
(what CI gates on, host/run/verdicts.py) and the list of ways it was degraded."""

from __future__ import annotations

import platform
from typing import Any

import numpy as np

from host.arm.model import ArmParams
from host.drives.client import ClientStats
from host.run.loop import RunRecord, RunSettings
from host.run.metrics import compute_metrics
from host.run.verdicts import degraded

__all__ = ["run_metrics"]


def _percentile(values: Any, q: float) -> float | None:
    arr = np.asarray(values, dtype=float)
    return float(np.percentile(arr, q)) if arr.size else None


def run_metrics(
    rec: RunRecord,
    arm: ArmParams,
    *,
    controller: str,
    preset: str | None,
    trajectory: str,
    scenario: str,
    mode: str,
    settings: RunSettings,
    stats: ClientStats,
    model_error: float,
    wall_total_s: float,
    truth_source: str = "simulation",
    seed: int = 0,
    emulator_started: bool = False,
) -> dict[str, Any]:
    """The run's metrics: tracking of the TRUE arm state (not the encoder), cost, bus counts.
    ``emulator_started``: the session started the emulator (so a missing summary of its
    counts is its own, not an attached emulator's)."""
    m: dict[str, Any] = {
        "controller": controller,
        "preset": preset,
        "trajectory": trajectory,
        "scenario": scenario,
        "mode": mode,
        "seed": seed,
        "model_error": model_error,
        "duration_s": settings.duration_s,
        "cycles": rec.cycles,
        "cycles_planned": settings.cycles,
        "control_period_s": settings.period_s,
        "partial": rec.partial,
        "stop_reason": rec.stop_reason,
        "error_source": truth_source,
    }
    sim_time = rec.cycles * settings.period_s
    if rec.cycles >= 2 and np.isfinite(rec.q).all():
        full = compute_metrics(rec.t, rec.q_ref, rec.q, rec.tau, arm)
        m.update(
            rms_joint_error_rad=full.rms_joint_error_norm_rad,
            max_joint_error_rad=full.max_joint_error_norm_rad,
            rms_joint_error_per_joint_rad=[
                full.rms_joint_error_j1_rad,
                full.rms_joint_error_j2_rad,
            ],
            max_joint_error_per_joint_rad=[
                full.max_joint_error_j1_rad,
                full.max_joint_error_j2_rad,
            ],
            rms_cartesian_error_m=full.rms_cartesian_error_m,
            max_cartesian_error_m=full.max_cartesian_error_m,
            torque_total_variation_nm=full.torque_total_variation_nm,
            torque_total_variation_per_joint_nm=[
                full.torque_total_variation_j1_nm,
                full.torque_total_variation_j2_nm,
            ],
            torque_tv_rate_nm_s=full.torque_tv_rate_nm_s,
            rms_torque_per_joint_nm=[full.rms_torque_j1_nm, full.rms_torque_j2_nm],
            peak_torque_per_joint_nm=[full.peak_torque_j1_nm, full.peak_torque_j2_nm],
        )
    else:
        for key in (
            "rms_joint_error_rad",
            "max_joint_error_rad",
            "rms_cartesian_error_m",
            "max_cartesian_error_m",
            "torque_total_variation_nm",
        ):
            m[key] = None
    s = stats
    m.update(
        wall_time_s=rec.wall_time_s,
        wall_time_total_s=wall_total_s,
        real_time_factor=(sim_time / rec.wall_time_s) if rec.wall_time_s > 0 else None,
        frames_sent=s.frames_sent,
        frames_received=s.frames_received,
        echoes_dropped=s.echoes_dropped,
        foreign_host_frames=s.foreign_host_frames,
        malformed_frames=s.malformed_frames,
        step_retries=s.step_retries,
        long_step_waits=s.long_waits,
        longest_step_wait_s=s.longest_step_wait_s,
        deadline_misses=rec.deadline_misses,
        cpu_wakeup_latency=rec.cpu_wakeup_latency,
        period_jitter_us_p50=_percentile(np.abs(rec.period_jitter_us), 50),
        period_jitter_us_p99=_percentile(np.abs(rec.period_jitter_us), 99),
        stop_kind=rec.stop_kind,
        feedback_hold_s=settings.feedback_hold_s,
        held_cycles=int(np.count_nonzero(rec.held.max(axis=1))) if rec.cycles else 0,
        max_held_cycles=int(rec.held.max()) if rec.cycles else 0,
        implausible_estimates=rec.implausible_estimates,
        controller_overruns=rec.controller_overruns,
        controller_step_us_median=_percentile(rec.step_time_us, 50),
        controller_step_us_p99=_percentile(rec.step_time_us, 99),
        machine=f"{platform.machine()}, {platform.python_implementation()} "
        f"{platform.python_version()}",
    )
    if rec.arming is not None:  # real drives: the arming check (host.run.plausibility)
        m["arming"] = rec.arming
    if rec.drive_parameters is not None:  # attached drives: the SDO check (host.drives.params)
        m["drive_parameters"] = rec.drive_parameters
    if rec.command_interface != "torque":  # setpoints for the drives' own loops
        m["command_interface"] = rec.command_interface
        m["feedforward_limited_cycles"] = [int(c) for c in rec.tau_ff_limited]
    emu = rec.emulator
    if emu is not None:
        counts = emu.get("fault_counts", {})
        m.update(
            faults=emu.get("faults", {}),
            faults_injected={k: v for k, v in counts.items() if v},
            emulator={
                k: emu.get(k)
                for k in ("reason", "compiled", "stats", "disarms", "drive_limits", "warnings")
            },
        )
    m.update(_drive_limits(emu, truth_source, emulator_started))
    m.update(_shares(m))
    m["degraded"] = degraded(m)
    cause = _disarm_cause(emu) if rec.stop_kind == "drive-fault" else None
    if cause is not None and cause[1] not in rec.stop_reason:  # it says more than the heartbeat
        m["stop_reason"] = f"{rec.stop_reason} (the emulator: node {cause[0]}: {cause[1]})"
    return m


NO_LIMIT_COUNTS_HARDWARE = (
    "real drives: CANSimple carries no limit counters; the host sees only the heartbeats' "
    "errors (in stop_reason) and Get_Torques' torque target beside its own command"
)
NO_LIMIT_COUNTS_ATTACHED = "an attached emulator: its counts are in its own --summary file"
NO_LIMIT_COUNTS_MISSING = (
    "the emulator's summary was not found: the emulator canarm started wrote no readable "
    "emulator.json (killed, or failed at exit), so its counts are lost"
)


def _shares(m: dict[str, Any]) -> dict[str, float | None]:
    """Counts as shares of the run's cycles (None when it ran none, or the count is
    unknown): what a gate or a warning compares, whatever the run's length."""
    cycles = m["cycles"]

    def share(count: Any) -> float | None:
        return count / cycles if cycles and isinstance(count, int | float) else None

    limited = m.get("torque_limited_cycles")
    counts = [c for c in limited.values() if c is not None] if isinstance(limited, dict) else []
    return {
        # lockstep has no deadlines: its count is 0, and so is its share
        "deadline_miss_share": share(m["deadline_misses"]),
        "held_cycle_share": share(m["held_cycles"]),
        "step_retry_share": share(m["step_retries"]),
        "torque_limited_share": share(max(counts)) if counts else None,
        **(
            {"feedforward_limited_share": share(max(m["feedforward_limited_cycles"]))}
            if "feedforward_limited_cycles" in m
            else {}
        ),
    }


def _drive_limits(
    emu: dict[str, Any] | None, truth_source: str, emulator_started: bool = False
) -> dict[str, Any]:
    """``drive_limits`` (per node: how often the drive limited the torque, and why),
    ``torque_limited_cycles`` (per node, the total), and where they come from."""
    limits = emu.get("drive_limits") if emu is not None else None
    if not isinstance(limits, dict):
        if truth_source == "encoder":
            why = NO_LIMIT_COUNTS_HARDWARE
        elif emulator_started:
            why = NO_LIMIT_COUNTS_MISSING
        else:
            why = NO_LIMIT_COUNTS_ATTACHED
        return {"torque_limited_cycles": None, "drive_limits": None, "drive_limits_source": why}
    return {
        "torque_limited_cycles": {n: c.get("torque_limited_cycles") for n, c in limits.items()},
        "drive_limits": limits,
        "drive_limits_source": "emulator",
        "emulator_warnings": list(emu.get("warnings") or []) if emu is not None else [],
    }


def _disarm_cause(emu: dict[str, Any] | None) -> tuple[Any, str] | None:
    """The emulator's account of the first disarm with an error: (node, reason)."""
    for event in (emu or {}).get("disarms") or []:
        if event.get("errors"):
            return event.get("node"), str(event.get("reason"))
    return None
