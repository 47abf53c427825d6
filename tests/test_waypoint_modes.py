"""CSV waypoints joined by each interpolation mode (host/arm/trajectories/interpolation.py),
how the mode is chosen, and a file's run lasting as long as the file.

The square: corners (1.2, 0.3), (1.5, 0.3), (1.5, 0.6), (1.2, 0.6) m, well inside the ROD
arm's workspace, 1 s an edge, closed at t = 4 s. Sampled every 0.1 ms plus at every waypoint
time (the linear mode's blend midpoints, where the path is nearest its corners).

Finite differences: central, h = 1e-5 s, away (by more than h) from the times where a
mode's acceleration steps (the ends of the linear blends; the monotone mode's waypoints).
In Cartesian space both modes are piecewise polynomials of degree at most 3, so the error
is h²/6·|p‴| ≤ 1e-10·|p‴| (|p‴| ≲ 4 m/s³ for monotone, 0 for linear) plus rounding of
about eps·t·|p̈|/h ≈ 2e-9: CART_TOL = 1e-8. In joint space q = IK(p) adds curvature: the
error is h²/6·|q‴| for q̇ and h²/6·|q⁗| for q̈; inside the linear blends |p̈| ≈ 22 m/s², so
|q⁗| ~ |p̈|²/l² ≈ 500 rad/s⁴ (l ≈ 1 m) and the error ~1e-8: JOINT_TOL = 1e-6 keeps a wide
margin (measured: below 5e-8).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from host.arm.model import ROD
from host.arm.trajectories import (
    INTERPOLATIONS,
    CsvCartesianTrajectory,
    CsvJointTrajectory,
    file_duration_s,
    load_trajectory,
)
from host.arm.trajectories.interpolation import AUTO_BLEND_DEVIATION, make_playback
from host.cli.main import main
from host.config import load_host_config
from host.errors import TrajectoryError

H = 1e-5
CART_TOL = 1e-8
JOINT_TOL = 1e-6
ROOT = Path(__file__).resolve().parents[1]

CORNERS = np.array([[1.2, 0.3], [1.5, 0.3], [1.5, 0.6], [1.2, 0.6]])
SQUARE = np.column_stack([np.arange(5.0), np.vstack([CORNERS, CORNERS[:1]])])
SQUARE_CSV = "t,x,y\n" + "".join(f"{t:g},{x:g},{y:g}\n" for t, x, y in SQUARE)
T_SQUARE = np.union1d(np.linspace(0.0, 4.0, 40001), SQUARE[:, 0])

JOINT = np.array([[0.0, 0.1, 1.2], [0.5, 0.3, 1.0], [1.2, -0.2, 1.5], [2.0, 0.0, 1.4]])
JOINT_CSV = "t,q1,q2\n" + "".join(f"{t:g},{a:g},{b:g}\n" for t, a, b in JOINT)


def write(tmp_path: Path, text: str, name: str = "w.csv") -> str:
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return str(path)


def square(tmp_path: Path, mode: str | None, header: str = "") -> CsvCartesianTrajectory:
    traj = load_trajectory(write(tmp_path, header + SQUARE_CSV), ROD, interpolation=mode)
    assert isinstance(traj, CsvCartesianTrajectory)
    return traj


def outside_square_m(p: np.ndarray) -> np.ndarray:
    """How far each point lies outside the square (0 inside)."""
    (x0, y0), (x1, y1) = CORNERS[0], CORNERS[2]
    return np.maximum.reduce([x0 - p[:, 0], p[:, 0] - x1, y0 - p[:, 1], p[:, 1] - y1, 0 * p[:, 0]])


def distance_to_edges_m(p: np.ndarray) -> np.ndarray:
    """Each point's distance to the square's outline."""
    d = np.full(len(p), np.inf)
    for a, b in zip(CORNERS, np.roll(CORNERS, -1, axis=0), strict=True):
        u = np.clip(((p - a) @ (b - a)) / ((b - a) @ (b - a)), 0.0, 1.0)
        d = np.minimum(d, np.linalg.norm(p - (a + u[:, None] * (b - a)), axis=1))
    return d


def acceleration_steps_s(mode: str, waypoints: np.ndarray) -> np.ndarray:
    """The times where ``mode``'s acceleration steps (finite differences straddling them are
    off by up to |Δacceleration|/2)."""
    t = waypoints[:, 0]
    if mode == "monotone":
        return t
    b = make_playback("linear", t, waypoints[:, 1:]).blend_s  # type: ignore[attr-defined]
    ends = [t[0], t[0] + b[0], t[-1] - b[-1], t[-1]]
    return np.concatenate([ends, t[1:-1] - b[1:-1] / 2, t[1:-1] + b[1:-1] / 2])


# ---------------------------------------------------------------------- linear


def test_linear_square_stays_inside_within_a_millimetre_of_every_corner(tmp_path: Path) -> None:
    s = square(tmp_path, "linear").sample(T_SQUARE)
    # The blends cut each corner inside the turn: never outside (beyond rounding).
    assert outside_square_m(s.p).max() <= 1e-12
    assert distance_to_edges_m(s.p).max() <= 1e-3
    # At t_i the blend is at its midpoint, |Δv|·b/8 from the corner: the automatic blend
    # time makes that AUTO_BLEND_DEVIATION = 1 mm (to rounding).
    nearest = [np.linalg.norm(s.p - c, axis=1).min() for c in CORNERS]
    assert nearest[0] <= 1e-12  # the first and last waypoint: passed exactly, at rest
    np.testing.assert_allclose(nearest[1:], AUTO_BLEND_DEVIATION, rtol=1e-9)
    at = s.t.searchsorted([1.0, 2.0, 3.0])
    np.testing.assert_allclose(
        np.linalg.norm(s.p[at] - CORNERS[1:], axis=1), AUTO_BLEND_DEVIATION, rtol=1e-9
    )
    np.testing.assert_allclose(s.p[[0, -1]], CORNERS[[0, 0]], atol=1e-12)
    np.testing.assert_array_equal(s.dq[[0, -1]], 0.0)


def test_linear_edges_are_straight_at_the_waypoints_timing(tmp_path: Path) -> None:
    traj = square(tmp_path, "linear")
    b = make_playback("linear", SQUARE[:, 0], SQUARE[:, 1:]).blend_s  # type: ignore[attr-defined]
    # Interior blends of 19 ms (8·1 mm/|Δv|, |Δv| ≈ 0.3·√2 m/s) at |Δv|²/(8·1 mm) ≈ 22.5 m/s²;
    # the start and end blends 27 ms, from and to rest.
    np.testing.assert_allclose(b[1:-1], 0.0188, atol=0.0002)
    np.testing.assert_allclose(b[[0, -1]], 8e-3 / 0.3, rtol=1e-12)
    _, _, ddy = make_playback("linear", SQUARE[:, 0], SQUARE[:, 1:])(T_SQUARE)
    assert 22.0 < np.linalg.norm(ddy, axis=1).max() < 23.0
    # Between blends the path is on the edge, moving at a constant speed; an interior
    # edge's line passes its corners at their times.
    t = np.linspace(1.0 + b[1] / 2 + 1e-6, 2.0 - b[2] / 2 - 1e-6, 50)
    s = traj.sample(t)
    np.testing.assert_allclose(s.p[:, 0], 1.5, atol=1e-12)
    np.testing.assert_allclose(s.p[:, 1], 0.3 + 0.3 * (t - 1.0), atol=1e-12)


def test_linear_velocity_is_continuous_and_acceleration_bounded(tmp_path: Path) -> None:
    traj = square(tmp_path, "linear")
    steps = acceleration_steps_s("linear", SQUARE)
    eps = 1e-9
    left, right = traj.sample(steps - eps), traj.sample(steps + eps)
    np.testing.assert_allclose(left.p, right.p, atol=1e-9)
    np.testing.assert_allclose(left.dq, right.dq, atol=1e-6)  # |q̈|·2ε ≲ 1e-7
    s = traj.sample(T_SQUARE)
    assert np.all(np.isfinite(s.ddq)) and np.abs(s.ddq).max() < 50.0


def test_linear_blend_time_from_the_file(tmp_path: Path) -> None:
    s = square(tmp_path, None, "# interpolation: linear\n# blend_s: 0.2\n").sample(T_SQUARE)
    assert outside_square_m(s.p).max() <= 1e-12
    # Interior corner: |Δv| = 0.3·√2 m/s, so the midpoint is 0.3·√2·0.2/8 m from it.
    at = s.t.searchsorted(2.0)
    np.testing.assert_allclose(
        np.linalg.norm(s.p[at] - CORNERS[2]), 0.3 * np.sqrt(2) * 0.2 / 8, rtol=1e-9
    )


def test_linear_two_waypoints_go_from_rest_to_rest_along_the_segment(tmp_path: Path) -> None:
    traj = load_trajectory(write(tmp_path, "t,x,y\n0,1.2,0.3\n2,1.5,0.3\n"), ROD, 1, "linear")
    s = traj.sample(np.linspace(0.0, 2.0, 2001))
    np.testing.assert_allclose(s.p[:, 1], 0.3, atol=1e-12)
    assert np.all(np.diff(s.p[:, 0]) >= -1e-15)
    np.testing.assert_allclose(s.p[[0, -1]], [[1.2, 0.3], [1.5, 0.3]], atol=1e-12)
    np.testing.assert_allclose(s.dq[[0, -1]], 0.0, atol=1e-12)


# ---------------------------------------------------------------------- monotone


def within_neighbours(t: np.ndarray, y: np.ndarray, waypoints: np.ndarray, tol: float) -> None:
    """On each interval every coordinate stays between its two waypoints' values."""
    k = np.clip(np.searchsorted(waypoints[:, 0], t, side="right") - 1, 0, len(waypoints) - 2)
    a, b = waypoints[k, 1:], waypoints[k + 1, 1:]
    assert np.all(y >= np.minimum(a, b) - tol) and np.all(y <= np.maximum(a, b) + tol)


