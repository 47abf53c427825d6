"""The pymunk arm against the host's analytic model, written independently of it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drive_emulator.arm import ArmSpec, ArmState, LinkSpec, PymunkArm
from host.arm.model import ArmParams, arm_preset


def _accel(arm: PymunkArm, q: np.ndarray, dq: np.ndarray, tau: np.ndarray, dt: float) -> np.ndarray:
    arm.set_state(ArmState(q[0], q[1], dq[0], dq[1]))
    arm.step(float(tau[0]), float(tau[1]), dt)
    s = arm.state()
    return (np.array([s.dq1_rad_s, s.dq2_rad_s]) - dq) / dt


def test_one_small_step_matches_analytic_forward_dynamics() -> None:
    """Accelerations after one 10 us step equal M^-1 (tau - C dq - g) within 1 %.

    pymunk integrates with semi-implicit Euler and an iterative impulse solver, so the
    velocity change over one step carries an O(dt) error; at dt = 1e-5 s and |dq| <= 3 rad/s
    that is far below the 1 % the issue allows (measured: < 0.03 %).
    """
    rng = np.random.default_rng(20261214)
    arm = PymunkArm(ArmSpec(), solver_iterations=30)
    model = arm_preset("rod")
    worst = 0.0
    for _ in range(300):
        q = rng.uniform(-math.pi, math.pi, 2)
        dq = rng.uniform(-3.0, 3.0, 2)
        tau = rng.uniform(-150.0, 150.0, 2)
        got = _accel(arm, q, dq, tau, 1e-5)
        want = model.forward_dynamics(q, dq, tau)
        worst = max(worst, float(np.linalg.norm(got - want) / np.linalg.norm(want)))
    assert worst < 0.01


def test_payload_and_other_geometry_match_the_model() -> None:
    """A non-rod arm with a tip payload: the emulator's folding agrees with the host's."""
    spec = ArmSpec(
        link1=LinkSpec(9.0, 0.8, 0.3, 0.4),
        link2=LinkSpec(4.0, 0.6, 0.25, 0.15),
        payload_kg=2.5,
    )
    params = ArmParams(
        m1_kg=9.0,
        m2_kg=4.0,
        l1_m=0.8,
        l2_m=0.6,
        lc1_m=0.3,
        lc2_m=0.25,
        ic1_kgm2=0.4,
        ic2_kgm2=0.15,
        payload_kg=2.5,
    )
    arm = PymunkArm(spec)
    rng = np.random.default_rng(7)
    for _ in range(50):
        q = rng.uniform(-math.pi, math.pi, 2)
        dq = rng.uniform(-2.0, 2.0, 2)
        tau = rng.uniform(-80.0, 80.0, 2)
        got = _accel(arm, q, dq, tau, 1e-5)
        want = params.forward_dynamics(q, dq, tau)
        assert np.linalg.norm(got - want) <= 0.01 * np.linalg.norm(want)


def test_static_equilibrium_under_gravity_torque() -> None:
    """Holding the analytic gravity torque keeps the arm still (to integration error)."""
    model = arm_preset("rod")
    arm = PymunkArm(ArmSpec())
    q = np.array([0.4, -0.9])
    arm.set_state(ArmState(q[0], q[1], 0.0, 0.0))
    g = model.gravity(q)
    for _ in range(8000):  # one second at 8 kHz
        arm.step(float(g[0]), float(g[1]), 1 / 8000)
    s = arm.state()
    assert abs(s.q1_rad - q[0]) < 1e-6 and abs(s.q2_rad - q[1]) < 1e-6


def test_coulomb_friction_sticks_below_and_slips_above() -> None:
    """Horizontal arm (gravity off): a torque under the Coulomb level does not move the joint."""
    link = LinkSpec(15.0, 1.0, 0.5, 1.25, coulomb_friction_nm=2.0)
    arm = PymunkArm(ArmSpec(link1=link, link2=LinkSpec(6.0, 1.0, 0.5, 0.5), gravity_m_s2=0.0))
    arm.set_state(ArmState(0.0, 0.0, 0.0, 0.0))
    for _ in range(4000):
        arm.step(1.9, 0.0, 1 / 8000)
    assert abs(arm.state().q1_rad) < 1e-9
    for _ in range(4000):
        arm.step(3.0, 0.0, 1 / 8000)
    assert arm.state().dq1_rad_s > 0.01


def test_viscous_friction_decays_speed_at_the_expected_rate() -> None:
    """A single free joint with viscous b: w(t) = w0 exp(-b t / I_joint) (gravity off)."""
    b = 3.0
    link1 = LinkSpec(15.0, 1.0, 0.5, 1.25, viscous_friction_nm_s_per_rad=b)
    # Joint 2 locked by stiction far above the torque it carries: the arm turns as one body.
    link2 = LinkSpec(6.0, 1.0, 0.5, 0.5, coulomb_friction_nm=1000.0)
    arm = PymunkArm(ArmSpec(link1=link1, link2=link2, gravity_m_s2=0.0))
    arm.set_state(ArmState(0.0, 0.0, 1.0, 0.0))
    i_joint = arm_preset("rod").mass_matrix(np.array([0.0, 0.0]))[0, 0]  # p1 + 2 p2 = 19
    for _ in range(8000):
        arm.step(0.0, 0.0, 1 / 8000)
    want = math.exp(-b * 1.0 / i_joint)
    assert abs(arm.state().q2_rad) < 1e-6
    assert arm.state().dq1_rad_s == pytest.approx(want, rel=2e-3)


def test_reset_repeats_bit_for_bit() -> None:
    arm = PymunkArm(ArmSpec())
    runs = []
    for _ in range(2):
        arm.set_state(ArmState(0.3, 0.5, 0.1, -0.2))
        for i in range(500):
            arm.step(math.sin(i * 0.01) * 50.0, 10.0, 1 / 8000, (1.0, -2.0))
        runs.append(arm.state())
    assert runs[0] == runs[1]


def test_tip_force_acts_as_jacobian_transpose_torque() -> None:
    """A force F at the tip is the joint torque J(q)^T F (the paper's case-2 disturbance)."""
    rng = np.random.default_rng(11)
    arm = PymunkArm(ArmSpec())
    model = arm_preset("rod")
    for _ in range(100):
        q = rng.uniform(-math.pi, math.pi, 2)
        dq = rng.uniform(-2.0, 2.0, 2)
        tau = rng.uniform(-100.0, 100.0, 2)
        force = rng.uniform(-50.0, 50.0, 2)
        arm.set_state(ArmState(q[0], q[1], dq[0], dq[1]))
        arm.step(float(tau[0]), float(tau[1]), 1e-5, (float(force[0]), float(force[1])))
        s = arm.state()
        got = (np.array([s.dq1_rad_s, s.dq2_rad_s]) - dq) / 1e-5
        want = model.forward_dynamics(q, dq, tau + model.jacobian(q).T @ force)
        assert np.linalg.norm(got - want) <= 0.01 * np.linalg.norm(want)


def test_the_fast_substep_is_bit_identical_to_the_public_pymunk_path() -> None:
    """``advance`` (direct Chipmunk calls) against ``step`` + ``state`` (pymunk's public API),
    with friction, a brake engaged half way and a tip force on some substeps."""
    spec = ArmSpec(
        LinkSpec(15.0, 1.0, 0.5, 15.0 / 12.0, 0.8, 2.0),
        LinkSpec(6.0, 1.0, 0.5, 0.5, 0.3, 1.0),
        payload_kg=1.5,
    )
    fast, public = PymunkArm(spec), PymunkArm(spec)
    start = ArmState(0.3, -0.7, 0.4, -1.1)
    fast.set_state(start)
    public.set_state(start)
    assert fast._fast is not None  # the fast path is in use on this pymunk
    rng = np.random.default_rng(7)
    for k in range(4000):
        tau1, tau2 = rng.uniform(-200, 200), rng.uniform(-60, 60)
        force = (float(rng.normal()), float(rng.normal())) if k % 7 == 0 else None
        if k == 2000:
            for arm in (fast, public):
                arm.set_brake(1, 50.0)
        got = fast.advance(tau1, tau2, 1.25e-4, force)
        public.step(tau1, tau2, 1.25e-4, force)
        s = public.state()
        assert got == (s.q1_rad, s.q2_rad, s.dq1_rad_s, s.dq2_rad_s), f"substep {k}"
