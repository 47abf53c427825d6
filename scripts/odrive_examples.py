"""Run ODrive's own CAN example scripts, unmodified, against ``canarm-drive``.

The scripts are ODrive's (MIT, github odriverobotics/ODriveResources ``examples/``), never
copied into this repository: ``--resources`` names a checkout or its git directory, and each
run takes them from there into a temporary directory. Each script gets a drive emulator of
its own in real time, on a fresh interface-local canarm_udp group, and only bus settings:
``-i canarm_udp -c GROUP`` and the port through python-can's ``CAN_CONFIG``; the two scripts
that hard-code ``can.interface.Bus("can0", interface="socketcan")`` run as a copy with that
one line changed (the diff is printed). A script passes by what the script itself checks.

    python scripts/odrive_examples.py --resources /work/.mirror/odriverobotics+ODriveResources/repo
"""

from __future__ import annotations

import argparse
import difflib
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from host.drives.spawn import EmulatorProcess, LocalBusSettings, fresh_local_bus  # noqa: E402

__all__ = ["CASES", "Case", "Outcome", "example_files", "main", "run_all", "scenario_toml"]

EXAMPLES = (
    "can_simple.py",
    "can_simple_utils.py",
    "can_enumerate.py",
    "can_calibrate.py",
    "can_restore_config.py",
    "can_param_access.py",
)
HARD_CODED_BUS = 'bus = can.interface.Bus("can0", interface="socketcan")'
READY_S = 60.0
"""The longest the emulator is waited for to open its bus (a start timeout, not a speed
limit: a machine busy with other work may take long to start Python)."""
SCRIPT_TIMEOUT_S = 120.0
"""A script that has not finished by then is stopped and reported as hung."""
RUN_FOREVER_S = 5.0
"""How long a script that loops until Ctrl-C (can_simple.py) runs before it gets SIGINT."""

SCENARIO = """\
# canarm-drive's world for ODrive's example scripts: the default drives with ODrive's
# factory watchdog (off) and 10 ms encoder messages, on a light horizontal geared arm.
base = "default"
name = "foreign-clients"
description = "light horizontal arm on 9:1 geared motors, drive 0 set up for velocity control"

[physics]
gravity_m_s2 = 0.0

[timing]
encoder_period_s = 0.01
heartbeat_period_s = 0.1

[arm.link1]
mass_kg = 3.0
length_m = 0.4
com_m = 0.2
inertia_com_kgm2 = 0.04
viscous_friction_nm_s_per_rad = 0.05
coulomb_friction_nm = 0.1

[arm.link2]
mass_kg = 1.5
length_m = 0.3
com_m = 0.15
inertia_com_kgm2 = 0.01125
viscous_friction_nm_s_per_rad = 0.02
coulomb_friction_nm = 0.05

# Joint 1 with link 2 braked: 0.63 kg m^2 at the joint, 0.0077 at the motor. vel_gain 0.4
# N m s/rad gives a 52 rad/s velocity loop there.
[[drive]]
node_id = {node0}
joint = 1
gear_ratio = 9.0
brake_torque_nm = 20.0

[drive.firmware]
torque_constant_nm_per_a = 0.1
current_limit_a = 30.0
torque_limit_nm = 3.0
vel_limit_rad_s = 100.0
pos_min_rad = -inf
pos_max_rad = inf
enable_watchdog = false
control_mode = 2                      # can_simple.py: "already configured for velocity control"
input_mode = 1
vel_gain_nm_s_per_rad = 0.4
vel_integrator_gain_nm_per_rad = 4.0
vel_ramp_rate_rad_s2 = 62.83185307179586   # 10 turn/s^2, ODrive's default since 0.6.8
input_filter_bandwidth_rad_s = 20.0        # ODrive's default since 0.6.8
motor_calibration_duration_s = 2.0
encoder_offset_calibration_duration_s = 3.0

[[drive]]
node_id = {node1}
joint = 2
gear_ratio = 9.0
brake_torque_nm = 10.0

[drive.firmware]
torque_constant_nm_per_a = 0.05
current_limit_a = 30.0
torque_limit_nm = 1.5
vel_limit_rad_s = 100.0
pos_min_rad = -inf
pos_max_rad = inf
enable_watchdog = false
"""

