"""Trajectories played back from CSV waypoints (joint ``t,q1,q2`` or Cartesian ``t,x,y``).

``load_csv_trajectory`` reads the file, with its optional ``# interpolation:`` and
``# blend_s:`` comment lines, and joins the waypoints by the chosen mode (interpolation.py);
every problem is a one-line TrajectoryError naming the file. scipy is imported only when a
CSV trajectory is built.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from host.arm.model import IK_BOUNDARY_MARGIN_M, ArmParams, FloatArray
from host.arm.trajectories.interpolation import (
    DEFAULT_INTERPOLATION,
    Interpolation,
    check_interpolation,
    make_playback,
)
from host.arm.trajectories.samples import (
    ReferenceSamples,
    _cartesian_to_joint,
    _joint_samples,
    _times,
)
from host.errors import ConfigError, TrajectoryError

__all__ = [
    "CsvCartesianTrajectory",
    "CsvFile",
    "CsvJointTrajectory",
    "load_csv_trajectory",
    "read_csv",
]

_SETTING = re.compile(r"#\s*(interpolation|blend_s)\s*:\s*(.*?)\s*$", re.IGNORECASE)


@dataclass(frozen=True, slots=True)
class CsvFile:
    """A trajectory CSV as read: its column names, (N, 3) rows, and the settings its comment
    lines give (None where it gives none)."""

    header: tuple[str, str, str]
    data: FloatArray
    interpolation: Interpolation | None
    blend_s: float | None

    @property
    def duration_s(self) -> float:
        """The last waypoint's time."""
        return float(self.data[-1, 0])


def _settings(
    path: Path, found: dict[str, tuple[int, str]]
) -> tuple[Interpolation | None, float | None]:
    """The interpolation and blend time the file's comment lines give, checked."""
    mode: Interpolation | None = None
    blend: float | None = None
    if "interpolation" in found:
        lineno, value = found["interpolation"]
        mode = check_interpolation(value.lower(), f"{path}: line {lineno}")
    if "blend_s" in found:
        lineno, value = found["blend_s"]
        try:
            blend = float(value)
        except ValueError:
            blend = math.nan
        if not (math.isfinite(blend) and blend > 0.0):
            raise TrajectoryError(
                f"{path}: line {lineno}: blend_s must be a positive number of seconds, "
                f"got {value!r}"
            )
    return mode, blend


def read_csv(path: Path) -> CsvFile:
    """A trajectory CSV read and checked, or TrajectoryError."""
    try:
        text = path.read_text(encoding="utf-8-sig")  # a BOM (Excel, Notepad) is not a header
    except FileNotFoundError:
        raise TrajectoryError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise TrajectoryError(f"{path}: cannot read file: {exc}") from exc
    header: tuple[str, str, str] | None = None
    rows: list[list[float]] = []
    found: dict[str, tuple[int, str]] = {}
    lines = text.splitlines()
    for lineno, cells in enumerate(csv.reader(lines), start=1):
        if cells and cells[0].lstrip().startswith("#"):
            setting = _SETTING.match(lines[lineno - 1].strip())
            if setting is not None:
                key = setting.group(1).lower()
                if key in found:
                    raise TrajectoryError(f"{path}: line {lineno}: '{key}' is given twice")
                found[key] = (lineno, setting.group(2))
            continue
        if not cells or all(not c.strip() for c in cells):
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
    mode, blend = _settings(path, found)
    return CsvFile(header, data, mode, blend)


class _WaypointTrajectory:
    """What every waypoint file's trajectory is: named by its file, as long as its last
    waypoint's time, never periodic."""

    _name: str
    _duration_s: float

    @property
    def name(self) -> str:
        return self._name

    @property
    def duration_s(self) -> float | None:
        return self._duration_s

    @property
    def period_s(self) -> float | None:
        return None


class CsvJointTrajectory(_WaypointTrajectory):
    """Joint waypoints ``t,q1,q2`` (s, rad) joined in joint space by ``interpolation``."""

    __slots__ = ("_name", "_arm", "_play", "_duration_s", "waypoints", "interpolation")

    def __init__(
        self,
        name: str,
        arm: ArmParams,
        waypoints: FloatArray,
        interpolation: Interpolation = DEFAULT_INTERPOLATION,
        blend_s: float | None = None,
    ) -> None:
        self._name = name
        self._arm = arm
        self.waypoints = waypoints
        self.interpolation = interpolation
        self._play = make_playback(interpolation, waypoints[:, 0], waypoints[:, 1:3], blend_s)
        self._duration_s = float(waypoints[-1, 0])

    def sample(self, t: npt.ArrayLike) -> ReferenceSamples:
        ta = _times(t)
        q, dq, ddq = self._play(ta)
        return _joint_samples(self._arm, ta, q, dq, ddq)


