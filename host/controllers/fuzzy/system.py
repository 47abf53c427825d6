"""Interval type-2 fuzzy logic systems: sets, rule bases, type reducers.

A pure module (numpy + stdlib) for the AT2FSMC's fuzzy surface (controller spec section 6):
zero-order TSK rules, singleton fuzzifier, product t-norm, centre-of-sets type reduction and
the crisp output ``y = (y_l + y_r) / 2``. Everything is vectorised over a batch dimension
``B`` (one row per joint); no Python loop runs over rules. This numpy code is the reference;
where it applies, ``IT2FLS`` runs the compiled kernel of ``fuzzy.kernel`` instead (numba,
loaded on first use), which computes the same numbers in a tenth of the time.

Pieces
------
``TrapezoidMF``
    ``mu(x)`` rises ``a -> b``, is flat ``b -> c``, falls ``c -> d``, scaled by ``height``.
    ``a == b`` (or ``c == d``) is a vertical edge, closed on the inside: ``mu(b) = height``.
    ``a = b = -inf`` (``c = d = +inf``) is a shoulder that continues forever.
``IT2Set``
    An upper and a lower MF with ``lower <= upper`` everywhere (checked exactly).
``blurred_triangle_sets``
    The spec's [INTERP-4] sets: the T1 triangles blurred by ``blur`` (delta).
``InputPartition``
    The sets of one input, parameters stacked for vectorised evaluation.
``PAPER_RULE_TABLE`` / ``paper_rule_base``
    [P]'s Table 1 and its 25 rules as index arrays (rule order below).
``IT2FLS``
    The batched system: ``firing``, ``evaluate`` (crisp consequents) and
    ``evaluate_interval`` (interval consequents), returning ``FLSOutput``. With the
    ``eiasc`` and ``exhaustive`` reducers, ``evaluate`` runs the compiled kernel of
    ``host.controllers.fuzzy.kernel`` (numba; the same numbers, see there) unless built with
    ``compiled=False``; the numpy code here is the reference (``evaluate_reference``).
``km``, ``ekm``, ``eiasc``, ``exhaustive``, ``nie_tan``
    Scalar type reducers on ONE system whose rules are already sorted by consequent.

Rule order of ``paper_rule_base``
---------------------------------
Labels are indexed ``NB, NS, ZE, PS, PB = 0..4``. Rule ``j = 5 * i_sdot + i_s``: the table
read from its bottom row (sdot = NB) to its top row (sdot = PB), each row from s = NB to
s = PB. The odd symmetry of Table 1 then reads ``label_values[24 - j] == -label_values[j]``.

Switch points (the spec's convention, 1-based counts)
-----------------------------------------------------
With the rules sorted ascending by consequent (``y_1 <= ... <= y_N``):

- ``y_l = sum(y_n w_n) / sum(w_n)`` with ``w_n = f_hi[n]`` for ``n <= L`` and ``f_lo[n]``
  for ``n > L``; so ``L`` is the NUMBER of leading rules weighted by the upper firing.
- ``y_r`` likewise with ``w_n = f_lo[n]`` for ``n <= R`` and ``f_hi[n]`` for ``n > R``.

In 0-based Python terms: sorted rules ``[:L]`` take ``f_hi`` in ``y_l`` and sorted rules
``[:R]`` take ``f_lo`` in ``y_r``. Normally ``1 <= L, R <= N - 1`` (the spec's k range).
Special cases: ``N == 1`` gives ``(y_1, y_1, 1, 0)``; ``sum(f_hi) == 0`` (nothing fires)
gives ``(0.0, 0.0, 0, 0)`` and, in ``IT2FLS``, a zero basis row. When ``sum(f_lo) == 0`` but
some rule fires, the reducers run on the rules with ``f_hi > 0`` (the others weigh zero in
every candidate) and map the switch points back, so no division by zero ever happens.

Numerics
--------
Inputs are not clipped here (the controller saturates them to [-1, 1]); they must be finite.
A non-finite input ``x`` raises ``ValueError``; non-finite consequents propagate to NaN.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import ModuleType
from typing import Any, Final, NamedTuple, cast

import numpy as np
import numpy.typing as npt

__all__ = [
    "PAPER_LABELS",
    "PAPER_LABEL_VALUES",
    "PAPER_RULE_TABLE",
    "REDUCERS",
    "FLSOutput",
    "IT2FLS",
    "IT2Set",
    "InputPartition",
    "TrapezoidMF",
    "blurred_triangle_sets",
    "eiasc",
    "ekm",
    "exhaustive",
    "km",
    "nie_tan",
    "paper_fls",
    "paper_rule_base",
]

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

REDUCERS: Final[tuple[str, ...]] = ("eiasc", "km", "ekm", "nie-tan", "exhaustive")
# Reducers the compiled kernel (host.controllers.fuzzy.kernel) serves; the others run on numpy.
_COMPILED_REDUCERS: Final[tuple[str, ...]] = ("eiasc", "exhaustive")

PAPER_LABELS: Final[tuple[str, ...]] = ("NB", "NS", "ZE", "PS", "PB")
PAPER_LABEL_VALUES: Final[tuple[float, ...]] = (-1.0, -0.5, 0.0, 0.5, 1.0)

# [P]'s Table 1, exactly as printed: rows are sdot from PB (top) to NB (bottom), columns are
# s from NB to PB, entries are the consequent labels.
PAPER_RULE_TABLE: Final[tuple[tuple[str, ...], ...]] = (
    ("ZE", "PB", "PB", "PB", "PB"),  # sdot = PB
    ("NS", "ZE", "PS", "PS", "PB"),  # sdot = PS
    ("NB", "NS", "ZE", "PS", "PB"),  # sdot = ZE
    ("NB", "NS", "NS", "ZE", "PS"),  # sdot = NS
    ("NB", "NB", "NB", "NB", "ZE"),  # sdot = NB
)

# Tolerance of the exact lower <= upper check (values are in [0, 1]).
_MF_CHECK_TOL: Final = 1e-12


# --------------------------------------------------------------------------------------------
# Membership functions
# --------------------------------------------------------------------------------------------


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


# --------------------------------------------------------------------------------------------
# The paper's rule base
# --------------------------------------------------------------------------------------------


def paper_rule_base() -> tuple[IntArray, FloatArray]:
    """[P]'s Table 1 as ``(antecedents (25, 2) int, label_values (25,) float)``.

    ``antecedents[j] = (i_s, i_sdot)``: column 0 indexes the s set (input 1), column 1 the
    sdot set (input 2), both into ``PAPER_LABELS`` (NB..PB = 0..4). Rule order
    ``j = 5 * i_sdot + i_s``. ``label_values[j]`` is ``v(label)`` in (-1, -0.5, 0, 0.5, 1),
    so the AT2FSMC's initial consequents are ``q(0) = k_mu * label_values``.
    """
    value = dict(zip(PAPER_LABELS, PAPER_LABEL_VALUES, strict=True))
    n = len(PAPER_LABELS)
    ante = np.empty((n * n, 2), dtype=np.intp)
    vals = np.empty(n * n, dtype=np.float64)
    for i_sdot in range(n):
        row = PAPER_RULE_TABLE[n - 1 - i_sdot]  # the table's top row is sdot = PB
        for i_s in range(n):
            j = n * i_sdot + i_s
            ante[j] = (i_s, i_sdot)
            vals[j] = value[row[i_s]]
    return ante, vals


# --------------------------------------------------------------------------------------------
# Scalar type reducers (one system, rules sorted ascending by consequent)
# --------------------------------------------------------------------------------------------

_Side = Callable[[FloatArray, FloatArray, FloatArray], tuple[float, int]]


def _bracket(y: FloatArray, v: float) -> int:
    """The k in [1, N-1] with y_k <= v <= y_{k+1} (1-based; the largest such k on ties)."""
    return min(max(int(np.searchsorted(y, v, side="right")), 1), y.size - 1)


def _round_half_up(v: float) -> int:
    """MATLAB's round() for v >= 0 (Python's round() rounds 2.5 to 2)."""
    return math.floor(v + 0.5)


def _weighted(y: FloatArray, w: FloatArray) -> float:
    return float(np.dot(y, w) / w.sum())


def _km_left(y: FloatArray, fl: FloatArray, fh: FloatArray) -> tuple[float, int]:
    n = y.size
    idx = np.arange(n)
    yp = _weighted(y, 0.5 * (fl + fh))
    k = 1
    for _ in range(n + 2):  # KM converges in at most N iterations; the cap guards rounding
        k = _bracket(y, yp)
        ypp = _weighted(y, np.where(idx < k, fh, fl))
        if ypp == yp:
            break
        yp = ypp
    return yp, k


def _km_right(y: FloatArray, fl: FloatArray, fh: FloatArray) -> tuple[float, int]:
    n = y.size
    idx = np.arange(n)
    yp = _weighted(y, 0.5 * (fl + fh))
    k = 1
    for _ in range(n + 2):
        k = _bracket(y, yp)
        ypp = _weighted(y, np.where(idx < k, fl, fh))
        if ypp == yp:
            break
        yp = ypp
    return yp, k


def _ekm_side(y: FloatArray, fl: FloatArray, fh: FloatArray, left: bool) -> tuple[float, int]:
    # Enhanced KM (Wu & Mendel 2009), as t2f_TR_EKM.m: start at k = round(N/2.4) for y_l,
    # round(N/1.7) for y_r, then move k and update a, b by the sigma-weighted sums.
    n = y.size
    k = min(max(_round_half_up(n / (2.4 if left else 1.7)), 1), n - 1)
    head, tail = (fh, fl) if left else (fl, fh)
    a = float(np.dot(y[:k], head[:k]) + np.dot(y[k:], tail[k:]))
    b = float(head[:k].sum() + tail[k:].sum())
    delta = fh - fl
    yv = a / b
    for _ in range(n + 2):  # terminates within N steps; the cap guards rounding
        kp = _bracket(y, yv)
        if kp == k:
            break
        sigma = 1.0 if kp > k else -1.0
        if not left:
            sigma = -sigma
        lo, hi = min(k, kp), max(k, kp)  # 1-based n = lo+1..hi is 0-based lo..hi-1
        a += sigma * float(np.dot(y[lo:hi], delta[lo:hi]))
        b += sigma * float(delta[lo:hi].sum())
        yv = a / b
        k = kp
    return yv, k


def _ekm_left(y: FloatArray, fl: FloatArray, fh: FloatArray) -> tuple[float, int]:
    return _ekm_side(y, fl, fh, left=True)


def _ekm_right(y: FloatArray, fl: FloatArray, fh: FloatArray) -> tuple[float, int]:
    return _ekm_side(y, fl, fh, left=False)


def _eiasc_left(y: FloatArray, fl: FloatArray, fh: FloatArray) -> tuple[float, int]:
    # EIASC (Wu & Nie 2011), as mlTSK/EIASC.m.
    n = y.size
    yv = y.tolist()
    d = (fh - fl).tolist()
    a = float(np.dot(y, fl))
    b = float(fl.sum())
    yl = a / b if b > 0.0 else math.inf
    for L in range(1, n):
        a += yv[L - 1] * d[L - 1]
        b += d[L - 1]
        yl = a / b
        if yl <= yv[L]:  # y_l <= y_{L+1} in 1-based terms
            return yl, L
    return yl, n - 1  # reached only through rounding: y_l(N-1) <= y_N in exact arithmetic


def _eiasc_right(y: FloatArray, fl: FloatArray, fh: FloatArray) -> tuple[float, int]:
    n = y.size
    yv = y.tolist()
    d = (fh - fl).tolist()
    a = float(np.dot(y, fl))
    b = float(fl.sum())
    yr = a / b if b > 0.0 else -math.inf
    R = n
    while R > 1:
        a += yv[R - 1] * d[R - 1]
        b += d[R - 1]
        yr = a / b
        R -= 1
        if yr >= yv[R - 1]:  # y_r >= y_R
            return yr, R
    return yr, 1  # reached only through rounding


def _candidates(
    y: FloatArray, fl: FloatArray, fh: FloatArray, left: bool
) -> tuple[FloatArray, FloatArray]:
    """Numerators and denominators of every switch point 1..N-1, from explicit weights."""
    n = y.size
    upto = np.arange(n)[None, :] < np.arange(1, n)[:, None]  # [k-1, n]: rule n is within k
    w = np.where(upto, fh, fl) if left else np.where(upto, fl, fh)
    return w @ y, w.sum(axis=1)


def _exhaustive_left(y: FloatArray, fl: FloatArray, fh: FloatArray) -> tuple[float, int]:
    num, den = _candidates(y, fl, fh, left=True)
    vals = num / den
    i = int(np.argmin(vals))
    return float(vals[i]), i + 1


def _exhaustive_right(y: FloatArray, fl: FloatArray, fh: FloatArray) -> tuple[float, int]:
    num, den = _candidates(y, fl, fh, left=False)
    vals = num / den
    i = int(np.argmax(vals))
    return float(vals[i]), i + 1


def _solve_side(
    side: _Side, y: FloatArray, fl: FloatArray, fh: FloatArray, left: bool
) -> tuple[float, int]:
    """Run one side's algorithm with the degenerate cases handled (see module docstring)."""
    n = y.size
    if not fh.sum() > 0.0:
        return 0.0, 0
    if fl.sum() > 0.0:
        if n == 1:
            return float(y[0]), 1 if left else 0
        return side(y, fl, fh)
    keep = np.flatnonzero(fh > 0.0)
    if keep.size == 1:
        k0 = int(keep[0])
        return float(y[k0]), k0 + 1 if left else k0
    v, k = side(y[keep], fl[keep], fh[keep])
    if left:
        return v, int(keep[k - 1]) + 1
    return v, (int(keep[k - 1]) + 1) if k >= 1 else int(keep[0])


