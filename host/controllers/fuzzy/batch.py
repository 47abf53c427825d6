"""The numpy path of ``IT2FLS``: batched firing and type reduction, the reference.

``NumpyPath`` is the half of ``IT2FLS`` that evaluates a batch with numpy (no Python loop
over rules; KM / EKM and degenerate rows go row by row through ``reducers``); the compiled
kernel (``fuzzy.kernel``) must give the same numbers. ``_BatchIndex`` holds the index
arrays that depend only on the batch size, cached per size.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple, cast

import numpy as np
import numpy.typing as npt

from host.controllers.fuzzy.reducers import _SIDES, _solve_side
from host.controllers.fuzzy.sets import FloatArray, IntArray, _MFCoeffs

__all__ = ["FLSOutput", "NumpyPath"]


class FLSOutput(NamedTuple):
    """Result of one batched evaluation; every array has B rows.

    ``y = (y_l + y_r) / 2``. ``basis`` (B, R) is the fuzzy basis ``xi = (xi_l + xi_r) / 2``
    in the ORIGINAL rule order ([CORR-7]), so ``y == sum(basis * consequents, axis=1)`` for
    crisp consequents; each row sums to 1 (0 where nothing fires). ``basis_l`` / ``basis_r``
    are ``xi_l`` / ``xi_r``, with ``y_l == sum(basis_l * c_left)`` and ``y_r == sum(basis_r *
    c_right)``; they are computed by ``evaluate_interval`` and by ``evaluate(...,
    side_bases=True)``, else None. For Nie-Tan ``y_l == y_r == y`` and every basis is
    ``(f_lo + f_hi) / sum(f_lo + f_hi)``. A row where nothing fires has ``y = y_l = y_r = 0``.

    A NamedTuple: immutable like a frozen dataclass, and cheaper to build, which counts on
    the compiled path (one per evaluation).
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
    shapes they meet (broadcasting would cost more than the arithmetic at this size)."""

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


class NumpyPath:
    """The numpy evaluation of an ``IT2FLS`` (a base class: ``IT2FLS`` builds the tables).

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

    __slots__ = ()

    # Set by IT2FLS.__init__ (see there).
    reducer: str
    n_inputs: int
    n_rules: int
    _coeffs: _MFCoeffs
    _x_col: IntArray
    _mu_cols: tuple[IntArray, ...]
    _n_mf: int
    _switch: FloatArray
    _wtab: FloatArray
    _wtab1: FloatArray
    _rev2: IntArray
    _lohi2: IntArray
    _cache: dict[int, _BatchIndex]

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
