"""``report.md`` and the figures of ``canarm compare``, from its rows and saved traces.

Every number in the report comes from the rows just measured; the statements of where each
controller wins and loses are computed from them, not written in advance.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from host.arm.model import ArmParams
from host.studies.compare import ABLATIONS, AMPLITUDES, CASES, CLOSED_CURVE_PERIOD_S, WINDOW_S

__all__ = ["write_report", "PAPER_REPORTED_M"]

PAPER_REPORTED_M = {
    "at2fsmc": ("AT2FSMC (the paper's method)", 0.05),
    "fpid": ("[49] fuzzy fractional-order PID", 0.09),
    "time-sync": ("[50] time-synchronised control (not implemented here)", 0.17),
    "nns-smc": ("[51] norm-normalised sign SMC", 0.25),
}
"""[P]'s reported tracking errors; [P] never says which statistic they are (spec §10)."""

HEADLINE = (2, "a2", 0.1)
TRACKING_M = 0.005
"""'Tracks' in the verdicts: RMS Cartesian error on 8-10 s at most 5 mm."""


def _f(value: Any, scale: float = 1.0, digits: int = 3) -> str:
    if value is None or value == "" or (isinstance(value, float) and math.isnan(value)):
        return "–"
    return f"{float(value) * scale:.{digits}f}"


def _label(row: dict[str, Any]) -> str:
    return f"{row['controller']} ({row['preset']})"


def _cell(rows: Sequence[dict[str, Any]], case: int, amp: str, me: float) -> list[dict[str, Any]]:
    return [
        r
        for r in rows
        if r.get("kind", "matrix") == "matrix"
        and r["case"] == case
        and r["amplitude"] == amp
        and abs(float(r["model_error"]) - me) < 1e-9
    ]


def _table(rows: Sequence[dict[str, Any]], smc_tv: float | None = None) -> list[str]:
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
            f"| {_label(r)} | {r['status']} | {_f(r.get('rms_cartesian_error_m'), 1e3)} | "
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


def _verdicts(rows: Sequence[dict[str, Any]]) -> list[str]:
    """Where each controller wins and loses, over all cells, computed from the rows."""
    out = []
    cells = [(c, a, m) for c in CASES for a in AMPLITUDES for m in (0.0, 0.1)]
    wins_acc: dict[str, int] = {}
    wins_tv: dict[str, int] = {}
    wins_smooth_tracking: dict[str, int] = {}
    at2_beaten: list[str] = []
    for c, a, m in cells:
        cell = _cell(rows, c, a, m)
        acc = _ok(cell, "rms_cartesian_error_m")
        tv = _ok(cell, "torque_tv_rate_nm_s")
        if acc:
            best = min(acc, key=lambda r: float(r["rms_cartesian_error_m"]))
            wins_acc[_label(best)] = wins_acc.get(_label(best), 0) + 1
            at2 = [r for r in acc if r["controller"] == "at2fsmc" and r["preset"] == "tuned"]
            if at2:
                better = [
                    _label(r)
                    for r in acc
                    if r["controller"] != "at2fsmc"
                    and float(r["rms_cartesian_error_m"]) < float(at2[0]["rms_cartesian_error_m"])
                ]
                if better:
                    at2_beaten.append(f"case {c}, {a}, model error {m:g}: {', '.join(better)}")
        if tv:
            best = min(tv, key=lambda r: float(r["torque_tv_rate_nm_s"]))
            wins_tv[_label(best)] = wins_tv.get(_label(best), 0) + 1
        tracking = [r for r in tv if float(r["rms_cartesian_error_m"]) <= TRACKING_M]
        if tracking:
            best = min(tracking, key=lambda r: float(r["torque_tv_rate_nm_s"]))
            wins_smooth_tracking[_label(best)] = wins_smooth_tracking.get(_label(best), 0) + 1
    n = len(cells)
    for name, count in sorted(wins_acc.items(), key=lambda kv: -kv[1]):
        out.append(f"- Most accurate (RMS e_x on 8–10 s) in {count} of {n} cells: **{name}**.")
    for name, count in sorted(wins_tv.items(), key=lambda kv: -kv[1]):
        out.append(f"- Smoothest torque (lowest TV rate) in {count} of {n} cells: **{name}**.")
    for name, count in sorted(wins_smooth_tracking.items(), key=lambda kv: -kv[1]):
        out.append(
            f"- Smoothest torque among the runs that track to {TRACKING_M * 1e3:g} mm RMS or "
            f"better, in {count} of {n} cells: **{name}**."
        )
    if at2_beaten:
        out.append("- Cells where a baseline is more accurate than the tuned AT2FSMC:")
        out.extend(f"  - {line}" for line in at2_beaten)
    else:
        out.append("- No baseline is more accurate than the tuned AT2FSMC in any cell.")
    bad = [r for r in rows if r["status"] != "ok"]
    if bad:
        out.append("- Runs that did not end well (a result, not a crash):")
        out.extend(
            f"  - {r['run_id']}: {r['status']} {r.get('stop_reason') or ''}".rstrip() for r in bad
        )
    return out


