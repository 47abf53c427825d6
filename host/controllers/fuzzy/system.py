"""The batched interval type-2 fuzzy system of the AT2FSMC (controller spec section 6).

Zero-order TSK rules, singleton fuzzifier, product t-norm, centre-of-sets type reduction and
the crisp output ``y = (y_l + y_r) / 2``, vectorised over a batch dimension ``B`` (one row
per joint). The numpy path (``batch.NumpyPath``) is the reference; for the ``eiasc`` and
``exhaustive`` reducers ``IT2FLS`` runs the compiled kernel of ``fuzzy.kernel`` instead
(numba, loaded on first use), which computes the same numbers. Inputs are not clipped here
(the controller saturates them to [-1, 1]); a non-finite input raises ``ValueError``,
non-finite consequents propagate to NaN.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from types import ModuleType
from typing import Final

import numpy as np
import numpy.typing as npt

from host.controllers.fuzzy.batch import FLSOutput, NumpyPath, _BatchIndex
from host.controllers.fuzzy.paper import (
    PAPER_LABEL_VALUES,
    PAPER_LABELS,
    PAPER_RULE_TABLE,
    paper_rule_base,
)
from host.controllers.fuzzy.reducers import eiasc, ekm, exhaustive, km, nie_tan
from host.controllers.fuzzy.sets import (
    FloatArray,
    InputPartition,
    IntArray,
    IT2Set,
    TrapezoidMF,
    _MFCoeffs,
    blurred_triangle_sets,
)

# This module's own names first; the rest are re-exported so that the names importable from
# host.controllers.fuzzy.system stay as they were.
__all__ = [
    "REDUCERS",
    "IT2FLS",
    "paper_fls",
    "PAPER_LABELS",
    "PAPER_LABEL_VALUES",
    "PAPER_RULE_TABLE",
    "FLSOutput",
    "IT2Set",
    "InputPartition",
    "TrapezoidMF",
    "blurred_triangle_sets",
    "eiasc",
    "ekm",
    "exhaustive",
    "km",
    "nie_tan",
    "paper_rule_base",
]

REDUCERS: Final[tuple[str, ...]] = ("eiasc", "km", "ekm", "nie-tan", "exhaustive")
# Reducers the compiled kernel (host.controllers.fuzzy.kernel) serves; the others run on numpy.
_COMPILED_REDUCERS: Final[tuple[str, ...]] = ("eiasc", "exhaustive")


class IT2FLS(NumpyPath):
    """Zero-order TSK interval type-2 fuzzy system, batched over B rows.

    Singleton fuzzifier, product t-norm, centre-of-sets type reduction, crisp output
    ``(y_l + y_r) / 2``. ``antecedents`` is an (R, n_inputs) int array: ``antecedents[j, i]``
    indexes the set of input i in rule j. ``reducer`` is one of ``REDUCERS``:

    - ``"eiasc"`` (default): EIASC's stopping rule, ``y(L) <= y_{L+1}``, applied to every
      switch point's ``y(L)`` computed at once (no Python loop over rules);
    - ``"km"`` / ``"ekm"``: the scalar algorithms, one call per row (for cross-checks);
    - ``"exhaustive"``: vectorised min / max over every switch point;
    - ``"nie-tan"``: the closed form (its basis does not depend on the consequents).

    The numpy evaluation (and how it batches the reduction) is ``NumpyPath``'s.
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

    def firing(self, x: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """``x`` (B, n_inputs) -> ``(f_lo (B, R), f_hi (B, R))``, product t-norm."""
        f, _ = self._firing_flat(x)
        n = self.n_rules
        return f[:, :n], f[:, n:]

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