_CURVE_NAMES: dict[Interpolation, str] = {
    "spline": "the spline",
    "linear": "the linear path",
    "monotone": "the monotone curve",
}


class CsvCartesianTrajectory(_WaypointTrajectory):
    """Cartesian waypoints ``t,x,y`` (s, m): joined in Cartesian space by ``interpolation``,
    then mapped through IK on one elbow branch per sample."""

    __slots__ = (
        "_name",
        "_arm",
        "_elbow",
        "_play",
        "_duration_s",
        "waypoints",
        "interpolation",
    )

    # Density of the load-time reachability check of the curve between waypoints.
    CHECK_SAMPLES_PER_SEGMENT = 64

    def __init__(
        self,
        name: str,
        arm: ArmParams,
        waypoints: FloatArray,
        elbow: int = 1,
        interpolation: Interpolation = DEFAULT_INTERPOLATION,
        blend_s: float | None = None,
    ) -> None:
        if elbow not in (1, -1):
            raise ConfigError(f"elbow must be +1 or -1, got {elbow!r}")
        self._name = name
        self._arm = arm
        self._elbow = elbow
        self.waypoints = waypoints
        self.interpolation = interpolation
        t, p = waypoints[:, 0], waypoints[:, 1:3]
        ok = arm.is_reachable(p)
        if not np.all(ok):
            i = int(np.argmin(ok))
            raise TrajectoryError(
                f"{name}: waypoint ({p[i, 0]:.6g}, {p[i, 1]:.6g}) m at t = {t[i]:.6g} s is "
                "unreachable (outside the workspace or within "
                f"{IK_BOUNDARY_MARGIN_M * 1e3:g} mm of its boundary)"
            )
        self._play = make_playback(interpolation, t, p, blend_s)
        self._duration_s = float(t[-1])
        # A spline can overshoot between waypoints, and a straight segment can cut through
        # the workspace's hole: check the curve densely now, so that an unreachable stretch
        # is reported when the file is loaded, not mid-run.
        frac = np.linspace(0.0, 1.0, self.CHECK_SAMPLES_PER_SEGMENT, endpoint=False)
        tc = np.concatenate([(t[:-1, None] + np.diff(t)[:, None] * frac).ravel(), t[-1:]])
        pc, _, _ = self._play(tc)
        ok = arm.is_reachable(pc)
        if not np.all(ok):
            i = int(np.argmin(ok))
            raise TrajectoryError(
                f"{name}: {_CURVE_NAMES[interpolation]} between waypoints leaves the workspace "
                f"at t = {tc[i]:.6g} s, point ({pc[i, 0]:.6g}, {pc[i, 1]:.6g}) m; add "
                "waypoints or move them inwards"
            )

    def sample(self, t: npt.ArrayLike) -> ReferenceSamples:
        ta = _times(t)
        p, dp, ddp = self._play(ta)
        return _cartesian_to_joint(self._arm, ta, p, dp, ddp, self._elbow, self._name)


def load_csv_trajectory(
    path: str | Path,
    arm: ArmParams,
    elbow: int = 1,
    interpolation: str | None = None,
) -> CsvJointTrajectory | CsvCartesianTrajectory:
    """A trajectory played back from a CSV file.

    Format: optional ``#`` comment lines and blank lines; a header row ``t,q1,q2`` (joint
    waypoints, s and rad) or ``t,x,y`` (Cartesian waypoints, s and m); then at least two rows
    with strictly increasing, finite times and finite values. A comment line
    ``# interpolation: spline|linear|monotone`` picks the mode and ``# blend_s: S`` the
    ``linear`` mode's blend time (default: automatic); ``interpolation`` given here overrides
    the file's, and without either the mode is ``spline``.

    Every mode passes exactly through the first and last waypoint, at rest; ``spline`` and
    ``monotone`` through every waypoint, ``linear`` within its blend of the interior ones.
    Before the first waypoint and after the last one the reference holds that point with
    zero velocity and acceleration (the acceleration steps to zero there; velocity is
    continuous). ``duration_s`` is the last waypoint's time. Errors raise TrajectoryError
    with one line naming the file and the problem.
    """
    p = Path(path)
    csv_file = read_csv(p)
    name = str(p)
    if interpolation is not None:
        mode = check_interpolation(interpolation, name)
    else:
        mode = csv_file.interpolation or DEFAULT_INTERPOLATION
    if csv_file.header[1] == "q1":
        return CsvJointTrajectory(name, arm, csv_file.data, mode, csv_file.blend_s)
    return CsvCartesianTrajectory(name, arm, csv_file.data, elbow, mode, csv_file.blend_s)
