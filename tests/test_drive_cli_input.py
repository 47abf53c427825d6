"""``canarm-drive`` and bad input: one line ``canarm-drive: error: ...``, exit 2, no traceback,
no bus left open and nothing already recorded lost.

The program runs for real (``python -m drive_emulator``); a run that gets as far as a bus is
on a random interface-local (ff11::) group and port, or on python-can's in-process virtual
bus, and never waits for a host (``--idle-timeout 0``).
"""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys
from pathlib import Path

import can
import pytest
from click.testing import CliRunner

from dbc import Codec
from drive_emulator import EmulatorCore, ScenarioError, load_scenario
from drive_emulator import cli as drive_cli
from drive_emulator.runner import EmulatorRunner, RunnerConfig

ROOT = Path(__file__).resolve().parents[1]

_rnd = random.Random()
GROUP = f"ff11::c4a2:{_rnd.randrange(0x1000, 0xFFFF):x}:{_rnd.randrange(1, 0xFFFF):x}"
PORT = _rnd.randrange(20000, 60000)
UDP = ["--interface", "udp_multicast", "--channel", GROUP, "--port", str(PORT)]
VIRTUAL = ["--interface", "virtual", "--channel", f"drive-cli-input-{os.getpid()}"]

BASE = 'base = "default"\n'


def _drive(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "drive_emulator", *args],
        capture_output=True,
        text=True,
        timeout=20,  # a NaN idle timeout would otherwise run for ever
        cwd=cwd,
        stdin=subprocess.DEVNULL,
    )


def _refused(res: subprocess.CompletedProcess[str], *words: str) -> str:
    """The one error line of a refused run (asserting it is one)."""
    assert res.returncode == 2, (res.returncode, res.stderr)
    assert "Traceback" not in res.stderr, res.stderr
    assert "not properly shut down" not in res.stderr, res.stderr
    lines = res.stderr.splitlines()
    assert len(lines) == 1, res.stderr
    (line,) = lines
    assert line.startswith("canarm-drive: error: "), line
    for word in words:
        assert word in line, (word, line)
    assert "canarm-drive: nodes" not in res.stderr  # it never started
    return line


# --- float options: NaN, inf, negative, zero -----------------------------------------------


@pytest.mark.parametrize(
    ("option", "value", "words"),
    [
        ("--idle-timeout", "nan", ("--idle-timeout", "nan", "finite")),
        ("--idle-timeout", "inf", ("--idle-timeout", "inf", "finite")),
        ("--idle-timeout", "-5", ("--idle-timeout", "-5", "range")),
        ("--host-timeout", "nan", ("--host-timeout", "nan", "finite")),
        ("--host-timeout", "-inf", ("--host-timeout", "-inf")),
        ("--host-timeout", "inf", ("--host-timeout", "inf", "finite")),
        ("--host-timeout", "-1", ("--host-timeout", "-1", "range")),
        ("--host-timeout", "0", ("--host-timeout", "0", "range")),
    ],
)
def test_bad_timeouts_are_refused(option: str, value: str, words: tuple[str, ...]) -> None:
    args = [*UDP, option, value]
    if option != "--idle-timeout":
        args += ["--idle-timeout", "0"]
    _refused(_drive(*args), *words)


def test_an_idle_timeout_of_zero_still_runs() -> None:
    """0 stays valid (host/studies/sweep_spec.py's emulator check runs with it): exit at once."""
    res = _drive(*UDP, "--idle-timeout", "0", "--host-timeout", "0.5")
    assert res.returncode == 0, res.stderr
    assert "exit (no host within 0 s)" in res.stderr


# --- seeds ------------------------------------------------------------------------------------


@pytest.mark.parametrize("value", ["-1", str(2**32), "many"])
def test_bad_seed_option_is_refused(value: str) -> None:
    _refused(_drive(*UDP, "--seed", value, "--idle-timeout", "0"), "--seed", value)


@pytest.mark.parametrize("value", ["-1", str(2**32)])
def test_bad_scenario_seed_is_refused(tmp_path: Path, value: str) -> None:
    scenario = tmp_path / "s.toml"
    scenario.write_text(f"{BASE}seed = {value}\n")
    res = _drive(*UDP, "--scenario", str(scenario), "--idle-timeout", "0")
    _refused(res, f"seed: {value} is outside the accepted range 0..4294967295")


