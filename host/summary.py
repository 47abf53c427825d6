"""``metrics.json`` contents and the short table ``canarm play`` prints."""

from __future__ import annotations

import platform
from pathlib import Path
from typing import Any

import numpy as np

from .arm_model import ArmParams
from .client import ClientStats
from .metrics import compute_metrics
from .runner import RunRecord, RunSettings

__all__ = ["run_metrics", "print_summary"]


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
) -> dict[str, Any]:
    """The run's metrics: tracking of the TRUE arm state (not the encoder), cost, bus counts."""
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
        deadline_misses=rec.deadline_misses,
        cpu_wakeup_latency=rec.cpu_wakeup_latency,
        period_jitter_us_p50=_percentile(np.abs(rec.period_jitter_us), 50),
        period_jitter_us_p99=_percentile(np.abs(rec.period_jitter_us), 99),
        stop_kind=rec.stop_kind,
        feedback_hold_s=settings.feedback_hold_s,
        held_cycles=int(np.count_nonzero(rec.held.max(axis=1))) if rec.cycles else 0,
        max_held_cycles=int(rec.held.max()) if rec.cycles else 0,
        implausible_estimates=rec.implausible_estimates,
        controller_step_us_median=_percentile(rec.step_time_us, 50),
        controller_step_us_p99=_percentile(rec.step_time_us, 99),
        machine=f"{platform.machine()}, {platform.python_implementation()} "
        f"{platform.python_version()}",
    )
    emu = rec.emulator
    if emu is not None:
        counts = emu.get("fault_counts", {})
        m.update(
            faults=emu.get("faults", {}),
            faults_injected={k: v for k, v in counts.items() if v},
            emulator={k: emu.get(k) for k in ("reason", "compiled", "stats", "disarms")},
        )
    return m


def print_summary(metrics: dict[str, Any], out: Path, bus_log: str = "bus.log") -> None:
    """The run's table, then the files it wrote in ``out`` (its bus log is ``bus_log``: an
    older run's log of another format in the same folder is not this run's)."""
    from rich.console import Console
    from rich.table import Table

    def fmt(key: str, scale: float = 1.0, unit: str = "", digits: int = 3) -> str:
        v = metrics.get(key)
        return "n/a" if v is None else f"{v * scale:.{digits}f}{unit}"

    table = Table(
        title=f"canarm play: {metrics['controller']} on {metrics['trajectory']}", show_header=False
    )
    table.add_column("metric", style="bold")
    table.add_column("value", justify="right")
    rows = [
        ("scenario / mode", f"{metrics['scenario']} / {metrics['mode']}"),
        (
            "cycles",
            f"{metrics['cycles']} of {metrics['cycles_planned']}"
            + (" (PARTIAL)" if metrics["partial"] else ""),
        ),
        ("RMS Cartesian error", fmt("rms_cartesian_error_m", 1e3, " mm")),
        ("max Cartesian error", fmt("max_cartesian_error_m", 1e3, " mm")),
        ("RMS joint error", fmt("rms_joint_error_rad", 1e3, " mrad")),
        ("torque total variation", fmt("torque_total_variation_nm", 1.0, " N·m", 1)),
        ("real-time factor", fmt("real_time_factor", 1.0, "x", 2)),
        ("frames sent / received", f"{metrics['frames_sent']} / {metrics['frames_received']}"),
        (
            "deadline misses / step retries",
            f"{metrics['deadline_misses']} / {metrics['step_retries']}",
        ),
    ]
    for k, v in rows:
        table.add_row(k, v)
    console = Console(stderr=False)
    console.print(table)
    names = ("metrics.json", "trace.csv", bus_log, "tracking.png")
    present = ", ".join(n for n in names if (out / n).exists())
    console.print(f"results in [bold]{out}[/bold]: {present}")
