"""``report.md`` of ``canarm compare``, from its rows (the figures: host.studies.report_figures).

Every number in the report comes from the rows just measured; the statements of where each
controller wins and loses are computed from them, not written in advance. What it says of
the world, the reference and the arm comes from the study's inputs (the paper's, or the
user's scenario, trajectory and host config).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from host.arm.model import ArmParams
from host.studies.compare.matrix import (
    ABLATIONS,
    AMPLITUDES,
    CASES,
    HEADLINE,
    cell_rows,
    row_label,
    tracking_run,
)
from host.studies.inputs import PAPER, StudyInputs
from host.studies.report_figures import figures, window_text
from host.studies.runner import UNSTABLE_ERROR_M, WINDOW_S
from host.studies.view_links import VIEW_NOTE, view_link

__all__ = ["write_report", "PAPER_REPORTED_M"]

PAPER_REPORTED_M = {
    "at2fsmc": ("AT2FSMC (the paper's method)", 0.05),
    "fpid": ("[49] fuzzy fractional-order PID", 0.09),
    "time-sync": ("[50] time-synchronised control (not implemented here)", 0.17),
    "nns-smc": ("[51] norm-normalised sign SMC", 0.25),
}
"""[P]'s reported tracking errors; [P] never says which statistic they are (spec §10)."""

TRACKING_M = 0.005
"""'Tracks' in the verdicts: RMS Cartesian error on 8-10 s at most 5 mm (on the paper's 2 m
arm; on another, scaled by its reach)."""


def _f(value: Any, scale: float = 1.0, digits: int = 3) -> str:
    if value is None or value == "" or (isinstance(value, float) and math.isnan(value)):
        return "–"
    return f"{float(value) * scale:.{digits}f}"


def _label(row: dict[str, Any], out: Path | None) -> str:
    """The row's label, linked to its run's view if the run kept a trace."""
    link = view_link(out, str(row.get("run_id"))) if out is not None else None
    return f"[{row_label(row)}]({link})" if link else row_label(row)


def _table(
    rows: Sequence[dict[str, Any]], smc_tv: float | None = None, out: Path | None = None
) -> list[str]:
    head = (
        "| controller | status | RMS e_x (mm) | max e_x (mm) | RMS e_x full (mm) | "
        "TV rate (N·m/s) | HF power > 10 Hz | RMS τ (N·m) | in layer | step (µs) |"
    )
    lines = [head, "|" + "---|" * 10]
    for r in rows:
        tv = r.get("torque_tv_rate_nm_s")
        tv_text = _f(tv, 1.0, 0)
        if smc_tv and tv not in (None, "") and not math.isnan(float(tv)):
            tv_text += f" ({float(tv) / smc_tv:.3g}× smc)"
        lines.append(
            f"| {_label(r, out)} | {r['status']} | {_f(r.get('rms_cartesian_error_m'), 1e3)} | "
            f"{_f(r.get('max_cartesian_error_m'), 1e3)} | "
            f"{_f(r.get('rms_cartesian_error_full_m'), 1e3)} | {tv_text} | "
            f"{_f(r.get('hf_torque_power_fraction'), 1.0, 3)} | "
            f"{_f(r.get('rms_torque_nm'), 1.0, 1)} | "
            f"{_f(r.get('in_boundary_layer_fraction'), 1.0, 2)} | "
            f"{_f(r.get('step_time_us_median'), 1.0, 1)} |"
        )
    return lines


def _ok(rows: Sequence[dict[str, Any]], key: str) -> list[dict[str, Any]]:
    return [
        r
        for r in rows
        if r["status"] == "ok" and r.get(key) not in (None, "") and math.isfinite(float(r[key]))
    ]


