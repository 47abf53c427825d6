"""The built-in trajectories by name, their descriptions, ``load_trajectory`` (a built-in
by name or a CSV file by path) and ``file_duration_s`` (how long a run of a file lasts by
default).

The built-in Cartesian paths are sized for the paper's arm (reach l1 + l2 = 2 m); on another
arm their every length scales by its reach over 2 m (periods stay), so ``circle`` lies where
it does on the paper's arm, in proportion, whatever the arm.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from host.arm.model import ArmParams
from host.arm.trajectories.cartesian import (
    CartesianTrajectory,
    CirclePath,
    Figure8Path,
    WeldSeamPath,
)
from host.arm.trajectories.joint import JointSineTrajectory
from host.arm.trajectories.playback import load_csv_trajectory, read_csv
from host.arm.trajectories.samples import Trajectory
from host.errors import TrajectoryError

__all__ = [
    "BUILTIN_TRAJECTORIES",
    "DEFAULT_TRAJECTORY",
    "PAPER_REACH_M",
    "reach_scale",
    "TrajectoryFactory",
    "describe",
    "file_duration_s",
    "load_trajectory",
]


TrajectoryFactory = Callable[[ArmParams, int], Trajectory]

PAPER_REACH_M = 2.0
"""The reach (l1 + l2) the built-in Cartesian paths are given for."""


def reach_scale(arm: ArmParams) -> float:
    """How much the built-in Cartesian paths are scaled by on ``arm``: its reach over 2 m."""
    return (arm.l1_m + arm.l2_m) / PAPER_REACH_M


def _circle(s: float) -> CirclePath:
    return CirclePath() if s == 1.0 else CirclePath(centre_m=(1.2 * s, 0.3 * s), radius_m=0.3 * s)


def _figure8(s: float) -> Figure8Path:
    if s == 1.0:
        return Figure8Path()
    return Figure8Path(centre_m=(1.2 * s, 0.3 * s), half_width_m=0.3 * s, half_height_m=0.15 * s)


def _weld(s: float) -> WeldSeamPath:
    if s == 1.0:
        return WeldSeamPath()
    return WeldSeamPath(centre_m=(1.2 * s, 0.3 * s), width_m=0.6 * s, height_m=0.4 * s)


BUILTIN_TRAJECTORIES: dict[str, TrajectoryFactory] = {
    "circle": lambda arm, elbow: CartesianTrajectory(_circle(reach_scale(arm)), arm, elbow),
    "figure8": lambda arm, elbow: CartesianTrajectory(_figure8(reach_scale(arm)), arm, elbow),
    "joint-sine": lambda arm, elbow: JointSineTrajectory(arm),
    "weld": lambda arm, elbow: CartesianTrajectory(_weld(reach_scale(arm)), arm, elbow),
}
DEFAULT_TRAJECTORY = "circle"

_DESCRIPTIONS: dict[str, str] = {
    "circle": "Cartesian circle, centre (1.2, 0.3) m, radius 0.3 m, period 4 s, "
    "counter-clockwise from angle 0 (the spec's default)",
    "figure8": "Cartesian figure-eight (lemniscate of Gerono), centre (1.2, 0.3) m, "
    "0.6 m x 0.3 m, period 8 s",
    "joint-sine": "joint space, q = (0.2, 1.4) + (0.5, 0.4)·sin(2π·(0.25, 0.5)·t) rad, period 4 s",
    "weld": "Cartesian rounded-rectangle weld seam, centre (1.2, 0.3) m, 0.6 m x 0.4 m, "
    "0.25 m/s, quintic-blended corners (0.4 s), period 8 s",
}


def describe() -> str:
    """Human-readable list of the built-in trajectories and the CSV format."""
    width = max(len(n) for n in BUILTIN_TRAJECTORIES)
    lines = ["Built-in trajectories:"]
    for name in BUILTIN_TRAJECTORIES:
        mark = " (default)" if name == DEFAULT_TRAJECTORY else ""
        lines.append(f"  {name:<{width}}  {_DESCRIPTIONS[name]}{mark}")
    lines += [
        "The Cartesian ones are sized for the paper's 2 m reach (l1 + l2); on another arm",
        "every length scales by its reach over 2 m, the periods stay.",
        "",
        "Or a CSV file path: a header 't,q1,q2' (s, rad) or 't,x,y' (s, m), then at least two",
        "rows with increasing time; '#' lines are comments. Waypoints are joined, from rest to",
        "rest, by the interpolation --interpolation or a '# interpolation: MODE' line picks:",
        "  spline    C2 cubic spline through every waypoint; can overshoot (default)",
        "  linear    straight segments, corners cut by parabolic blends ('# blend_s: S', or",
        "            automatic: each corner passed within 1 mm, or 1 mrad, of its waypoint)",
        "  monotone  C1 cubic (PCHIP) through every waypoint, never overshooting them",
        "A run of a file lasts as long as the file unless --duration says otherwise; the last",
        "point is held afterwards.",
    ]
    return "\n".join(lines)


def load_trajectory(
    spec: str, arm: ArmParams, elbow: int = 1, interpolation: str | None = None
) -> Trajectory:
    """A built-in trajectory by name, or a CSV file by path (see :func:`load_csv_trajectory`).

    ``interpolation`` applies to CSV files (None: the file's own, else ``spline``); the
    built-ins are curves, not waypoints, and ignore it.
    """
    factory = BUILTIN_TRAJECTORIES.get(spec)
    if factory is not None:
        return factory(arm, elbow)
    return load_csv_trajectory(_csv_path(spec), arm, elbow, interpolation)


def file_duration_s(spec: str) -> float | None:
    """A CSV file's duration (its last waypoint's time), None for a built-in trajectory.

    Reads and checks the file as ``load_trajectory`` does, raising the same errors.
    """
    if spec in BUILTIN_TRAJECTORIES:
        return None
    return read_csv(_csv_path(spec)).duration_s


def _csv_path(spec: str) -> Path:
    """``spec`` as a CSV file's path, or TrajectoryError if it names nothing known."""
    path = Path(spec)
    if path.suffix.lower() == ".csv" or path.exists() or "/" in spec or "\\" in spec:
        return path
    known = ", ".join(BUILTIN_TRAJECTORIES)
    raise TrajectoryError(
        f"unknown trajectory {spec!r}; built-ins are {known}, or give a path to a .csv file"
    )
