"""Tests of the controller registry and the computed-torque controller (ctpd).

The closed-loop tests integrate the plant here, by RK4 with the torque held over each
control step (zero-order hold, as on the bench), using dynamics written out independently
of host/arm/model.py from the spec's formulas.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from scipy.linalg import expm

from host.arm.model import ROD, ArmParams
from host.arm.trajectories import JointSineTrajectory, Trajectory, load_trajectory
from host.controllers import CONTROLLERS, Controller, JointState, Reference, make_controller
from host.controllers.computed_torque import PRESETS, ComputedTorque, ComputedTorqueConfig
from host.errors import ConfigError


def plant_accel(arm: ArmParams, x: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """q̈ of the spec's 2-link model, from the raw link parameters (no payload)."""
    q1, q2, w1, w2 = x
    p1 = arm.ic1_kgm2 + arm.ic2_kgm2 + arm.m1_kg * arm.lc1_m**2
    p1 += arm.m2_kg * (arm.l1_m**2 + arm.lc2_m**2)
    p2 = arm.m2_kg * arm.l1_m * arm.lc2_m
    p3 = arm.ic2_kgm2 + arm.m2_kg * arm.lc2_m**2
    g0 = arm.g_m_s2
    m = np.array([[p1 + 2 * p2 * math.cos(q2), p3 + p2 * math.cos(q2)],
                  [p3 + p2 * math.cos(q2), p3]])  # fmt: skip
    c = p2 * math.sin(q2) * np.array([[-w2, -(w1 + w2)], [w1, 0.0]])
    g = np.array(
        [
            (arm.m1_kg * arm.lc1_m + arm.m2_kg * arm.l1_m) * g0 * math.cos(q1)
            + arm.m2_kg * arm.lc2_m * g0 * math.cos(q1 + q2),
            arm.m2_kg * arm.lc2_m * g0 * math.cos(q1 + q2),
        ]
    )
    return np.linalg.solve(m, tau - c @ np.array([w1, w2]) - g)


def rk4_step(arm: ArmParams, x: np.ndarray, tau: np.ndarray, dt: float) -> np.ndarray:
    def f(s: np.ndarray) -> np.ndarray:
        return np.concatenate([s[2:], plant_accel(arm, s, tau)])

    k1 = f(x)
    k2 = f(x + 0.5 * dt * k1)
    k3 = f(x + 0.5 * dt * k2)
    k4 = f(x + dt * k3)
    return x + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


