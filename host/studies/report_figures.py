"""The figures of ``canarm compare``'s report, drawn from its rows and saved traces
(``runs/<id>.npz``): tracking and torque in the headline cell, the fuzzy surface, the
closed-curve paths.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from host.arm.model import ArmParams
from host.studies.compare.matrix import (
    CASES,
    CLOSED_CURVE_PERIOD_S,
    HEADLINE,
    cell_rows,
    row_label,
)
from host.studies.runner import WINDOW_S
from host.studies.store import RUNS_DIR

__all__ = ["figures", "window_text"]


def window_text(window: tuple[float, float]) -> str:
    """A metric window as the report writes it: ``8–10 s``."""
    return f"{window[0]:g}–{window[1]:g} s"


def _load(runs: Path, run_id: str) -> dict[str, np.ndarray] | None:
    path = runs / f"{run_id}.npz"
    if not path.exists():
        return None
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def figures(
    out: Path,
    rows: Sequence[dict[str, Any]],
    arm: ArmParams,
    window: tuple[float, float] = WINDOW_S,
) -> list[tuple[str, str]]:
    """Draw the figures into ``out``; their file names and captions, in order. ``arm``: the
    host's (the closed curves' kinematics); ``window``: the tracking runs' metric window."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from host.controllers.fuzzy.system import (
        IT2FLS,
        InputPartition,
        blurred_triangle_sets,
        paper_rule_base,
    )

    runs = out / RUNS_DIR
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
        cell = tuned_first(cell_rows(rows, case, "a2", 0.1))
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
            ax1.plot(z["t"], z["q"][:, 1], lw=0.9, label=row_label(r))
            ax2.plot(z["t"], (z["q"][:, 1] - z["q_ref"][:, 1]) * 1e3, lw=0.8, label=row_label(r))
        ax1.set(ylabel="q2 [rad]", title=f"End joint tracking, case {case}, a2, model error 0.1")
        ax1.legend(fontsize=7, ncol=2)
        ax2.set(xlabel="t [s]", ylabel="e2 [mrad]", ylim=(-20, 20))
        ax2.axvspan(*window, color="0.9")
        save(
            fig,
            f"fig_tracking_case{case}.png",
            f"End joint (q2) tracking and error, case {case} (cf. [P] Figs. 8–13); "
            f"shaded: the {window_text(window)} window.",
        )

    # Torque signals: chattering.
    cell = cell_rows(rows, *HEADLINE)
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
        mask = (z["t"] >= window[0]) & (z["t"] <= window[1])
        ax.plot(z["t"][mask], z["tau"][mask, 0], lw=0.6, label="τ1")
        ax.plot(z["t"][mask], z["tau"][mask, 1], lw=0.6, label="τ2")
        ax.set_ylabel("N·m", fontsize=7)
        ax.set_title(row_label(r), fontsize=8)
    axes[-1].set_xlabel("t [s]")
    save(
        fig,
        "fig_torque.png",
        f"Joint torques on {window_text(window)}, case 2, a2, model error 0.1: chattering shows "
        "as fast switching.",
    )

    # psi(t) and the adapted switching gain.
    at2 = [r for r in cell_rows(rows, *HEADLINE) if r["controller"] == "at2fsmc"]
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
            ax.plot(p[:, 0], p[:, 1], lw=0.8, label=row_label(r))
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
