"""Your own arm: the host config's arm tables, the built-in paths scaled to the arm's reach,
scenario drives merged over a base's, the factory-limit warning, and torque limiting counted
by the drives and reported (issue 15). The end-to-end runs of the example arm
(docs/examples/small_arm) start processes and are marked ``crossprocess``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from dbc import Codec, SetAxisState, SetControllerMode, SetInputTorque, SimStep
from drive_emulator import EmulatorCore, load_scenario
from drive_emulator.core import TimeMode
from drive_emulator.records import DisarmEvent
from drive_emulator.scenario import ScenarioError
from firmware_model import AxisError, AxisState
from host.arm.model import ROD, arm_preset
from host.arm.trajectories import load_trajectory
from host.arm.trajectories.cartesian import CirclePath
from host.cli.summary import limited_text
from host.config import load_host_config
from host.drives.client import ClientStats
from host.errors import ConfigError
from host.run.loop import RunRecord, RunSettings
from host.run.summary import run_metrics

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "docs" / "examples" / "small_arm"
CODEC = Codec()


def _host(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "host.toml"
    path.write_text(text)
    return path


# --- the host's arm ---------------------------------------------------------------------


def test_the_example_host_config_is_the_small_arm() -> None:
    config = load_host_config(EXAMPLE / "host.toml")
    arm = config.arm
    assert (arm.l1_m, arm.l2_m, arm.m1_kg, arm.m2_kg) == (0.4, 0.3, 3.0, 1.5)
    assert (arm.lc1_m, arm.lc2_m, arm.ic1_kgm2, arm.ic2_kgm2) == (0.2, 0.15, 0.04, 0.01125)
    assert (arm.fv1_nm_s_per_rad, arm.fc2_nm) == (0.05, 0.05)
    assert [(j.gear_ratio, j.direction) for j in config.joints] == [(9.0, 1), (9.0, -1)]
    # gravity coefficients from the links: (m1 lc1 + m2 l1) g and m2 lc2 g
    g1, g2 = arm.gravity_coefficients_nm
    assert g1 == pytest.approx((3.0 * 0.2 + 1.5 * 0.4) * 9.81)
    assert g2 == pytest.approx(1.5 * 0.15 * 9.81)


def test_the_host_and_the_scenario_describe_the_same_arm() -> None:
    """The example pair agrees link by link (the host's own parsing, the same keys)."""
    arm = load_host_config(EXAMPLE / "host.toml").arm
    world = load_scenario(str(EXAMPLE / "scenario.toml"))
    for n, link in ((1, world.arm.link1), (2, world.arm.link2)):
        assert getattr(arm, f"m{n}_kg") == link.mass_kg
        assert getattr(arm, f"l{n}_m") == link.length_m
        assert getattr(arm, f"lc{n}_m") == link.com_m
        assert getattr(arm, f"ic{n}_kgm2") == link.inertia_com_kgm2
        assert getattr(arm, f"fv{n}_nm_s_per_rad") == link.viscous_friction_nm_s_per_rad
        assert getattr(arm, f"fc{n}_nm") == link.coulomb_friction_nm
    joints = load_host_config(EXAMPLE / "host.toml").joints
    assert [(d.gear_ratio, d.direction) for d in world.drives] == [
        (j.gear_ratio, j.direction) for j in joints
    ]


def test_a_preset_is_a_starting_point_the_tables_override(tmp_path: Path) -> None:
    path = _host(tmp_path, 'arm_preset = "pm"\n[arm]\npayload_kg = 0.5\n[arm.link2]\nmass_kg = 4\n')
    config = load_host_config(path)
    assert config.arm == dataclasses.replace(arm_preset("pm"), m2_kg=4.0, payload_kg=0.5)
    assert config.arm_preset == "pm"
    assert load_host_config(_host(tmp_path, "payload_kg = 0.5\n")).arm == ROD.with_payload(0.5)
    assert load_host_config(_host(tmp_path, "[arm]\n")).arm == ROD


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("[arm.link1]\nmass = 3\n", "arm.link1: unknown key 'mass'"),
        ("[arm]\nlink3 = {}\n", "arm: unknown key 'link3'"),
        ("[arm.link1]\nlength_m = 0\n", "arm.link1.length_m: expected a positive number"),
        ("[arm.link1]\nmass_kg = -1\n", "arm.link1.mass_kg: expected a positive number"),
        ("[arm.link2]\ninertia_com_kgm2 = nan\n", "arm.link2.inertia_com_kgm2"),
        ("[arm.link2]\ncom_m = true\n", "arm.link2.com_m: expected a non-negative number"),
        ("[arm.link1]\nlength_m = 0.4\n", "com_m = 0.5 m lies beyond the link's length_m"),
        ("payload_kg = 1\n[arm]\npayload_kg = 1\n", "payload_kg is given twice"),
        ("arm = 3\n", "'arm' must be a table"),
    ],
)
def test_a_bad_arm_table_is_one_error_naming_the_key(
    tmp_path: Path, text: str, fragment: str
) -> None:
    with pytest.raises(ConfigError, match=None) as info:
        load_host_config(_host(tmp_path, text))
    assert fragment in str(info.value), str(info.value)