def test_the_largest_seed_runs() -> None:
    res = _drive(*VIRTUAL, "--seed", str(2**32 - 1), "--idle-timeout", "0", "--no-bus-check")
    assert res.returncode == 0, res.stderr


# --- --parent-pid ------------------------------------------------------------------------------


@pytest.mark.parametrize("value", ["-1", "0"])
def test_non_positive_parent_pid_is_refused(value: str) -> None:
    _refused(_drive(*UDP, "--parent-pid", value, "--idle-timeout", "0"), "--parent-pid", value)


def test_a_live_process_that_is_not_the_parent_is_refused() -> None:
    grandparent = os.getppid()  # alive (it started this test run), not the program's parent
    res = _drive(*UDP, "--parent-pid", str(grandparent), "--idle-timeout", "0")
    _refused(res, f"--parent-pid {grandparent}", "not the process that started")


def test_the_real_parent_is_accepted() -> None:
    res = _drive(*VIRTUAL, "--parent-pid", str(os.getpid()), "--idle-timeout", "0")
    assert res.returncode == 0, res.stderr
    assert "exit (no host within 0 s)" in res.stderr


# --- output files ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("option", "name"),
    [("--record", "y.csv"), ("--truth-record", "y"), ("--summary", "y.json")],
)
def test_unwritable_outputs_are_refused_before_the_bus_opens(option: str, name: str) -> None:
    path = f"/proc/canarm-no-such-dir/{name}"
    res = _drive(*UDP, option, path, "--idle-timeout", "0")
    _refused(res, option, "cannot write", path, "No such file or directory")


@pytest.mark.parametrize("option", ["--record", "--truth-record", "--summary"])
def test_an_output_under_a_file_is_refused(tmp_path: Path, option: str) -> None:
    (tmp_path / "plain").write_text("keep me\n")
    path = tmp_path / "plain" / "out"
    _refused(_drive(*UDP, option, str(path), "--idle-timeout", "0"), option, "cannot write")
    assert (tmp_path / "plain").read_text() == "keep me\n"


def test_a_summary_is_never_renamed_over_a_fifo_or_device(tmp_path: Path) -> None:
    """The summary is written to a temporary name and renamed over NAME: over a device (as root,
    ``--summary /dev/null`` replaced /dev/null with a file) or a pipe that is refused. A
    FIFO of our own stands in for the device, so that a regression cannot harm the machine."""
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    res = _drive(*UDP, "--summary", str(fifo), "--idle-timeout", "0")
    _refused(res, "--summary", str(fifo), "not a regular file")
    assert fifo.is_fifo() and sorted(tmp_path.iterdir()) == [fifo]


def test_a_file_named_like_the_summary_plus_tmp_is_nobody_s_scratch(tmp_path: Path) -> None:
    summary, theirs = tmp_path / "s.json", tmp_path / "s.json.tmp"
    theirs.write_text("a user's own file\n")
    res = _drive(*UDP, "--summary", str(summary), "--idle-timeout", "0")
    assert "Traceback" not in res.stderr
    assert json.loads(summary.read_text())["reason"]  # written, by a name of its own
    assert theirs.read_text() == "a user's own file\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.json", "s.json.tmp"]


def test_two_outputs_in_one_file_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "x.csv"
    res = _drive(*UDP, "--record", str(path), "--summary", str(path), "--idle-timeout", "0")
    _refused(res, "--record and --summary name the same file")
    assert not path.exists()


def test_a_refused_run_loses_no_earlier_record(tmp_path: Path) -> None:
    """The checks probe without truncating: a record and a summary from an earlier run stay
    as they were when another option is refused, and no probe file is left."""
    record, truth, summary = tmp_path / "r.csv", tmp_path / "t.txt", tmp_path / "s.json"
    record.write_text("t,q1,q2,dq1,dq2\n0.001,1,2,3,4\n")
    truth.write_text("1000,7ff,00\n")
    summary.write_text('{"reason": "earlier"}\n')
    before = {p: p.read_text() for p in (record, truth, summary)}
    args = ["--record", str(record), "--truth-record", str(truth), "--summary", str(summary)]
    _refused(_drive(*UDP, *args, "--truth-record", "/proc/nope/t", "--idle-timeout", "0"))
    _refused(_drive(*UDP, *args, "--seed", "-1", "--idle-timeout", "0"))
    _refused(_drive(*UDP, *args, "--host-timeout", "nan", "--idle-timeout", "0"))
    assert {p: p.read_text() for p in before} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.csv", "s.json", "t.txt"]