def _verdicts(
    rows: Sequence[dict[str, Any]],
    window: tuple[float, float] = WINDOW_S,
    tracking_m: float = TRACKING_M,
) -> list[str]:
    """Where each controller wins and loses, over all cells, computed from the rows."""
    out = []
    cells = [(c, a, m) for c in CASES for a in AMPLITUDES for m in (0.0, 0.1)]
    wins_acc: dict[str, int] = {}
    wins_tv: dict[str, int] = {}
    wins_smooth_tracking: dict[str, int] = {}
    at2_beaten: list[str] = []
    at2_run = False
    for c, a, m in cells:
        cell = cell_rows(rows, c, a, m)
        acc = _ok(cell, "rms_cartesian_error_m")
        tv = _ok(cell, "torque_tv_rate_nm_s")
        if acc:
            best = min(acc, key=lambda r: float(r["rms_cartesian_error_m"]))
            wins_acc[row_label(best)] = wins_acc.get(row_label(best), 0) + 1
            at2 = [r for r in acc if r["controller"] == "at2fsmc" and r["preset"] == "tuned"]
            at2_run = at2_run or bool(at2)
            if at2:
                better = [
                    row_label(r)
                    for r in acc
                    if r["controller"] != "at2fsmc"
                    and float(r["rms_cartesian_error_m"]) < float(at2[0]["rms_cartesian_error_m"])
                ]
                if better:
                    at2_beaten.append(f"case {c}, {a}, model error {m:g}: {', '.join(better)}")
        if tv:
            best = min(tv, key=lambda r: float(r["torque_tv_rate_nm_s"]))
            wins_tv[row_label(best)] = wins_tv.get(row_label(best), 0) + 1
        tracking = [r for r in tv if float(r["rms_cartesian_error_m"]) <= tracking_m]
        if tracking:
            best = min(tracking, key=lambda r: float(r["torque_tv_rate_nm_s"]))
            wins_smooth_tracking[row_label(best)] = wins_smooth_tracking.get(row_label(best), 0) + 1
    n = len(cells)
    for name, count in sorted(wins_acc.items(), key=lambda kv: -kv[1]):
        out.append(
            f"- Most accurate (RMS e_x on {window_text(window)}) in {count} of {n} cells: "
            f"**{name}**."
        )
    for name, count in sorted(wins_tv.items(), key=lambda kv: -kv[1]):
        out.append(f"- Smoothest torque (lowest TV rate) in {count} of {n} cells: **{name}**.")
    for name, count in sorted(wins_smooth_tracking.items(), key=lambda kv: -kv[1]):
        out.append(
            f"- Smoothest torque among the runs that track to {tracking_m * 1e3:g} mm RMS or "
            f"better, in {count} of {n} cells: **{name}**."
        )
    if at2_beaten:
        out.append("- Cells where a baseline is more accurate than the tuned AT2FSMC:")
        out.extend(f"  - {line}" for line in at2_beaten)
    elif at2_run:
        out.append("- No baseline is more accurate than the tuned AT2FSMC in any cell.")
    bad = [r for r in rows if r["status"] != "ok"]
    if bad:
        out.append("- Runs that did not end well (a result, not a crash):")
        out.extend(
            f"  - {r['run_id']}: {r['status']} {r.get('stop_reason') or ''}".rstrip() for r in bad
        )
    return out


def _world(inputs: StudyInputs) -> str:
    """The scenario, as the report's first paragraph names it."""
    if inputs.scenario == "default":
        return (
            "the `default` scenario: direct drives with 16-bit absolute encoders and a PLL, 1 kHz "
            "current loops, 240/75 N·m torque limits, viscous and Coulomb friction the host does "
            "not model"
        )
    if "/" not in inputs.scenario:
        return f"the built-in `{inputs.scenario}` scenario, its own disturbances replaced"
    return f"the scenario `{inputs.scenario}`, its own `[[disturbance]]` replaced by each cell's"


def _reference(inputs: StudyInputs) -> str:
    """The matrix's reference, as the report's first paragraph names it."""
    trajectory, duration, _ = tracking_run(inputs)
    if trajectory == "circle":
        s = inputs.reach_scale
        centre = f"({1.2 * s:g}, {0.3 * s:g}) m"
        return f"the circle reference (centre {centre}, radius {0.3 * s:g} m, 4 s)"
    if inputs.trajectory_duration_s() is None:
        return f"the `{trajectory}` reference"
    return f"the reference of `{trajectory}` ({duration:g} s)"


def _window(window: tuple[float, float]) -> str:
    """A user's trajectory's metric window, as the first paragraph names it."""
    span = "all of the run" if window[0] == 0.0 else "the run's last 2 s"
    return f"the {window_text(window)} window ({span})"


def _arm(inputs: StudyInputs, arm: ArmParams) -> str:
    """The host's arm, if it is the user's: one sentence (else none)."""
    if inputs.host_config is None:
        return ""
    s = inputs.reach_scale
    return (
        f" The host's arm and joints are those of `{inputs.host_config}` (links of "
        f"{arm.l1_m:g} m and {arm.l2_m:g} m, {arm.m1_kg:g} kg and {arm.m2_kg:g} kg); the "
        f"bounds in metres scale with its reach ('unstable' past {UNSTABLE_ERROR_M * s:g} m, "
        f"'tracks' within {TRACKING_M * s * 1e3:g} mm), the paper's disturbance amplitudes "
        "do not."
    )


