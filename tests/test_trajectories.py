"""Unit tests of host/arm/trajectories/: built-in references and CSV playback.

Finite differences: central differences with h = 1e-5 s. For a C∞ reference the error is
h²/6·|f‴| + eps·|f|/h; here |q‴| ≲ 20 rad/s³ and |q| ≲ 3 rad, so the error is below 1e-9
and FD_TOL = 1e-7 has a wide margin. Where the jerk steps (the weld seam's blend windows)
the central difference of a C2 function is off by at most h·|Δjerk|/4, bounded explicitly.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from host.arm.model import ROD, ArmParams
from host.arm.trajectories import (
    BUILTIN_TRAJECTORIES,
    DEFAULT_TRAJECTORY,
    CartesianTrajectory,
    CirclePath,
    CsvCartesianTrajectory,
    CsvJointTrajectory,
    Figure8Path,
    JointSineTrajectory,
    ReferenceSamples,
    WeldSeamPath,
    describe,
    load_trajectory,
)
from host.errors import ConfigError, TrajectoryError

H = 1e-5
FD_TOL = 1e-7
T = np.linspace(0.0, 17.0, 3401)  # 5 ms grid over several periods of every built-in


def fd(
    traj_sample: ReferenceSamples, plus: ReferenceSamples, minus: ReferenceSamples
) -> tuple[np.ndarray, np.ndarray]:
    dq_fd = (plus.q - minus.q) / (2 * H)
    ddq_fd = (plus.dq - minus.dq) / (2 * H)
    return np.abs(dq_fd - traj_sample.dq), np.abs(ddq_fd - traj_sample.ddq)


# ---------------------------------------------------------------------- built-ins


@pytest.mark.parametrize("name", ["circle", "figure8", "joint-sine"])
def test_smooth_builtin_derivatives_match_finite_differences(name: str) -> None:
    traj = load_trajectory(name, ROD)
    err_dq, err_ddq = fd(traj.sample(T), traj.sample(T + H), traj.sample(T - H))
    assert err_dq.max() < FD_TOL
    assert err_ddq.max() < FD_TOL


def test_weld_derivatives_match_finite_differences() -> None:
    path = WeldSeamPath()
    traj = CartesianTrajectory(path, ROD)
    t = np.linspace(0.0, 16.0, 160_001)  # 0.1 ms grid: samples land near every window end
    s = traj.sample(t)
    err_dq, err_ddq = fd(s, traj.sample(t + H), traj.sample(t - H))
    assert err_dq.max() < FD_TOL  # q̇ is C1 with a continuous q̈: no kink to worry about
    # Cartesian jerk step at a window end: σ″(0)/T_b²·|Δv| with σ = 3τ² − 2τ³ (σ″(0) = 6) and
    # |Δv| = speed·√2; in joint space it is scaled by at most max‖J⁻¹‖ (and J̇ terms are C1).
    speed = 2 * (path.width_m + path.height_m) / path.period_s
    jerk_step = 6.0 / path.blend_s**2 * speed * math.sqrt(2.0)
    jinv = np.linalg.inv(ROD.jacobian(s.q))
    bound = H * jerk_step * np.linalg.norm(jinv, ord=2, axis=(1, 2)).max() / 4.0
    assert err_ddq.max() < 1.01 * bound + FD_TOL
    assert err_ddq.max() > FD_TOL  # the bound is not vacuous: the jerk really steps
    # C2: q̈ varies by at most max|q⃛|·dt between neighbouring samples (no jumps).
    assert np.abs(np.diff(s.ddq, axis=0)).max() < 1e-2


@pytest.mark.parametrize("name", ["circle", "figure8", "weld"])
def test_cartesian_builtins_reproduce_the_path_through_fk(name: str) -> None:
    traj = load_trajectory(name, ROD)
    assert isinstance(traj, CartesianTrajectory)
    s = traj.sample(T)
    p_d, dp_d, _ = traj.path.cartesian(T)
    np.testing.assert_allclose(ROD.forward_kinematics(s.q), p_d, rtol=0, atol=1e-12)
    np.testing.assert_allclose(s.p, p_d, rtol=0, atol=1e-12)
    # And the joint rates map back to the Cartesian velocity: J·q̇ = ṗ.
    np.testing.assert_allclose(np.einsum("nij,nj->ni", ROD.jacobian(s.q), s.dq), dp_d, atol=1e-12)


def test_every_builtin_reports_p_as_fk_of_q_and_is_vectorised() -> None:
    t = np.arange(0.0, 20.0, 1e-3)  # a whole run at 1 kHz in one call
    for name in BUILTIN_TRAJECTORIES:
        s = load_trajectory(name, ROD).sample(t)
        assert s.t.shape == (20_000,)
        assert s.q.shape == s.dq.shape == s.ddq.shape == s.p.shape == (20_000, 2)
        np.testing.assert_allclose(s.p, ROD.forward_kinematics(s.q), atol=1e-15)
        assert np.all(np.isfinite(s.ddq))
        one = load_trajectory(name, ROD).sample(1.234)
        assert one.q.shape == (1, 2)


def test_circle_geometry() -> None:
    traj = load_trajectory("circle", ROD)
    assert DEFAULT_TRAJECTORY == "circle"
    assert traj.period_s == 4.0 and traj.duration_s is None
    s = traj.sample(T)
    rel = s.p - np.array([1.2, 0.3])
    np.testing.assert_allclose(np.hypot(rel[:, 0], rel[:, 1]), 0.3, atol=1e-12)
    np.testing.assert_allclose(s.p[0], [1.5, 0.3], atol=1e-12)  # starts at angle 0
    np.testing.assert_allclose(traj.sample(T + 4.0).q, s.q, atol=1e-9)  # period 4 s
    # Counter-clockwise at constant speed 2πr/T.
    _, dp, _ = CirclePath().cartesian(T)
    assert np.all(rel[:, 0] * dp[:, 1] - rel[:, 1] * dp[:, 0] > 0)
    np.testing.assert_allclose(np.hypot(dp[:, 0], dp[:, 1]), 2 * math.pi * 0.3 / 4.0)
    # Quarter period: at the top of the circle.
    np.testing.assert_allclose(traj.sample(1.0).p[0], [1.2, 0.6], atol=1e-12)


def test_figure8_geometry() -> None:
    traj = load_trajectory("figure8", ROD)
    assert traj.period_s == 8.0
    s = traj.sample(T)
    np.testing.assert_allclose(s.p[0], [1.2, 0.3], atol=1e-12)
    np.testing.assert_allclose(traj.sample(4.0).p[0], [1.2, 0.3], atol=1e-12)  # crossing
    np.testing.assert_allclose(traj.sample(T + 8.0).q, s.q, atol=1e-9)
    assert np.ptp(s.p[:, 0]) == pytest.approx(0.6) and np.ptp(s.p[:, 1]) == pytest.approx(0.3)


def test_weld_geometry() -> None:
    path = WeldSeamPath()
    t = np.linspace(0.0, 8.0, 8001)
    p, dp, ddp = path.cartesian(t)
    np.testing.assert_allclose(p[0], [1.2, 0.1], atol=1e-12)
    np.testing.assert_allclose(path.cartesian(t + 8.0)[0], p, atol=1e-12)
    # Corners are cut inside the rectangle; the straight parts are on its edges.
    assert p[:, 0].min() >= 0.9 - 1e-12 and p[:, 0].max() <= 1.5 + 1e-12
    assert p[:, 1].min() >= 0.1 - 1e-12 and p[:, 1].max() <= 0.5 + 1e-12
    speed = np.hypot(dp[:, 0], dp[:, 1])
    straight = np.hypot(ddp[:, 0], ddp[:, 1]) == 0.0
    np.testing.assert_allclose(speed[straight], 0.25)
    assert 0.6 < straight.mean() < 0.9  # four 0.4 s blends in 8 s → 80 % straight
    with pytest.raises(TrajectoryError):
        WeldSeamPath(blend_s=2.0)


def test_joint_sine_formula() -> None:
    traj = load_trajectory("joint-sine", ROD)
    assert isinstance(traj, JointSineTrajectory)
    assert traj.period_s == 4.0
    s = traj.sample(T)
    expected = np.array([0.2, 1.4]) + np.array([0.5, 0.4]) * np.sin(
        2 * math.pi * np.array([0.25, 0.5]) * T[:, None]
    )
    np.testing.assert_allclose(s.q, expected, atol=1e-15)
    assert np.ptp(s.q[:, 0]) == pytest.approx(1.0, abs=1e-3)
    assert s.q[:, 1].min() > 0.9  # far from the q2 = 0 singularity


def test_elbow_down_branch() -> None:
    s = load_trajectory("circle", ROD, elbow=-1).sample(T)
    assert np.all(s.q[:, 1] < 0)
    np.testing.assert_allclose(s.p, CirclePath().cartesian(T)[0], atol=1e-12)
    with pytest.raises(ConfigError):
        load_trajectory("circle", ROD, elbow=2)


def test_unreachable_builtin_raises_with_time_and_point() -> None:
    far = CartesianTrajectory(CirclePath(centre_m=(1.6, 0.3), radius_m=0.5), ROD)
    with pytest.raises(TrajectoryError, match=r"circle: point \(2\.1, 0\.3\) m at t = 0 s"):
        far.sample(T)


def test_figure8_rejects_bad_parameters() -> None:
    with pytest.raises(TrajectoryError):
        Figure8Path(period_s=0.0)


def test_unknown_builtin_lists_the_known_ones() -> None:
    with pytest.raises(TrajectoryError, match="circle, figure8, joint-sine, weld"):
        load_trajectory("cirle", ROD)


def test_describe_mentions_every_builtin_and_the_csv_format() -> None:
    text = describe()
    for name in BUILTIN_TRAJECTORIES:
        assert name in text
    assert "t,q1,q2" in text and "t,x,y" in text and "(default)" in text


# ---------------------------------------------------------------------- CSV playback


def write(tmp_path: Path, text: str, name: str = "traj.csv") -> Path:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


JOINT_CSV = """# joint waypoints
t, q1, q2

