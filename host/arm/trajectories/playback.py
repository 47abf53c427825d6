"""Trajectories played back from CSV waypoints through a clamped cubic spline.

``load_csv_trajectory`` reads ``t,q1,q2`` (joint) or ``t,x,y`` (Cartesian) files; every
problem is a one-line TrajectoryError naming the file. scipy is imported only here, when a
CSV trajectory is built.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import numpy.typing as npt

from host.arm.model import IK_BOUNDARY_MARGIN_M, ArmParams, FloatArray
from host.arm.trajectories.samples import (
    ReferenceSamples,
    _cartesian_to_joint,
    _joint_samples,
    _times,
)
from host.errors import ConfigError, TrajectoryError

__all__ = ["CsvCartesianTrajectory", "CsvJointTrajectory", "load_csv_trajectory"]


def _read_csv(path: Path) -> tuple[tuple[str, str, str], FloatArray]:
    """Header and (N, 3) numeric rows of a trajectory CSV, or TrajectoryError."""
    try:
        text = path.read_text(encoding="utf-8-sig")  # a BOM (Excel, Notepad) is not a header
    except FileNotFoundError:
        raise TrajectoryError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise TrajectoryError(f"{path}: cannot read file: {exc}") from exc
    header: tuple[str, str, str] | None = None
    rows: list[list[float]] = []
    for lineno, cells in enumerate(csv.reader(text.splitlines()), start=1):
        if not cells or all(not c.strip() for c in cells) or cells[0].lstrip().startswith("#"):
            continue
        stripped = [c.strip() for c in cells]
        if header is None:
            names = tuple(c.lower() for c in stripped)
            if names not in (("t", "q1", "q2"), ("t", "x", "y")):
                raise TrajectoryError(
                    f"{path}: line {lineno}: bad header {','.join(stripped)!r}; expected "
                    "'t,q1,q2' (rad) or 't,x,y' (m)"
                )
            header = (names[0], names[1], names[2])
            continue
        if len(stripped) != 3:
            raise TrajectoryError(f"{path}: line {lineno}: expected 3 values, got {len(stripped)}")
        values: list[float] = []
        for col, cell in zip(header, stripped, strict=True):
            try:
                value = float(cell)
            except ValueError:
                raise TrajectoryError(
                    f"{path}: line {lineno}: non-numeric value {cell!r} in column {col!r}"
                ) from None
            if not math.isfinite(value):
                raise TrajectoryError(
                    f"{path}: line {lineno}: value {cell!r} in column {col!r} is not finite "
                    "(NaN or infinity)"
                )
            values.append(value)
        rows.append(values)
    if header is None:
        raise TrajectoryError(f"{path}: file is empty (no header, no data)")
    if len(rows) < 2:
        raise TrajectoryError(f"{path}: needs at least 2 data rows, got {len(rows)}")
    data = np.asarray(rows, dtype=np.float64)
    dt = np.diff(data[:, 0])
    if np.any(dt <= 0.0):
        i = int(np.argmax(dt <= 0.0))
        raise TrajectoryError(
            f"{path}: time must be strictly increasing: t = {data[i + 1, 0]:.6g} s follows "
            f"t = {data[i, 0]:.6g} s (data row {i + 2})"
        )
    return header, data


class _SplinePlayback:
    """C2 cubic spline through waypoints (clamped: zero velocity at both ends), holding the
    first point before the first waypoint and the last point after the last one."""

    __slots__ = ("_spline", "_d1", "_d2", "_t0", "_t1", "_y0", "_y1")

    def __init__(self, t: FloatArray, y: FloatArray) -> None:
        # Here, not at import: scipy.interpolate takes ~0.4 s to load, and only CSV
        # trajectories need it.
        from scipy.interpolate import CubicSpline

        self._spline = CubicSpline(t, y, axis=0, bc_type="clamped")
        self._d1 = self._spline.derivative(1)
        self._d2 = self._spline.derivative(2)
        self._t0, self._t1 = float(t[0]), float(t[-1])
        self._y0, self._y1 = y[0].copy(), y[-1].copy()

    def __call__(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        tc = np.clip(t, self._t0, self._t1)
        y = np.asarray(self._spline(tc), dtype=np.float64)
        dy = np.asarray(self._d1(tc), dtype=np.float64)
        ddy = np.asarray(self._d2(tc), dtype=np.float64)
        outside = (t < self._t0) | (t > self._t1)
        y[t < self._t0] = self._y0
        y[t > self._t1] = self._y1
        dy[outside] = 0.0
        ddy[outside] = 0.0
        return y, dy, ddy


class CsvJointTrajectory:
    """Joint waypoints ``t,q1,q2`` (s, rad) played back through a clamped cubic spline."""

    __slots__ = ("_name", "_arm", "_play", "_duration_s", "waypoints")

    def __init__(self, name: str, arm: ArmParams, waypoints: FloatArray) -> None:
        self._name = name
        self._arm = arm
        self.waypoints = waypoints
        self._play = _SplinePlayback(waypoints[:, 0], waypoints[:, 1:3])
        self._duration_s = float(waypoints[-1, 0])

    @property
    def name(self) -> str:
        return self._name

    @property
    def duration_s(self) -> float | None:
        return self._duration_s

    @property
    def period_s(self) -> float | None:
        return None

    def sample(self, t: npt.ArrayLike) -> ReferenceSamples:
        ta = _times(t)
        q, dq, ddq = self._play(ta)
        return _joint_samples(self._arm, ta, q, dq, ddq)


class CsvCartesianTrajectory:
    """Cartesian waypoints ``t,x,y`` (s, m): splined in Cartesian space (clamped cubic),
    then mapped through IK on one elbow branch per sample."""

    __slots__ = ("_name", "_arm", "_elbow", "_play", "_duration_s", "waypoints")

    # Density of the load-time reachability check of the spline between waypoints.
    CHECK_SAMPLES_PER_SEGMENT = 64

    def __init__(self, name: str, arm: ArmParams, waypoints: FloatArray, elbow: int = 1) -> None:
        if elbow not in (1, -1):
            raise ConfigError(f"elbow must be +1 or -1, got {elbow!r}")
        self._name = name
        self._arm = arm
        self._elbow = elbow
        self.waypoints = waypoints
        t, p = waypoints[:, 0], waypoints[:, 1:3]
        ok = arm.is_reachable(p)
        if not np.all(ok):
            i = int(np.argmin(ok))
            raise TrajectoryError(
                f"{name}: waypoint ({p[i, 0]:.6g}, {p[i, 1]:.6g}) m at t = {t[i]:.6g} s is "
                "unreachable (outside the workspace or within "
                f"{IK_BOUNDARY_MARGIN_M * 1e3:g} mm of its boundary)"
            )
        self._play = _SplinePlayback(t, p)
        self._duration_s = float(t[-1])
        # The spline can overshoot between waypoints: check it densely now, so that an
        # unreachable stretch is reported when the file is loaded, not mid-run.
        frac = np.linspace(0.0, 1.0, self.CHECK_SAMPLES_PER_SEGMENT, endpoint=False)
        tc = np.concatenate([(t[:-1, None] + np.diff(t)[:, None] * frac).ravel(), t[-1:]])
        pc, _, _ = self._play(tc)
        ok = arm.is_reachable(pc)
        if not np.all(ok):
            i = int(np.argmin(ok))
            raise TrajectoryError(
                f"{name}: the spline between waypoints leaves the workspace at t = {tc[i]:.6g} "
                f"s, point ({pc[i, 0]:.6g}, {pc[i, 1]:.6g}) m; add waypoints or move them "
                "inwards"
            )

    @property
    def name(self) -> str:
        return self._name

    @property
    def duration_s(self) -> float | None:
        return self._duration_s

    @property
    def period_s(self) -> float | None:
        return None

    def sample(self, t: npt.ArrayLike) -> ReferenceSamples:
        ta = _times(t)
        p, dp, ddp = self._play(ta)
        return _cartesian_to_joint(self._arm, ta, p, dp, ddp, self._elbow, self._name)


def load_csv_trajectory(
    path: str | Path, arm: ArmParams, elbow: int = 1
) -> CsvJointTrajectory | CsvCartesianTrajectory:
    """A trajectory played back from a CSV file.

    Format: optional ``#`` comment lines and blank lines; a header row ``t,q1,q2`` (joint
    waypoints, s and rad) or ``t,x,y`` (Cartesian waypoints, s and m); then at least two rows
    with strictly increasing, finite times and finite values.

    Interpolation is a C2 cubic spline with *clamped* ends (zero velocity at the first and
    last waypoint), which is what playing back waypoints from rest to rest means; the spline
    passes exactly through every waypoint. Before the first waypoint and after the last one
    the reference holds that point with zero velocity and acceleration (the acceleration
    steps to zero there; velocity is continuous). ``duration_s`` is the last waypoint's time.
    Errors raise TrajectoryError with one line naming the file and the problem.
    """
    p = Path(path)
    header, data = _read_csv(p)
    name = str(p)
    if header[1] == "q1":
        return CsvJointTrajectory(name, arm, data)
    return CsvCartesianTrajectory(name, arm, data, elbow)
