"""Fractional-order operators on sampled signals (spec §9.2): D^α for α > 0, I^λ = D^(−λ).

Two discretisations, both banks of operators with explicit state and a per-sample
``step(x, dt)``:

- :class:`GrunwaldLetnikov` (default): D^α x_k ≈ dt^(−α)·Σ_{j=0}^{L−1} w_j·x_{k−j} with
  w_0 = 1, w_j = (1 − (α+1)/j)·w_{j−1} (so w_j = (−1)^j·C(α, j)), zero history before the
  first sample, and a short-memory window of L samples. It is first-order accurate in dt for
  smooth signals. Integer orders are exact: D^0 is the identity, D^1 the backward difference
  (x_k − x_{k−1})/dt and D^(−1) the rectangle rule dt·Σx (within the window).

  Cost: O(1) per sample. The last L samples sit in a doubled ring buffer (each sample is
  written at slot h and h + L), so the window is always one contiguous slice and the whole
  bank is one matrix-vector product with the (pre-reversed) weights, no allocation beyond
  the result.

- :class:`Oustaloup`: s^α ≈ K·∏_{k=−N}^{N} (s + ω′_k)/(s + ω_k) on [ω_b, ω_h] (spec §9.2,
  FOMCON defaults N = 5, [1e-3, 1e3] rad/s), each first-order factor discretised by Tustin
  at dt. The bank is one state-space system x⁺ = A·x + B·u, y = C·x + D·u, stepped with a
  single matrix-vector product. It is designed at the first ``dt`` it sees (and again if dt
  changes, which also clears its state). Tustin needs ω_h ≤ 2/dt (spec); a larger ω_h is
  lowered to 2/dt (see :attr:`Oustaloup.omega_h_effective_rad_s`).

A bank applies ``orders[c, o]`` to input channel c: ``step`` takes x of shape (n_channels,)
and returns y of shape (n_channels, n_orders) with y[c, o] = D^orders[c, o] x_c.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np
import numpy.typing as npt

from host.arm.model import FloatArray
from host.errors import ConfigError

__all__ = [
    "FractionalOperator",
    "gl_weights",
    "GrunwaldLetnikov",
    "oustaloup_zpk",
    "oustaloup_state_space",
    "Oustaloup",
    "DEFAULT_MEMORY_SAMPLES",
]

DEFAULT_MEMORY_SAMPLES = 2000
"""Short-memory window L of the Grünwald–Letnikov sum (2 s at dt = 1 ms, spec §9.2)."""


class FractionalOperator(Protocol):
    """A bank of fractional operators with explicit state."""

    @property
    def orders(self) -> FloatArray:
        """The orders α, shape (n_channels, n_orders) (negative: integrals)."""
        ...

    def reset(self) -> None:
        """Forget the history (zero history before the next sample)."""
        ...

    def step(self, x: npt.ArrayLike, dt: float) -> FloatArray:
        """Feed x_k (n_channels,), sampled dt after x_{k−1}; returns D^α x at k,
        shape (n_channels, n_orders)."""
        ...


def _orders_2d(orders: npt.ArrayLike) -> FloatArray:
    a = np.array(orders, dtype=np.float64, ndmin=2)
    if a.ndim != 2 or a.size == 0:
        raise ConfigError(
            f"fractional orders must have shape (n_channels, n_orders), got {a.shape}"
        )
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"fractional orders must be finite, got {a.tolist()!r}")
    a.flags.writeable = False
    return a


def gl_weights(alpha: float, n: int) -> FloatArray:
    """The first n Grünwald–Letnikov weights w_j = (1 − (α+1)/j)·w_{j−1}, w_0 = 1.

    Computed as a running product in the recursion's order (``np.cumprod``), so integer α
    gives exact zeros after w_α (e.g. α = 1: [1, −1, 0, …]).
    """
    w = np.empty(n, dtype=np.float64)
    if n == 0:
        return w
    w[0] = 1.0
    if n > 1:
        j = np.arange(1, n, dtype=np.float64)
        w[1:] = np.cumprod(1.0 - (alpha + 1.0) / j)
    return w


def _dt_scale(orders: FloatArray, dt: float) -> FloatArray:
    """dt^(−α) per operator (flattened); NaN for a dt that is not > 0 (never raises)."""
    flat = orders.reshape(-1)
    if not dt > 0.0 or not math.isfinite(dt):
        return np.full(flat.shape, math.nan)
    return np.power(dt, -flat)


class GrunwaldLetnikov:
    """Short-memory Grünwald–Letnikov bank (module docstring); O(1) work per sample."""

    __slots__ = (
        "_orders",
        "_n",
        "_shape",
        "_buf",
        "_views",
        "_wt",
        "_acc",
        "_head",
        "_dt",
        "_scale",
    )

    def __init__(self, orders: npt.ArrayLike, memory_samples: int = DEFAULT_MEMORY_SAMPLES):
        a = _orders_2d(orders)
        if isinstance(memory_samples, bool) or not isinstance(memory_samples, int | np.integer):
            raise ConfigError(f"memory_samples must be an integer, got {memory_samples!r}")
        n = int(memory_samples)
        if n < 1:
            raise ConfigError(f"memory_samples must be >= 1, got {n}")
        n_ch, n_ord = a.shape
        self._orders = a
        self._n = n
        self._shape = (n_ch, n_ord)
        # Row c·n_ord + o holds operator (c, o)'s weights against the flattened window
        # [x_{k−L+1}[0..n_ch), …, x_k[0..n_ch)]: column i·n_ch + c multiplies x_{k−(L−1−i)}[c].
        wt = np.zeros((n_ch * n_ord, n * n_ch))
        for c in range(n_ch):
            for o in range(n_ord):
                wt[c * n_ord + o, c::n_ch] = gl_weights(float(a[c, o]), n)[::-1]
        self._wt = wt
        self._buf = np.zeros((2 * n, n_ch))
        # views[h] is the window ending at the sample just written to slot h (and h + L).
        self._views = [self._buf[h + 1 : h + 1 + n].reshape(-1) for h in range(n)]
        self._acc = np.zeros(n_ch * n_ord)
        self._head = n - 1
        self._dt = math.nan
        self._scale = np.full(n_ch * n_ord, math.nan)

    @property
    def orders(self) -> FloatArray:
        return self._orders

    @property
    def memory_samples(self) -> int:
        """The window length L, samples."""
        return self._n

    def reset(self) -> None:
        self._buf.fill(0.0)
        self._head = self._n - 1

    def step(self, x: npt.ArrayLike, dt: float) -> FloatArray:
        h = self._head + 1
        if h == self._n:
            h = 0
        self._head = h
        buf = self._buf
        buf[h] = x
        buf[h + self._n] = x
        np.dot(self._wt, self._views[h], out=self._acc)
        if dt != self._dt:
            self._dt = dt
            self._scale = _dt_scale(self._orders, dt)
        return (self._acc * self._scale).reshape(self._shape)


def oustaloup_zpk(
    alpha: float, n: int = 5, omega_b_rad_s: float = 1e-3, omega_h_rad_s: float = 1e3
) -> tuple[FloatArray, FloatArray, float]:
    """Continuous Oustaloup approximation of s^α: (zeros, poles, gain) of
    K·∏_{k=−N}^{N} (s + ω′_k)/(s + ω_k), i.e. zeros −ω′_k, poles −ω_k (rad/s), K = ω_h^α."""
    if n < 0:
        raise ConfigError(f"Oustaloup order N must be >= 0, got {n}")
    if not 0.0 < omega_b_rad_s < omega_h_rad_s or not math.isfinite(omega_h_rad_s):
        raise ConfigError(
            f"Oustaloup band must satisfy 0 < ω_b < ω_h < inf, got "
            f"[{omega_b_rad_s!r}, {omega_h_rad_s!r}]"
        )
    k = np.arange(-n, n + 1, dtype=np.float64)
    ratio = omega_h_rad_s / omega_b_rad_s
    m = 2 * n + 1
    w_zero = omega_b_rad_s * ratio ** ((k + n + (1.0 - alpha) / 2.0) / m)
    w_pole = omega_b_rad_s * ratio ** ((k + n + (1.0 + alpha) / 2.0) / m)
    return -w_zero, -w_pole, omega_h_rad_s**alpha


def oustaloup_state_space(
    alpha: float, dt: float, n: int = 5, omega_b_rad_s: float = 1e-3, omega_h_rad_s: float = 1e3
) -> tuple[FloatArray, FloatArray, FloatArray, float]:
    """Tustin (at dt) discretisation of :func:`oustaloup_zpk` as a cascade of first-order
    sections: (A (m, m), B (m,), C (m,), D) with m = 2N + 1, y = C·x + D·u, x⁺ = A·x + B·u.

    Section (s + a)/(s + b) with c = 2/dt becomes (b0 + b1·z⁻¹)/(1 + a1·z⁻¹), b0 = (c + a)/(c + b),
    b1 = (a − c)/(c + b), a1 = (b − c)/(c + b), realised in transposed direct form II
    (state gain −a1, input gain b1 − a1·b0, feed-through b0). The gain K scales the input.
    """
    zeros, poles, gain = oustaloup_zpk(alpha, n, omega_b_rad_s, omega_h_rad_s)
    c = 2.0 / dt
    m = zeros.size
    a_mat = np.zeros((m, m))
    b_vec = np.zeros(m)
    # u_k (the input of section k) as a row over [x_0 … x_{m−1}, u]; u_0 = K·u.
    u_row = np.zeros(m + 1)
    u_row[m] = gain
    for i in range(m):
        za, pb = -float(zeros[i]), -float(poles[i])  # (s + za)/(s + pb)
        den = c + pb
        b0 = (c + za) / den
        b1 = (za - c) / den
        a1 = (pb - c) / den
        # x_i⁺ = −a1·x_i + (b1 − a1·b0)·u_i
        a_mat[i, :] = (b1 - a1 * b0) * u_row[:m]
        a_mat[i, i] += -a1
        b_vec[i] = (b1 - a1 * b0) * u_row[m]
        # y_i = x_i + b0·u_i is the next section's input.
        nxt = b0 * u_row
        nxt[i] += 1.0
        u_row = nxt
    return a_mat, b_vec, u_row[:m].copy(), float(u_row[m])


class Oustaloup:
    """Oustaloup bank (module docstring): one state-space product per sample."""

    __slots__ = (
        "_orders",
        "_n",
        "_wb",
        "_wh",
        "_wh_eff",
        "_shape",
        "_dt",
        "_g",
        "_v",
        "_w",
        "_ns",
    )

    def __init__(
        self,
        orders: npt.ArrayLike,
        n: int = 5,
        omega_b_rad_s: float = 1e-3,
        omega_h_rad_s: float = 1e3,
    ) -> None:
        a = _orders_2d(orders)
        oustaloup_zpk(0.5, n, omega_b_rad_s, omega_h_rad_s)  # validates N and the band
        self._orders = a
        self._n = int(n)
        self._wb = float(omega_b_rad_s)
        self._wh = float(omega_h_rad_s)
        self._wh_eff = math.nan
        self._shape = a.shape
        self._dt = math.nan
        n_ch, n_ord = a.shape
        self._ns = n_ch * n_ord * (2 * self._n + 1)
        self._g = np.zeros((self._ns + n_ch * n_ord, self._ns + n_ch))
        self._v = np.zeros(self._ns + n_ch)
        self._w = np.zeros(self._ns + n_ch * n_ord)

    @property
    def orders(self) -> FloatArray:
        return self._orders

    @property
    def omega_h_effective_rad_s(self) -> float:
        """The ω_h used at the current dt: min(ω_h, 2/dt) (NaN before the first step)."""
        return self._wh_eff

    def state_space(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """(A, B, C, D) of the whole bank at the current design dt (copies): x⁺ = A·x + B·u,
        y = C·x + D·u with u (n_channels,) and y flattened (n_channels·n_orders,)."""
        ns = self._ns
        g = self._g
        return g[:ns, :ns].copy(), g[:ns, ns:].copy(), g[ns:, :ns].copy(), g[ns:, ns:].copy()

    def design(self, dt: float) -> None:
        """(Re)build the discrete bank for dt and clear the state."""
        n_ch, n_ord = self._shape
        m = 2 * self._n + 1
        ns = self._ns
        wh = min(self._wh, 2.0 / dt)
        g = np.zeros_like(self._g)
        for c in range(n_ch):
            for o in range(n_ord):
                r = c * n_ord + o
                blk = slice(r * m, (r + 1) * m)
                a_mat, b_vec, c_vec, d = oustaloup_state_space(
                    float(self._orders[c, o]), dt, self._n, self._wb, wh
                )
                g[blk, blk] = a_mat
                g[blk, ns + c] = b_vec
                g[ns + r, blk] = c_vec
                g[ns + r, ns + c] = d
        self._g = g
        self._wh_eff = wh
        self._dt = dt
        self.reset()

    def reset(self) -> None:
        self._v.fill(0.0)

    def step(self, x: npt.ArrayLike, dt: float) -> FloatArray:
        if dt != self._dt:
            if not dt > 0.0 or not math.isfinite(dt) or 2.0 / dt <= self._wb:
                return np.full(self._shape, math.nan)
            self.design(dt)
        ns = self._ns
        v = self._v
        v[ns:] = x
        np.dot(self._g, v, out=self._w)
        v[:ns] = self._w[:ns]
        return self._w[ns:].reshape(self._shape).copy()
