"""Reference trajectories: built-in curves and CSV playback (controller spec, section 2).

A trajectory maps an array of times to joint references (q_d, q̇_d, q̈_d) and the Cartesian
position of the reference, all at once: the runner samples a whole run (up to ~20,000
samples) in one vectorised call before it starts.

Cartesian references are mapped to joint space on a fixed elbow branch with
θ_d = IK(p_d), θ̇_d = J⁻¹ṗ_d, θ̈_d = J⁻¹(p̈_d − J̇θ̇_d), using analytic ṗ_d and p̈_d.

Built-ins (see :func:`describe`): ``circle`` (default), ``figure8``, ``joint-sine``, ``weld``.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
import numpy.typing as npt

from host.arm.model import IK_BOUNDARY_MARGIN_M, ArmParams, FloatArray
from host.errors import ConfigError, TrajectoryError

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
    "describe",
    "load_trajectory",
    "load_csv_trajectory",
    "with_approach",
]


@dataclass(frozen=True, slots=True)
class ReferenceSamples:
    """A sampled reference: t (N,) s; q (N, 2) rad; dq (N, 2) rad/s; ddq (N, 2) rad/s²;
    p (N, 2) m, the tip position of the reference, FK(q)."""

    t: FloatArray
    q: FloatArray
    dq: FloatArray
    ddq: FloatArray
    p: FloatArray


class Trajectory(Protocol):
    """What the runner needs from a reference.

    ``duration_s`` is None for periodic/unbounded references; ``period_s`` is the period of a
    closed curve (for per-cycle metrics) or None.
    """

    @property
    def name(self) -> str: ...

    @property
    def duration_s(self) -> float | None: ...

    @property
    def period_s(self) -> float | None: ...

    def sample(self, t: npt.ArrayLike) -> ReferenceSamples:
        """The reference at each time in t (shape (N,)), vectorised."""
        ...


def _times(t: npt.ArrayLike) -> FloatArray:
    ta = np.atleast_1d(np.asarray(t, dtype=np.float64))
    if ta.ndim != 1:
        raise ValueError(f"t must be one-dimensional, got shape {ta.shape}")
    return ta


def _solve2(a: FloatArray, b: FloatArray) -> FloatArray:
    """Solve a x = b for stacks of 2x2 matrices a (..., 2, 2) and vectors b (..., 2)."""
    a11, a12 = a[..., 0, 0], a[..., 0, 1]
    a21, a22 = a[..., 1, 0], a[..., 1, 1]
    det = a11 * a22 - a12 * a21
    out = np.empty(b.shape, dtype=np.float64)
    out[..., 0] = (a22 * b[..., 0] - a12 * b[..., 1]) / det
    out[..., 1] = (a11 * b[..., 1] - a21 * b[..., 0]) / det
    return out


def _cartesian_to_joint(
    arm: ArmParams,
    t: FloatArray,
    p: FloatArray,
    dp: FloatArray,
    ddp: FloatArray,
    elbow: int,
    label: str,
) -> ReferenceSamples:
    ok = arm.is_reachable(p, IK_BOUNDARY_MARGIN_M)
    if not np.all(ok):
        i = int(np.argmin(ok))
        raise TrajectoryError(
            f"{label}: point ({p[i, 0]:.6g}, {p[i, 1]:.6g}) m at t = {t[i]:.6g} s is "
            f"unreachable (outside the workspace or within {IK_BOUNDARY_MARGIN_M * 1e3:g} mm "
            "of its boundary)"
        )
    q = arm.inverse_kinematics(p, elbow)
    jac = arm.jacobian(q)
    dq = _solve2(jac, dp)
    jdot_dq = np.einsum("...ij,...j->...i", arm.jacobian_dot(q, dq), dq)
    ddq = _solve2(jac, ddp - jdot_dq)
    return ReferenceSamples(t=t, q=q, dq=dq, ddq=ddq, p=arm.forward_kinematics(q))


def _joint_samples(
    arm: ArmParams, t: FloatArray, q: FloatArray, dq: FloatArray, ddq: FloatArray
) -> ReferenceSamples:
    return ReferenceSamples(t=t, q=q, dq=dq, ddq=ddq, p=arm.forward_kinematics(q))


# ---------------------------------------------------------------------- Cartesian paths


class CartesianPath(Protocol):
    """A Cartesian tip path with analytic derivatives."""

    @property
    def name(self) -> str: ...

    @property
    def duration_s(self) -> float | None: ...

    @property
    def period_s(self) -> float | None: ...

    def cartesian(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """(p, ṗ, p̈), each of shape (N, 2), in m, m/s, m/s²."""
        ...


@dataclass(frozen=True, slots=True)
class CirclePath:
    """Counter-clockwise circle p = c + r·[cos ωt, sin ωt], starting at angle 0."""

    centre_m: tuple[float, float] = (1.2, 0.3)
    radius_m: float = 0.3
    period_s: float = 4.0
    name: str = "circle"
    duration_s: float | None = None

    def __post_init__(self) -> None:
        if not (self.radius_m > 0.0 and self.period_s > 0.0):
            raise TrajectoryError(
                f"circle needs radius > 0 and period > 0, got {self.radius_m}, {self.period_s}"
            )

    def cartesian(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        w = 2.0 * math.pi / self.period_s
        c, s = np.cos(w * t), np.sin(w * t)
        r = self.radius_m
        p = np.stack([self.centre_m[0] + r * c, self.centre_m[1] + r * s], axis=-1)
        dp = np.stack([-r * w * s, r * w * c], axis=-1)
        ddp = np.stack([-r * w * w * c, -r * w * w * s], axis=-1)
        return p, dp, ddp


@dataclass(frozen=True, slots=True)
class Figure8Path:
    """Lemniscate of Gerono lying on its side, p = c + [a·sin ωt, b·sin 2ωt].

    It passes through the centre at t = 0 heading up-right, sweeps the right lobe
    counter-clockwise and the left lobe clockwise, and is C∞.
    """

    centre_m: tuple[float, float] = (1.2, 0.3)
    half_width_m: float = 0.3
    half_height_m: float = 0.15
    period_s: float = 8.0
    name: str = "figure8"
    duration_s: float | None = None

    def __post_init__(self) -> None:
        if not (self.half_width_m > 0.0 and self.half_height_m > 0.0 and self.period_s > 0.0):
            raise TrajectoryError("figure8 needs positive half-width, half-height and period")

    def cartesian(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        w = 2.0 * math.pi / self.period_s
        a, b = self.half_width_m, self.half_height_m
        s1, c1 = np.sin(w * t), np.cos(w * t)
        s2, c2 = np.sin(2.0 * w * t), np.cos(2.0 * w * t)
        p = np.stack([self.centre_m[0] + a * s1, self.centre_m[1] + b * s2], axis=-1)
        dp = np.stack([a * w * c1, 2.0 * b * w * c2], axis=-1)
        ddp = np.stack([-a * w * w * s1, -4.0 * b * w * w * s2], axis=-1)
        return p, dp, ddp


def _smoothstep3(tau: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """σ(τ) = 3τ² − 2τ³, its derivative σ′ and its integral Σ = ∫₀^τ σ = τ³ − τ⁴/2."""
    tau2 = tau * tau
    return tau2 * (3.0 - 2.0 * tau), 6.0 * tau * (1.0 - tau), tau2 * tau * (1.0 - 0.5 * tau)


@dataclass(frozen=True, slots=True)
class WeldSeamPath:
    """Rounded-rectangle weld seam: straight edges at constant speed, quintic-blended corners.

    The nominal path runs counter-clockwise round the rectangle at constant speed, starting
    at the middle of the bottom edge. Within ``blend_s``/2 of the time a corner C is reached,
    the position is the quintic polynomial in t that matches the straight-line motion's
    position, velocity and (zero) acceleration at both ends of the window: equivalently the
    velocity is v_in + σ(τ)·(v_out − v_in) with the cubic smoothstep σ and
    τ = (t − t_C + blend_s/2)/blend_s. The corner is cut inside the rectangle, the path
    rejoins the nominal polyline exactly after each window, and it is C2 (the jerk steps at
    the window ends).
    """

    centre_m: tuple[float, float] = (1.2, 0.3)
    width_m: float = 0.6
    height_m: float = 0.4
    period_s: float = 8.0
    blend_s: float = 0.4
    name: str = "weld"
    duration_s: float | None = None

    def __post_init__(self) -> None:
        if not (self.width_m > 0.0 and self.height_m > 0.0 and self.period_s > 0.0):
            raise TrajectoryError("weld needs positive width, height and period")
        speed = 2.0 * (self.width_m + self.height_m) / self.period_s
        # Blend windows must not overlap: each full edge must outlast one blend, and the half
        # bottom edges either side of the start point must outlast half a blend.
        longest_blend_s = min(self.width_m, self.height_m) / speed
        if not 0.0 < self.blend_s <= longest_blend_s:
            raise TrajectoryError(
                f"weld blend time {self.blend_s} s must be > 0 and at most the shortest edge "
                f"time ({longest_blend_s:.6g} s)"
            )

    def _corners(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Corner times (s), corner points (4, 2) and edge velocities (5, 2), edge k leaving
        corner k−1 (edge 0 is the first half of the bottom edge)."""
        cx, cy = self.centre_m
        hw, hh = self.width_m / 2.0, self.height_m / 2.0
        speed = 2.0 * (self.width_m + self.height_m) / self.period_s
        corners = np.array(
            [[cx + hw, cy - hh], [cx + hw, cy + hh], [cx - hw, cy + hh], [cx - hw, cy - hh]]
        )
        edges_s = np.array([hw, self.height_m, self.width_m, self.height_m]) / speed
        times = np.cumsum(edges_s)
        v = speed * np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0], [1.0, 0.0]])
        return times, corners, v

    def cartesian(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        times, corners, v = self._corners()
        tm = np.mod(t, self.period_s)
        # Nominal polyline: on edge k (k = 0..4) between corner k−1 and corner k.
        k = np.searchsorted(times, tm, side="right")  # 0..4
        start_t = np.concatenate([[0.0], times])[k]
        start_p = np.concatenate(
            [[[self.centre_m[0], self.centre_m[1] - self.height_m / 2.0]], corners]
        )[k]
        vel = v[k]
        p = start_p + vel * (tm - start_t)[:, None]
        dp = vel.copy()
        ddp = np.zeros_like(p)
        h = self.blend_s / 2.0
        # Corner j blends edge j (in) into edge j+1 (out); the corner at t = period (start
        # point) does not exist because the start is mid-edge.
        for j in range(4):
            u = tm - times[j]
            m = np.abs(u) < h
            if not np.any(m):
                continue
            uu = u[m]
            big_t = self.blend_s
            sig, dsig, isig = _smoothstep3((uu + h) / big_t)
            dv = v[j + 1] - v[j]
            p[m] = (
                corners[j]
                - h * v[j]
                + big_t * (((uu + h) / big_t)[:, None] * v[j] + isig[:, None] * dv)
            )
            dp[m] = v[j] + sig[:, None] * dv
            ddp[m] = (dsig / big_t)[:, None] * dv
        return p, dp, ddp


class CartesianTrajectory:
    """A Cartesian path mapped to joint space on one elbow branch of ``arm``."""

    __slots__ = ("_path", "_arm", "_elbow")

    def __init__(self, path: CartesianPath, arm: ArmParams, elbow: int = 1) -> None:
        if elbow not in (1, -1):
            raise ConfigError(f"elbow must be +1 or -1, got {elbow!r}")
        self._path = path
        self._arm = arm
        self._elbow = elbow

    @property
    def name(self) -> str:
        return self._path.name

    @property
    def duration_s(self) -> float | None:
        return self._path.duration_s

    @property
    def period_s(self) -> float | None:
        return self._path.period_s

    @property
    def path(self) -> CartesianPath:
        return self._path

    def sample(self, t: npt.ArrayLike) -> ReferenceSamples:
        ta = _times(t)
        p, dp, ddp = self._path.cartesian(ta)
        return _cartesian_to_joint(self._arm, ta, p, dp, ddp, self._elbow, self.name)


@dataclass(frozen=True, slots=True)
class JointSineTrajectory:
    """q_i = q0_i + A_i·sin(2π·f_i·t), a joint-space reference.

    Defaults: q0 = (0.2, 1.4) rad, A = (0.5, 0.4) rad, f = (0.25, 0.5) Hz, so joint 1 swings
    between −0.3 and 0.7 rad, joint 2 between 1.0 and 1.8 rad (well away from the q2 = 0
    singularity), and the common period is 4 s.
    """

    arm: ArmParams
    q0_rad: tuple[float, float] = (0.2, 1.4)
    amplitude_rad: tuple[float, float] = (0.5, 0.4)
    frequency_hz: tuple[float, float] = (0.25, 0.5)
    name: str = "joint-sine"
    duration_s: float | None = None

    @property
    def period_s(self) -> float | None:
        """The common period if f2/f1 is a ratio of small integers, else None."""
        f1, f2 = self.frequency_hz
        if f1 == 0.0 and f2 == 0.0:
            return None
        if f1 == 0.0 or f2 == 0.0:
            return 1.0 / max(f1, f2)
        for n1 in range(1, 17):
            n2 = n1 * f2 / f1
            if abs(n2 - round(n2)) < 1e-9:
                return n1 / f1
        return None

    def sample(self, t: npt.ArrayLike) -> ReferenceSamples:
        ta = _times(t)
        w = 2.0 * math.pi * np.asarray(self.frequency_hz, dtype=np.float64)
        a = np.asarray(self.amplitude_rad, dtype=np.float64)
        phase = ta[:, None] * w
        s, c = np.sin(phase), np.cos(phase)
        q = np.asarray(self.q0_rad, dtype=np.float64) + a * s
        return _joint_samples(self.arm, ta, q, a * w * c, -a * w * w * s)


# ---------------------------------------------------------------------- CSV playback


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


# ---------------------------------------------------------------------- registry

TrajectoryFactory = Callable[[ArmParams, int], Trajectory]

BUILTIN_TRAJECTORIES: dict[str, TrajectoryFactory] = {
    "circle": lambda arm, elbow: CartesianTrajectory(CirclePath(), arm, elbow),
    "figure8": lambda arm, elbow: CartesianTrajectory(Figure8Path(), arm, elbow),
    "joint-sine": lambda arm, elbow: JointSineTrajectory(arm),
    "weld": lambda arm, elbow: CartesianTrajectory(WeldSeamPath(), arm, elbow),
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
        "",
        "Or a CSV file path: a header 't,q1,q2' (s, rad) or 't,x,y' (s, m), then at least two",
        "rows with increasing time; '#' lines are comments. Waypoints are joined by a C2",
        "cubic spline with zero velocity at both ends; the last point is held afterwards.",
    ]
    return "\n".join(lines)


def load_trajectory(spec: str, arm: ArmParams, elbow: int = 1) -> Trajectory:
    """A built-in trajectory by name, or a CSV file by path (see :func:`load_csv_trajectory`)."""
    factory = BUILTIN_TRAJECTORIES.get(spec)
    if factory is not None:
        return factory(arm, elbow)
    path = Path(spec)
    if path.suffix.lower() == ".csv" or path.exists() or "/" in spec or "\\" in spec:
        return load_csv_trajectory(path, arm, elbow)
    known = ", ".join(BUILTIN_TRAJECTORIES)
    raise TrajectoryError(
        f"unknown trajectory {spec!r}; built-ins are {known}, or give a path to a .csv file"
    )


# ---------------------------------------------------------------------- approach segment


def _quintic(
    x0: FloatArray, x1: FloatArray, v1: FloatArray, a1: FloatArray, big_t: float, t: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Per-joint quintic from rest at x0 to (x1, v1, a1) at time T; rows are samples."""
    d = x1 - x0
    c3 = (20.0 * d - 8.0 * v1 * big_t + a1 * big_t**2) / (2.0 * big_t**3)
    c4 = (-30.0 * d + 14.0 * v1 * big_t - 2.0 * a1 * big_t**2) / (2.0 * big_t**4)
    c5 = (12.0 * d - 6.0 * v1 * big_t + a1 * big_t**2) / (2.0 * big_t**5)
    tt = t[:, None]
    q = x0 + tt**3 * (c3 + tt * (c4 + tt * c5))
    dq = tt**2 * (3.0 * c3 + tt * (4.0 * c4 + tt * 5.0 * c5))
    ddq = tt * (6.0 * c3 + tt * (12.0 * c4 + tt * 20.0 * c5))
    return q, dq, ddq


def with_approach(
    arm: ArmParams, q_start: npt.ArrayLike, ref: ReferenceSamples, duration_s: float
) -> ReferenceSamples:
    """``ref`` preceded by a joint-space quintic from rest at ``q_start`` to ``ref``'s start.

    For real arms, which are where they are: the approach joins the reference with matching
    position, velocity and acceleration, so the controller never sees a step. The returned
    samples keep ``ref``'s spacing and are shifted by ``duration_s``.
    """
    if not duration_s > 0.0:
        raise TrajectoryError(f"approach duration must be positive, got {duration_s}")
    if ref.t.size < 2:
        raise TrajectoryError("the reference needs at least two samples")
    step = float(ref.t[1] - ref.t[0])
    n = int(round(duration_s / step))
    ta = np.arange(n, dtype=np.float64) * step
    q, dq, ddq = _quintic(
        np.asarray(q_start, dtype=np.float64), ref.q[0], ref.dq[0], ref.ddq[0], n * step, ta
    )
    return ReferenceSamples(
        t=np.concatenate([ta, ref.t + n * step]),
        q=np.concatenate([q, ref.q]),
        dq=np.concatenate([dq, ref.dq]),
        ddq=np.concatenate([ddq, ref.ddq]),
        p=np.concatenate([arm.forward_kinematics(q), ref.p]),
    )