def test_built_in_paths_scale_with_the_reach_and_stay_put_on_the_papers_arm() -> None:
    t = np.linspace(0.0, 4.0, 401)
    paper = load_trajectory("circle", ROD).sample(t)
    assert np.array_equal(paper.p, load_trajectory("circle", ROD).sample(t).p)
    p, _, _ = CirclePath().cartesian(t)
    assert np.allclose(paper.p, p, atol=1e-9)  # the paper's circle, as before
    small = load_host_config(EXAMPLE / "host.toml").arm
    ref = load_trajectory("circle", small).sample(t)
    s = 0.7 / 2.0
    centre = ref.p.mean(axis=0)
    radius = np.hypot(*(ref.p - np.array([1.2 * s, 0.3 * s])).T)
    assert np.allclose(radius, 0.3 * s, atol=1e-9) and np.allclose(centre, [0.42, 0.105], atol=1e-3)
    for name in ("figure8", "weld"):
        assert np.isfinite(load_trajectory(name, small).sample(t).q).all()  # reachable


# --- scenario drives over a base -----------------------------------------------------------


def _scenario(tmp_path: Path, text: str, name: str = "s.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_a_drive_on_a_base_keeps_what_it_does_not_set(tmp_path: Path) -> None:
    path = _scenario(
        tmp_path,
        'base = "default"\n[[drive]]\nnode_id = 0\njoint = 1\ngear_ratio = 9.0\n'
        "[drive.firmware]\ntorque_limit_nm = 20.0\n",
    )
    world = load_scenario(str(path))
    base = load_scenario("default")
    d0 = world.drives[0]
    assert d0.gear_ratio == 9.0 and d0.firmware.torque_limit_nm == 20.0
    assert d0.firmware == dataclasses.replace(base.drives[0].firmware, torque_limit_nm=20.0)
    assert d0.brake_torque_nm == base.drives[0].brake_torque_nm
    assert world.drives[1] == base.drives[1]  # the base's second drive stays
    assert world.warnings == ()


def test_a_drive_beyond_the_bases_and_a_standalone_scenario_are_warned(tmp_path: Path) -> None:
    limits = (
        "vel_limit_rad_s = 20.0\nenable_torque_mode_vel_limit = false\ncurrent_limit_a = 30.0\n"
    )
    one = _standalone().split("[[drive]]\nnode_id = 1")[0] + "[drive.firmware]\n" + limits
    _scenario(tmp_path, one, "one.toml")
    assert load_scenario(str(tmp_path / "one.toml")).warnings == ()
    two = 'base = "one.toml"\n' + "[[drive]]\nnode_id = 0\njoint = 1\n"
    two += "[[drive]]\nnode_id = 1\njoint = 2\n"
    world = load_scenario(str(_scenario(tmp_path, two, "two.toml")))
    assert len(world.drives) == 2 and world.drives[0].firmware.current_limit_a == 30.0
    (line,) = world.warnings
    assert "drive[1] (node 1) vel_limit_rad_s = 12.57 rad/s (2 turn/s)" in line
    assert "enable_torque_mode_vel_limit = true" in line and "drive[0]" not in line
    alone = _scenario(tmp_path, _standalone(), "alone.toml")
    (line,) = load_scenario(str(alone)).warnings
    assert "\n" not in line and line.startswith(f"{alone}: [drive.firmware] left at ODrive's")
    assert "drive[0] (node 0) vel_limit_rad_s" in line and "current_limit_a = 10 A" in line
    assert "drive[1] (node 1) enable_torque_mode_vel_limit" in line  # its vel limit is set
    for builtin in ("ideal", "default", "case1", "case2"):
        assert load_scenario(builtin).warnings == ()


def _standalone() -> str:
    return (
        "[arm.link1]\nmass_kg = 3.0\nlength_m = 0.4\ncom_m = 0.2\ninertia_com_kgm2 = 0.04\n"
        "[arm.link2]\nmass_kg = 1.5\nlength_m = 0.3\ncom_m = 0.15\ninertia_com_kgm2 = 0.01\n"
        "[[drive]]\nnode_id = 0\njoint = 1\n"
        "[[drive]]\nnode_id = 1\njoint = 2\n[drive.firmware]\nvel_limit_rad_s = 50.0\n"
    )


def test_a_third_drive_on_the_same_joint_is_still_refused(tmp_path: Path) -> None:
    """Merging keeps the checks: a drive beyond the base's two moves joint 2 again."""
    text = 'base = "default"\n' + "[[drive]]\nnode_id = 0\njoint = 1\n"
    text += "[[drive]]\nnode_id = 1\njoint = 2\n[[drive]]\nnode_id = 2\njoint = 2\n"
    with pytest.raises(ScenarioError, match="two drives move the same joint"):
        load_scenario(str(_scenario(tmp_path, text)))


# --- torque limiting, counted and reported ------------------------------------------------


def _armed_core(scenario: str = "default") -> EmulatorCore:
    core = EmulatorCore(load_scenario(scenario), CODEC, TimeMode.LOCKSTEP, compiled=False)
    for node in core.node_ids:
        core.handle(CODEC.encode(SetControllerMode(node, 1, 1)))  # torque, passthrough
        core.handle(CODEC.encode(SetAxisState(node, AxisState.CLOSED_LOOP_CONTROL)))
    return core


def test_ten_times_the_drives_torque_is_clamped_counted_and_never_starves_the_watchdog() -> None:
    """The issue's run: a controller asking for 10x the drive's torque. Lockstep, 300 steps
    of 1 ms, three times the 0.1 s watchdog: both axes stay armed at their limits."""
    core = _armed_core()
    limits = [core.axis(n).config.effective_torque_limit_nm for n in core.node_ids]
    for k in range(1, 301):
        sign = 1.0 if k % 2 else -1.0  # bang-bang: the arm stays near where it started
        for node, limit in zip(core.node_ids, limits, strict=True):
            core.handle(CODEC.encode(SetInputTorque(node, sign * 10.0 * limit * 1.001)))
        core.handle(CODEC.encode(SimStep(k, 1000, 2, 0)))
    assert core.last_step == 300
    assert all(core.axis(n).armed for n in core.node_ids) and core.disarms == []
    counts = core.drive_limits()
    for node in ("0", "1"):
        c = counts[node]
        assert c["torque_limited_cycles"] == c["torque_limit_cycles"] == 300
        assert c["absurd_commands"] == c["over_limit_commands"] == 300
        assert c["rejected_commands"] == 0


def test_the_torque_mode_velocity_limiter_is_counted_as_such() -> None:
    world = load_scenario("default")
    drives = tuple(
        dataclasses.replace(
            d,
            firmware=dataclasses.replace(
                d.firmware, enable_torque_mode_vel_limit=True, vel_limit_rad_s=2.0
            ),
        )
        for d in world.drives
    )
    world = dataclasses.replace(world, drives=drives)
    core = EmulatorCore(world, CODEC, TimeMode.LOCKSTEP, compiled=False)
    for node in core.node_ids:
        core.handle(CODEC.encode(SetControllerMode(node, 1, 1)))
        core.handle(CODEC.encode(SetAxisState(node, AxisState.CLOSED_LOOP_CONTROL)))
    for k in range(1, 51):
        for node in core.node_ids:  # the limiter caps both at vel_gain*(2 rad/s - vel)
            core.handle(CODEC.encode(SetInputTorque(node, 200.0 if node == 0 else 60.0)))
        core.handle(CODEC.encode(SimStep(k, 1000, 2, 0)))
    assert all(core.axis(n).armed for n in core.node_ids)
    for c in core.drive_limits().values():
        assert c["vel_limiter_cycles"] == c["torque_limited_cycles"] == 50


def test_a_watchdog_starved_by_refusals_says_so() -> None:
    event = DisarmEvent(0, 1000, int(AxisError.WATCHDOG_TIMER_EXPIRED), refused_commands=7)
    assert event.reason == "WATCHDOG_TIMER_EXPIRED after 7 refused command(s)"
    assert DisarmEvent(0, 1000, int(AxisError.WATCHDOG_TIMER_EXPIRED)).reason == (
        "WATCHDOG_TIMER_EXPIRED"
    )
    core = _armed_core()
    for k in range(1, 121):
        core.handle(CODEC.encode(SetInputTorque(0, math.nan)))
        core.handle(CODEC.encode(SetInputTorque(1, 0.0)))
        core.handle(CODEC.encode(SimStep(k, 1000, 2, 0)))
    (event,) = core.disarms
    assert event.node_id == 0 and event.reason.startswith("WATCHDOG_TIMER_EXPIRED after ")


def test_the_summary_row_names_the_causes() -> None:
    metrics = {
        "drive_limits": {
            "0": {"torque_limited_cycles": 12, "torque_limit_cycles": 10, "vel_limiter_cycles": 2},
            "1": {"torque_limited_cycles": 0},
        }
    }
    assert limited_text(metrics) == ("node 0: 12 (velocity limiter 2, torque limit 10), node 1: 0")
    hardware = {"drive_limits": None, "drive_limits_source": "real drives: CANSimple ..."}
    assert limited_text(hardware) == "n/a (real drives)"


# --- end to end (processes) -----------------------------------------------------------------

CANARM = [sys.executable, "-c", "from host.program import entry; entry()"]


def _forward_kinematics(q: np.ndarray, l1: float, l2: float) -> np.ndarray:
    """Tip position of a planar 2-link arm, written here independently of host.arm."""
    q1, q2 = q[:, 0], q[:, 1]
    x = l1 * np.cos(q1) + l2 * np.cos(q1 + q2)
    y = l1 * np.sin(q1) + l2 * np.sin(q1 + q2)
    return np.stack([x, y], axis=1)


@pytest.mark.crossprocess
def test_the_example_arm_tracks_a_circle_within_a_millimetre(tmp_path: Path) -> None:
    out = tmp_path / "run"
    res = subprocess.run(
        [
            *CANARM,
            "play",
            "circle",
            *("--controller", "ctpd", "--preset", "tuned"),
            *("--scenario", str(EXAMPLE / "scenario.toml")),
            *("--host-config", str(EXAMPLE / "host.toml")),
            *("--duration", "4", "--out", str(out), "--quiet"),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert res.returncode == 0, res.stderr
    trace = np.genfromtxt(out / "trace.csv", delimiter=",", names=True)
    q_ref = np.stack([trace["q1_ref"], trace["q2_ref"]], axis=1)
    q = np.stack([trace["q1"], trace["q2"]], axis=1)
    error = np.linalg.norm(
        _forward_kinematics(q, 0.4, 0.3) - _forward_kinematics(q_ref, 0.4, 0.3), axis=1
    )
    rms = float(np.sqrt(np.mean(error**2)))
    assert len(trace) == 4000 and rms < 1e-3, rms
    # the reference is the scaled circle: centre (0.42, 0.105) m, radius 0.105 m
    radius = np.hypot(*(_forward_kinematics(q_ref, 0.4, 0.3) - [0.42, 0.105]).T)
    assert np.allclose(radius, 0.105, atol=1e-9)
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["rms_cartesian_error_m"] == pytest.approx(rms, rel=1e-6)
    assert metrics["drive_limits_source"] == "emulator"
    assert metrics["torque_limited_cycles"] == {"0": 0, "1": 0}
    assert metrics["emulator_warnings"] == [] and metrics["stop_reason"] == ""


@pytest.mark.crossprocess
def test_ten_times_the_torque_in_play_is_reported_not_a_watchdog(tmp_path: Path) -> None:
    plugin = tmp_path / "greedy.py"
    plugin.write_text(
        "import numpy as np\n\n\n"
        "class Greedy:\n"
        "    def __init__(self, model):\n"
        "        self.k = 0\n\n"
        "    def reset(self):\n"
        "        self.k = 0\n\n"
        "    def step(self, ref, meas, dt):\n"
        "        self.k += 1\n"
        "        s = 1.0 if self.k % 2 else -1.0\n"
        "        return np.array([2500.0 * s, 800.0 * s])\n"
    )
    out = tmp_path / "run"
    res = subprocess.run(
        [
            *CANARM,
            "play",
            *("--controller", f"{plugin}:Greedy", "--duration", "0.3", "--out", str(out)),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert res.returncode == 0, res.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["cycles"] == 300 and metrics["stop_reason"] == ""
    for node in ("0", "1"):
        c = metrics["drive_limits"][node]
        assert c["torque_limited_cycles"] >= 299 and c["absurd_commands"] == 300, c
    assert "torque-limited cycles" in res.stdout and "node 0: 3" in res.stdout


@pytest.mark.crossprocess
def test_the_emulator_warns_of_factory_limits_at_load(tmp_path: Path) -> None:
    scenario = _scenario(tmp_path, _standalone(), "alone.toml")
    summary = tmp_path / "emulator.json"
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "drive_emulator",
            *("--scenario", str(scenario), "--summary", str(summary)),
            *("--interface", "virtual", "--channel", f"your-arm-{tmp_path.name}"),
            *("--idle-timeout", "0"),
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
        stdin=subprocess.DEVNULL,
    )
    assert res.returncode == 0, res.stderr
    warnings = [line for line in res.stderr.splitlines() if "warning" in line]
    assert len(warnings) == 1 and warnings[0].startswith("canarm-drive: warning: ")
    assert "vel_limit_rad_s" in warnings[0]
    data = json.loads(summary.read_text())
    assert data["warnings"] == [warnings[0].removeprefix("canarm-drive: warning: ")]
    assert set(data["drive_limits"]) == {"0", "1"}


def test_the_docs_host_config_examples_load(tmp_path: Path) -> None:
    """docs/host-config.md's small-arm block is the example file's arm and joints."""
    text = (ROOT / "docs" / "host-config.md").read_text()
    blocks = [b.split("```", 1)[0] for b in text.split("```toml\n")[1:]]
    configs = [load_host_config(_host(tmp_path, block)) for block in blocks]
    assert configs[0] == load_host_config(EXAMPLE / "host.toml")
    assert configs[1].arm == ROD.with_payload(0.5)


@pytest.mark.crossprocess
def test_play_shows_the_emulators_load_warning(tmp_path: Path) -> None:
    scenario = _scenario(tmp_path, _standalone(), "alone.toml")
    out = tmp_path / "run"
    res = subprocess.run(
        [*CANARM, "play", "--scenario", str(scenario), "--duration", "0.05", "--out", str(out)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert res.returncode == 0, res.stderr
    (warning,) = json.loads((out / "metrics.json").read_text())["emulator_warnings"]
    assert "vel_limit_rad_s" in warning
    assert f"emulator warning: {warning}" in res.stdout.splitlines()  # one line, unwrapped


def test_the_compiled_substeps_count_the_same_limits() -> None:
    """The count reads the state a period leaves, so the compiled kernel's periods count
    exactly as the Python loop's."""
    counts = []
    for compiled in (False, True):
        core = EmulatorCore(load_scenario("default"), CODEC, TimeMode.LOCKSTEP, compiled=compiled)
        for node in core.node_ids:
            core.handle(CODEC.encode(SetControllerMode(node, 1, 1)))
            core.handle(CODEC.encode(SetAxisState(node, AxisState.CLOSED_LOOP_CONTROL)))
        for k in range(1, 201):
            asked = (300.0 if k % 40 < 20 else -100.0, 20.0 if k % 3 else 90.0)
            for node, torque in zip(core.node_ids, asked, strict=True):
                core.handle(CODEC.encode(SetInputTorque(node, torque)))
            core.handle(CODEC.encode(SimStep(k, 1000, 2, 0)))
        counts.append(core.drive_limits())
        assert core.compiled == compiled or pytest.importorskip("numba") is None
    assert counts[0] == counts[1]
    assert counts[0]["0"]["torque_limit_cycles"] == 100  # 300 N.m asked of a 240 N.m drive
    assert counts[0]["1"]["torque_limit_cycles"] == 66  # 90 N.m of 75, every third step


def _metrics(
    emulator: dict[str, object] | None, stop: tuple[str, str], source: str
) -> dict[str, Any]:
    rec = RunRecord.empty(0)
    if stop[0]:
        rec.stop(*stop)
    rec.emulator = emulator
    settings = RunSettings(duration_s=0.01)
    return run_metrics(
        rec,
        ROD,
        controller="ctpd",
        preset="tuned",
        trajectory="circle",
        scenario="default",
        mode="lockstep",
        settings=settings,
        stats=ClientStats(),
        model_error=0.0,
        wall_total_s=0.0,
        truth_source=source,
    )


def test_the_stop_reason_quotes_the_emulators_cause_when_it_says_more() -> None:
    heartbeat = "drive fault at t = 0.100 s: node 0: state IDLE, errors WATCHDOG_TIMER_EXPIRED"
    starved = "WATCHDOG_TIMER_EXPIRED after 97 refused command(s)"
    emulator = {
        "disarms": [{"node": 0, "t_s": 0.1, "errors": 0x800000, "reason": starved}],
        "drive_limits": {"0": {"torque_limited_cycles": 0}},
    }
    m = _metrics(emulator, ("drive-fault", heartbeat), "simulation")
    assert m["stop_reason"] == f"{heartbeat} (the emulator: node 0: {starved})"
    assert m["torque_limited_cycles"] == {"0": 0} and m["drive_limits_source"] == "emulator"
    plain = {"disarms": [{"node": 0, "t_s": 0.1, "errors": 1, "reason": "WATCHDOG_TIMER_EXPIRED"}]}
    assert _metrics(plain, ("drive-fault", heartbeat), "simulation")["stop_reason"] == heartbeat


def test_real_drives_report_no_limit_counts_and_say_so() -> None:
    m = _metrics(None, ("", ""), "encoder")
    assert m["drive_limits"] is None and m["torque_limited_cycles"] is None
    assert m["drive_limits_source"].startswith("real drives: CANSimple carries no limit counters")
    assert _metrics(None, ("", ""), "simulation")["drive_limits_source"].startswith("an attached")
