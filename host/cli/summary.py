"""The short table ``canarm play`` prints at the end of a run, and the files it wrote."""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["limited_text", "print_summary", "timing_rows"]

_CAUSES = (
    ("velocity limiter", "vel_limiter_cycles"),
    ("torque limit", "torque_limit_cycles"),
    ("current limit", "current_limit_cycles"),
)


def limited_text(metrics: dict[str, Any]) -> str:
    """``node 0: 120 (torque limit), node 1: 0``; ``n/a (...)`` where the drives keep no
    counts the host can read (real drives, an attached emulator, an emulator that left no
    summary)."""
    limits = metrics.get("drive_limits")
    if not isinstance(limits, dict):
        source = str(metrics.get("drive_limits_source") or "no counts")
        if source.startswith("real drives"):
            return "n/a (real drives)"
        return "n/a (no emulator summary)" if "summary was not found" in source else "n/a"
    parts = []
    for node, counts in limits.items():
        causes = ", ".join(f"{name} {counts[k]}" for name, k in _CAUSES if counts.get(k))
        absurd = counts.get("absurd_commands")
        if absurd:
            causes += (", " if causes else "") + f"{absurd} absurd commands"
        total = counts.get("torque_limited_cycles", 0)
        parts.append(f"node {node}: {total}" + (f" ({causes})" if causes else ""))
    return ", ".join(parts)


def _count(metrics: dict[str, Any], key: str, share_key: str) -> str:
    """``3528 (58.8 %)``: a count and its share of the run's cycles."""
    share = metrics.get(share_key)
    return f"{metrics.get(key, 0)}" + ("" if share is None else f" ({share * 100:.3g} %)")


def timing_rows(metrics: dict[str, Any]) -> list[tuple[str, str]]:
    """The table's timing rows: real time's deadline misses and period jitter, lockstep's
    step retries (lockstep has no deadlines, so no jitter), and the held-feedback cycles."""
    if metrics.get("mode") == "realtime":
        p50, p99 = metrics.get("period_jitter_us_p50"), metrics.get("period_jitter_us_p99")
        jitter = "n/a" if p50 is None or p99 is None else f"{p50:.0f} / {p99:.0f} µs"
        rows = [
            ("deadline misses", _count(metrics, "deadline_misses", "deadline_miss_share")),
            ("period jitter p50 / p99", jitter),
        ]
    else:
        rows = [
            ("step retries", _count(metrics, "step_retries", "step_retry_share")),
            ("period jitter p50 / p99", "n/a (lockstep)"),
        ]
    rows.append(("cycles on held feedback", _count(metrics, "held_cycles", "held_cycle_share")))
    return rows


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
        *timing_rows(metrics),
        ("controller overruns", str(metrics.get("controller_overruns", 0))),
        ("torque-limited cycles", limited_text(metrics)),
    ]
    if metrics.get("long_step_waits"):
        rows.append(
            (
                "lockstep waits for the emulator",
                f"{metrics['long_step_waits']}, longest {metrics['longest_step_wait_s']:.1f} s",
            )
        )
    script = metrics.get("script")
    if script:
        verdicts = script.get("expectations") or []
        met = sum(1 for e in verdicts if e["passed"])
        rows.append(("script expectations met", f"{met} of {len(verdicts)}"))
    for k, v in rows:
        table.add_row(k, v)
    console = Console(stderr=False)
    console.print(table)
    for line in metrics.get("emulator_warnings") or []:
        console.print(f"emulator warning: {line}", markup=False, highlight=False, soft_wrap=True)
    names = ("metrics.json", "trace.csv", bus_log, "tracking.png", "run.mcap")
    present = ", ".join(n for n in names if (out / n).exists())
    console.print(f"results in [bold]{out}[/bold]: {present}")
    if str(metrics.get("run_mcap", "")).startswith("not written"):
        console.print(f"run.mcap {metrics['run_mcap']}", markup=False, highlight=False)