def _as_problem(
    y: npt.ArrayLike, f_lo: npt.ArrayLike, f_hi: npt.ArrayLike, need_sorted: bool = True
) -> tuple[FloatArray, FloatArray, FloatArray]:
    ya = np.asarray(y, dtype=np.float64)
    fl = np.asarray(f_lo, dtype=np.float64)
    fh = np.asarray(f_hi, dtype=np.float64)
    if ya.ndim != 1 or ya.size == 0 or fl.shape != ya.shape or fh.shape != ya.shape:
        raise ValueError(
            f"y, f_lo, f_hi must be 1-D of one length N >= 1, got {ya.shape}, {fl.shape}, "
            f"{fh.shape}"
        )
    if not (np.isfinite(ya).all() and np.isfinite(fl).all() and np.isfinite(fh).all()):
        raise ValueError("y, f_lo, f_hi must be finite")
    if need_sorted and np.any(np.diff(ya) < 0.0):
        raise ValueError("y must be sorted ascending (sort the rules by consequent first)")
    if np.any(fl < 0.0) or np.any(fh < fl):
        raise ValueError("firing intervals need 0 <= f_lo <= f_hi")
    return ya, fl, fh


def _reduce(
    left: _Side, right: _Side, y: npt.ArrayLike, f_lo: npt.ArrayLike, f_hi: npt.ArrayLike
) -> tuple[float, float, int, int]:
    ya, fl, fh = _as_problem(y, f_lo, f_hi)
    yl, L = _solve_side(left, ya, fl, fh, left=True)
    yr, R = _solve_side(right, ya, fl, fh, left=False)
    return yl, yr, L, R


