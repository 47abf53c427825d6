"""Interval type-2 fuzzy sets: trapezoid MFs, IT2 sets, the blurred triangles, input partitions.

``TrapezoidMF`` evaluates vectorised over any array shape; an ``InputPartition`` stacks the
MFs of one input (``_MFCoeffs``) so a whole batch is one numpy expression, the form the
batched system and the compiled kernel both read.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Final

import numpy as np
import numpy.typing as npt

from host.controllers.fuzzy.paper import PAPER_LABELS

__all__ = [
    "FloatArray",
    "IntArray",
    "IT2Set",
    "InputPartition",
    "TrapezoidMF",
    "blurred_triangle_sets",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

# Tolerance of the exact lower <= upper check (values are in [0, 1]).
_MF_CHECK_TOL: Final = 1e-12


@dataclass(frozen=True, slots=True)
class _MFCoeffs:
    """Stacked coefficients of K trapezoids, the form the vectorised kernel evaluates.

    Row 0 describes the MFs' rising edges, row 1 their falling edges; ``v = (x - off) /
    width`` is an edge's ramp value (a rising ramp has off = a, width = b - a, so v is
    pyit2fls's ``(x - a) / (b - a)`` to the bit; a falling ramp off = d, width = c - d < 0;
    a shoulder off = -inf or +inf with width +1 or -1, so v = +inf) and
    ``mu = h * clip(min(v_rise, v_fall), 0, 1)``. A finite vertical edge (a == b or c == d)
    has off = 0, width = inf (v = 0) plus a step, ``v = max(v, x >= b)`` (``x <= c``); only
    stacks holding one pay for the step.
    """

    off: FloatArray  # (2, K)
    width: FloatArray  # (2, K)
    height: FloatArray | None  # (K,), or None when every height is 1
    step: FloatArray | None  # (2, K) step positions (+inf / -inf: none), or None

    @classmethod
    def stack(cls, mfs: Sequence[TrapezoidMF]) -> _MFCoeffs:
        k = len(mfs)
        coeffs = np.array([mf._coefficients() for mf in mfs], dtype=np.float64).reshape(k, 7)
        off = np.ascontiguousarray(coeffs[:, [0, 3]].T)
        width = np.ascontiguousarray(coeffs[:, [1, 4]].T)
        step = np.ascontiguousarray(coeffs[:, [2, 5]].T)
        heights = coeffs[:, 6].copy()
        for arr in (off, width, heights, step):
            arr.setflags(write=False)
        has_step = bool(np.isfinite(step).any())
        return cls(
            off, width, None if (heights == 1.0).all() else heights, step if has_step else None
        )

    def __call__(self, x: FloatArray) -> FloatArray:
        """``x`` of any shape S -> ``mu`` of shape S + (K,)."""
        shape = (2,) + (1,) * x.ndim + (self.off.shape[1],)
        return self.kernel(x[None, ..., None], self.off.reshape(shape), self.width.reshape(shape))

    def kernel(self, x: FloatArray, off: FloatArray, width: FloatArray) -> FloatArray:
        """``x``, ``off``, ``width`` broadcasting to (2, ..., K) -> ``mu`` (..., K).

        Passing them pre-tiled to one shape is faster (no broadcasting)."""
        v = x - off
        v /= width
        if self.step is not None:
            xb = np.broadcast_to(x, v.shape)
            st = self.step.reshape((2,) + (1,) * (v.ndim - 2) + (self.step.shape[1],))
            np.maximum(v[0], xb[0] >= st[0], out=v[0])
            np.maximum(v[1], xb[1] <= st[1], out=v[1])
        mu = np.minimum(v[0], v[1])
        np.minimum(mu, 1.0, out=mu)
        np.maximum(mu, 0.0, out=mu)
        if self.height is not None:
            mu *= self.height
        return mu


@dataclass(frozen=True, slots=True)
class TrapezoidMF:
    """Trapezoidal membership function, vectorised over any array shape.

    ``mu`` rises linearly from 0 at ``a`` to ``height`` at ``b``, stays at ``height`` up to
    ``c`` and falls to 0 at ``d``. ``a == b`` (``c == d``) is a vertical edge, closed on the
    inside (``mu(b) == height``, the pyit2fls convention). ``a = b = -inf`` is a left
    shoulder (``mu == height`` for every ``x <= c``), ``c = d = +inf`` a right one.
    """

    a: float
    b: float
    c: float
    d: float
    height: float = 1.0

    def __post_init__(self) -> None:
        a, b, c, d, h = self.a, self.b, self.c, self.d, self.height
        if any(math.isnan(v) for v in (a, b, c, d, h)):
            raise ValueError(f"TrapezoidMF parameters must not be NaN: {self}")
        if not a <= b <= c <= d:
            raise ValueError(f"TrapezoidMF needs a <= b <= c <= d, got {self}")
        if not (b < math.inf and c > -math.inf):
            raise ValueError(f"TrapezoidMF needs a finite part of its core [b, c], got {self}")
        if (a == -math.inf) != (b == -math.inf) or (d == math.inf) != (c == math.inf):
            raise ValueError(
                f"an infinite edge is a shoulder: write a = b = -inf or c = d = +inf, got {self}"
            )
        if not 0.0 <= h <= 1.0:
            raise ValueError(f"TrapezoidMF height must be in [0, 1], got {h}")

    @classmethod
    def triangle(cls, centre: float, half_width: float, height: float = 1.0) -> TrapezoidMF:
        """Symmetric triangle ``[centre - half_width, centre, centre + half_width]``."""
        if not (math.isfinite(centre) and math.isfinite(half_width) and half_width >= 0.0):
            raise ValueError(
                f"triangle needs a finite centre and half_width >= 0, got {centre}, {half_width}"
            )
        return cls(centre - half_width, centre, centre, centre + half_width, height)

    def _coefficients(self) -> tuple[float, float, float, float, float, float, float]:
        """(rise off, rise width, rise step, fall off, fall width, fall step, height)."""
        inf = math.inf
        if self.a == -inf:
            rise = (-inf, 1.0, inf)
        elif self.a == self.b:
            rise = (0.0, inf, self.b)
        else:
            rise = (self.a, self.b - self.a, inf)
        if self.d == inf:
            fall = (inf, -1.0, -inf)
        elif self.c == self.d:
            fall = (0.0, inf, self.c)
        else:
            fall = (self.d, self.c - self.d, -inf)
        return (*rise, *fall, self.height)

    def __call__(self, x: npt.ArrayLike) -> FloatArray:
        return _MFCoeffs.stack((self,))(np.asarray(x, dtype=np.float64))[..., 0]

    def breakpoints(self) -> tuple[float, ...]:
        """The finite ones of ``a, b, c, d``."""
        return tuple(v for v in (self.a, self.b, self.c, self.d) if math.isfinite(v))


def _check_lower_le_upper(lower: TrapezoidMF, upper: TrapezoidMF) -> bool:
    """Exact check of ``lower(x) <= upper(x)`` for every real x.

    Both MFs are linear on each open piece between consecutive breakpoints (theirs joined)
    and constant beyond the outermost ones, so the gap ``upper - lower`` is linear on each
    piece. A vertical edge is closed on the inside, so on the open piece beside it the MF is
    either continuous with its value at the breakpoint or identically 0. Hence a negative
    gap anywhere shows at a breakpoint or at the midpoint of a piece (or in a tail).
    """
    pts = sorted(set(lower.breakpoints()) | set(upper.breakpoints()))
    if not pts:  # both constant
        return lower.height <= upper.height + _MF_CHECK_TOL
    mids = [0.5 * (p + q) for p, q in itertools.pairwise(pts)]
    x = np.array([pts[0] - 1.0, pts[-1] + 1.0, *pts, *mids])
    return bool((upper(x) - lower(x)).min() >= -_MF_CHECK_TOL)


@dataclass(frozen=True, slots=True)
class IT2Set:
    """One interval type-2 fuzzy set: its footprint of uncertainty between two MFs."""

    name: str
    upper: TrapezoidMF
    lower: TrapezoidMF

    def __post_init__(self) -> None:
        if not _check_lower_le_upper(self.lower, self.upper):
            raise ValueError(f"IT2Set {self.name!r}: the lower MF exceeds the upper MF somewhere")

    @classmethod
    def type1(cls, name: str, mf: TrapezoidMF) -> IT2Set:
        """A type-1 set seen as an IT2 set with ``upper == lower``."""
        return cls(name, mf, mf)

    def memberships(self, x: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """``(lower(x), upper(x))``."""
        return self.lower(x), self.upper(x)


def blurred_triangle_sets(
    centres: Sequence[float] = (-1.0, -0.5, 0.0, 0.5, 1.0),
    names: Sequence[str] = PAPER_LABELS,
    half_width: float = 0.5,
    blur: float = 0.2,
    lower_height: float = 1.0,
    shoulders: bool = True,
) -> tuple[IT2Set, ...]:
    """The spec's [INTERP-4] IT2 sets: T1 triangles of half-width ``w`` blurred by ``blur``.

    Each upper MF is the triangle of half-width ``w (1 + blur)``, each lower MF the triangle
    of half-width ``w (1 - blur)`` and height ``lower_height``. With ``shoulders`` the first
    and last sets are shoulders: NB upper = ``[-inf, -inf, c_0, c_0 + w (1 + blur)]`` (the
    spec writes ``[-2, -2, -1, ...]``; here the shoulder continues to -inf, which only
    differs for x < -2, never reached since the inputs are saturated to [-1, 1]), its lower
    MF likewise with ``w (1 - blur)`` and height ``lower_height``; PB mirrors NB.
    ``blur = 0`` with ``lower_height = 1`` is the type-1 ablation (upper == lower).
    """
    cs = [float(c) for c in centres]
    if len(cs) != len(names) or not cs:
        raise ValueError("centres and names must be non-empty and of equal length")
    if len(set(names)) != len(names):
        raise ValueError(f"set names must be unique, got {names}")
    if not all(math.isfinite(c) for c in cs) or any(q <= p for p, q in itertools.pairwise(cs)):
        raise ValueError(f"centres must be finite and strictly increasing, got {centres}")
    if shoulders and len(cs) < 2:
        raise ValueError("shoulders need at least two sets")
    if not (math.isfinite(half_width) and half_width > 0.0):
        raise ValueError(f"half_width must be > 0, got {half_width}")
    if not 0.0 <= blur < 1.0:
        raise ValueError(f"blur must be in [0, 1), got {blur}")
    if not 0.0 <= lower_height <= 1.0:
        raise ValueError(f"lower_height must be in [0, 1], got {lower_height}")
    wu = half_width * (1.0 + blur)
    wl = half_width * (1.0 - blur)
    sets = []
    last = len(cs) - 1
    for i, (c, name) in enumerate(zip(cs, names, strict=True)):
        if shoulders and i == 0:
            upper = TrapezoidMF(-math.inf, -math.inf, c, c + wu)
            lower = TrapezoidMF(-math.inf, -math.inf, c, c + wl, lower_height)
        elif shoulders and i == last:
            upper = TrapezoidMF(c - wu, c, math.inf, math.inf)
            lower = TrapezoidMF(c - wl, c, math.inf, math.inf, lower_height)
        else:
            upper = TrapezoidMF.triangle(c, wu)
            lower = TrapezoidMF.triangle(c, wl, lower_height)
        sets.append(IT2Set(str(name), upper, lower))
    return tuple(sets)


class InputPartition:
    """The IT2 sets of one input, with their parameters stacked for vectorised evaluation."""

    __slots__ = ("sets", "names", "_coeffs")

    def __init__(self, sets: Sequence[IT2Set]) -> None:
        self.sets: tuple[IT2Set, ...] = tuple(sets)
        if not self.sets:
            raise ValueError("an input partition needs at least one set")
        self.names: tuple[str, ...] = tuple(s.name for s in self.sets)
        if len(set(self.names)) != len(self.names):
            raise ValueError(f"set names must be unique, got {self.names}")
        # Columns: the S lower MFs, then the S upper MFs.
        self._coeffs = _MFCoeffs.stack([s.lower for s in self.sets] + [s.upper for s in self.sets])

    def __len__(self) -> int:
        return len(self.sets)

    def __repr__(self) -> str:
        return f"InputPartition({list(self.names)})"

    def index(self, name: str) -> int:
        """Index of the set called ``name``."""
        return self.names.index(name)

    def memberships(self, x: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """``x`` (B,) -> ``(lower (B, S), upper (B, S))``."""
        xa = np.asarray(x, dtype=np.float64)
        if xa.ndim != 1:
            raise ValueError(f"memberships expects x of shape (B,), got {xa.shape}")
        mu = self._coeffs(xa)
        s = len(self.sets)
        return mu[:, :s], mu[:, s:]
