"""Shared sliding-mode pieces: the sliding variable, the two control laws, sat (spec §0, §5).

Notation (spec §0): e = q − q_d, ė = q̇ − q̇_d, s = ė + Λ∘e with Λ diagonal, given as a
(2,) array. The reference velocity is q̇_r = q̇_d − Λ∘e = q̇ − s and the reference
acceleration q̈_r = q̈_d − Λ∘ė.

Two laws close the loop around s (u_r is the robust/switching term of each controller):

- :func:`acceleration_law`, the default (spec §5.1, corrected Eq. 12):
  τ = M̂(q)[q̈_d − Λ∘ė − K_v∘s − u_r] + Ĉ(q, q̇)q̇ + ĝ(q). With M̂, Ĉ, ĝ exact the loop is
  ṡ = −K_v∘s − u_r, with K_v in s⁻¹ and u_r in rad/s². With u_r = 0 this is computed torque
  with K_d = Λ + K_v and K_p = K_v∘Λ.
- :func:`torque_level_law`, the Slotine–Li option (spec §5.3):
  τ = M̂q̈_r + Ĉ(q, q̇)q̇_r + ĝ − K_v∘s − u_r. The loop is M·ṡ + C·s + K_v∘s = −u_r (exact
  model), so here K_v is in N·m·s/rad and u_r in N·m.

Speed: these run every control cycle, so they unpack the (2,) arrays once into floats and use
the model's float fast path; they never allocate more than the result.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from host.arm.model import ArmParams, FloatArray
from host.controllers.base import JointState, Reference
from host.errors import ConfigError

__all__ = [
    "sliding_variable",
    "acceleration_law",
    "torque_level_law",
    "sat",
    "gain_pair",
    "as_array",
]


def sliding_variable(
    ref: Reference, meas: JointState, lam: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """e = q − q_d, ė = q̇ − q̇_d, s = ė + Λ∘e (Λ diagonal, given as a (2,) array).

    Returns (e, de, s), three fresh (2,) arrays (the measurement's arrays may be reused by
    the caller between cycles, so nothing here aliases them).
    """
    e = meas.q - ref.q
    de = meas.dq - ref.dq
    s = de + lam * e
    return e, de, s


def acceleration_law(
    model: ArmParams,
    ref: Reference,
    meas: JointState,
    lam: np.ndarray,
    de: np.ndarray,
    kv: np.ndarray,
    s: np.ndarray,
    u_r: np.ndarray,
) -> np.ndarray:
    """Spec §5.1 (corrected Eq. 12): τ = M̂(q)[q̈_d − Λ∘ė − K_v∘s − u_r] + Ĉ(q,q̇)q̇ + ĝ(q).

    kv (2,) in s⁻¹, u_r (2,) in rad/s²; returns τ (2,) in N·m.
    """
    a1, a2 = ref.ddq.tolist()
    l1, l2 = lam.tolist()
    d1, d2 = de.tolist()
    k1, k2 = kv.tolist()
    s1, s2 = s.tolist()
    u1, u2 = u_r.tolist()
    q1, q2 = meas.q.tolist()
    w1, w2 = meas.dq.tolist()
    t1, t2 = model.inverse_dynamics_floats(
        q1, q2, w1, w2, a1 - l1 * d1 - k1 * s1 - u1, a2 - l2 * d2 - k2 * s2 - u2
    )
    return np.array([t1, t2])


def torque_level_law(
    model: ArmParams,
    ref: Reference,
    meas: JointState,
    lam: np.ndarray,
    de: np.ndarray,
    kv: np.ndarray,
    s: np.ndarray,
    u_r: np.ndarray,
) -> np.ndarray:
    """Spec §5.3 (Slotine–Li): τ = M̂ q̈_r + Ĉ q̇_r + ĝ − K_v∘s − u_r.

    q̇_r = q̇_d − Λ∘e (computed as q̇ − s, the same thing), q̈_r = q̈_d − Λ∘ė, and Ĉ = Ĉ(q, q̇)
    is evaluated at the *measured* rate. K_v (2,) in N·m·s/rad and u_r (2,) in N·m here.
    """
    a1, a2 = ref.ddq.tolist()
    l1, l2 = lam.tolist()
    d1, d2 = de.tolist()
    k1, k2 = kv.tolist()
    s1, s2 = s.tolist()
    u1, u2 = u_r.tolist()
    q1, q2 = meas.q.tolist()
    w1, w2 = meas.dq.tolist()
    vr1 = w1 - s1  # q̇_r
    vr2 = w2 - s2
    ar1 = a1 - l1 * d1  # q̈_r
    ar2 = a2 - l2 * d2
    p2 = model.p2
    p3 = model.p3
    g1, g2 = model.gravity_coefficients_nm
    b = p2 * math.cos(q2)
    h = p2 * math.sin(q2)
    m12 = p3 + b
    gc12 = g2 * math.cos(q1 + q2)
    # M q̈_r + C(q, q̇) q̇_r + g, with C = h·[[−q̇2, −(q̇1 + q̇2)], [q̇1, 0]].
    t1 = (
        (model.p1 + 2.0 * b) * ar1
        + m12 * ar2
        - h * (w2 * vr1 + (w1 + w2) * vr2)
        + g1 * math.cos(q1)
        + gc12
    )
    t2 = m12 * ar1 + p3 * ar2 + h * w1 * vr1 + gc12
    return np.array([t1 - k1 * s1 - u1, t2 - k2 * s2 - u2])


def sat(x: np.ndarray) -> np.ndarray:
    """Elementwise clip to [−1, 1] (NaN stays NaN)."""
    return np.minimum(np.maximum(x, -1.0), 1.0)


def gain_pair(
    controller: str, key: str, value: npt.ArrayLike, *, allow_zero: bool = False
) -> tuple[float, float]:
    """Validate a per-joint gain given as a scalar or a pair: returns (v1, v2) as floats.

    Each value must be finite and > 0 (≥ 0 with ``allow_zero``); otherwise ConfigError names
    ``controller`` and ``key``. Used by the configs' ``__post_init__`` so that a config
    built from a list or an array is still a hashable, comparable tuple.
    """
    a = np.asarray(value, dtype=np.float64)
    if a.shape == ():
        a = np.array([a, a])
    if a.shape != (2,):
        raise ConfigError(f"{controller}: {key} must be a scalar or a pair, got shape {a.shape}")
    v1, v2 = float(a[0]), float(a[1])
    for v in (v1, v2):
        if not math.isfinite(v) or v < 0.0 or (v == 0.0 and not allow_zero):
            bound = ">= 0" if allow_zero else "> 0"
            raise ConfigError(f"{controller}: {key} must be finite and {bound}, got {value!r}")
    return v1, v2


def as_array(pair: tuple[float, float]) -> FloatArray:
    """A read-only (2,) float array of a validated gain pair (shared, never mutated)."""
    a = np.array(pair, dtype=np.float64)
    a.flags.writeable = False
    return a