def km(y: npt.ArrayLike, f_lo: npt.ArrayLike, f_hi: npt.ArrayLike) -> tuple[float, float, int, int]:
    """Karnik-Mendel type reduction: ``(y_l, y_r, L, R)`` (spec section 6, KM).

    ``y`` sorted ascending; ``0 <= f_lo <= f_hi``. Iterates ``k -> y(k) -> k`` from the
    midpoint firing until ``y'' == y'``; ``k`` is the largest with ``y_k <= y'``, clipped to
    [1, N-1]. Switch points as in the module docstring.
    """
    return _reduce(_km_left, _km_right, y, f_lo, f_hi)


def ekm(
    y: npt.ArrayLike, f_lo: npt.ArrayLike, f_hi: npt.ArrayLike
) -> tuple[float, float, int, int]:
    """Enhanced KM (Wu & Mendel 2009): ``(y_l, y_r, L, R)``.

    Starts at ``k = round(N/2.4)`` for y_l and ``round(N/1.7)`` for y_r (rounding half up,
    as MATLAB does) and updates the running sums by ``sigma * sum y_n (f_hi - f_lo)``.
    Unlike pyit2fls 0.9.0's ``EKM_algorithm`` it sums exactly rules ``min(k,k')+1 ..
    max(k,k')`` (1-based), so it agrees with KM and the exhaustive search.
    """
    return _reduce(_ekm_left, _ekm_right, y, f_lo, f_hi)


