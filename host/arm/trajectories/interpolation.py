"""How CSV waypoints are joined: the three interpolation modes a user picks.

``spline`` is a clamped C2 cubic spline: exact at every waypoint, but it can overshoot
between them (a square becomes a rounded, bulging loop). ``linear`` is exact straight
segments joined by parabolic (constant-acceleration) blends that cut each interior corner,
as robot controllers move. ``monotone`` is a C1 cubic with PCHIP slopes that never leaves
the range of its two neighbouring waypoints in any coordinate. Each starts and ends at rest,
holds the first and last waypoint outside the file's time span, and returns the position
with its analytic first and second derivatives.
"""

from __future__ import annotations

from typing import Any, Literal, Protocol, cast, get_args

import numpy as np

from host.arm.model import FloatArray
from host.errors import TrajectoryError

__all__ = [
    "AUTO_BLEND_DEVIATION",
    "DEFAULT_INTERPOLATION",
    "INTERPOLATIONS",
    "Interpolation",
    "Playback",
    "check_interpolation",
    "make_playback",
]

Interpolation = Literal["spline", "linear", "monotone"]
INTERPOLATIONS: tuple[Interpolation, ...] = get_args(Interpolation)
DEFAULT_INTERPOLATION: Interpolation = "spline"

AUTO_BLEND_DEVIATION = 1e-3
"""How close (m for Cartesian waypoints, rad for joint ones) an automatic ``linear`` blend
passes to its corner waypoint."""


class Playback(Protocol):
    """Waypoints joined into a curve: (y, ẏ, ÿ) at each time, each of shape (N, D)."""

    def __call__(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]: ...


def check_interpolation(mode: str, where: str) -> Interpolation:
    """``mode`` as an Interpolation, or a TrajectoryError naming ``where`` it came from."""
    if mode not in INTERPOLATIONS:
        raise TrajectoryError(
            f"{where}: unknown interpolation {mode!r}; expected one of {', '.join(INTERPOLATIONS)}"
        )
    return cast(Interpolation, mode)