0.0, 0.1, 1.2
0.5, 0.3, 1.0
1.2, -0.2, 1.5
2.0, 0.0, 1.4
"""

CART_CSV = """t,x,y
# Cartesian waypoints inside the ROD workspace
0.0,1.5,0.3
1.0,1.2,0.6
2.0,0.9,0.3
3.0,1.2,0.0
"""


def knot_checks(traj: CsvJointTrajectory | CsvCartesianTrajectory, knots: np.ndarray) -> None:
    """C2 at interior knots: q, q̇, q̈ agree from both sides to within |q⃛|·ε."""
    eps = 1e-7
    left, right = traj.sample(knots - eps), traj.sample(knots + eps)
    np.testing.assert_allclose(left.q, right.q, atol=1e-6)
    np.testing.assert_allclose(left.dq, right.dq, atol=1e-5)
    np.testing.assert_allclose(left.ddq, right.ddq, atol=1e-4)  # a cubic's q⃛ is finite


def test_csv_joint_playback(tmp_path: Path) -> None:
    traj = load_trajectory(str(write(tmp_path, JOINT_CSV)), ROD)
    assert isinstance(traj, CsvJointTrajectory)
    assert traj.duration_s == 2.0 and traj.period_s is None
    knots = np.array([0.0, 0.5, 1.2, 2.0])
    wp = np.array([[0.1, 1.2], [0.3, 1.0], [-0.2, 1.5], [0.0, 1.4]])
    s = traj.sample(knots)
    np.testing.assert_allclose(s.q, wp, atol=1e-14)
    np.testing.assert_allclose(s.dq[[0, -1]], 0.0, atol=1e-12)  # clamped ends
    knot_checks(traj, knots[1:-1])
    # Derivatives are consistent with q.
    t = np.linspace(0.01, 1.99, 400)
    err_dq, err_ddq = fd(traj.sample(t), traj.sample(t + H), traj.sample(t - H))
    assert err_dq.max() < 1e-6 and err_ddq.max() < 1e-4  # ddq of a cubic: O(h) at knots
    # Hold after the last waypoint (and before the first).
    after = traj.sample(np.array([2.5, 10.0]))
    np.testing.assert_allclose(after.q, [wp[-1], wp[-1]])
    assert np.all(after.dq == 0.0) and np.all(after.ddq == 0.0)
    before = traj.sample(-1.0)
    np.testing.assert_allclose(before.q[0], wp[0])
    np.testing.assert_allclose(s.p, ROD.forward_kinematics(s.q))


def test_csv_cartesian_playback(tmp_path: Path) -> None:
    traj = load_trajectory(str(write(tmp_path, CART_CSV)), ROD)
    assert isinstance(traj, CsvCartesianTrajectory)
    assert traj.duration_s == 3.0
    knots = np.array([0.0, 1.0, 2.0, 3.0])
    wp = np.array([[1.5, 0.3], [1.2, 0.6], [0.9, 0.3], [1.2, 0.0]])
    s = traj.sample(knots)
    np.testing.assert_allclose(ROD.forward_kinematics(s.q), wp, atol=1e-12)
    np.testing.assert_allclose(s.p, wp, atol=1e-12)
    np.testing.assert_allclose(s.dq[[0, -1]], 0.0, atol=1e-12)
    assert np.all(s.q[:, 1] > 0)  # elbow +1
    knot_checks(traj, knots[1:-1])
    after = traj.sample(np.array([3.0 + 1e-9, 5.0]))
    np.testing.assert_allclose(after.p, [wp[-1], wp[-1]], atol=1e-12)
    assert np.all(after.dq == 0.0) and np.all(after.ddq == 0.0)


def test_csv_header_is_case_and_space_insensitive(tmp_path: Path) -> None:
    path = write(tmp_path, " T , Q1 ,Q2\n0,0,1\n1,1,1\n")
    assert isinstance(load_trajectory(str(path), ROD), CsvJointTrajectory)


def test_csv_with_a_byte_order_mark_reads_as_without(tmp_path: Path) -> None:
    # Excel's "CSV UTF-8" and Notepad write one: it is not part of the header
    plain = load_trajectory(str(write(tmp_path, JOINT_CSV)), ROD)
    path = tmp_path / "bom.csv"
    path.write_bytes(b"\xef\xbb\xbf" + JOINT_CSV.encode("utf-8"))
    marked = load_trajectory(str(path), ROD)
    t = np.linspace(0.0, 2.0, 201)
    assert np.array_equal(marked.sample(t).q, plain.sample(t).q)


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("", "file is empty"),
        ("# only a comment\n\n", "file is empty"),
        ("time,a,b\n0,0,0\n1,1,1\n", "line 1: bad header 'time,a,b'"),
        ("t,q1\n0,0\n", "bad header"),
        ("t,q1,q2\n0,0,1\n1,abc,1\n", "line 3: non-numeric value 'abc' in column 'q1'"),
        ("t,q1,q2\n0,0,1\n1,0\n", "line 3: expected 3 values, got 2"),
        ("t,q1,q2\n0,0,1\n", "needs at least 2 data rows, got 1"),
        ("t,q1,q2\n", "needs at least 2 data rows, got 0"),
        ("t,q1,q2\n0,0,1\n1,0,1\n1,0,1\n", "time must be strictly increasing"),
        ("t,q1,q2\n0,0,1\n2,0,1\n1,0,1\n", "t = 1 s follows t = 2 s"),
        ("t,q1,q2\n0,0,1\n1,nan,1\n", "line 3: value 'nan' in column 'q1' is not finite"),
        ("t,x,y\n0,1.5,0.3\n1,2.5,0.3\n", "waypoint (2.5, 0.3) m at t = 1 s is unreachable"),
        ("t,x,y\n0,0.0,0.0\n1,1.5,0.3\n", "waypoint (0, 0) m at t = 0 s is unreachable"),
    ],
)
def test_malformed_csv_raises(tmp_path: Path, text: str, fragment: str) -> None:
    path = write(tmp_path, text)
    with pytest.raises(TrajectoryError) as info:
        load_trajectory(str(path), ROD)
    message = str(info.value)
    assert fragment in message
    assert str(path) in message and "\n" not in message


def test_csv_spline_overshoot_outside_the_workspace_is_caught_at_load(tmp_path: Path) -> None:
    # Both waypoints are reachable, but the clamped spline between a waypoint near full reach
    # and a sharp return overshoots beyond r = 2 m.
    text = "t,x,y\n0,1.2,0.0\n1,1.99,0.0\n1.05,1.2,0.0\n"
    with pytest.raises(TrajectoryError, match="spline between waypoints leaves the workspace"):
        load_trajectory(str(write(tmp_path, text)), ROD)


def test_missing_csv_file(tmp_path: Path) -> None:
    missing = tmp_path / "nope.csv"
    with pytest.raises(TrajectoryError, match="nope.csv: file not found"):
        load_trajectory(str(missing), ROD)


def test_csv_playback_uses_the_given_arm(tmp_path: Path) -> None:
    short = ArmParams(
        m1_kg=1.0,
        m2_kg=1.0,
        l1_m=0.5,
        l2_m=0.5,
        lc1_m=0.25,
        lc2_m=0.25,
        ic1_kgm2=0.1,
        ic2_kgm2=0.1,
    )
    with pytest.raises(TrajectoryError, match="unreachable"):
        load_trajectory(str(write(tmp_path, CART_CSV)), short)
