"""A fault campaign's ``report.md``: the table of its runs, what the statuses mean, why runs
stopped.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from host.studies.campaign.runs import CONTROLLER, FOLLOWING_ERROR_RAD, SURVIVE_ERROR_M, TRAJECTORY
from host.studies.inputs import PAPER, StudyInputs
from host.studies.view_links import VIEW_NOTE, view_link

__all__ = ["write_report"]


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def _ms(seconds: float | None) -> str:
    return _fmt(seconds * 1e3 if seconds is not None else None, 1)


def write_report(
    out: Path,
    rows: Sequence[dict[str, Any]],
    quick: bool,
    machine: str,
    interrupted_of: int | None = None,
    controller: tuple[str, str] = CONTROLLER,
    inputs: StudyInputs = PAPER,
) -> Path:
    """``report.md``: the table, what the statuses mean, and the crashes if any.
    ``interrupted_of``: the campaign was interrupted, and had this many runs in all.
    ``controller``: the runs' controller and preset; ``inputs``: what they ran on."""
    survive_m = SURVIVE_ERROR_M * inputs.reach_scale
    host = "" if inputs.host_config is None else f", the host config `{inputs.host_config}`"
    counts: dict[str, int] = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    title = f"# Fault campaign{' (quick)' if quick else ''}"
    lines = [title, ""]
    if interrupted_of is not None:
        lines[0] += ", interrupted"
        lines += [
            f"**Partial: interrupted: {len(rows)} of {interrupted_of} runs.** The table holds "
            "the runs that finished; the same command again (same output folder) runs only "
            "the others.",
            "",
        ]
    lines += [
        f"{len(rows)} runs through the bench ({controller[0]} ({controller[1]}) on "
        f"'{inputs.trajectory or TRAJECTORY}', scenario '{inputs.scenario}' plus each run's "
        f"faults{host}; {machine}). "
        + ", ".join(f"{n} {s}" for s, n in sorted(counts.items()))
        + ".",
        "",
        f"survived: completed within {survive_m * 1e3:g} mm of the reference; "
        "safe-stopped: a fault was detected (held feedback ran out, a drive error, a "
        f"following error over {FOLLOWING_ERROR_RAD:g} rad) and every axis was disarmed; "
        "degraded: completed outside the bound with nothing noticing; crashed: anything "
        "else. Times in simulated seconds from the onset; errors of the true arm state.",
        "",
        VIEW_NOTE,
        "",
        "| fault | level | mode | status | detect (ms) | safe (ms) | RMS e_x (mm) | "
        "max e_x (mm) | RMS vs fault-free | frames lost | injected | held cycles | retries | "
        "view |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ratio = r.get("rms_ratio")
        cells = [
            r["fault"],
            r["level"],
            r["mode"],
            r["status"],
            _ms(r.get("detect_s")),
            _ms(r.get("safe_s")),
            _fmt(r.get("rms_cartesian_error_mm")),
            _fmt(r.get("max_cartesian_error_mm")),
            f"{ratio:.2f}×" if ratio is not None else "–",
            *(_fmt(r.get(k)) for k in ("frames_lost", "faults_injected", "held_cycles")),
            _fmt(r.get("step_retries")),
            f"[view]({link})" if (link := view_link(out, r["run_id"])) else "–",
        ]
        lines.append("| " + " | ".join(str(c) for c in cells) + " |")
    stops = [r for r in rows if r.get("stop_reason")]
    if stops:
        lines += ["", "## Why runs stopped", ""]
        lines += [f"- {r['run_id']}: {r['stop_reason']}" for r in stops]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