def eiasc(
    y: npt.ArrayLike, f_lo: npt.ArrayLike, f_hi: npt.ArrayLike
) -> tuple[float, float, int, int]:
    """EIASC (Wu & Nie 2011): ``(y_l, y_r, L, R)``.

    y_l: start from all-lower firing and switch rules 1, 2, ... to upper until
    ``y_l <= y_{L+1}``; y_r: switch rules N, N-1, ... to upper until ``y_r >= y_R``.
    """
    return _reduce(_eiasc_left, _eiasc_right, y, f_lo, f_hi)


def exhaustive(
    y: npt.ArrayLike, f_lo: npt.ArrayLike, f_hi: npt.ArrayLike
) -> tuple[float, float, int, int]:
    """Reference reducer: every switch point 1..N-1, ``y_l = min``, ``y_r = max``.

    Ties in value report the smallest switch point.
    """
    return _reduce(_exhaustive_left, _exhaustive_right, y, f_lo, f_hi)


def nie_tan(y: npt.ArrayLike, f_lo: npt.ArrayLike, f_hi: npt.ArrayLike) -> float:
    """Nie-Tan closed form ``sum y (f_lo + f_hi) / sum (f_lo + f_hi)`` (0 if nothing fires).

    ``y`` need not be sorted.
    """
    ya, fl, fh = _as_problem(y, f_lo, f_hi, need_sorted=False)
    w = fl + fh
    total = float(w.sum())
    return float(np.dot(ya, w) / total) if total > 0.0 else 0.0


_SIDES: Final[dict[str, tuple[_Side, _Side]]] = {
    "eiasc": (_eiasc_left, _eiasc_right),
    "km": (_km_left, _km_right),
    "ekm": (_ekm_left, _ekm_right),
    "exhaustive": (_exhaustive_left, _exhaustive_right),
}


# --------------------------------------------------------------------------------------------
# The batched system
# --------------------------------------------------------------------------------------------


class FLSOutput(NamedTuple):
    """Result of one batched evaluation; every array has B rows.

    ``y = (y_l + y_r) / 2``. ``basis`` (B, R) is the fuzzy basis ``xi = (xi_l + xi_r) / 2``
    in the ORIGINAL rule order ([CORR-7]), so ``y == sum(basis * consequents, axis=1)`` for
    crisp consequents; each row sums to 1 (0 where nothing fires). ``basis_l`` / ``basis_r``
    are ``xi_l`` / ``xi_r``, with ``y_l == sum(basis_l * c_left)`` and ``y_r == sum(basis_r *
    c_right)``; they are computed by ``evaluate_interval`` and by ``evaluate(...,
    side_bases=True)``, else None. For Nie-Tan ``y_l == y_r == y`` and every basis is
    ``(f_lo + f_hi) / sum(f_lo + f_hi)``. A row where nothing fires has ``y = y_l = y_r = 0``.

    A NamedTuple (immutable like a frozen dataclass, but built in a quarter of the time,
    which matters at ~2 us per compiled evaluation).
    """

    y: FloatArray
    y_l: FloatArray
    y_r: FloatArray
    basis: FloatArray
    basis_l: FloatArray | None = None
    basis_r: FloatArray | None = None


@dataclass(frozen=True, slots=True)
class _BatchIndex:
    """Arrays that depend only on the batch size B, cached per B and pre-tiled to the
    shapes they meet (numpy broadcasting costs about a microsecond per op at this size)."""

    x_flat: IntArray  # (2, B, K): where each MF edge reads x
    mf_off: FloatArray  # (2, B, K): the kernel's offsets, tiled
    mf_width: FloatArray  # (2, B, K): the kernel's widths, tiled
    firing: tuple[IntArray, ...]  # per input, (B, 2R): flat columns of mu, [lower | upper]
    rev_flat: IntArray  # (B, 2, 2R): flat positions in (B, R) of each side's order, twice
    q_off: IntArray  # (B, 2, 2R): flat offset of row b in (B, R)
    f_base: IntArray  # (B, 2, 2R): flat offset of row b's [f_lo | f_hi] in (B, 2R)
    side_off: IntArray  # (B, 2, 2R): flat offset of (side, b) in (2, B, R)
    sign: FloatArray  # (B, 2, 2R): +1 on side 0, -1 on side 1
    sel_off: IntArray  # (B, 2): flat offset of (b, side) in (B, 2, R-1)


