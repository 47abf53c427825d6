"""``canarm commission``: the fit on synthetic torques, the choice between mirror images, the
check and the written config; then the whole procedure against the emulator (lockstep): the
geared, reversed, offset arm of docs/examples/geared_arm and the default one."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from host.commission.fit import Samples, fit_mapping
from host.commission.result import check_config, choose, render_host_config
from host.config import HostConfig, JointConfig, load_host_config

ROOT = Path(__file__).resolve().parent.parent
GEARED = ROOT / "docs" / "examples" / "geared_arm"


def _synthetic(k: tuple[float, float], off: tuple[float, float], friction: float) -> Samples:
    """Sweeps of each motor around q = (0.2, -0.4), torques from the model's gravity."""
    g1, g2 = HostConfig().arm.gravity_coefficients_nm
    q0 = np.array([0.2, -0.4])
    m0 = np.array(k) * q0 + np.array(off)
    rows = []
    for j in (1, 0):
        for sign in (1.0, -1.0):
            for dq in np.linspace(-0.3, 0.3, 41):
                m = m0.copy()
                m[j] += k[j] * dq
                q = (m - np.array(off)) / np.array(k)
                grav = HostConfig().arm.gravity(q)
                rows.append((j, m, grav[j] / k[j] + sign * friction / abs(k[j]), sign))
    assert math.isclose(g1 + g2, HostConfig().arm.gravity([0.0, 0.0])[0])
    return Samples(
        moved=np.array([r[0] for r in rows]),
        motor_rad=np.array([r[1] for r in rows]),
        torque_nm=np.array([r[2] for r in rows]),
        sign=np.array([r[3] for r in rows]),
    )


def _nominal(d1: int, gear1: float, off1: float) -> HostConfig:
    return HostConfig(
        joints=(
            JointConfig(0, gear_ratio=gear1, direction=d1, zero_offset_rad=off1),
            JointConfig(1),
        )
    )


def test_fit_recovers_a_geared_reversed_offset_mapping_and_its_mirror_is_ruled_out() -> None:
    s = _synthetic((-9.0, 1.0), (0.3, 0.0), friction=1.0)
    hyps = fit_mapping(s, HostConfig().arm.gravity_coefficients_nm)
    start = tuple(np.median(s.motor_rad, axis=0))
    found, why = choose(hyps, _nominal(-1, 9.0, 0.3), (float(start[0]), float(start[1])))
    assert "mirror image" in why
    assert [m.direction for m in found] == [-1, 1]
    assert found[0].gear_ratio == pytest.approx(9.0, rel=1e-6)
    assert found[0].zero_offset_rad == pytest.approx(0.3, abs=1e-6)
    assert found[1].zero_offset_rad == pytest.approx(0.0, abs=1e-6)
    assert check_config(found, _nominal(-1, 9.0, 0.3)) == []
    # A nominal direction of +1 still gets the mapping whose pose lies in the joint limits.
    again, _ = choose(hyps, _nominal(1, 9.0, 0.3), (float(start[0]), float(start[1])))
    assert [m.direction for m in again] == [-1, 1]


@pytest.mark.parametrize(
    ("nominal", "word"),
    [((-1, 1.0, 0.3), "gear_ratio"), ((1, 9.0, 0.3), "direction"), ((-1, 9.0, 0.0), "zero_offset")],
)
def test_check_names_each_mismatch(nominal: tuple[int, float, float], word: str) -> None:
    s = _synthetic((-9.0, 1.0), (0.3, 0.0), friction=0.5)
    hyps = fit_mapping(s, HostConfig().arm.gravity_coefficients_nm)
    start = tuple(float(x) for x in np.median(s.motor_rad, axis=0))
    config = _nominal(*nominal)
    found, _ = choose(hyps, config, (start[0], start[1]))
    bad = check_config(found, config)
    assert len(bad) == 1 and word in bad[0] and "joint 1" in bad[0]


