"""Cartesian tip paths with analytic derivatives (circle, figure-8, weld seam) and their
mapping to joint space on one elbow branch (``CartesianTrajectory``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import numpy.typing as npt

from host.arm.model import ArmParams, FloatArray
from host.arm.trajectories.samples import ReferenceSamples, _cartesian_to_joint, _times
from host.errors import ConfigError, TrajectoryError

__all__ = ["CartesianPath", "CartesianTrajectory", "CirclePath", "Figure8Path", "WeldSeamPath"]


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