def test_monotone_square_never_overshoots_and_stops_at_the_corners(tmp_path: Path) -> None:
    traj = square(tmp_path, "monotone")
    s = traj.sample(T_SQUARE)
    within_neighbours(s.t, s.p, SQUARE, 1e-12)
    assert outside_square_m(s.p).max() <= 1e-12
    at = s.t.searchsorted(SQUARE[:, 0])
    np.testing.assert_allclose(s.p[at], SQUARE[:, 1:], atol=1e-12)
    # One coordinate is constant along each edge, so PCHIP's slopes are zero at every
    # corner: the square's own edges, stopping at each corner.
    np.testing.assert_allclose(s.dq[at], 0.0, atol=1e-12)
    assert distance_to_edges_m(s.p).max() <= 1e-12


def test_monotone_joint_waypoints_stay_between_neighbours_and_hit_them(tmp_path: Path) -> None:
    traj = load_trajectory(write(tmp_path, JOINT_CSV), ROD, interpolation="monotone")
    assert isinstance(traj, CsvJointTrajectory) and traj.interpolation == "monotone"
    t = np.union1d(np.linspace(0.0, 2.0, 20001), JOINT[:, 0])
    s = traj.sample(t)
    within_neighbours(t, s.q, JOINT, 1e-15)
    np.testing.assert_allclose(s.q[t.searchsorted(JOINT[:, 0])], JOINT[:, 1:], atol=1e-15)
    np.testing.assert_allclose(s.dq[[0, -1]], 0.0, atol=1e-15)
    # The spline through the same waypoints does overshoot (q1 dips below -0.2).
    spline = load_trajectory(write(tmp_path, JOINT_CSV, "s.csv"), ROD).sample(t)
    assert spline.q[:, 0].min() < -0.2 - 1e-3


