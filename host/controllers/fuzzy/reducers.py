"""Scalar type reducers on ONE system whose rules are already sorted by consequent.

``km``, ``ekm``, ``eiasc``, ``exhaustive`` return ``(y_l, y_r, L, R)``; ``nie_tan`` the crisp
closed form. ``IT2FLS`` runs them row by row for KM / EKM and for degenerate rows, and the
tests cross-check them against each other and pyit2fls.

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
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Final

import numpy as np
import numpy.typing as npt

from host.controllers.fuzzy.sets import FloatArray

__all__ = ["eiasc", "ekm", "exhaustive", "km", "nie_tan"]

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