class _PPolyPlayback:
    """A scipy piecewise polynomial through the waypoints, holding the first point before the
    first waypoint and the last point after the last one (zero velocity and acceleration)."""

    __slots__ = ("_curve", "_d1", "_d2", "_t0", "_t1", "_y0", "_y1")

    def __init__(self, curve: Any, t: FloatArray, y: FloatArray) -> None:
        self._curve = curve
        self._d1 = curve.derivative(1)
        self._d2 = curve.derivative(2)
        self._t0, self._t1 = float(t[0]), float(t[-1])
        self._y0, self._y1 = y[0].copy(), y[-1].copy()

    def __call__(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        tc = np.clip(t, self._t0, self._t1)
        y = np.asarray(self._curve(tc), dtype=np.float64)
        dy = np.asarray(self._d1(tc), dtype=np.float64)
        ddy = np.asarray(self._d2(tc), dtype=np.float64)
        outside = (t < self._t0) | (t > self._t1)
        y[t < self._t0] = self._y0
        y[t > self._t1] = self._y1
        dy[outside] = 0.0
        ddy[outside] = 0.0
        return y, dy, ddy


def _spline(t: FloatArray, y: FloatArray) -> _PPolyPlayback:
    """C2 cubic spline, clamped: zero velocity at the first and last waypoint."""
    # Here, not at import: scipy.interpolate takes ~0.4 s to load, and only CSV
    # trajectories need it.
    from scipy.interpolate import CubicSpline

    return _PPolyPlayback(CubicSpline(t, y, axis=0, bc_type="clamped"), t, y)


def _monotone(t: FloatArray, y: FloatArray) -> _PPolyPlayback:
    """C1 cubic Hermite curve with scipy's PCHIP slopes, except zero at the first and last
    waypoint (from and to rest). A zero slope keeps PCHIP's shape preservation, so on each
    interval every coordinate stays between its two waypoints' values."""
    from scipy.interpolate import CubicHermiteSpline, PchipInterpolator

    slopes = np.asarray(PchipInterpolator(t, y, axis=0).derivative(1)(t), dtype=np.float64)
    slopes[0] = 0.0
    slopes[-1] = 0.0
    return _PPolyPlayback(CubicHermiteSpline(t, y, slopes, axis=0), t, y)


class _BlendedLinear:
    """Straight segments between waypoints with a parabolic blend at every waypoint.

    The blend at interior waypoint i lasts b_i, centred on t_i: the velocity changes at a
    constant acceleration from the incoming segment's to the outgoing one's, so the corner
    is cut inside the turn and passed at t_i at a distance |Δv|·b_i/8. The first and last
    blends start from and end at rest, lying on the first and last segments, so the path
    passes exactly through the first and last waypoints at their times; the first and last
    segments' lines pass through the end waypoints b/2 later (earlier), which keeps every
    interior waypoint's time. Each blend takes at most half of each segment it touches.
    ``blend_s`` None chooses each b_i so the corner is passed ``deviation`` from its waypoint.
    """

    __slots__ = ("_start", "_pos", "_vel", "_acc", "_t0", "_t1", "_y0", "_y1", "blend_s")

    def __init__(self, t: FloatArray, y: FloatArray, blend_s: float | None, deviation: float):
        seg_s = np.diff(t)
        cap = np.empty(t.size)
        cap[0], cap[-1] = seg_s[0] / 2.0, seg_s[-1] / 2.0
        cap[1:-1] = np.minimum(seg_s[:-1], seg_s[1:])
        if blend_s is not None:
            b = np.minimum(blend_s, cap)
        else:
            # The end blends first (they fix the end segments' speeds), from rest to the
            # plain chord speed; then each interior blend from its actual speed change.
            b = cap.copy()
            chord_speed = np.linalg.norm(np.diff(y, axis=0), axis=1) / seg_s
            for end, speed in ((0, chord_speed[0]), (-1, chord_speed[-1])):
                if speed > 0.0:
                    b[end] = min(cap[end], 8.0 * deviation / speed)
        tau, v_in, v_out = _segment_velocities(t, y, b)
        if blend_s is None:
            # Interior blends do not move the lines, so the velocities stay as they are.
            dv = np.linalg.norm(v_out - v_in, axis=1)[1:-1]
            with np.errstate(divide="ignore"):
                b[1:-1] = np.minimum(cap[1:-1], 8.0 * deviation / dv)
        half = (b / 2.0)[:, None]
        # Pieces in time order: blend 0, line 0, blend 1, ..., line n-1, blend n; each is
        # y = pos + vel·u + acc·u²/2 with u the time since the piece's start.
        m = t.size
        self._start = np.empty(2 * m - 1)
        self._start[0::2] = tau - b / 2.0
        self._start[1::2] = (tau + b / 2.0)[:-1]
        self._start[0] = t[0]
        self._pos = np.empty((2 * m - 1, y.shape[1]))
        self._pos[0::2] = y - v_in * half
        self._pos[1::2] = (y + v_out * half)[:-1]
        self._vel = np.empty_like(self._pos)
        self._vel[0::2] = v_in
        self._vel[1::2] = v_out[:-1]
        self._acc = np.zeros_like(self._pos)
        self._acc[0::2] = (v_out - v_in) / b[:, None]
        self._t0, self._t1 = float(t[0]), float(t[-1])
        self._y0, self._y1 = y[0].copy(), y[-1].copy()
        self.blend_s = b
        """Each waypoint's blend time, s."""

    def __call__(self, t: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        tc = np.clip(t, self._t0, self._t1)
        j = np.clip(np.searchsorted(self._start, tc, side="right") - 1, 0, self._start.size - 1)
        u = (tc - self._start[j])[:, None]
        acc = self._acc[j]
        y = self._pos[j] + u * (self._vel[j] + 0.5 * acc * u)
        dy = self._vel[j] + acc * u
        ddy = acc.copy()
        # The end points exactly, at rest (the pieces reach them only to rounding).
        ends = (t <= self._t0) | (t >= self._t1)
        y[t <= self._t0] = self._y0
        y[t >= self._t1] = self._y1
        dy[ends] = 0.0
        outside = (t < self._t0) | (t > self._t1)
        ddy[outside] = 0.0
        return y, dy, ddy


def _segment_velocities(
    t: FloatArray, y: FloatArray, b: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The times the segment lines pass the waypoints, and each waypoint's incoming and
    outgoing segment velocity (zero before the first and after the last): a line passes an
    interior waypoint at its time, the first b_0/2 after its time, the last b_n/2 before."""
    tau = t.copy()
    tau[0] += b[0] / 2.0
    tau[-1] -= b[-1] / 2.0
    v = np.diff(y, axis=0) / np.diff(tau)[:, None]
    zero = np.zeros((1, y.shape[1]))
    return tau, np.concatenate([zero, v]), np.concatenate([v, zero])


def make_playback(
    mode: Interpolation,
    t: FloatArray,
    y: FloatArray,
    blend_s: float | None = None,
    deviation: float = AUTO_BLEND_DEVIATION,
) -> Playback:
    """Waypoints ``y`` (N, D) at strictly increasing times ``t`` (N,) joined by ``mode``.

    ``blend_s`` and ``deviation`` apply to ``linear`` only: a blend time for every waypoint
    (each limited to half of the segments it touches), or None for automatic blends passing
    each corner ``deviation`` from its waypoint.
    """
    if mode == "spline":
        return _spline(t, y)
    if mode == "monotone":
        return _monotone(t, y)
    if mode == "linear":
        if blend_s is not None and not blend_s > 0.0:
            raise TrajectoryError(f"the blend time must be positive, got {blend_s:g} s")
        return _BlendedLinear(t, y, blend_s, deviation)
    raise TrajectoryError(f"unknown interpolation {mode!r}")