def _load(runs: Path, run_id: str) -> dict[str, np.ndarray] | None:
    path = runs / f"{run_id}.npz"
    if not path.exists():
        return None
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def _figures(out: Path, rows: Sequence[dict[str, Any]], arm: ArmParams) -> list[tuple[str, str]]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from host.controllers.fuzzy.system import (
        IT2FLS,
        InputPartition,
        blurred_triangle_sets,
        paper_rule_base,
    )

    runs = out / "runs"
    figs: list[tuple[str, str]] = []

    def save(fig: Any, name: str, caption: str) -> None:
        fig.savefig(out / name, dpi=100)
        plt.close(fig)
        figs.append((name, caption))

    def tuned_first(cell: list[dict[str, Any]]) -> list[dict[str, Any]]:
        best: dict[str, dict[str, Any]] = {}
        for r in cell:
            if r["controller"] not in best or r["preset"] == "tuned":
                best[r["controller"]] = r
        return list(best.values())

    # Figs. 8-13: end-joint tracking per case (a2, model error 0.1).
    for case in CASES:
        cell = tuned_first(_cell(rows, case, "a2", 0.1))
        if not cell:
            continue
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True, constrained_layout=True)
        plotted_ref = False
        for r in cell:
            z = _load(runs, r["run_id"])
            if z is None:
                continue
            if not plotted_ref:
                ax1.plot(z["t"], z["q_ref"][:, 1], "k--", lw=1.2, label="reference")
                plotted_ref = True
            ax1.plot(z["t"], z["q"][:, 1], lw=0.9, label=_label(r))
            ax2.plot(z["t"], (z["q"][:, 1] - z["q_ref"][:, 1]) * 1e3, lw=0.8, label=_label(r))
        ax1.set(ylabel="q2 [rad]", title=f"End joint tracking, case {case}, a2, model error 0.1")
        ax1.legend(fontsize=7, ncol=2)
        ax2.set(xlabel="t [s]", ylabel="e2 [mrad]", ylim=(-20, 20))
        ax2.axvspan(*WINDOW_S, color="0.9")
        save(
            fig,
            f"fig_tracking_case{case}.png",
            f"End joint (q2) tracking and error, case {case} (cf. [P] Figs. 8–13); "
            "shaded: the 8–10 s window.",
        )

    # Torque signals: chattering.
    cell = _cell(rows, *HEADLINE)
    fig, axes = plt.subplots(
        len(cell) or 1,
        1,
        figsize=(9, 1.6 * max(1, len(cell))),
        sharex=True,
        constrained_layout=True,
    )
    axes = np.atleast_1d(axes)
    for ax, r in zip(axes, cell, strict=False):
        z = _load(runs, r["run_id"])
        if z is None:
            continue
        mask = (z["t"] >= WINDOW_S[0]) & (z["t"] <= WINDOW_S[1])
        ax.plot(z["t"][mask], z["tau"][mask, 0], lw=0.6, label="τ1")
        ax.plot(z["t"][mask], z["tau"][mask, 1], lw=0.6, label="τ2")
        ax.set_ylabel("N·m", fontsize=7)
        ax.set_title(_label(r), fontsize=8)
    axes[-1].set_xlabel("t [s]")
    save(
        fig,
        "fig_torque.png",
        "Joint torques on 8–10 s, case 2, a2, model error 0.1: chattering shows as fast switching.",
    )

    # psi(t) and the adapted switching gain.
    at2 = [r for r in _cell(rows, *HEADLINE) if r["controller"] == "at2fsmc"]
    if at2:
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(9, 5), sharex=True, constrained_layout=True)
        for r in at2:
            z = _load(runs, r["run_id"])
            if z is None or "diag_psi" not in z:
                continue
            for j in (0, 1):
                ax1.plot(z["t"], z["diag_psi"][:, j], lw=0.9, label=f"{r['preset']} ψ{j + 1}")
                ax2.plot(z["t"], z["diag_k_bar"][:, j], lw=0.9, label=f"{r['preset']} K̄{j + 1}")
        ax1.set(
            ylabel="ψ [rad/s]",
            yscale="log",
            title="AT2FSMC boundary layer and adapted gain, case 2, a2, model error 0.1",
        )
        ax1.legend(fontsize=7, ncol=2)
        ax2.set(xlabel="t [s]", ylabel="K̄ = max |q̂| [rad/s²]")
        ax2.legend(fontsize=7, ncol=2)
        save(
            fig,
            "fig_psi_gain.png",
            "AT2FSMC ψ(t) (Eq. 20) and the adapted switching amplitude K̄(t) = max_j |q̂_ij|.",
        )

    # Figs. 4-5: type-1 and interval type-2 membership functions.
    x = np.linspace(-1.0, 1.0, 401)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.2), constrained_layout=True)
    for ax, blur, title in (
        (ax1, 0.0, "Type-1 sets (cf. Fig. 4)"),
        (ax2, 0.2, "Interval type-2 sets, δ = 0.2 (cf. Fig. 5)"),
    ):
        sets = blurred_triangle_sets(blur=blur)
        part = InputPartition(sets)
        lo, hi = part.memberships(x)
        for i, s in enumerate(sets):
            line = ax.plot(x, hi[:, i], lw=1.2, label=s.name)[0]
            if blur:
                ax.plot(x, lo[:, i], "--", lw=1.0, color=line.get_color())
                ax.fill_between(x, lo[:, i], hi[:, i], color=line.get_color(), alpha=0.15)
        ax.set(xlabel="normalised input (s/ψ or ṡ/(βψ))", ylabel="μ", title=title)
        ax.legend(fontsize=7, ncol=5)
    save(
        fig,
        "fig_membership.png",
        "Membership functions: type-1 (left) and the upper (solid) and lower (dashed) MFs "
        "of the IT2 sets (right).",
    )

    # The type-2 control surface with the initial consequents.
    antecedents, labels = paper_rule_base()
    fls = IT2FLS([InputPartition(blurred_triangle_sets())] * 2, antecedents)
    g = np.linspace(-1.0, 1.0, 61)
    xs, ys = np.meshgrid(g, g)
    pts = np.column_stack([xs.ravel(), ys.ravel()])
    gamma = fls.evaluate(pts, 5.0 * labels).y.reshape(xs.shape)
    fig = plt.figure(figsize=(6.5, 5), constrained_layout=True)
    ax3 = fig.add_subplot(projection="3d")
    ax3.plot_surface(xs, ys, gamma, cmap="viridis", linewidth=0)
    ax3.set(
        xlabel="s/ψ",
        ylabel="ṡ/(βψ)",
        zlabel="γ [rad/s²]",
        title="IT2 switching surface, q(0) = 5·v(label)",
    )
    save(
        fig,
        "fig_surface.png",
        "The interval type-2 control surface γ(s/ψ, ṡ/(βψ)) with Table 1's rules and q(0) (EIASC).",
    )

    # Fig. 15: the closed curves.
    closed = [r for r in rows if r.get("kind") == "closed"]
    if closed:
        fig, ax = plt.subplots(figsize=(7, 5), constrained_layout=True)
        plotted_ref = False
        for r in tuned_first(closed):
            z = _load(runs, r["run_id"])
            if z is None:
                continue
            if not plotted_ref:
                p = arm.forward_kinematics(z["q_ref"].astype(np.float64))
                ax.plot(p[:, 0], p[:, 1], "k--", lw=1.4, label="reference")
                plotted_ref = True
            p = arm.forward_kinematics(z["q"].astype(np.float64))
            ax.plot(p[:, 0], p[:, 1], lw=0.8, label=_label(r))
        ax.set(
            xlabel="x [m]",
            ylabel="y [m]",
            title="Closed curves (cf. Fig. 15), case 2, a2, model error 0.1",
        )
        ax.set_aspect("equal", adjustable="datalim")
        ax.legend(fontsize=7)
        save(
            fig,
            "fig_closed_curve.png",
            f"End-effector paths on the figure-eight ({CLOSED_CURVE_PERIOD_S:g} s per lap), "
            "starting on the curve.",
        )
    return figs