def test_written_config_reads_back_with_the_nominal_arm_and_limits(tmp_path: Path) -> None:
    s = _synthetic((-9.0, 1.0), (0.3, 0.0), friction=0.0)
    hyps = fit_mapping(s, HostConfig().arm.gravity_coefficients_nm)
    nominal_path = GEARED / "host.toml"
    nominal = load_host_config(nominal_path)
    start = tuple(float(x) for x in np.median(s.motor_rad, axis=0))
    found, _ = choose(hyps, nominal, (start[0], start[1]))
    out = tmp_path / "host.toml"
    out.write_text(render_host_config(found, nominal_path, nominal, "test"), encoding="utf-8")
    back = load_host_config(out)
    assert back.arm == nominal.arm
    assert back.joints[0].direction == -1
    assert back.joints[0].gear_ratio == pytest.approx(9.0, rel=1e-5)
    assert back.joints[0].torque_limit_nm == nominal.joints[0].torque_limit_nm
    assert back.joints[1].q_max_rad == nominal.joints[1].q_max_rad


# --- against the emulator --------------------------------------------------------------

_CLI = 'import sys; sys.argv[0] = "canarm"; from host.program import entry; entry()'


def _canarm(*args: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run(
        [sys.executable, "-c", _CLI, *args], cwd=ROOT, env=env, capture_output=True, text=True
    )


def _joint_line(out: str, n: int) -> str:
    return next(line for line in out.splitlines() if line.startswith(f"joint {n} (node"))


@pytest.mark.crossprocess
def test_geared_arm_is_found_and_its_written_config_tracks(tmp_path: Path) -> None:
    written = tmp_path / "found.toml"
    r = _canarm(
        "commission", "--scenario", str(GEARED / "scenario.toml"),
        "--host-config", str(GEARED / "host.toml"), "--write", str(written), "--quiet",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    found = load_host_config(written)
    j1 = found.joints[0]
    assert j1.direction == -1
    # Tolerances: the fit's own 1-sigma is ~0.002 (gear) and ~0.016 rad (offset, motor
    # side); 1 mm at the tip of the 2 m arm allows ~0.5 mrad at the joint, 4.5 mrad at the
    # motor: the tracking run below is the test that matters.
    assert j1.gear_ratio == pytest.approx(9.0, abs=0.02)
    assert j1.zero_offset_rad == pytest.approx(0.3, abs=0.02)
    assert found.joints[1].gear_ratio == pytest.approx(1.0, abs=0.005)
    # The motions stayed within the 0.3 rad range (the emulator's truth).
    for n in (1, 2):
        moved = float(_joint_line(r.stdout, n).rsplit("moved at most ", 1)[1].split()[0])
        assert 0.05 < moved <= 0.3
    out = tmp_path / "play"
    p = _canarm(
        "play", "circle", "--scenario", str(GEARED / "scenario.toml"),
        "--host-config", str(written), "--out", str(out), "-q",
    )  # fmt: skip
    assert p.returncode == 0, p.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["rms_cartesian_error_m"] < 1e-3


@pytest.mark.crossprocess
@pytest.mark.parametrize(
    ("old", "new", "word"),
    [
        ("gear_ratio = 9.0", "gear_ratio = 1.0", "gear_ratio"),
        ("direction = -1", "direction = 1", "direction"),
        ("zero_offset_rad = 0.3", "zero_offset_rad = 0.0", "zero_offset_rad"),
    ],
)
def test_check_refuses_a_wrong_config(tmp_path: Path, old: str, new: str, word: str) -> None:
    text = (GEARED / "host.toml").read_text()
    assert old in text
    wrong = tmp_path / "wrong.toml"
    wrong.write_text(text.replace(old, new, 1))
    r = _canarm(
        "commission", "--scenario", str(GEARED / "scenario.toml"),
        "--host-config", str(wrong), "--check", "--quiet",
    )  # fmt: skip
    assert r.returncode == 3, r.stdout + r.stderr
    mismatches = [line for line in r.stderr.splitlines() if "mismatch" in line]
    assert len(mismatches) == 1 and word in mismatches[0] and "joint 1" in mismatches[0]
    assert "refused" in r.stderr


@pytest.mark.crossprocess
def test_default_arm_is_found_as_gear_1_direction_1_offset_0(tmp_path: Path) -> None:
    written = tmp_path / "found.toml"
    r = _canarm("commission", "--write", str(written), "--quiet")
    assert r.returncode == 0, r.stderr
    for joint in load_host_config(written).joints:
        assert joint.direction == 1
        assert joint.gear_ratio == pytest.approx(1.0, abs=0.005)
        assert joint.zero_offset_rad == pytest.approx(0.0, abs=0.01)
    r = _canarm("commission", "--check", "--host-config", str(written), "--quiet")
    assert r.returncode == 0, r.stderr
