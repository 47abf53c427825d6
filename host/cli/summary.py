"""The short table ``canarm play`` prints at the end of a run, and the files it wrote."""

from __future__ import annotations

from pathlib import Path
from typing import Any

__all__ = ["limited_text", "print_summary"]

_CAUSES = (
    ("velocity limiter", "vel_limiter_cycles"),
    ("torque limit", "torque_limit_cycles"),
    ("current limit", "current_limit_cycles"),
)


def limited_text(metrics: dict[str, Any]) -> str:
    """``node 0: 120 (torque limit), node 1: 0``; ``n/a (...)`` where the drives keep no
    counts the host can read (real drives, an attached emulator)."""
    limits = metrics.get("drive_limits")
    if not isinstance(limits, dict):
        source = str(metrics.get("drive_limits_source") or "no counts")
        return "n/a (real drives)" if source.startswith("real drives") else "n/a"
    parts = []
    for node, counts in limits.items():
        causes = ", ".join(f"{name} {counts[k]}" for name, k in _CAUSES if counts.get(k))
        absurd = counts.get("absurd_commands")
        if absurd:
            causes += (", " if causes else "") + f"{absurd} absurd commands"
        total = counts.get("torque_limited_cycles", 0)
        parts.append(f"node {node}: {total}" + (f" ({causes})" if causes else ""))
    return ", ".join(parts)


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
    for k, v in rows:
        table.add_row(k, v)
    console = Console(stderr=False)
    console.print(table)
    for line in metrics.get("emulator_warnings") or []:
        console.print(f"emulator warning: {line}", markup=False, highlight=False, soft_wrap=True)
    names = ("metrics.json", "trace.csv", bus_log, "tracking.png")
    present = ", ".join(n for n in names if (out / n).exists())
    console.print(f"results in [bold]{out}[/bold]: {present}")