class IT2FLS:
    """Zero-order TSK interval type-2 fuzzy system, batched over B rows.

    Singleton fuzzifier, product t-norm, centre-of-sets type reduction, crisp output
    ``(y_l + y_r) / 2``. ``antecedents`` is an (R, n_inputs) int array: ``antecedents[j, i]``
    indexes the set of input i in rule j. ``reducer`` is one of ``REDUCERS``:

    - ``"eiasc"`` (default): EIASC's stopping rule, ``y(L) <= y_{L+1}``, applied to every
      switch point's ``y(L)`` computed at once (no Python loop over rules);
    - ``"km"`` / ``"ekm"``: the scalar algorithms, one call per row (for cross-checks);
    - ``"exhaustive"``: vectorised min / max over every switch point;
    - ``"nie-tan"``: the closed form (its basis does not depend on the consequents).

    How the batched reduction works: per row there are two "left" problems. Side 0 is y_l
    (rules ascending by c_left); side 1 is -y_r on the mirror image (rules descending by
    c_right, consequents negated), since ``max sum(y w) / sum(w) = -min sum(-y w) /
    sum(w)``; EIASC's y_r loop is exactly its y_l loop on the mirror, with ``R = N - L'``.
    For every switch point L = 1..N-1 the numerator and denominator of y(L) are one matrix
    product of the sorted ``[f_lo | f_hi]`` with a constant 0/1 switch matrix. The first L
    with ``y(L) <= y_{L+1}`` is EIASC's answer (it is also the exhaustive minimum: y(L) falls
    while y_{L+1} < y(L) and rises after). Rows whose candidate denominators are not all
    positive (only possible if their lower firings sum to zero; never with the default sets
    on [-1, 1]^2) go through the scalar algorithm, which handles them exactly.
    """

    __slots__ = (
        "partitions",
        "antecedents",
        "reducer",
        "n_inputs",
        "n_rules",
        "_coeffs",
        "_x_col",
        "_mu_cols",
        "_n_mf",
        "_switch",
        "_wtab",
        "_wtab1",
        "_rev2",
        "_lohi2",
        "_cache",
        "compiled",
        "_kernel",
        "_adapt_kernel",
        "_tab",
        "_itab",
    )

    def __init__(
        self,
        partitions: Sequence[InputPartition],
        antecedents: npt.ArrayLike,
        reducer: str = "eiasc",
        *,
        compiled: bool = True,
    ) -> None:
        if reducer not in REDUCERS:
            raise ValueError(f"unknown reducer {reducer!r}; choose one of {REDUCERS}")
        self.partitions: tuple[InputPartition, ...] = tuple(partitions)
        if not self.partitions:
            raise ValueError("an IT2FLS needs at least one input")
        ante = np.array(antecedents)
        if ante.ndim != 2 or ante.shape[1] != len(self.partitions) or ante.shape[0] == 0:
            raise ValueError(
                f"antecedents must be (R >= 1, {len(self.partitions)}), got {ante.shape}"
            )
        if not np.issubdtype(ante.dtype, np.integer):
            raise ValueError(f"antecedents must be integers, got dtype {ante.dtype}")
        ante = ante.astype(np.intp)
        for i, part in enumerate(self.partitions):
            if ante[:, i].min() < 0 or ante[:, i].max() >= len(part):
                raise ValueError(f"antecedent column {i} out of range 0..{len(part) - 1}")
        ante.setflags(write=False)
        self.antecedents: IntArray = ante
        self.reducer: str = reducer
        self.n_inputs: int = len(self.partitions)
        n = int(ante.shape[0])
        self.n_rules: int = n

        # All MFs of all inputs in one stack: input i owns 2 S_i of them, its S_i lower MFs
        # then its S_i upper MFs.
        mfs: list[TrapezoidMF] = []
        x_col: list[int] = []
        mu_cols: list[IntArray] = []
        for i, part in enumerate(self.partitions):
            off = len(mfs)
            s = len(part)
            mfs += [st.lower for st in part.sets] + [st.upper for st in part.sets]
            x_col += [i] * (2 * s)
            mu_cols.append(np.concatenate([off + ante[:, i], off + s + ante[:, i]]))
        self._coeffs = _MFCoeffs.stack(mfs)
        self._x_col: IntArray = np.array(x_col, dtype=np.intp)
        self._mu_cols = tuple(mu_cols)
        self._n_mf = len(mfs)

        # Weight table (N+1, 2N): row L selects, from a side's sorted [f_lo | f_hi], f_hi for
        # rules n <= L and f_lo for n > L (n 1-based): the weights of switch point L.
        # Its rows 1..N-1 transposed are the switch matrix: [f_lo | f_hi] @ it = den(L).
        upto = np.arange(n)[None, :] < np.arange(n + 1)[:, None]
        self._wtab: FloatArray = np.concatenate([~upto, upto], axis=1).astype(np.float64)
        self._wtab1: FloatArray = self._wtab[1:]  # indexed by L - 1
        self._switch: FloatArray = np.ascontiguousarray(self._wtab[1:n].T)
        fwd, rev = np.arange(n), np.arange(n)[::-1]
        self._rev2: IntArray = np.array(
            [np.concatenate([fwd, fwd]), np.concatenate([rev, rev])], dtype=np.intp
        )
        self._lohi2: IntArray = np.repeat(np.array([0, n], dtype=np.intp), n)
        self._cache: dict[int, _BatchIndex] = {}

        # The compiled kernel (fuzzy.kernel), where it applies and numba is installed.
        fast = _fast_module() if compiled and n >= 2 and reducer in _COMPILED_REDUCERS else None
        self.compiled: bool = fast is not None
        self._kernel: Callable[..., int] | None = None
        self._adapt_kernel: Callable[..., int] | None = None
        if fast is not None:
            self._tab, self._itab = fast.tables(self)
            self._kernel = fast.evaluate_rows
            self._adapt_kernel = fast.evaluate_adapt

    def __repr__(self) -> str:
        return (
            f"IT2FLS({self.n_inputs} inputs, {self.n_rules} rules, reducer={self.reducer!r}, "
            f"compiled={self.compiled})"
        )

    # ---- index bookkeeping --------------------------------------------------------------

    def _index(self, b: int) -> _BatchIndex:
        idx = self._cache.get(b)
        if idx is None:
            if len(self._cache) > 16:
                self._cache.clear()
            n = self.n_rules
            k = self._n_mf
            rows = np.arange(b, dtype=np.intp)
            shape = (b, 2, 2 * n)

            def tile(a: npt.NDArray[np.generic], shp: tuple[int, ...]) -> npt.NDArray[Any]:
                return np.ascontiguousarray(np.broadcast_to(a, shp))

            q_off = tile((rows * n)[:, None, None], shape)
            idx = _BatchIndex(
                x_flat=tile(rows[None, :, None] * self.n_inputs + self._x_col, (2, b, k)),
                mf_off=tile(self._coeffs.off[:, None, :], (2, b, k)),
                mf_width=tile(self._coeffs.width[:, None, :], (2, b, k)),
                firing=tuple(rows[:, None] * k + c[None, :] for c in self._mu_cols),
                rev_flat=q_off + self._rev2[None],
                q_off=q_off,
                f_base=tile((rows * 2 * n)[:, None, None] + self._lohi2, shape),
                side_off=tile((np.arange(2)[None, :, None] * b + rows[:, None, None]) * n, shape),
                sign=tile(np.array([[1.0], [-1.0]])[None], shape),
                sel_off=(rows[:, None] * 2 + np.arange(2)[None, :]) * max(n - 1, 1),
            )
            self._cache[b] = idx
        return idx

    # ---- inference ----------------------------------------------------------------------

    def _firing_flat(self, x: npt.ArrayLike) -> tuple[FloatArray, _BatchIndex]:
        xa = np.asarray(x, dtype=np.float64)
        if xa.ndim != 2 or xa.shape[1] != self.n_inputs or xa.shape[0] == 0:
            raise ValueError(f"x must be (B >= 1, {self.n_inputs}), got {xa.shape}")
        idx = self._index(xa.shape[0])
        mu = self._coeffs.kernel(xa.reshape(-1)[idx.x_flat], idx.mf_off, idx.mf_width)
        mu = mu.reshape(-1)
        cols = idx.firing
        f = mu[cols[0]]
        for c in cols[1:]:
            f *= mu[c]
        return f, idx

    def firing(self, x: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """``x`` (B, n_inputs) -> ``(f_lo (B, R), f_hi (B, R))``, product t-norm."""
        f, _ = self._firing_flat(x)
        n = self.n_rules
        return f[:, :n], f[:, n:]

    def _consequents(self, c: npt.ArrayLike, b: int) -> FloatArray:
        ca = np.asarray(c, dtype=np.float64)
        if ca.shape == (b, self.n_rules):
            return ca
        if ca.shape == (self.n_rules,):
            tiled = np.empty((b, self.n_rules))
            tiled[:] = ca
            return tiled
        raise ValueError(
            f"consequents must be ({self.n_rules},) or ({b}, {self.n_rules}), got {ca.shape}"
        )

    def evaluate(
        self, x: npt.ArrayLike, consequents: npt.ArrayLike, *, side_bases: bool = False
    ) -> FLSOutput:
        """``x`` (B, n_inputs), crisp consequents (B, R) or (R,) (shared) -> ``FLSOutput``.

        ``side_bases`` also fills ``basis_l`` / ``basis_r``. Runs the compiled kernel when
        ``self.compiled`` (and not ``side_bases``), else (or for a batch the kernel hands
        back) the numpy path, :meth:`evaluate_reference`; both give the same numbers.
        """
        kernel = self._kernel
        if kernel is not None and not side_bases:
            xa = np.asarray(x, dtype=np.float64)
            ca = np.asarray(consequents, dtype=np.float64)
            if xa.ndim == 2 and ca.ndim <= 2:
                b = xa.shape[0]
                ys = np.empty((3, b))  # y, y_l, y_r
                basis = np.empty((b, self.n_rules))
                if kernel(xa, ca, self._tab, self._itab, ys, basis) == 0:
                    return FLSOutput(ys[0], ys[1], ys[2], basis)
            return self.evaluate_reference(xa, ca)
        return self.evaluate_reference(x, consequents, side_bases=side_bases)

    def evaluate_adapt(
        self,
        x: FloatArray,
        q: FloatArray,
        gain: FloatArray,
        q_max: FloatArray,
        y: FloatArray,
        basis: FloatArray,
        k_bar: FloatArray,
    ) -> bool:
        """One step of an adaptive fuzzy system, in one compiled call, into caller-owned
        float64 arrays: ``y`` (B,) and ``basis`` (B, R) as ``evaluate(x, q)`` with per-row
        consequents ``q`` (B, R); then the projected gradient step, in place, ``q = clip(q +
        gain[:, None] * basis, -q_max[:, None], q_max[:, None])`` (the AT2FSMC's spec 7.1
        with ``gain = eta * dt * s_delta``; ``q_max = inf`` and ``gain = 0`` leave ``q``
        as it is); then ``k_bar = max(|q|, axis=1)``.

        Returns False, touching nothing, when not ``self.compiled`` or when the batch needs
        the numpy path (see ``host.controllers.fuzzy.kernel``): the caller then does the same with
        :meth:`evaluate_reference` and numpy. Raises ValueError on mismatched shapes.
        """
        kernel = self._adapt_kernel
        if kernel is None:
            return False
        status = kernel(x, q, self._tab, self._itab, y, basis, gain, q_max, k_bar)
        if status == 2:
            raise ValueError(
                f"evaluate_adapt: x must be (B, {self.n_inputs}), q and basis (B, "
                f"{self.n_rules}), y, gain, q_max and k_bar (B,), all float64"
            )
        return bool(status == 0)

    def warm_up(self) -> None:
        """Compile the kernels (or load them from numba's on-disk cache) now, for the
        argument types of a two-row :meth:`evaluate` and :meth:`evaluate_adapt`, rather than
        in the first call (a real-time loop's first cycle). A no-op when not compiled."""
        fast = _fast_module() if self._kernel is not None else None
        if fast is not None:
            fast.warm_up(self._tab, self._itab)

    def evaluate_reference(
        self, x: npt.ArrayLike, consequents: npt.ArrayLike, *, side_bases: bool = False
    ) -> FLSOutput:
        """:meth:`evaluate` on the numpy path, whatever ``self.compiled`` says."""
        f, idx = self._firing_flat(x)
        q = self._consequents(consequents, f.shape[0])
        return self._type_reduce(f, idx, q, q, side_bases)

    def evaluate_interval(
        self, x: npt.ArrayLike, c_left: npt.ArrayLike, c_right: npt.ArrayLike
    ) -> FLSOutput:
        """Interval consequents ``[c_left, c_right]``: y_l uses c_left, y_r uses c_right.

        Fills ``basis_l`` / ``basis_r``; ``basis`` is their mean.
        """
        f, idx = self._firing_flat(x)
        cl = self._consequents(c_left, f.shape[0])
        cr = self._consequents(c_right, f.shape[0])
        if np.any(cl > cr):
            raise ValueError("interval consequents need c_left <= c_right")
        return self._type_reduce(f, idx, cl, cr, True)

    def _type_reduce(
        self, f: FloatArray, idx: _BatchIndex, cl: FloatArray, cr: FloatArray, sides: bool
    ) -> FLSOutput:
        if self.reducer == "nie-tan":
            return self._nie_tan(f, cl, cr, sides)
        n = self.n_rules
        # permq[b, side]: the side's sorted rule order, twice (to pick f_lo, then f_hi);
        # y2 the matching consequents, negated on side 1.
        if cl is cr:
            permq = cl.argsort(axis=1, kind="stable").reshape(-1)[idx.rev_flat]
            qpos = permq + idx.q_off
            y2 = cl.reshape(-1)[qpos]
        else:
            ol = cl.argsort(axis=1, kind="stable").reshape(-1)[idx.rev_flat[:, 0]]
            orr = cr.argsort(axis=1, kind="stable").reshape(-1)[idx.rev_flat[:, 1]]
            permq = np.stack([ol, orr], axis=1)
            qpos = permq + idx.q_off
            y2 = np.stack([cl.reshape(-1)[qpos[:, 0]], cr.reshape(-1)[qpos[:, 1]]], axis=1)
        y2 *= idx.sign
        fs = f.reshape(-1)[permq + idx.f_base]  # (B, 2, 2N): sorted [f_lo | f_hi] per side

        if n == 1:
            ylv = np.where(fs[:, :, 1] > 0.0, y2[:, :, 0], 0.0)
            return self._finish(fs, permq, qpos, idx, ylv, np.ones_like(ylv, np.intp), sides)
        if self.reducer == "km" or self.reducer == "ekm":
            return self._rowwise(f, fs, y2, permq, qpos, idx, sides)
        den = fs @ self._switch  # (B, 2, N-1): den(L), L = 1..N-1; zero only from L = 1 on
        if not den[:, :, 0].min() > 0.0:
            return self._rowwise(f, fs, y2, permq, qpos, idx, sides)
        yall = (fs * y2) @ self._switch
        yall /= den  # y(L)
        if self.reducer == "eiasc":
            stop = yall <= y2[:, :, 1:n]  # EIASC's stop test y(L) <= y_{L+1}
            stop[:, :, -1] = True  # it always stops by L = N-1
            i = stop.argmax(axis=2)
        else:  # "exhaustive"
            i = yall.argmin(axis=2)
        sel = i + idx.sel_off
        ylv = yall.reshape(-1)[sel]
        # Bases: the switch point's weights, normalised (the 1/2 of xi = (xi_l + xi_r) / 2
        # folded in), summed into the original rule order by bincount.
        w = fs * self._wtab1[i]
        w *= (0.5 / den.reshape(-1)[sel])[:, :, None]
        return self._output(w, permq, qpos, idx, ylv, sides)

    def _output(
        self,
        w: FloatArray,
        permq: IntArray,
        qpos: IntArray,
        idx: _BatchIndex,
        ylv: FloatArray,
        sides: bool,
    ) -> FLSOutput:
        """``w`` (B, 2, 2N): half the normalised switch weights of each side, sorted;
        ``ylv`` (B, 2): (y_l, -y_r)."""
        b = ylv.shape[0]
        n = self.n_rules
        y_l = ylv[:, 0]
        y_r = -ylv[:, 1]
        y = (y_l + y_r) * 0.5
        if not sides:
            basis = np.bincount(qpos.reshape(-1), w.reshape(-1), b * n).reshape(b, n)
            return FLSOutput(y, y_l, y_r, cast(FloatArray, basis))
        pos = permq + idx.side_off
        half = cast(
            FloatArray, np.bincount(pos.reshape(-1), w.reshape(-1), 2 * b * n).reshape(2, b, n)
        )
        return FLSOutput(y, y_l, y_r, half[0] + half[1], 2.0 * half[0], 2.0 * half[1])

    def _finish(
        self,
        fs: FloatArray,
        permq: IntArray,
        qpos: IntArray,
        idx: _BatchIndex,
        ylv: FloatArray,
        L2: IntArray,
        sides: bool,
    ) -> FLSOutput:
        """Output from the switch points ``L2`` (B, 2) of both sides (0 <= L <= N)."""
        w = fs * self._wtab[L2]
        den = w.sum(axis=2)
        scale = np.divide(0.5, den, out=np.zeros_like(den), where=den > 0.0)
        w *= scale[:, :, None]  # rows where nothing fires get zero bases
        return self._output(w, permq, qpos, idx, ylv, sides)

    def _rowwise(
        self,
        f: FloatArray,
        fs: FloatArray,
        y2: FloatArray,
        permq: IntArray,
        qpos: IntArray,
        idx: _BatchIndex,
        sides: bool,
    ) -> FLSOutput:
        """Row by row through the scalar algorithms (km, ekm, and rows with zero sums)."""
        if not np.isfinite(f).all():
            raise ValueError("non-finite fuzzy system input")
        b = f.shape[0]
        n = self.n_rules
        left, right = _SIDES[self.reducer]
        ylv = np.empty((b, 2))
        L2 = np.empty((b, 2), dtype=np.intp)
        for r in range(b):
            yl, L = _solve_side(left, y2[r, 0, :n], fs[r, 0, :n], fs[r, 0, n:], left=True)
            yr, R = _solve_side(  # side 1 mirrored back to ascending c_right
                right, -y2[r, 1, :n][::-1], fs[r, 1, :n][::-1], fs[r, 1, n:][::-1], left=False
            )
            ylv[r] = (yl, -yr)
            L2[r] = (L, n - R)
        return self._finish(fs, permq, qpos, idx, ylv, L2, sides)

    def _nie_tan(self, f: FloatArray, cl: FloatArray, cr: FloatArray, sides: bool) -> FLSOutput:
        n = self.n_rules
        w = f[:, :n] + f[:, n:]
        total = w.sum(axis=1, keepdims=True)
        if total.min() > 0.0:
            w /= total
        else:
            if not np.isfinite(f).all():
                raise ValueError("non-finite fuzzy system input")
            np.divide(w, total, out=w, where=total > 0.0)
        mid = cl if cl is cr else 0.5 * (cl + cr)
        y = (w * mid).sum(axis=1)
        if sides:
            return FLSOutput(y, y, y, w, w, w)
        return FLSOutput(y, y, y, w)


def paper_fls(
    reducer: str = "eiasc",
    *,
    half_width: float = 0.5,
    blur: float = 0.2,
    lower_height: float = 1.0,
    compiled: bool = True,
) -> IT2FLS:
    """The spec's system: inputs (x1, x2) = (sat(s/psi), sat(sdot/(beta psi))), each with
    ``blurred_triangle_sets(...)``, and ``paper_rule_base()``'s rules in its order.
    Evaluate with ``consequents = k_mu * paper_rule_base()[1]`` for the initial surface.
    ``compiled=False``: the numpy path only (the reference).
    """
    part = InputPartition(
        blurred_triangle_sets(half_width=half_width, blur=blur, lower_height=lower_height)
    )
    ante, _ = paper_rule_base()
    return IT2FLS((part, part), ante, reducer=reducer, compiled=compiled)


@functools.cache
def _fast_module() -> ModuleType | None:
    """``fuzzy.kernel``, imported on first use (it loads numba); None without numba."""
    try:
        from host.controllers.fuzzy import kernel as it2fls_fast
    except ImportError:  # numba is a main dependency; without it the numpy path serves all
        return None
    return it2fls_fast