# ---------------------------------------------------------------------- derivatives


@pytest.mark.parametrize("mode", ["linear", "monotone"])
@pytest.mark.parametrize("kind", ["cartesian", "joint"])
def test_derivatives_match_finite_differences(tmp_path: Path, mode: str, kind: str) -> None:
    waypoints = SQUARE if kind == "cartesian" else JOINT
    text = SQUARE_CSV if kind == "cartesian" else JOINT_CSV
    t_end = waypoints[-1, 0]
    t = np.linspace(0.0, t_end, 20001)[1:-1] + 3.7e-6  # off the waypoints' round times
    steps = acceleration_steps_s(mode, waypoints)
    t = t[np.abs(t[:, None] - steps[None, :]).min(axis=1) > 1.5 * H]
    # The played curve itself, before IK: piecewise polynomial.
    play = make_playback(mode, waypoints[:, 0], waypoints[:, 1:])  # type: ignore[arg-type]
    y, dy, ddy = play(t)
    (yp, dyp, _), (ym, dym, _) = play(t + H), play(t - H)
    assert np.abs((yp - ym) / (2 * H) - dy).max() < CART_TOL
    assert np.abs((dyp - dym) / (2 * H) - ddy).max() < CART_TOL
    # What the controllers get: q, q̇, q̈.
    traj = load_trajectory(write(tmp_path, text), ROD, interpolation=mode)
    s, sp, sm = traj.sample(t), traj.sample(t + H), traj.sample(t - H)
    assert np.abs((sp.q - sm.q) / (2 * H) - s.dq).max() < JOINT_TOL
    assert np.abs((sp.dq - sm.dq) / (2 * H) - s.ddq).max() < JOINT_TOL