RESTORE_CONFIG = {
    "axis0.controller.config.vel_limit": 12.5,
    "axis0.controller.config.pos_gain": 15.0,
    "axis0.controller.config.vel_gain": 2.25,
    "axis0.controller.config.input_mode": 2,
    "axis0.config.enable_watchdog": False,
    "axis0.config.can.heartbeat_msg_rate_ms": 50,
}
"""What can_restore_config.py writes, reads back and saves (one value of each type)."""


def scenario_toml(node0: int = 0, node1: int = 1) -> str:
    """The scenario with these node IDs (63 = 0x3F: unaddressed)."""
    return SCENARIO.format(node0=node0, node1=node1)


@dataclass(frozen=True, slots=True)
class Case:
    """One run of one script: its arguments (after the bus's), stdin, and how it is judged."""

    name: str
    script: str
    args: tuple[str, ...] = ()
    node1: int = 1
    bus_args: bool = True
    """``-i/-c/-b`` on its command line, else the hard-coded bus line is changed."""
    forever: bool = False
    judge: Callable[[int, str, Path], tuple[bool, str]] = field(
        default=lambda rc, out, d: (rc == 0, "")
    )


@dataclass(frozen=True, slots=True)
class Outcome:
    name: str
    command: str
    returncode: int | None
    passed: bool
    verdict: str
    output: str
    diff: str
    emulator_nodes_at_exit: list[int]
    ignored: list[dict[str, object]]
    malformed_frames: int


def _judge_simple(rc: int, out: str, _: Path) -> tuple[bool, str]:
    vels = [float(v) for v in re.findall(r"vel: (-?[\d.]+) \[turns/s\]", out)]
    if not vels:
        return False, "no encoder feedback printed: it never saw CLOSED_LOOP_CONTROL"
    peak = max(abs(v) for v in vels)
    return True, (
        f"entered CLOSED_LOOP_CONTROL, {len(vels)} feedback lines, "
        f"peak |vel| {peak:.3f} turn/s (its setpoint: a 1 turn/s sine)"
    )


def _judge_enumerate(expect: str) -> Callable[[int, str, Path], tuple[bool, str]]:
    def judge(rc: int, out: str, _: Path) -> tuple[bool, str]:
        found = re.findall(r"Discovered ODrive ([0-9A-F]{12}) \(([^)]*)\)", out)
        summary = re.search(r"Scan complete\. Discovered (\d+) ODrives", out)
        ok = rc == 0 and summary is not None and expect in out
        return ok, f"{summary.group(0) if summary else 'no scan result'}: {found}"

    return judge


def _judge_calibrate(rc: int, out: str, work: Path) -> tuple[bool, str]:
    saved = sorted(p.name for p in (work / "config").glob("*.json"))
    ok = rc == 0 and "Calibration successful!" in out and len(saved) == 1
    return (
        ok,
        f"'Calibration successful!' {'printed' if 'successful' in out else 'missing'}; saved {saved}",
    )


def _judge_restore(rc: int, out: str, work: Path) -> tuple[bool, str]:
    files = list((work / "config").glob("*.json"))
    saved = json.loads(files[0].read_text())["config"] if len(files) == 1 else {}
    kept = {k: saved.get(k) for k in RESTORE_CONFIG}
    ok = rc == 0 and kept == RESTORE_CONFIG
    return ok, f"every write read back equal (its own check); saved configuration holds {kept}"


def _judge_param_access(rc: int, out: str, _: Path) -> tuple[bool, str]:
    got = re.findall(r"received: (.*)", out)
    ok = rc == 0 and len(got) == 2 and abs(float(got[0]) - 1.234) < 1e-6
    last = out.strip().splitlines()[-1:] or [""]
    return ok, f"received {got}" if ok else f"exit {rc}: {last[0]}"