def closed_loop(
    controller: Controller,
    plant: ArmParams,
    trajectory: str | Trajectory,
    duration_s: float,
    dt: float,
    e0: tuple[float, float] = (0.05, -0.05),
    disturbance: Callable[[float], np.ndarray] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Run the loop; returns t (N,), e = q − q_d (N, 2) and ė (N, 2) at the sample times."""
    traj = load_trajectory(trajectory, plant) if isinstance(trajectory, str) else trajectory
    n = round(duration_s / dt)
    t = np.arange(n + 1) * dt
    ref = traj.sample(t)
    x = np.concatenate([ref.q[0] + np.array(e0), np.zeros(2)])  # starts at rest
    controller.reset()
    e = np.empty((n + 1, 2))
    de = np.empty((n + 1, 2))
    for k in range(n + 1):
        e[k] = x[:2] - ref.q[k]
        de[k] = x[2:] - ref.dq[k]
        if k == n:
            break
        tau = controller.step(
            Reference(ref.q[k], ref.dq[k], ref.ddq[k]), JointState(x[:2].copy(), x[2:].copy()), dt
        )
        assert tau.shape == (2,)
        if disturbance is not None:
            tau = tau + disturbance(t[k])
        x = rk4_step(plant, x, tau, dt)
    return t, e, de


def linear_error_solution(
    kp: float, kd: float, ki: float, e0: np.ndarray, de0: np.ndarray, n: int, dt: float
) -> np.ndarray:
    """e(k·dt), k = 0..n, of ë + kd·ė + kp·e + ki·∫e = 0 per joint with ∫e(0) = 0, exactly:
    state [∫e, e, ė] propagated by Φ = expm(A·dt)."""
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-ki, -kp, -kd]])
    phi = expm(a * dt)
    out = np.empty((n + 1, 2))
    for j in range(2):
        x = np.array([0.0, e0[j], de0[j]])
        for k in range(n + 1):
            out[k, j] = x[1]
            x = phi @ x
    return out


# ---------------------------------------------------------------------- exact model


@pytest.mark.parametrize(
    ("kp", "kd", "ki"),
    [(400.0, 40.0, 0.0), (400.0, 12.0, 0.0), (400.0, 40.0, 1000.0)],
    ids=["critically-damped", "underdamped", "with-integral"],
)
@pytest.mark.parametrize("trajectory", ["circle", "joint-sine"])
def test_exact_model_gives_linear_error_dynamics(
    kp: float, kd: float, ki: float, trajectory: str
) -> None:
    """With M̂ = M etc. the loop is ë + kd·ė + kp·e (+ ki·∫e) = 0 up to the sampling effect.

    The zero-order hold and the rectangle-rule integral perturb the continuous solution by
    O(dt): at dt = 1e-4 s by ≲ 7e-5 rad against e0 = 0.05 rad (the stale torque acts like
    a delay of dt/2). Halving dt must halve that deviation (first order), and the Richardson
    extrapolation 2·e(dt/2) − e(dt) must then match the analytic solution to O(dt²)
    (measured ≲ 1.2e-7 rad): a model error would leave an O(1) residual in both checks.
    """
    cfg = ComputedTorqueConfig(kp, kd, ki, integral_limit_rad_s=1e9)
    dt = 2e-4
    t, e_coarse, de = closed_loop(ComputedTorque(cfg, ROD), ROD, trajectory, 0.6, dt)
    _, e_fine, _ = closed_loop(ComputedTorque(cfg, ROD), ROD, trajectory, 0.6, dt / 2)
    e_fine = e_fine[::2]
    analytic = linear_error_solution(kp, kd, ki, e_coarse[0], de[0], t.size - 1, dt)
    dev_coarse = np.abs(e_coarse - analytic).max()
    dev_fine = np.abs(e_fine - analytic).max()
    assert dev_fine < 1e-4
    assert 1.9 < dev_coarse / dev_fine < 2.1
    assert np.abs(2.0 * e_fine - e_coarse - analytic).max() < 5e-7


def test_exact_model_zero_error_gives_pure_feedforward() -> None:
    ctl = make_controller("ctpd", "default", ROD)
    traj = load_trajectory("circle", ROD).sample(np.array([0.7]))
    ref = Reference(traj.q[0], traj.dq[0], traj.ddq[0])
    tau = ctl.step(ref, JointState(traj.q[0].copy(), traj.dq[0].copy()), 1e-3)
    np.testing.assert_allclose(tau, ROD.inverse_dynamics(ref.q, ref.dq, ref.ddq), rtol=1e-14)


# ---------------------------------------------------------------------- model error


def test_model_error_still_converges_to_a_bounded_error() -> None:
    """δ_m = 0.1 (every mass and inertia 10 % low) and the spec's case-1 disturbance."""
    model = ROD.scaled(0.9)

    def dist(tk: float) -> np.ndarray:
        return 2.285 * math.sin(math.pi * tk) * np.ones(2)

    results = {}
    for preset in ("default", "stiff"):
        ctl = make_controller("ctpd", preset, model)
        t, e, _ = closed_loop(ctl, ROD, "circle", 10.0, 1e-3, disturbance=dist)
        assert np.all(np.isfinite(e))
        early = np.abs(e[(t >= 2.0) & (t < 6.0)]).max()
        late = np.abs(e[t >= 6.0]).max()
        # Converged from 0.05 rad to a few mrad, and periodic (circle 4 s, disturbance 2 s):
        # the last lap is no worse than the one before.
        assert late < 5e-3
        assert late <= early * 1.01
        results[preset] = late
    assert results["stiff"] < results["default"] / 4  # twice ω_n: ~1/ω_n² smaller error


def test_integral_removes_a_constant_torque_offset() -> None:
    """Holding a pose against a constant unmodelled torque d (e.g. static friction or a
    payload): without integral action e → M⁻¹(q)d/kp (mrad here); with it e → 0 (the slowest
    pole, −3.8 rad/s, has decayed by e^(−3.8·3) ≈ 1e-5 in the last 0.5 s of 4 s)."""

    def dist(tk: float) -> np.ndarray:
        return np.array([2.0, -1.0])

    no_i = ComputedTorque(ComputedTorqueConfig(400.0, 40.0), ROD)
    with_i = make_controller("ctpd", "default", ROD)
    hold = JointSineTrajectory(ROD, amplitude_rad=(0.0, 0.0))
    _, e_no, _ = closed_loop(no_i, ROD, hold, 4.0, 1e-3, disturbance=dist)
    _, e_i, _ = closed_loop(with_i, ROD, hold, 4.0, 1e-3, disturbance=dist)
    q = np.array(hold.q0_rad)
    expected = np.linalg.solve(ROD.mass_matrix(q), np.array([2.0, -1.0])) / 400.0
    np.testing.assert_allclose(e_no[-1], expected, rtol=5e-3)  # M at q_d, not q_d + e
    assert np.abs(e_i[-500:]).max() < 1e-3 * np.abs(expected).max()


# ---------------------------------------------------------------------- state and config


def test_integral_is_clamped_and_reset() -> None:
    cfg = ComputedTorqueConfig(400.0, 40.0, 1000.0, integral_limit_rad_s=0.01)
    ctl = ComputedTorque(cfg, ROD)
    ref = Reference.at_rest(np.array([0.0, 1.0]))
    meas = JointState(np.array([0.1, 0.8]), np.zeros(2))
    for _ in range(1000):
        ctl.step(ref, meas, 1e-3)
    assert ctl.integral_rad_s == (0.01, -0.01)
    first = ctl.step(ref, meas, 1e-3)
    ctl.reset()
    assert ctl.integral_rad_s == (0.0, 0.0)
    again = ctl.step(ref, meas, 1e-3)
    assert not np.allclose(first, again)


def test_presets() -> None:
    d, s = PRESETS["default"], PRESETS["stiff"]
    assert (d.kp_per_s2, d.kd_per_s, d.ki_per_s3) == (400.0, 40.0, 1000.0)
    assert (s.kp_per_s2, s.kd_per_s, s.ki_per_s3) == (1600.0, 80.0, 8000.0)
    for cfg in (d, s):
        # All three closed-loop poles real and in the left half-plane.
        roots = np.roots([1.0, cfg.kd_per_s, cfg.kp_per_s2, cfg.ki_per_s3])
        assert np.all(roots.real < 0) and np.allclose(roots.imag, 0.0)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"kp_per_s2": 0.0, "kd_per_s": 40.0},
        {"kp_per_s2": 400.0, "kd_per_s": -1.0},
        {"kp_per_s2": 400.0, "kd_per_s": 40.0, "ki_per_s3": 16000.0},  # Routh boundary
        {"kp_per_s2": 400.0, "kd_per_s": 40.0, "integral_limit_rad_s": math.nan},
    ],
)
def test_invalid_config_raises(kwargs: dict[str, float]) -> None:
    with pytest.raises(ConfigError, match="ctpd"):
        ComputedTorqueConfig(**kwargs)


