"""A host that arms real drives safely: an explicit host config with finite torque limits,
a bumpless arming (the gravity hold is the first torque), and the arming check that stops a
wrong joint mapping before it tracks anything (host/run/plausibility.py).

The cross-process tests run ``canarm-drive --mode realtime`` with docs/examples/geared_arm
(joint 1 geared 9:1, reversed, encoder offset 0.3 rad) and attach ``canarm play --hardware``
to it with the right host config and with wrong ones; the emulator's --record is the true arm.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

from dbc import AxisState, Codec, ControlMode, SetAxisState, SetControllerMode, SetInputTorque
from dbc.messages import SetInputPos
from host.arm.model import DEFAULT_ARM_PRESET, arm_preset
from host.cli.main import main
from host.config import HostConfig, JointConfig, check_hardware_config
from host.drives.protocol import DriveProtocol
from host.drives.spawn import fresh_local_bus
from host.errors import ConfigError
from host.run.plausibility import TOLERANCE_RAD, VELOCITY_TOLERANCE_RAD_S, likely_mismatch

ROOT = Path(__file__).resolve().parents[1]
GEARED = ROOT / "docs" / "examples" / "geared_arm"


def _invoke(*args: str) -> tuple[int, str]:
    result = CliRunner().invoke(main, list(args))
    return result.exit_code, result.output


def _host_toml(tmp_path: Path, name: str, **changes: str) -> Path:
    text = (GEARED / "host.toml").read_text(encoding="utf-8")
    for old, new in changes.items():
        assert old in text
        text = text.replace(old, new, 1)
    path = tmp_path / f"{name}.toml"
    path.write_text(text, encoding="utf-8")
    return path


# --- refusals -----------------------------------------------------------------------------


def test_hardware_needs_an_explicit_host_config(tmp_path: Path) -> None:
    code, out = _invoke(
        "play", "--attach", "--hardware", "--mode", "realtime", "--out", str(tmp_path / "o")
    )
    assert code == 2
    assert "--hardware needs --host-config" in out
    assert len(out.strip().splitlines()) == 1


def test_hardware_refuses_a_joint_without_a_finite_torque_limit(tmp_path: Path) -> None:
    cfg = tmp_path / "host.toml"
    cfg.write_text("[[joint]]\nnode_id = 0\ntorque_limit_nm = 240.0\n[[joint]]\nnode_id = 1\n")
    code, out = _invoke(
        "play", "--attach", "--hardware", "--mode", "realtime", "--host-config", str(cfg),
        "--out", str(tmp_path / "o"),
    )  # fmt: skip
    assert code == 2
    assert "joint 2 (node 1) has no finite torque_limit_nm" in out
    assert len(out.strip().splitlines()) == 1


def test_the_default_host_config_leaves_limits_to_the_emulated_drives() -> None:
    """No file (simulation): the host records what the controller commands, the emulated
    drives limit it (a finite default would change the paper's recorded torques)."""
    with pytest.raises(ConfigError, match="joint 1"):
        check_hardware_config(HostConfig())
    finite = HostConfig(
        joints=(JointConfig(0, torque_limit_nm=240.0), JointConfig(1, torque_limit_nm=75.0))
    )
    check_hardware_config(finite)


# --- the arming burst and the position hold -----------------------------------------------


def test_the_bring_up_burst_arms_with_the_gravity_hold_on_either_side_of_closed_loop() -> None:
    joints = (JointConfig(0, gear_ratio=9.0, direction=-1, torque_limit_nm=100.0), JointConfig(1))
    proto = DriveProtocol(joints)
    codec = Codec()
    msgs = [codec.decode(f) for f in proto.bring_up_frames([162.0, 29.4])]
    assert [type(m) for m in msgs[:4]] == [
        SetControllerMode, SetInputTorque, SetAxisState, SetInputTorque
    ]  # fmt: skip
    assert msgs[0].control_mode == ControlMode.TORQUE
    assert msgs[2].requested_state == AxisState.CLOSED_LOOP_CONTROL
    # joint 1: clipped to its 100 N.m, then through the reversed 9:1 gear
    assert msgs[1].torque_nm == pytest.approx(-100.0 / 9.0, abs=1e-3)
    assert msgs[3].torque_nm == msgs[1].torque_nm
    assert msgs[5].torque_nm == pytest.approx(29.4, abs=1e-3) == msgs[7].torque_nm
    # without a hold: the zero-torque burst of before, unchanged
    plain = [codec.decode(f) for f in DriveProtocol(joints).bring_up_frames()]
    assert [type(m) for m in plain] == [SetControllerMode, SetInputTorque, SetAxisState] * 2


def test_the_position_hold_keeps_each_motor_where_its_estimate_is() -> None:
    proto = DriveProtocol((JointConfig(0, gear_ratio=9.0, direction=-1), JointConfig(1)))
    proto.axes[0].motor_pos_rad, proto.axes[1].motor_pos_rad = 0.42, -1.5
    msgs = proto.position_hold()
    assert [type(m) for m in msgs] == [SetControllerMode, SetInputPos] * 2
    assert msgs[0].control_mode == ControlMode.POSITION  # type: ignore[union-attr]
    assert [m.position_rad for m in msgs[1::2]] == [0.42, -1.5]  # type: ignore[union-attr]
    proto.axes[0].motor_pos_rad = 9.0  # the target stays where the hold began
    assert [m.position_rad for m in proto.input_pos_again()] == [0.42, -1.5]


@pytest.mark.parametrize(
    ("joint", "r", "named"),
    [(0, -1.0, "direction or gear ratio"), (1, -1.0, "direction or gear ratio"),
     (0, 9.0, "gear ratio"), (0, -9.0, "direction and gear ratio"),
     (1, 3.0, "direction or gear ratio")],
)  # fmt: skip
def test_the_likely_mismatch_is_the_one_whose_motion_was_measured(
    joint: int, r: float, named: str
) -> None:
    """The acceleration a joint whose direction * gear is r times the configured shows under
    the gravity hold, R M^-1 (R g - g), is named as that kind of error on that joint, or, where
    other hypotheses predict a motion within a few degrees of it, as every kind among them."""
    arm = arm_preset(DEFAULT_ARM_PRESET)
    q0 = np.zeros(2)
    g = arm.gravity(q0)
    rr = np.ones(2)
    rr[joint] = r
    a = rr * (np.linalg.inv(arm.mass_matrix(q0)) @ (rr * g - g))
    got, why = likely_mismatch(arm, q0, g, a)
    assert got == named
    assert why.startswith(f"{named}, joint ")
    assert str(joint + 1) in why.split(" (fit")[0].split("joint ")[1]


def test_no_motion_names_nothing() -> None:
    arm = arm_preset(DEFAULT_ARM_PRESET)
    assert likely_mismatch(arm, np.zeros(2), arm.gravity(np.zeros(2)), np.zeros(2))[0] == "unknown"


# --- against canarm-drive in real time ----------------------------------------------------


def _run(
    tmp_path: Path, host_config: Path, scenario: Path, *trajectory: str
) -> tuple[int, str, dict[str, Any], np.ndarray]:
    local = fresh_local_bus()
    bus = ["--interface", "canarm_udp", "--channel", local.group, "--port", str(local.port)]
    truth = tmp_path / "truth.csv"
    emu = subprocess.Popen(
        [sys.executable, "-m", "drive_emulator", *bus, "--mode", "realtime", "--scenario",
         str(scenario), "--once", "--idle-timeout", "120", "--record", str(truth)],
        stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=ROOT,
    )  # fmt: skip
    out = tmp_path / "run"
    try:
        play = subprocess.run(
            [sys.executable, "-c", "from host.cli.main import main; main()", "play",
             *(trajectory or ("circle",)), "--attach", "--hardware", "--mode", "realtime",
             *bus, "--host-config", str(host_config), "--duration", "2", "--out", str(out), "-q"],
            capture_output=True, text=True, cwd=ROOT, timeout=300,
        )  # fmt: skip
        emu.communicate(timeout=120)
    finally:
        if emu.poll() is None:
            emu.kill()
            emu.wait()
    with truth.open(encoding="utf-8") as f:
        rows = np.array([[float(x) for x in r] for r in list(csv.reader(f))[1:]])
    metrics = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    return play.returncode, play.stderr, metrics, rows


@pytest.mark.crossprocess
@pytest.mark.parametrize(
    ("name", "changes", "named"),
    [
        ("direction", {"direction = -1": "direction = 1"}, "direction or gear ratio"),
        ("gear", {"gear_ratio = 9.0": "gear_ratio = 1.0"}, "gear ratio"),
        (
            "all",
            {"gear_ratio = 9.0": "gear_ratio = 1.0", "direction = -1": "direction = 1",
             "zero_offset_rad = 0.3": "zero_offset_rad = 0.0"},
            "direction and gear ratio",
        ),
    ],
)  # fmt: skip
def test_a_wrong_mapping_is_stopped_at_arming(
    tmp_path: Path, name: str, changes: dict[str, str], named: str
) -> None:
    code, err, m, truth = _run(
        tmp_path, _host_toml(tmp_path, name, **changes), GEARED / "scenario.toml"
    )
    assert code == 1, err
    assert m["partial"] is True and m["cycles"] == 0
    assert m["stop_kind"] == "implausible"
    a = m["arming"]
    assert a["passed"] is False
    assert a["tripped_on"] in ("angle", "velocity")
    assert a["likely_mismatch"] == named
    assert f"likely {named}, joint " in err
    assert "arming check: joint" in err and "IDLE at once" in err
    assert (
        max(a["max_deviation_rad"]) > TOLERANCE_RAD
        or max(a["max_velocity_deviation_rad_s"]) > VELOCITY_TOLERANCE_RAD_S
    )
    # the hold never commanded beyond the configured limits
    assert abs(a["hold_nm"][0]) <= 239.9 and abs(a["hold_nm"][1]) <= 75.0
    start = truth[0, 1:3]
    # true arm: never 0.1 rad from its start (the bar), the brakes caught it once IDLE
    assert np.abs(truth[:, 1:3] - start).max() < 0.1
    assert np.abs(truth[-1, 3:5]).max() < 1e-3  # at rest at the end: drives IDLE, braked


@pytest.mark.crossprocess
def test_the_right_mapping_arms_without_a_sag(tmp_path: Path) -> None:
    """Held at its start (q = 0: horizontal, the most gravity), the true arm never moves
    more than 1 mrad: the first torque armed is the gravity hold, and the loop's first
    command agrees with it."""
    hold = tmp_path / "hold.csv"
    hold.write_text("t,q1,q2\n0,0,0\n1,0,0\n", encoding="utf-8")
    code, err, m, truth = _run(
        tmp_path, GEARED / "host.toml", GEARED / "scenario.toml", str(hold),
        "--interpolation", "linear", "--approach", "0.1",
    )  # fmt: skip
    assert m["arming"]["passed"] is True, err
    assert max(m["arming"]["max_deviation_rad"]) <= TOLERANCE_RAD
    assert max(m["arming"]["max_velocity_deviation_rad_s"]) <= VELOCITY_TOLERANCE_RAD_S
    assert np.abs(truth[:, 1:3] - truth[0, 1:3]).max() <= 1e-3


@pytest.mark.crossprocess
def test_the_right_mapping_tracks(tmp_path: Path) -> None:
    code, err, m, truth = _run(tmp_path, GEARED / "host.toml", GEARED / "scenario.toml")
    assert m["arming"]["passed"] is True, err
    assert m["stop_kind"] != "implausible"
    # a hand-written config: nothing verified its zero offsets, and the run says so
    assert "warning: the host config was not written by canarm commission" in err
    assert m["rms_joint_error_rad"] is not None and m["rms_joint_error_rad"] < 0.05
