"""Run results on disk: ``trace.csv``, ``metrics.json`` and ``tracking.png``.

``trace.csv`` carries simulated time only, formatted deterministically, so two lockstep runs
with the same scenario and seed give byte-identical files. Wall-clock figures go to
``metrics.json``.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import tempfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Any

import numpy as np

from host.arm.model import ArmParams
from host.run.loop import RunRecord

__all__ = [
    "TRACE_COLUMNS",
    "replace_atomically",
    "write_atomic",
    "write_trace",
    "write_metrics",
    "plot_tracking",
]


def replace_atomically(path: Path, write: Callable[[IO[bytes]], object]) -> None:
    """Write ``path`` through ``write`` so that a reader (or a later run) sees all of it or
    none: a temporary file beside it, fsync, rename (the resumable sweeps, comparisons and
    campaigns keep their finished runs this way)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        os.fchmod(fd, 0o644)  # mkstemp's 0600 is for secrets; these are results
        with os.fdopen(fd, "wb") as fh:
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` so that a reader (or a later run) sees all of it or none."""
    replace_atomically(path, lambda fh: fh.write(text.encode("utf-8")))


TRACE_COLUMNS = (
    "t",
    "q1_ref",
    "q2_ref",
    "q1",
    "q2",
    "dq1",
    "dq2",
    "q1_meas",
    "q2_meas",
    "dq1_meas",
    "dq2_meas",
    "tau1",
    "tau2",
)


def write_trace(path: Path, rec: RunRecord) -> None:
    """One row per control cycle; floats with 17 significant digits (exact round trip)."""
    cols = np.column_stack([rec.t, rec.q_ref, rec.q, rec.dq, rec.q_meas, rec.dq_meas, rec.tau])
    with open(path, "w", encoding="utf-8", newline="") as fh:
        fh.write(",".join(TRACE_COLUMNS) + "\n")
        for row in cols:
            fh.write(f"{row[0]:.6f}," + ",".join(f"{v:.17g}" for v in row[1:]) + "\n")


def _jsonable(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, np.floating | np.integer):
        return _jsonable(value.item())
    if isinstance(value, Mapping):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    return value


def write_metrics(path: Path, metrics: Mapping[str, Any]) -> None:
    path.write_text(json.dumps(_jsonable(metrics), indent=2) + "\n", encoding="utf-8")


def plot_tracking(path: Path, rec: RunRecord, arm: ArmParams, title: str) -> None:
    """Reference against the true arm: joints, the Cartesian path, and the errors."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p_ref = arm.forward_kinematics(rec.q_ref)
    p = arm.forward_kinematics(rec.q)
    e_cart_mm = np.linalg.norm(p - p_ref, axis=1) * 1e3
    fig, axes = plt.subplots(2, 2, figsize=(11, 7.5), constrained_layout=True)
    ax = axes[0, 0]
    for j, colour in ((0, "tab:blue"), (1, "tab:orange")):
        ax.plot(rec.t, rec.q_ref[:, j], "--", color=colour, lw=1.2, label=f"q{j + 1} reference")
        ax.plot(rec.t, rec.q[:, j], "-", color=colour, lw=0.9, alpha=0.8, label=f"q{j + 1} true")
    ax.set(xlabel="t [s]", ylabel="angle [rad]", title="Joint tracking")
    ax.legend(fontsize=8, ncol=2)
    ax = axes[0, 1]
    ax.plot(p_ref[:, 0], p_ref[:, 1], "--", color="tab:red", lw=1.2, label="reference")
    ax.plot(p[:, 0], p[:, 1], "-", color="tab:blue", lw=0.8, label="true end effector")
    ax.set(xlabel="x [m]", ylabel="y [m]", title="Cartesian path")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=8)
    ax = axes[1, 0]
    e = (rec.q - rec.q_ref) * 1e3
    ax.plot(rec.t, e[:, 0], lw=0.8, label="e1")
    ax.plot(rec.t, e[:, 1], lw=0.8, label="e2")
    ax.set(xlabel="t [s]", ylabel="joint error [mrad]", title="Joint error (true state)")
    ax.legend(fontsize=8)
    ax = axes[1, 1]
    ax.plot(rec.t, e_cart_mm, lw=0.8, color="tab:green")
    ax.set(xlabel="t [s]", ylabel="|p - p_ref| [mm]", title="Cartesian error (true state)")
    fig.suptitle(title, fontsize=10)
    fig.savefig(path, dpi=110)
    plt.close(fig)