def write_report(
    out: Path,
    rows: Sequence[dict[str, Any]],
    arm: ArmParams,
    quick: bool,
    machine: str,
    inputs: StudyInputs = PAPER,
) -> Path:
    """``report.md`` and its figures in ``out``, from ``rows``; ``arm``: the host's arm (the
    figures' kinematics); ``inputs``: what the runs were on."""
    _, _, window = tracking_run(inputs)
    paper_window = "the paper's 8–10 s window" if window == WINDOW_S else None
    lines = [
        "# canarm compare: the AT2FSMC and its baselines through the bench",
        "",
        f"Measured on {machine}. {'Quick subset (`--quick`).' if quick else 'Full matrix.'}",
        "",
        "Every run is a full bench session: the drive emulator as its own process "
        f"({_world(inputs)}), CAN frames over udp_multicast, lockstep at 1 kHz, "
        f"{_reference(inputs)}, the paper's initial error (+0.05, −0.05) rad, "
        "and the paper's disturbance on top (case 1: a·sin(πt) N·m on both joints; case 2: tip "
        "force [a·sin(πt), a·sin(2πt)] N). The controllers see only the encoders; errors are of "
        f"the arm's true state.{_arm(inputs, arm)} Model error 0.1 scales the host's masses "
        "and inertias by 0.9. Metrics are on "
        f"{paper_window or _window(window)} "
        "unless marked full; TV rate is the torque "
        "total variation per second summed over joints; HF is the share of torque power above "
        "10 Hz (Welch); 'in layer' is the share of cycles with |s| ≤ ψ; 'step' is the median "
        "time of the host's measurement read-out plus controller step, measured under the "
        "compare's own parallel load.",
        "",
        VIEW_NOTE,
        "",
        "## Headline: case 2, a2 = 2.285, model error 0.1",
        "",
    ]
    head = cell_rows(rows, *HEADLINE)
    smc = [
        r
        for r in head
        if r["controller"] == "smc" and r.get("torque_tv_rate_nm_s") not in (None, "")
    ]
    smc_tv = float(smc[0]["torque_tv_rate_nm_s"]) if smc else None
    lines += _table(head, smc_tv, out)
    if inputs.is_paper:  # the paper's numbers are of its own world, path and arm only
        lines += _against_paper(head)
    lines += ["", "## Where each controller wins and loses", ""]
    lines += _verdicts(rows, window, TRACKING_M * inputs.reach_scale)
    closed = [r for r in rows if r.get("kind") == "closed"]
    if closed:
        lines += [
            "",
            "## Closed curves (figure-eight, case 2, a2, model error 0.1)",
            "",
            "The end effector runs the figure-eight's two closed lobes lap after lap, starting "
            "on the curve; per lap, the max and RMS Cartesian error of the true arm.",
            "",
            "| controller | status | lap | max e_x (mm) | RMS e_x (mm) |",
            "|---|---|---|---|---|",
        ]
        for r in closed:
            for lap in r.get("laps", []):
                if lap["complete"]:
                    lines.append(
                        f"| {row_label(r)} | {r['status']} | {lap['index'] + 1} | "
                        f"{_f(lap['max_cartesian_error_m'], 1e3)} | "
                        f"{_f(lap['rms_cartesian_error_m'], 1e3)} |"
                    )
    ablations = [r for r in rows if r.get("kind") == "ablation"]
    if ablations:
        names = {";".join(f"{k}={v}" for k, v in o): label for label, o in ABLATIONS}
        lines += [
            "",
            "## AT2FSMC ablations (case 2, a2, model error 0.1)",
            "",
            "Each row changes one thing of the tuned AT2FSMC (first row: unchanged).",
            "",
        ]
        base = [r for r in head if r["controller"] == "at2fsmc" and r["preset"] == "tuned"]
        rows_ab = base + [
            {**r, "preset": names.get(r.get("overrides", ""), r.get("overrides", ""))}
            for r in ablations
        ]
        lines += _table(rows_ab, out=out)
    lines += ["", "## All cells", ""]
    for case in CASES:
        for amp in AMPLITUDES:
            for me in (0.0, 0.1):
                cell = cell_rows(rows, case, amp, me)
                if not cell:
                    continue
                lines += [f"### case {case}, {amp} = {AMPLITUDES[amp]}, model error {me:g}", ""]
                lines += _table(cell, out=out)
                lines.append("")
    lines += ["## Figures", ""]
    for name, caption in figures(out, rows, arm, window):
        lines += [f"![{caption}]({name})", "", f"*{caption}*", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _against_paper(head: Sequence[dict[str, Any]]) -> list[str]:
    """The headline cell against [P]'s reported errors."""
    lines = [
        "",
        "## Against the paper's reported errors",
        "",
        "[P] reports one error per method without saying which statistic or which case. Ours, "
        "case 2, a2, model error 0.1, 8–10 s:",
        "",
        "| method | [P] (m) | ours: preset | max e_x (m) | RMS e_x (m) |",
        "|---|---|---|---|---|",
    ]
    for key, (desc, value) in PAPER_REPORTED_M.items():
        mine = [r for r in head if r["controller"] == key]
        if not mine:
            lines.append(f"| {desc} | {value} | not run | – | – |")
        for r in mine:
            lines.append(
                f"| {desc} | {value} | {r['preset']} ({r['status']}) | "
                f"{_f(r.get('max_cartesian_error_m'), 1.0, 4)} | "
                f"{_f(r.get('rms_cartesian_error_m'), 1.0, 4)} |"
            )
    return lines