CASES = (
    Case("can_simple.py", "can_simple.py", bus_args=False, forever=True, judge=_judge_simple),
    Case(
        "can_enumerate.py",
        "can_enumerate.py",
        judge=_judge_enumerate("Scan complete. Discovered 2 ODrives."),
    ),
    Case(
        "can_enumerate.py, drive 1 unaddressed",
        "can_enumerate.py",
        node1=63,
        judge=_judge_enumerate("Assigning node ID 1 to "),
    ),
    Case(
        "can_calibrate.py",
        "can_calibrate.py",
        ("--node-id", "0", "--save-config"),
        judge=_judge_calibrate,
    ),  # fmt: skip
    Case(
        "can_restore_config.py",
        "can_restore_config.py",
        (
            "--node-id",
            "0",
            "--endpoints-json",
            "flat_endpoints.json",
            "--config",
            "restore.json",
            "--save-config",
        ),
        judge=_judge_restore,
    ),  # fmt: skip
    Case("can_param_access.py", "can_param_access.py", bus_args=False, judge=_judge_param_access),
)


def example_files(resources: Path) -> tuple[dict[str, str], str]:
    """ODrive's example scripts from a checkout (or its examples/ folder) or a git
    directory, and where they came from (the commit, for a git directory)."""
    for folder in (resources / "examples", resources):
        if all((folder / name).is_file() for name in EXAMPLES):
            return {n: (folder / n).read_text(encoding="utf-8") for n in EXAMPLES}, str(folder)
    git = ["git", "--git-dir", str(resources)]
    try:
        commit = subprocess.run(
            [*git, "rev-parse", "HEAD"], capture_output=True, text=True, check=True
        ).stdout.strip()
        files = {
            n: subprocess.run(
                [*git, "show", f"{commit}:examples/{n}"], capture_output=True, text=True, check=True
            ).stdout
            for n in EXAMPLES
        }
    except (OSError, subprocess.CalledProcessError) as exc:
        raise SystemExit(
            f"odrive_examples: error: --resources {resources}: not an ODriveResources checkout "
            f"or git directory with examples/ ({exc})"
        ) from None
    return files, f"{resources} @ {commit}"


def _wait_ready(emu: EmulatorProcess) -> None:
    deadline = time.monotonic() + READY_S
    while time.monotonic() < deadline:
        if " on canarm_udp group " in emu.log_path.read_text(errors="replace"):
            return
        if not emu.alive():
            break
        time.sleep(0.05)
    raise RuntimeError(f"canarm-drive did not open its bus: {emu.log_tail()}")


def _changed_bus(source: str, bus: LocalBusSettings, name: str) -> tuple[str, str]:
    line = f'bus = can.interface.Bus("{bus.group}", interface="canarm_udp", port={bus.port})'
    if source.count(HARD_CODED_BUS) != 1:
        raise RuntimeError(f"{name}: the line {HARD_CODED_BUS!r} is not there exactly once")
    changed = source.replace(HARD_CODED_BUS, line)
    diff = difflib.unified_diff(
        source.splitlines(keepends=True),
        changed.splitlines(keepends=True),
        f"a/examples/{name}",
        f"b/examples/{name}",
        n=0,
    )
    return changed, "".join(diff)