@pytest.mark.parametrize("mode", INTERPOLATIONS)
def test_every_mode_holds_the_end_points_outside_the_file(tmp_path: Path, mode: str) -> None:
    traj = load_trajectory(write(tmp_path, JOINT_CSV), ROD, interpolation=mode)
    s = traj.sample(np.array([-1.0, 0.0, 2.0, 2.5]))
    np.testing.assert_allclose(s.q, JOINT[[0, 0, -1, -1], 1:], atol=1e-12)
    np.testing.assert_allclose(s.dq, 0.0, atol=1e-12)
    assert np.all(s.ddq[[0, 3]] == 0.0)


# ---------------------------------------------------------------------- choosing


def test_spline_is_the_default_and_the_option_overrides_the_file(tmp_path: Path) -> None:
    t = np.linspace(0.0, 4.0, 4001)
    plain = square(tmp_path, None).sample(t)
    assert np.array_equal(square(tmp_path, "spline").sample(t).q, plain.q)
    marked = square(tmp_path, None, "# interpolation: Linear\n")
    assert marked.interpolation == "linear"
    assert np.array_equal(marked.sample(t).q, square(tmp_path, "linear").sample(t).q)
    overridden = square(tmp_path, "spline", "# interpolation: linear\n")
    assert np.array_equal(overridden.sample(t).q, plain.q)
    # The spline is what overshoots: 68 mm outside the square, the trouble the modes fix.
    assert 0.067 < outside_square_m(square(tmp_path, None).sample(T_SQUARE).p).max() < 0.069


@pytest.mark.parametrize(
    ("header", "fragment"),
    [
        ("# interpolation: cubic\n", "line 1: unknown interpolation 'cubic'; expected one of"),
        ("# blend_s: fast\n", "line 1: blend_s must be a positive number of seconds"),
        ("# blend_s: -1\n", "line 1: blend_s must be a positive number of seconds"),
        ("# interpolation: linear\n#interpolation: spline\n", "line 2: 'interpolation' is given"),
    ],
)
def test_bad_settings_in_the_file_raise(tmp_path: Path, header: str, fragment: str) -> None:
    path = write(tmp_path, header + SQUARE_CSV)
    with pytest.raises(TrajectoryError) as info:
        load_trajectory(path, ROD)
    assert fragment in str(info.value) and path in str(info.value)


def test_an_unknown_mode_in_the_call_raises(tmp_path: Path) -> None:
    with pytest.raises(TrajectoryError, match="unknown interpolation 'cubic'"):
        load_trajectory(write(tmp_path, SQUARE_CSV), ROD, interpolation="cubic")


def test_builtins_ignore_the_mode() -> None:
    t = np.linspace(0.0, 4.0, 401)
    a = load_trajectory("circle", ROD, interpolation="linear").sample(t)
    assert np.array_equal(a.q, load_trajectory("circle", ROD).sample(t).q)


def test_file_duration(tmp_path: Path) -> None:
    assert file_duration_s(write(tmp_path, SQUARE_CSV)) == 4.0
    assert file_duration_s("circle") is None
    with pytest.raises(TrajectoryError, match="file not found"):
        file_duration_s(str(tmp_path / "nope.csv"))


def test_play_help_names_the_modes_and_rejects_others() -> None:
    result = CliRunner().invoke(main, ["play", "--help"])
    assert result.exit_code == 0
    text = " ".join(result.output.split())
    assert "--interpolation" in text
    for mode in INTERPOLATIONS:
        assert mode in text
    assert "Built-in trajectories ignore it" in text
    bad = CliRunner().invoke(main, ["play", "x.csv", "--interpolation", "cubic"])
    assert bad.exit_code == 2 and "cubic" in bad.output


@pytest.mark.crossprocess
def test_a_file_runs_as_long_as_the_file_in_the_mode_asked(tmp_path: Path) -> None:
    path = write(tmp_path, "t,x,y\n0,1.2,0.3\n0.5,1.3,0.3\n1.0,1.3,0.4\n1.5,1.2,0.4\n")
    out = tmp_path / "out"
    res = subprocess.run(
        [sys.executable, "-c", "from host.cli.main import main; main()", "play", path]
        + ["--interpolation", "linear", "--mode", "lockstep", "--scenario", "ideal"]
        + ["--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert res.returncode == 0, res.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert m["duration_s"] == 1.5 and m["cycles"] == 1500 and m["partial"] is False
    rows = np.loadtxt(out / "trace.csv", delimiter=",", skiprows=1)
    ref = load_trajectory(path, load_host_config(None).arm, interpolation="linear")
    np.testing.assert_array_equal(rows[:, 1:3], ref.sample(np.arange(1500) / 1000.0).q)