# ---------------------------------------------------------------------- registry


def test_registry_lists_ctpd_and_its_presets() -> None:
    assert "ctpd" in CONTROLLERS
    entry = CONTROLLERS["ctpd"]
    assert list(entry.presets) == ["default", "stiff", "tuned"]
    assert entry.default_preset == "default"
    ctl = make_controller("ctpd", "stiff", ROD)
    assert ctl.name == "ctpd"
    assert isinstance(ctl, ComputedTorque) and ctl.config == PRESETS["stiff"]
    assert make_controller("ctpd", "default", ROD) is not make_controller("ctpd", "default", ROD)


def test_unknown_controller_raises_with_the_valid_names() -> None:
    with pytest.raises(ConfigError, match=r"unknown controller 'pid'.*ctpd"):
        make_controller("pid", "default", ROD)


def test_unknown_preset_raises_with_the_valid_presets() -> None:
    with pytest.raises(
        ConfigError, match=r"unknown preset 'paper' for controller 'ctpd'.*default, stiff"
    ):
        make_controller("ctpd", "paper", ROD)


def test_overrides_replace_named_gains_and_are_validated() -> None:
    ctl = make_controller("ctpd", "default", ROD, {"kp_per_s2": "900", "kd_per_s": "60"})
    assert isinstance(ctl, ComputedTorque)
    assert ctl.config.kp_per_s2 == 900.0 and ctl.config.kd_per_s == 60.0
    with pytest.raises(ConfigError, match="unknown gain 'kq'"):
        make_controller("ctpd", "default", ROD, {"kq": "1"})
    with pytest.raises(ConfigError, match="cannot set kp_per_s2"):
        make_controller("ctpd", "default", ROD, {"kp_per_s2": "lots"})
    with pytest.raises(ConfigError, match="unstable"):  # the config's own validation still runs
        make_controller("ctpd", "default", ROD, {"ki_per_s3": "1e9"})
    at2 = make_controller(
        "at2fsmc", "tuned", ROD, {"kv_per_s": "20,10", "reducer": "km", "adapt": "false"}
    )
    assert at2.config.kv_per_s == (20.0, 10.0)  # type: ignore[attr-defined]
    assert at2.config.reducer == "km" and at2.config.adapt is False  # type: ignore[attr-defined]
