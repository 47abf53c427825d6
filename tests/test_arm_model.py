"""Unit tests of the host's analytic 2-link arm model (host/arm/model.py).

Finite-difference tolerances: a central difference with step h has truncation error
h²/6·|f‴| and rounding error about eps·|f|/h. With h = 1e-5, |f| ≲ 30 and |f‴| ≲ 100 both are
below 1e-9, so 1e-7 leaves two orders of magnitude of margin.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from host.arm.model import (
    ARM_PRESETS,
    COM,
    IK_BOUNDARY_MARGIN_M,
    PM,
    ROD,
    ArmParams,
    arm_preset,
)
from host.errors import ConfigError, TrajectoryError

H = 1e-5
FD_TOL = 1e-7

PAYLOAD = ArmParams(
    m1_kg=15.0,
    m2_kg=6.0,
    l1_m=1.0,
    l2_m=0.8,
    lc1_m=0.45,
    lc2_m=0.35,
    ic1_kgm2=1.1,
    ic2_kgm2=0.4,
    payload_kg=2.5,
)
ALL_ARMS = [ROD, PM, COM, PAYLOAD, ROD.scaled(0.7)]
ARM_IDS = ["rod", "pm", "com", "payload", "rod*0.7"]


def random_states(n: int, seed: int = 0) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    return [
        (rng.uniform(-math.pi, math.pi, 2), rng.uniform(-2.0, 2.0, 2), rng.uniform(-5, 5, 2))
        for _ in range(n)
    ]


# ---------------------------------------------------------------------- presets


@pytest.mark.parametrize(
    ("arm", "p", "gravity"),
    [
        (ROD, (13.0, 3.0, 2.0), (132.4, 29.4)),
        (PM, (27.0, 6.0, 6.0), (206.0, 58.9)),
        (COM, (18.25, 3.0, 3.5), (132.4, 29.4)),
    ],
    ids=["ROD", "PM", "COM"],
)
def test_presets_match_the_spec_table(
    arm: ArmParams, p: tuple[float, float, float], gravity: tuple[float, float]
) -> None:
    assert (arm.p1, arm.p2, arm.p3) == p  # exact: these are sums of exact binary fractions
    g1, g2 = arm.gravity_coefficients_nm
    # The table prints one decimal; check both the rounding and the underlying formula.
    assert (round(g1, 1), round(g2, 1)) == gravity
    assert g1 == pytest.approx((arm.m1_kg * arm.lc1_m + arm.m2_kg * arm.l1_m) * 9.81, rel=1e-15)
    assert g2 == pytest.approx(arm.m2_kg * arm.lc2_m * 9.81, rel=1e-15)


def test_rod_preset_is_table2_as_uniform_rods() -> None:
    assert (ROD.m1_kg, ROD.m2_kg, ROD.l1_m, ROD.l2_m) == (15.0, 6.0, 1.0, 1.0)
    # Table 2's I = m·l²/3 is the rod's inertia about its proximal joint.
    assert ROD.ic1_kgm2 + ROD.m1_kg * ROD.lc1_m**2 == pytest.approx(5.0)
    assert ROD.ic2_kgm2 + ROD.m2_kg * ROD.lc2_m**2 == pytest.approx(2.0)
    assert ArmParams.rod() is ROD and ArmParams.point_masses() is PM and ArmParams.com() is COM


def test_arm_preset_lookup() -> None:
    assert arm_preset("ROD") is ROD
    assert set(ARM_PRESETS) == {"rod", "pm", "com"}
    with pytest.raises(ConfigError, match="rod, pm, com"):
        arm_preset("rods")


def test_scaled_scales_masses_and_inertias_only() -> None:
    s = ROD.scaled(0.9)
    assert (s.l1_m, s.l2_m, s.lc1_m, s.lc2_m, s.g_m_s2) == (1.0, 1.0, 0.5, 0.5, 9.81)
    assert (s.p1, s.p2, s.p3) == pytest.approx((0.9 * 13.0, 0.9 * 3.0, 0.9 * 2.0), rel=1e-15)
    g1, g2 = s.gravity_coefficients_nm
    assert (g1, g2) == pytest.approx(tuple(0.9 * g for g in ROD.gravity_coefficients_nm))
    q, dq, ddq = random_states(1)[0]
    assert s.inverse_dynamics(q, dq, ddq) == pytest.approx(0.9 * ROD.inverse_dynamics(q, dq, ddq))
    with pytest.raises(ConfigError):
        ROD.scaled(0.0)


@pytest.mark.parametrize(
    "kwargs",
    [{"m1_kg": -1.0}, {"l2_m": 0.0}, {"ic2_kgm2": math.nan}, {"m2_kg": 0.0, "ic2_kgm2": 0.0}],
)
def test_invalid_parameters_raise(kwargs: dict[str, float]) -> None:
    base = dict(
        m1_kg=15.0, m2_kg=6.0, l1_m=1.0, l2_m=1.0, lc1_m=0.5, lc2_m=0.5, ic1_kgm2=1.0, ic2_kgm2=1.0
    )
    base.update(kwargs)
    with pytest.raises(ConfigError):
        ArmParams(**base)


# ---------------------------------------------------------------------- payload


def test_payload_folding_matches_an_independent_computation() -> None:
    arm = PAYLOAD
    mp, m2, l1, l2, lc2 = arm.payload_kg, arm.m2_kg, arm.l1_m, arm.l2_m, arm.lc2_m
    # Direct sums over the three bodies (link 1, link 2, point payload at the tip).
    p1 = arm.ic1_kgm2 + arm.m1_kg * arm.lc1_m**2 + arm.ic2_kgm2 + m2 * (l1**2 + lc2**2)
    p1 += mp * (l1**2 + l2**2)
    p2 = l1 * (m2 * lc2 + mp * l2)
    p3 = arm.ic2_kgm2 + m2 * lc2**2 + mp * l2**2
    assert (arm.p1, arm.p2, arm.p3) == pytest.approx((p1, p2, p3), rel=1e-14)
    g = 9.81
    expected_g = ((arm.m1_kg * arm.lc1_m + (m2 + mp) * l1) * g, (m2 * lc2 + mp * l2) * g)
    assert arm.gravity_coefficients_nm == pytest.approx(expected_g, rel=1e-14)


def test_payload_adds_a_point_mass_at_the_tip() -> None:
    """M_with − M_without = mp·JᵀJ (tip kinetic energy), g_with − g_without = mp·g0·J[1, :]."""
    bare = PAYLOAD.with_payload(0.0)
    mp = PAYLOAD.payload_kg
    for q, _, _ in random_states(50, seed=1):
        jac = bare.jacobian(q)
        dm = PAYLOAD.mass_matrix(q) - bare.mass_matrix(q)
        np.testing.assert_allclose(dm, mp * jac.T @ jac, atol=1e-12)
        dg = PAYLOAD.gravity(q) - bare.gravity(q)
        np.testing.assert_allclose(dg, mp * 9.81 * jac[1, :], atol=1e-12)


# ---------------------------------------------------------------------- dynamics


@pytest.mark.parametrize("arm", ALL_ARMS, ids=ARM_IDS)
def test_mdot_minus_2c_is_skew_symmetric(arm: ArmParams) -> None:
    for q, dq, _ in random_states(200, seed=2):
        mdot = (arm.mass_matrix(q + H * dq) - arm.mass_matrix(q - H * dq)) / (2 * H)
        mdot_exact = -arm.p2 * math.sin(q[1]) * dq[1] * np.array([[2.0, 1.0], [1.0, 0.0]])
        np.testing.assert_allclose(mdot, mdot_exact, atol=FD_TOL)
        n = mdot_exact - 2.0 * arm.coriolis_matrix(q, dq)
        np.testing.assert_allclose(n + n.T, 0.0, atol=1e-12)
        n_fd = mdot - 2.0 * arm.coriolis_matrix(q, dq)
        np.testing.assert_allclose(n_fd + n_fd.T, 0.0, atol=2 * FD_TOL)


@pytest.mark.parametrize("arm", ALL_ARMS, ids=ARM_IDS)
def test_coriolis_vector_equals_christoffel_symbols(arm: ArmParams) -> None:
    """c_i = Σ_jk (∂M_ij/∂q_k − ½·∂M_jk/∂q_i)·q̇_j·q̇_k, with ∂M by central differences."""
    for q, dq, _ in random_states(200, seed=3):
        dm = np.empty((2, 2, 2))  # dm[k] = ∂M/∂q_k
        for k in range(2):
            step = np.zeros(2)
            step[k] = H
            dm[k] = (arm.mass_matrix(q + step) - arm.mass_matrix(q - step)) / (2 * H)
        c = np.zeros(2)
        for i in range(2):
            for j in range(2):
                for k in range(2):
                    c[i] += (dm[k][i, j] - 0.5 * dm[i][j, k]) * dq[j] * dq[k]
        # Each ∂M entry has error < 1e-9; summed over 8 terms with |q̇| ≤ 2 → < 4e-8.
        np.testing.assert_allclose(arm.coriolis_matrix(q, dq) @ dq, c, atol=FD_TOL)


@pytest.mark.parametrize("arm", ALL_ARMS, ids=ARM_IDS)
def test_inverse_and_forward_dynamics_are_inverses(arm: ArmParams) -> None:
    for q, dq, ddq in random_states(200, seed=4):
        tau = arm.inverse_dynamics(q, dq, ddq)
        expected = arm.mass_matrix(q) @ ddq + arm.coriolis_matrix(q, dq) @ dq + arm.gravity(q)
        np.testing.assert_allclose(tau, expected, rtol=1e-13, atol=1e-12)
        np.testing.assert_allclose(arm.forward_dynamics(q, dq, tau), ddq, rtol=1e-12, atol=1e-12)
        t1, t2 = arm.inverse_dynamics_floats(*q, *dq, *ddq)
        assert (t1, t2) == (tau[0], tau[1])


def kinetic_energy_of_bodies(arm: ArmParams, q: np.ndarray, dq: np.ndarray) -> float:
    """Σ ½m|v_c|² + ½Ic·ω² over link 1, link 2 and the payload, from the geometry."""
    q1, q12 = q[0], q[0] + q[1]
    w1, w12 = dq[0], dq[0] + dq[1]
    v1 = arm.lc1_m * w1 * np.array([-math.sin(q1), math.cos(q1)])
    elbow_v = arm.l1_m * w1 * np.array([-math.sin(q1), math.cos(q1)])
    v2 = elbow_v + arm.lc2_m * w12 * np.array([-math.sin(q12), math.cos(q12)])
    vt = elbow_v + arm.l2_m * w12 * np.array([-math.sin(q12), math.cos(q12)])
    return 0.5 * (
        arm.m1_kg * v1 @ v1
        + arm.ic1_kgm2 * w1 * w1
        + arm.m2_kg * v2 @ v2
        + arm.ic2_kgm2 * w12 * w12
        + arm.payload_kg * vt @ vt
    )


def potential_energy_of_bodies(arm: ArmParams, q: np.ndarray) -> float:
    """g0·Σ m·y_c from the heights of the centres of mass (and of the tip payload)."""
    s1, s12 = math.sin(q[0]), math.sin(q[0] + q[1])
    y1 = arm.lc1_m * s1
    y2 = arm.l1_m * s1 + arm.lc2_m * s12
    yt = arm.l1_m * s1 + arm.l2_m * s12
    return arm.g_m_s2 * (arm.m1_kg * y1 + arm.m2_kg * y2 + arm.payload_kg * yt)


@pytest.mark.parametrize("arm", ALL_ARMS, ids=ARM_IDS)
def test_mass_matrix_gives_the_bodies_kinetic_energy(arm: ArmParams) -> None:
    for q, dq, _ in random_states(100, seed=5):
        ke = 0.5 * dq @ arm.mass_matrix(q) @ dq
        assert ke == pytest.approx(kinetic_energy_of_bodies(arm, q, dq), rel=1e-12, abs=1e-12)


def test_gravity_is_the_gradient_of_the_potential() -> None:
    for arm in ALL_ARMS:
        for q, _, _ in random_states(50, seed=6):
            grad = np.array(
                [
                    (
                        potential_energy_of_bodies(arm, q + H * e)
                        - potential_energy_of_bodies(arm, q - H * e)
                    )
                    / (2 * H)
                    for e in np.eye(2)
                ]
            )
            # |U| ≲ 300 J: rounding eps·|U|/h ≈ 7e-9, truncation h²/6·|U‴| ≈ 5e-9.
            np.testing.assert_allclose(arm.gravity(q), grad, atol=1e-6)


def rk4_free_motion(
    arm: ArmParams, q: np.ndarray, dq: np.ndarray, dt: float, n: int
) -> tuple[np.ndarray, np.ndarray]:
    x = np.concatenate([q, dq])
    zero = np.zeros(2)

    def f(x: np.ndarray) -> np.ndarray:
        return np.concatenate([x[2:], arm.forward_dynamics(x[:2], x[2:], zero)])

    for _ in range(n):
        k1 = f(x)
        k2 = f(x + 0.5 * dt * k1)
        k3 = f(x + 0.5 * dt * k2)
        k4 = f(x + dt * k3)
        x = x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x[:2], x[2:]


@pytest.mark.parametrize("arm", [ROD, PAYLOAD], ids=["rod", "payload"])
def test_free_motion_conserves_energy(arm: ArmParams) -> None:
    """τ = 0, no friction: RK4's energy error is O(dt⁴). Over 2 s of a vigorous swing it is
    below 1e-6 J at dt = 1 ms, and halving dt must cut it by about 2⁴ = 16 (we ask for > 8),
    which shows the residual is integration error, not a modelling error."""
    q0, dq0 = np.array([0.3, -1.0]), np.array([1.5, -2.0])

    def energy(q: np.ndarray, dq: np.ndarray) -> float:
        return 0.5 * dq @ arm.mass_matrix(q) @ dq + potential_energy_of_bodies(arm, q)

    e0 = energy(q0, dq0)
    drift = []
    for dt in (2e-3, 1e-3):
        q, dq = rk4_free_motion(arm, q0, dq0, dt, round(2.0 / dt))
        drift.append(abs(energy(q, dq) - e0))
    assert drift[1] < 1e-6 * max(1.0, abs(e0))
    assert drift[0] / drift[1] > 8.0


# ---------------------------------------------------------------------- kinematics


def test_forward_kinematics_values_and_batching() -> None:
    np.testing.assert_allclose(ROD.forward_kinematics([0.0, 0.0]), [2.0, 0.0])
    np.testing.assert_allclose(ROD.forward_kinematics([math.pi / 2, -math.pi / 2]), [1.0, 1.0])
    qs = np.random.default_rng(7).uniform(-3, 3, (3, 4, 2))
    batch = PAYLOAD.forward_kinematics(qs)
    assert batch.shape == (3, 4, 2)
    for idx in np.ndindex(3, 4):
        np.testing.assert_allclose(batch[idx], PAYLOAD.forward_kinematics(qs[idx]), atol=1e-15)
    assert PAYLOAD.jacobian(qs).shape == (3, 4, 2, 2)
    assert PAYLOAD.jacobian_dot(qs, qs).shape == (3, 4, 2, 2)


@pytest.mark.parametrize("arm", [ROD, PAYLOAD], ids=["rod", "l2<l1"])
@pytest.mark.parametrize("elbow", [1, -1])
def test_fk_ik_round_trip(arm: ArmParams, elbow: int) -> None:
    rng = np.random.default_rng(8)
    q = np.stack([rng.uniform(-math.pi, math.pi, 500), elbow * rng.uniform(0.1, 3.0, 500)], -1)
    p = arm.forward_kinematics(q)
    q_back = arm.inverse_kinematics(p, elbow)
    assert np.all(elbow * q_back[:, 1] >= 0.0)
    assert np.all((q_back[:, 0] >= -math.pi) & (q_back[:, 0] < math.pi))
    wrapped = np.angle(np.exp(1j * (q_back - q)))
    np.testing.assert_allclose(wrapped, 0.0, atol=1e-9)
    np.testing.assert_allclose(arm.forward_kinematics(q_back), p, atol=1e-12)


def test_jacobian_is_the_derivative_of_fk() -> None:
    for arm in (ROD, PAYLOAD):
        for q, _, _ in random_states(100, seed=9):
            fd = np.stack(
                [
                    (arm.forward_kinematics(q + H * e) - arm.forward_kinematics(q - H * e))
                    / (2 * H)
                    for e in np.eye(2)
                ],
                axis=-1,
            )
            np.testing.assert_allclose(arm.jacobian(q), fd, atol=FD_TOL)
            assert np.linalg.det(arm.jacobian(q)) == pytest.approx(
                arm.l1_m * arm.l2_m * math.sin(q[1]), abs=1e-12
            )


def test_jacobian_dot_is_the_derivative_of_j_along_dq() -> None:
    for arm in (ROD, PAYLOAD):
        for q, dq, _ in random_states(100, seed=10):
            fd = (arm.jacobian(q + H * dq) - arm.jacobian(q - H * dq)) / (2 * H)
            np.testing.assert_allclose(arm.jacobian_dot(q, dq), fd, atol=FD_TOL)


@pytest.mark.parametrize(
    "point",
    [
        (2.5, 0.0),  # beyond the reach l1 + l2 = 2 m
        (0.0, -2.0 + 0.5 * IK_BOUNDARY_MARGIN_M),  # inside the singular margin at full stretch
        (0.0, 0.0),  # the base, where q1 is undefined (l1 = l2)
        (math.nan, 0.5),
    ],
)
def test_unreachable_points_raise(point: tuple[float, float]) -> None:
    with pytest.raises(TrajectoryError, match="unreachable"):
        ROD.inverse_kinematics(point)


def test_unreachable_inside_the_inner_circle_names_the_point() -> None:
    # PAYLOAD has l1 = 1.0, l2 = 0.8: the annulus is 0.2 m <= r <= 1.8 m.
    pts = np.array([[1.0, 0.5], [0.1, 0.05]])
    with pytest.raises(TrajectoryError, match=r"\(0\.1, 0\.05\) m is unreachable"):
        PAYLOAD.inverse_kinematics(pts)


def test_points_just_inside_the_margin_are_reachable() -> None:
    r = 2.0 - 2 * IK_BOUNDARY_MARGIN_M
    q = ROD.inverse_kinematics([r, 0.0])
    np.testing.assert_allclose(ROD.forward_kinematics(q), [r, 0.0], atol=1e-12)
    assert 0.0 < q[1] < 0.1
    with pytest.raises(ConfigError):
        ROD.inverse_kinematics([1.0, 1.0], elbow=0)
