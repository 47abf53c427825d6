"""Reference trajectories: built-in curves and CSV playback (controller spec, section 2).

``samples`` (``ReferenceSamples``, the ``Trajectory`` protocol), ``cartesian`` (circle,
figure-8, weld seam), ``joint`` (joint sine), ``playback`` (CSV waypoints) joined by
``interpolation`` (spline, linear, monotone), ``approach`` (the quintic from rest to a
reference's start) and ``registry`` (the built-ins by name, ``load_trajectory``,
``file_duration_s``, ``describe``). Built-ins: ``circle`` (default), ``figure8``,
``joint-sine``, ``weld``.
"""

from host.arm.trajectories.approach import with_approach
from host.arm.trajectories.cartesian import (
    CartesianPath,
    CartesianTrajectory,
    CirclePath,
    Figure8Path,
    WeldSeamPath,
)
from host.arm.trajectories.interpolation import DEFAULT_INTERPOLATION, INTERPOLATIONS
from host.arm.trajectories.joint import JointSineTrajectory
from host.arm.trajectories.playback import (
    CsvCartesianTrajectory,
    CsvJointTrajectory,
    load_csv_trajectory,
)
from host.arm.trajectories.registry import (
    BUILTIN_TRAJECTORIES,
    DEFAULT_TRAJECTORY,
    describe,
    file_duration_s,
    load_trajectory,
)
from host.arm.trajectories.samples import ReferenceSamples, Trajectory

__all__ = [
    "ReferenceSamples",
    "Trajectory",
    "CartesianPath",
    "CartesianTrajectory",
    "CirclePath",
    "Figure8Path",
    "WeldSeamPath",
    "JointSineTrajectory",
    "CsvJointTrajectory",
    "CsvCartesianTrajectory",
    "BUILTIN_TRAJECTORIES",
    "DEFAULT_TRAJECTORY",
    "DEFAULT_INTERPOLATION",
    "INTERPOLATIONS",
    "describe",
    "file_duration_s",
    "load_trajectory",
    "load_csv_trajectory",
    "with_approach",
]