def test_good_outputs_are_written(tmp_path: Path) -> None:
    record, truth, summary = tmp_path / "r.csv", tmp_path / "t.txt", tmp_path / "s.json"
    summary.write_text('{"reason": "earlier"}\n')  # replaced whole
    res = _drive(
        *VIRTUAL,
        *("--record", str(record), "--truth-record", str(truth), "--summary", str(summary)),
        "--idle-timeout",
        "0",
    )
    assert res.returncode == 0, res.stderr
    assert record.read_text() == "t,q1,q2,dq1,dq2\n"
    assert truth.read_text() == ""
    assert json.loads(summary.read_text())["reason"] == "no host within 0 s"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.csv", "s.json", "t.txt"]


def test_a_record_that_fails_to_open_late_shuts_the_bus(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Past the up-front checks (skipped here, as if the directory went away meanwhile) a
    record that cannot be opened is still one line, exit 2, with the bus shut down."""
    buses: list[can.BusABC] = []
    real_open_bus = drive_cli.open_bus

    def open_bus(*args: object, **kwargs: object) -> can.BusABC:
        bus = real_open_bus(*args, **kwargs)  # type: ignore[arg-type]
        buses.append(bus)
        return bus

    monkeypatch.setattr(drive_cli, "open_bus", open_bus)
    monkeypatch.setattr(drive_cli, "_check_output", lambda *a, **k: None)
    good = tmp_path / "r.csv"
    result = CliRunner().invoke(
        drive_cli.main,
        [
            *VIRTUAL,
            "--no-bus-check",
            "--record",
            str(good),
            "--truth-record",
            str(tmp_path / "gone" / "t.txt"),
            "--idle-timeout",
            "0",
        ],
    )
    assert result.exit_code == 2, result.output
    assert result.stderr.splitlines() == [
        f"canarm-drive: error: --truth-record: cannot write {tmp_path / 'gone' / 't.txt'}: "
        "No such file or directory"
    ]
    assert len(buses) == 1 and buses[0]._is_shutdown


def test_open_outputs_leaves_nothing_open_when_one_fails(tmp_path: Path) -> None:
    bus = can.Bus(interface="virtual", channel=f"drive-cli-input-runner-{os.getpid()}")
    try:
        core = EmulatorCore(load_scenario("default"), Codec(), "lockstep")
        runner = EmulatorRunner(
            bus,
            core,
            RunnerConfig(
                record_path=tmp_path / "r.csv", truth_record_path=tmp_path / "no" / "t.txt"
            ),
        )
        with pytest.raises(FileNotFoundError):
            runner.open_outputs()
        assert runner._record_file is None and core.on_feedback is None
        assert core.truth_sink is None
    finally:
        bus.shutdown()


# --- scenario values -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "words"),
    [
        (
            "[physics]\nsubstep_hz = 1e12\n",
            ("physics.substep_hz: 1e+12 is outside the accepted range 5000..1e+06 Hz",),
        ),
        ("[physics]\nsubstep_hz = inf\n", ("physics.substep_hz", "finite")),
        ("[physics]\nsubstep_hz = nan\n", ("physics.substep_hz", "NaN")),
        (
            "[physics]\nsolver_iterations = 4294967296\n",
            ("physics.solver_iterations: 4294967296 is outside the accepted range 1..1000",),
        ),
        ("[arm]\npayload_kg = inf\n", ("arm.payload_kg", "finite")),
        (
            "[arm]\npayload_kg = 1e300\n",
            ("arm.payload_kg: 1e+300 is outside the accepted range 0..10000 kg",),
        ),
        (
            "[[drive]]\nnode_id = 0\njoint = 1\n[drive.firmware]\ntorque_limit_nm = 1e30\n",
            ("drive[0].firmware.torque_limit_nm: 1e+30 is outside the accepted range",),
        ),
        ("[initial]\nq_rad = [nan, 0.0]\n", ("initial.q_rad", "finite")),
    ],
)
def test_bad_scenario_numbers_are_refused_by_the_program(
    tmp_path: Path, text: str, words: tuple[str, ...]
) -> None:
    scenario = tmp_path / "s.toml"
    scenario.write_text(BASE + text)
    _refused(_drive(*UDP, "--scenario", str(scenario), "--idle-timeout", "0"), *words)


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("seed = -1\n", "s.toml: seed: -1 is outside the accepted range 0..4294967295"),
        ("seed = 4294967296\n", "seed: 4294967296 is outside the accepted range 0..4294967295"),
        (
            "[physics]\nsubstep_hz = 1000001\n",
            "physics.substep_hz: 1000001 is outside the accepted range 5000..1e+06 Hz",
        ),
        ("[physics]\nsubstep_hz = -inf\n", "physics.substep_hz: must be a finite number"),
        ("[physics]\ngravity_m_s2 = inf\n", "physics.gravity_m_s2: must be a finite number"),
        ("[physics]\ngravity_m_s2 = nan\n", "physics.gravity_m_s2: NaN is not allowed"),
        (
            "[physics]\nsolver_iterations = 1001\n",
            "physics.solver_iterations: 1001 is outside the accepted range 1..1000",
        ),
        (
            "[physics]\nsolver_iterations = 0\n",
            "physics.solver_iterations: 0 is outside the accepted range 1..1000",
        ),
        ("[timing]\nencoder_period_s = nan\n", "timing.encoder_period_s: NaN"),
        ("[timing]\nheartbeat_period_s = inf\n", "timing.heartbeat_period_s"),
        ("[arm]\npayload_kg = nan\n", "arm.payload_kg: NaN"),
        (
            "[arm.link1]\nmass_kg = inf\nlength_m = 1\ncom_m = 0.5\ninertia_com_kgm2 = 1\n",
            "arm.link1.mass_kg: must be a finite number",
        ),
        (
            "[arm.link2]\nmass_kg = 1\nlength_m = 1\ncom_m = 0.5\ninertia_com_kgm2 = inf\n",
            "arm.link2.inertia_com_kgm2: must be a finite number",
        ),
        ("[initial]\ndq_rad_s = [0.0, -inf]\n", "initial.dq_rad_s: expected two finite"),
        (
            "[[drive]]\nnode_id = 0\njoint = 1\ngear_ratio = inf\n",
            "drive[0].gear_ratio: must be a finite number",
        ),
        (
            "[[drive]]\nnode_id = 0\njoint = 1\nencoder_offset_rad = nan\n",
            "drive[0].encoder_offset_rad: NaN",
        ),
        (
            "[[drive]]\nnode_id = 0\njoint = 1\nencoder_noise_counts_rms = inf\n",
            "drive[0].encoder_noise_counts_rms: must be a finite number",
        ),
        (
            "[[drive]]\nnode_id = 0\njoint = 1\n[drive.firmware]\npos_gain_per_s = nan\n",
            "drive[0].firmware.pos_gain_per_s: NaN",
        ),
        (
            '[[disturbance]]\nkind = "tip_force"\naxis = "x"\nfrequency_hz = inf\n',
            "disturbance[0].frequency_hz: must be a finite number",
        ),
        (
            '[[disturbance]]\nkind = "joint_torque"\njoint = 1\namplitude = -inf\n',
            "disturbance[0].amplitude: must be a finite number",
        ),
    ],
)
def test_bad_scenario_numbers_name_the_key(tmp_path: Path, text: str, fragment: str) -> None:
    scenario = tmp_path / "s.toml"
    scenario.write_text(BASE + text)
    with pytest.raises(ScenarioError) as info:
        load_scenario(str(scenario))
    assert fragment in str(info.value)
    assert "\n" not in str(info.value)


def test_inf_stays_allowed_where_the_firmware_gives_it_a_meaning(tmp_path: Path) -> None:
    assert load_scenario("ideal").drives[0].firmware.current_bandwidth_rad_s == float("inf")
    scenario = tmp_path / "s.toml"
    scenario.write_text(
        BASE + "[physics]\nsubstep_hz = 1000000\nsolver_iterations = 1000\n"
        "[[drive]]\nnode_id = 0\njoint = 1\n[drive.firmware]\ntorque_limit_nm = inf\n"
    )
    world = load_scenario(str(scenario))
    assert world.substep_hz == 1e6 and world.solver_iterations == 1000
    assert world.drives[0].firmware.torque_limit_nm == float("inf")