def _run(cmd: list[str], cwd: Path, env: dict[str, str], forever: bool) -> tuple[int | None, str]:
    with open(cwd / "script.out", "wb") as out:
        proc = subprocess.Popen(
            cmd, cwd=cwd, env=env, stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT
        )
        try:
            if forever:
                try:
                    proc.wait(RUN_FOREVER_S)
                except subprocess.TimeoutExpired:
                    proc.send_signal(signal.SIGINT)
            proc.wait(SCRIPT_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            return None, (cwd / "script.out").read_text(errors="replace") + "\n[hung: killed]"
    return proc.returncode, (cwd / "script.out").read_text(errors="replace")


def run_case(case: Case, files: dict[str, str], work: Path) -> Outcome:
    """Run ``case`` in ``work`` (a fresh directory) with an emulator of its own."""
    bus = fresh_local_bus()
    (work / "scenario.toml").write_text(scenario_toml(node1=case.node1))
    (work / "restore.json").write_text(json.dumps(RESTORE_CONFIG))
    for name, text in files.items():
        (work / name).write_text(text, encoding="utf-8")
    py = sys.executable
    # This tree's canarm: the emulator, and the canarm_udp plugin the scripts open.
    emu_env = {**os.environ, "PYTHONPATH": str(ROOT)}
    subprocess.run(
        [py, "-m", "drive_emulator", "-s", "scenario.toml", "--write-endpoints",
         "flat_endpoints.json"], cwd=work, env=emu_env, check=True, capture_output=True,
    )  # fmt: skip
    emu_args = [
        "-s", str(work / "scenario.toml"), "--mode", "realtime",
        "-i", "canarm_udp", "-c", bus.group, "--port", str(bus.port),
        "--idle-timeout", str(SCRIPT_TIMEOUT_S),
        "--config-dir", str(work / "config"), "--summary", str(work / "emulator.json"),
    ]  # fmt: skip
    diff = ""
    script = work / case.script
    if case.bus_args:
        args = ["-i", "canarm_udp", "-c", bus.group, *case.args]
    else:
        changed, diff = _changed_bus(files[case.script], bus, case.script)
        script = work / f"changed_{case.script}"
        script.write_text(changed, encoding="utf-8")
        args = list(case.args)
    env = {**emu_env, "CAN_CONFIG": json.dumps({"port": bus.port}), "PYTHONUNBUFFERED": "1"}
    cmd = [py, script.name, *args]
    with EmulatorProcess(emu_args, work / "emulator.log") as emu:
        _wait_ready(emu)
        rc, out = _run(cmd, work, env, case.forever)
        emu.stop()
    passed, verdict = case.judge(rc if rc is not None else -9, out, work)
    summary = json.loads((work / "emulator.json").read_text())
    shown = " ".join([f"CAN_CONFIG='{env['CAN_CONFIG']}' python", script.name, *args])
    return Outcome(
        name=case.name,
        command=shown,
        returncode=rc,
        passed=passed and rc is not None,
        verdict=verdict,
        output=out,
        diff=diff,
        emulator_nodes_at_exit=summary["nodes"],
        ignored=summary["ignored"],
        malformed_frames=summary["stats"]["malformed_frames"],
    )


def run_all(resources: Path, only: list[str] | None = None) -> tuple[list[Outcome], str]:
    files, origin = example_files(resources)
    outcomes = []
    with tempfile.TemporaryDirectory(prefix="odrive-examples-") as tmp:
        for k, case in enumerate(CASES):
            if only and case.script not in only:
                continue
            work = Path(tmp) / f"{k}"
            work.mkdir()
            outcomes.append(run_case(case, files, work))
    return outcomes, origin


def _report(outcome: Outcome) -> str:
    lines = [f"== {outcome.name}: {'PASS' if outcome.passed else 'FAIL'}"]
    lines.append(f"   command: {outcome.command}")
    if outcome.diff:
        lines += ["   bus line changed:", *("     " + d for d in outcome.diff.splitlines())]
    lines.append(f"   exit code: {outcome.returncode}; {outcome.verdict}")
    lines.append(
        f"   emulator: nodes at exit {outcome.emulator_nodes_at_exit}, "
        f"malformed {outcome.malformed_frames}, ignored {outcome.ignored or 'none'}"
    )
    out = outcome.output.strip().splitlines()
    shown = out if len(out) <= 12 else [*out[:6], f"... ({len(out) - 10} lines)", *out[-4:]]
    lines += ["   output:", *("     | " + line for line in shown)]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--resources",
        type=Path,
        required=True,
        help="ODriveResources checkout, its examples/ folder, or its git dir",
    )
    parser.add_argument("--only", action="append", help="run only this script (repeatable)")
    parser.add_argument("--json", type=Path, help="write the outcomes to this JSON file")
    args = parser.parse_args(argv)  # fmt: skip
    # EmulatorProcess starts `python -m drive_emulator`: this tree's, from anywhere.
    os.environ["PYTHONPATH"] = os.pathsep.join(
        filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])
    )
    outcomes, origin = run_all(args.resources, args.only)
    print(f"ODrive's examples from {origin}")
    for outcome in outcomes:
        print(_report(outcome), flush=True)
    if args.json is not None:
        args.json.write_text(json.dumps([asdict(o) for o in outcomes], indent=2) + "\n")
    return 0 if all(o.passed for o in outcomes) else 1


if __name__ == "__main__":
    sys.exit(main())