def write_report(
    out: Path, rows: Sequence[dict[str, Any]], arm: ArmParams, quick: bool, machine: str
) -> Path:
    lines = [
        "# canarm compare: the AT2FSMC and its baselines through the bench",
        "",
        f"Measured on {machine}. {'Quick subset (`--quick`).' if quick else 'Full matrix.'}",
        "",
        "Every run is a full bench session: the drive emulator as its own process (the "
        "`default` scenario: direct drives with 16-bit absolute encoders and a PLL, 1 kHz "
        "current loops, 240/75 N·m torque limits, viscous and Coulomb friction the host does "
        "not model), CAN frames over udp_multicast, lockstep at 1 kHz, the circle reference "
        "(centre (1.2, 0.3) m, radius 0.3 m, 4 s), the paper's initial error (+0.05, −0.05) rad, "
        "and the paper's disturbance on top (case 1: a·sin(πt) N·m on both joints; case 2: tip "
        "force [a·sin(πt), a·sin(2πt)] N). The controllers see only the encoders; errors are of "
        "the arm's true state. Model error 0.1 scales the host's masses and inertias by 0.9. "
        "Metrics are on the paper's 8–10 s window unless marked full; TV rate is the torque "
        "total variation per second summed over joints; HF is the share of torque power above "
        "10 Hz (Welch); 'in layer' is the share of cycles with |s| ≤ ψ; 'step' is the median "
        "time of the host's measurement read-out plus controller step, measured under the "
        "compare's own parallel load.",
        "",
        "## Headline: case 2, a2 = 2.285, model error 0.1",
        "",
    ]
    head = _cell(rows, *HEADLINE)
    smc = [
        r
        for r in head
        if r["controller"] == "smc" and r.get("torque_tv_rate_nm_s") not in (None, "")
    ]
    smc_tv = float(smc[0]["torque_tv_rate_nm_s"]) if smc else None
    lines += _table(head, smc_tv)
    lines += [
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
    lines += ["", "## Where each controller wins and loses", ""]
    lines += _verdicts(rows)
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
                        f"| {_label(r)} | {r['status']} | {lap['index'] + 1} | "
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
        lines += _table(rows_ab)
    lines += ["", "## All cells", ""]
    for case in CASES:
        for amp in AMPLITUDES:
            for me in (0.0, 0.1):
                cell = _cell(rows, case, amp, me)
                if not cell:
                    continue
                lines += [f"### case {case}, {amp} = {AMPLITUDES[amp]}, model error {me:g}", ""]
                lines += _table(cell)
                lines.append("")
    lines += ["## Figures", ""]
    for name, caption in _figures(out, rows, arm):
        lines += [f"![{caption}]({name})", "", f"*{caption}*", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
