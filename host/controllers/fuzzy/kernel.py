"""The compiled fast path of :class:`~host.controllers.fuzzy.system.IT2FLS` (numba), exact.

``IT2FLS.evaluate`` runs these kernels for the reducers ``"eiasc"`` and ``"exhaustive"`` with
crisp consequents; everything else (KM, EKM, Nie-Tan, interval consequents, side bases,
degenerate rows) stays on the numpy path, the reference the tests check these kernels
against. They compute the numpy path's arithmetic operation for operation (same membership
formula, t-norm order, stable consequent order, stop test, and every sum in the order of the
numpy path's matrix product), so results are bitwise equal where that product sums in index
order (OpenBLAS does). Imported lazily by ``fuzzy.system``, so a process that builds no
compiled ``IT2FLS`` never loads numba.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Final

import numpy as np
import numpy.typing as npt
from numba import njit

if TYPE_CHECKING:
    from host.controllers.fuzzy.sets import InputPartition, TrapezoidMF
    from host.controllers.fuzzy.system import IT2FLS

__all__ = ["MODES", "evaluate_adapt", "evaluate_rows", "tables", "warm_up"]

MODES: Final[dict[str, int]] = {"eiasc": 0, "exhaustive": 1}

_TAB_COLS: Final = 9
_HEAD: Final = 5  # itab's header: I, S, R, has_step, mode


def tables(fls: IT2FLS) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.intp]]:
    """``(tab, itab)`` of ``fls``, built once per system; ``fls.reducer`` in ``MODES``.

    ``tab`` float, flat: 9 numbers per MF in the system's stack order, its rising edge ``(off,
    width, step)``, falling edge ``(off, width, step)``, ``height``, support ``a``, ``d`` (as
    ``fuzzy.sets._MFCoeffs``; steps are +-inf where an MF has none); then the scratch space
    (I*2*S + 5R). ``itab`` int: ``[I, S, R, has_step, mode]``, then ``idx`` (I, 2, S) with
    ``idx[i, 0, s]`` / ``idx[i, 1, s]`` the MF of input i's lower / upper set s (-1 past the
    input's last set; S is the most sets of any input), then per rule and input the offset of
    its lower membership in the membership scratch (``i*2*S + antecedent``; the upper one is S
    further), then R ints of scratch. ``mode`` 0 = EIASC, 1 = exhaustive.
    """
    c = fls._coeffs
    k = c.off.shape[1]
    tab = np.empty((k, _TAB_COLS))
    tab[:, 0], tab[:, 1] = c.off[0], c.width[0]
    tab[:, 3], tab[:, 4] = c.off[1], c.width[1]
    if c.step is None:
        tab[:, 2], tab[:, 5] = math.inf, -math.inf
    else:
        tab[:, 2], tab[:, 5] = c.step[0], c.step[1]
    tab[:, 6] = 1.0 if c.height is None else c.height
    # the MFs in the stack's order: per input its lower MFs, then its upper MFs
    mfs = [mf for p in fls.partitions for mf in (*_lowers(p), *_uppers(p))]
    tab[:, 7] = [mf.a for mf in mfs]
    tab[:, 8] = [mf.d for mf in mfs]
    sizes = [len(p) for p in fls.partitions]
    n_in, s_max, n_r = fls.n_inputs, max(sizes), fls.n_rules
    idx = np.full((n_in, 2, s_max), -1, dtype=np.intp)
    off = 0
    for i, s in enumerate(sizes):
        idx[i, 0, :s] = off + np.arange(s)
        idx[i, 1, :s] = off + s + np.arange(s)
        off += 2 * s
    head = [n_in, s_max, n_r, int(c.step is not None), MODES[fls.reducer]]
    rule_mu = fls.antecedents + (np.arange(n_in) * 2 * s_max)[None, :]
    scratch = np.zeros(n_in * 2 * s_max + 5 * n_r)
    itab = np.concatenate(
        [np.array(head), idx.ravel(), rule_mu.ravel(), np.zeros(n_r, dtype=np.intp)]
    )
    return np.concatenate([tab.ravel(), scratch]), itab.astype(np.intp)


def _lowers(part: InputPartition) -> list[TrapezoidMF]:
    return [st.lower for st in part.sets]


def _uppers(part: InputPartition) -> list[TrapezoidMF]:
    return [st.upper for st in part.sets]


@njit(cache=True, error_model="numpy")
def _qv(q, b, j):
    """Consequent j of row b: ``q`` is (R,) shared or (B, R) (numba prunes the other branch)."""
    if q.ndim == 1:
        return q[j]
    return q[b, j]


@njit(cache=True, error_model="numpy")
def evaluate_rows(x, q, tab, itab, ys, basis):
    """``x`` (B, I), ``q`` (R,) shared or (B, R) -> ``ys`` (3, B) = rows ``y``, ``y_l``,
    ``y_r``, and ``basis`` (B, R) in the original rule order, written in place.

    Returns the status: 0 = done; 1 = the batch needs the numpy path (a non-finite input or
    consequent, nothing firing, or a lower-firing sum of zero: the cases it handles row by
    row, or rejects with ``ValueError``); 2 = shapes do not match (the numpy path raises the
    error). Outputs are unspecified unless the status is 0.

    Exact sparsity: a membership is computed only where ``x`` lies in the closed support
    ``[a, d]`` of its MF (outside it the numpy path's value is exactly 0), and the type
    reduction runs on the active rules only (``f_lo > 0`` or ``f_hi > 0``). A rule that does
    not fire weighs zero in every switch point, so ``y(L)`` is constant between two active
    rules: the switch points collapse into blocks ``c = 0..m`` (the number of active rules on
    their upper firing), and EIASC's first stop over ``L`` is its first stop over ``c``
    against the next active rule's consequent. Where the first (last) rule of the full order
    is active, block 0 (block m) is empty, as in the numpy path's ``L = 1..N-1``. The kernel
    holds the GIL, so a system's scratch space is never used by two threads at once.
    """
    n_b = x.shape[0]
    n_in = itab[0]
    n_s = itab[1]
    n_r = itab[2]
    has_step = itab[3] != 0
    mode = itab[4]
    m0 = _HEAD  # start of idx in itab
    a0 = m0 + n_in * 2 * n_s  # start of the antecedents
    if n_b == 0 or x.shape[1] != n_in or q.shape[q.ndim - 1] != n_r:
        return 2
    if q.ndim == 2 and q.shape[0] != n_b:
        return 2
    if ys.shape[0] != 3 or ys.shape[1] != n_b:
        return 2
    if basis.shape[0] != n_b or basis.shape[1] != n_r:
        return 2
    if n_r < 2:
        return 1
    # scratch: mu (I*2*S: per input its S lower then S upper memberships) | f_lo (R) |
    # f_hi (R) | one side's active rules in order: y, f_lo, f_hi (R each)
    o_lo = n_in * 2 * n_s
    o_hi = o_lo + n_r
    o_y = o_hi + n_r
    o_l = o_y + n_r
    o_h = o_l + n_r
    w = tab[tab.shape[0] - o_h - n_r :]  # the float scratch at the end of tab
    act = itab[a0 + n_r * n_in :]  # the int scratch at the end of itab
    for b in range(n_b):
        # memberships, computed only inside each MF's support [a, d] (0 outside, exactly)
        for i in range(n_in):
            xv = x[b, i]
            if not xv - xv == 0.0:  # inf or nan
                return 1
            for h in range(2 * n_s):
                k = itab[m0 + i * 2 * n_s + h]
                if k < 0:
                    continue
                k9 = k * _TAB_COLS
                if xv < tab[k9 + 7] or xv > tab[k9 + 8]:
                    w[i * 2 * n_s + h] = 0.0
                    continue
                v0 = (xv - tab[k9 + 0]) / tab[k9 + 1]
                v1 = (xv - tab[k9 + 3]) / tab[k9 + 4]
                if has_step:
                    st = 1.0 if xv >= tab[k9 + 2] else 0.0
                    if st > v0:
                        v0 = st
                    st = 1.0 if xv <= tab[k9 + 5] else 0.0
                    if st > v1:
                        v1 = st
                v = v0 if v0 < v1 else v1
                if v > 1.0:
                    v = 1.0
                if v < 0.0:
                    v = 0.0
                w[i * 2 * n_s + h] = v * tab[k9 + 6]
        # firing (product t-norm in input order); the active rules sorted by (q_j, j) by
        # insertion; the first and last rule of the full order
        m = 0
        j_first = 0
        j_last = 0
        q_first = _qv(q, b, 0)
        q_last = q_first
        for j in range(n_r):
            qj = _qv(q, b, j)
            if not qj - qj == 0.0:
                return 1
            s0 = itab[a0 + j * n_in]
            fl = w[s0]
            fh = w[n_s + s0]
            for i in range(1, n_in):
                si = itab[a0 + j * n_in + i]
                fl *= w[si]
                fh *= w[n_s + si]
            w[o_lo + j] = fl
            w[o_hi + j] = fh
            if qj < q_first:
                j_first = j
                q_first = qj
            if qj >= q_last:
                j_last = j
                q_last = qj
            basis[b, j] = 0.0
            if fh > 0.0 or fl > 0.0:
                p = m
                while p > 0 and _qv(q, b, act[p - 1]) > qj:
                    act[p] = act[p - 1]
                    p -= 1
                act[p] = j
                m += 1
        if m == 0:
            return 1
        first_active = w[o_hi + j_first] > 0.0 or w[o_lo + j_first] > 0.0
        last_active = w[o_hi + j_last] > 0.0 or w[o_lo + j_last] > 0.0
        for side in range(2):
            # side 0: y_l on the ascending order; side 1: -y_r on the descending order
            for k in range(m):
                j = act[k] if side == 0 else act[m - 1 - k]
                qj = _qv(q, b, j)
                w[o_y + k] = qj if side == 0 else -qj
                w[o_l + k] = w[o_lo + j]
                w[o_h + k] = w[o_hi + j]
            c_lo = 1 if (first_active if side == 0 else last_active) else 0
            c_hi = m - 1 if (last_active if side == 0 else first_active) else m
            best = -1
            best_y = 0.0
            best_den = 0.0
            for c in range(c_lo, c_hi + 1):
                num = 0.0
                den = 0.0
                for k in range(c, m):
                    num += w[o_l + k] * w[o_y + k]
                    den += w[o_l + k]
                for k in range(c):
                    num += w[o_h + k] * w[o_y + k]
                    den += w[o_h + k]
                if c == c_lo and not den > 0.0:
                    return 1
                yc = num / den
                if mode == 0:
                    if c == c_hi or yc <= w[o_y + c]:
                        best, best_y, best_den = c, yc, den
                        break
                elif best < 0 or yc < best_y:
                    best, best_y, best_den = c, yc, den
            scale = 0.5 / best_den
            for k in range(m):
                j = act[k] if side == 0 else act[m - 1 - k]
                basis[b, j] += w[(o_h if k < best else o_l) + k] * scale
            if side == 0:
                ys[1, b] = best_y
            else:
                ys[2, b] = -best_y
        ys[0, b] = (ys[1, b] + ys[2, b]) * 0.5
    return 0


@njit(cache=True, error_model="numpy")
def evaluate_adapt(x, q, tab, itab, y, basis, gain, q_max, k_bar):
    """:func:`evaluate_rows` with per-row consequents ``q`` (B, R), then the projected
    gradient step ``q[b] = clip(q[b] + gain[b] * basis[b], -q_max[b], q_max[b])`` in place
    (``np.clip`` of ``q + gain[:, None] * basis``, elementwise the same operations; a zero
    gain still clips) and ``k_bar[b] = max_j |q[b, j]|``. ``gain``, ``q_max``, ``k_bar``
    are (B,) (status 2 otherwise). Returns the status; ``q`` and ``k_bar`` are untouched
    unless it is 0."""
    n_b = x.shape[0]
    if q.ndim != 2 or gain.shape[0] != n_b or q_max.shape[0] != n_b or k_bar.shape[0] != n_b:
        return 2
    if y.shape[0] != n_b:
        return 2
    ys = np.empty((3, n_b))
    status = evaluate_rows(x, q, tab, itab, ys, basis)
    if status != 0:
        return status
    y[:] = ys[0]
    for b in range(n_b):
        g = gain[b]
        hi = q_max[b]
        lo = -hi
        top = 0.0
        for j in range(q.shape[1]):
            v = q[b, j] + g * basis[b, j]
            if v < lo:
                v = lo
            if v > hi:
                v = hi
            q[b, j] = v
            a = abs(v)
            if a > top:
                top = a
        k_bar[b] = top
    return 0


def warm_up(tab: npt.NDArray[np.float64], itab: npt.NDArray[np.intp]) -> None:
    """Compile (or load from numba's cache) the kernels for the argument types of a
    two-row evaluation with per-row consequents and of the controllers' adaptive step."""
    n_r = int(itab[2])
    x = np.zeros((2, int(itab[0])))
    q = np.zeros((2, n_r))
    basis = np.empty((2, n_r))
    evaluate_rows(x, q, tab, itab, np.empty((3, 2)), basis)
    evaluate_adapt(x, q, tab, itab, np.empty(2), basis, np.zeros(2), np.ones(2), np.empty(2))
