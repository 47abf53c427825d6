"""scripts/test-vcan's verdict on what came back from the VM (runs/vcan/).

Usage: vcan_report.py OUT APT_SECONDS VM_SECONDS. Reads the guest's JUnit reports (every test
must have passed; the only skip allowed is the real-time test's own measured "too slow for
real time"), prints the timings and the run figures, writes them to OUT/timings.txt, and
exits 1 with the reason on any failure. Its last line is "test-vcan: N passed, 0 failed".
"""

from __future__ import annotations

import json
import re
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

ALLOWED_SKIP = "too slow for real time"  # measured by the test itself; see docs/vcan.md
BENCH = "test_lockstep_playback_over_vcan"
REALTIME = "test_realtime_over_vcan_heartbeats_and_the_watchdog"


def fail(why: str) -> None:
    print(f"test-vcan: FAILED: {why}", file=sys.stderr)
    sys.exit(1)


def main(out: Path, apt_s: str, vm_s: str) -> None:
    cases = []
    for name in ("junit-socketcan.xml", "junit-bench.xml"):
        if not (out / name).exists():
            fail(f"no {name} from the guest (see runs/vcan/guest.log and pytest-*.log)")
        cases += list(ET.parse(out / name).getroot().iter("testcase"))
    passed, failed, skipped = [], [], []
    for case in cases:
        name = case.get("name", "?")
        if case.find("failure") is not None or case.find("error") is not None:
            failed.append(name)
        elif (skip := case.find("skipped")) is not None:
            skipped.append((name, skip.get("message", "")))
        else:
            passed.append(name)

    guest = (out / "guest.log").read_text(errors="replace")
    boot = re.search(r"up ([\d.]+) s at start", guest)
    tests_s = re.search(r"pytest exit \d+ after (\d+) s", guest)
    lines = [
        f"install (apt) {apt_s} s; VM {vm_s} s in all: boot {boot.group(1) if boot else '?'} s, "
        f"tests {tests_s.group(1) if tests_s else '?'} s"
    ]
    res = out / "results"
    for folder, label in ((BENCH, "lockstep vcan"), (f"{REALTIME}/run", "realtime vcan")):
        path = res / folder / "metrics.json"
        if path.exists():
            m = json.loads(path.read_text())
            lines.append(
                f"{label}: {m['cycles']} cycles at {1 / m['control_period_s']:g} Hz, rms cartesian "
                f"{m['rms_cartesian_error_m'] * 1e3:.3f} mm, max "
                f"{m['max_cartesian_error_m'] * 1e3:.3f} mm, real-time factor "
                f"{m['real_time_factor']:.3f}, step retries {m['step_retries']}"
            )
    vs = res / BENCH / "vs-udp.txt"
    if vs.exists():
        diffs = [(float(d), n) for n, d in (line.split() for line in vs.read_text().splitlines())]
        worst, column = max(diffs)
        lines.append(
            f"lockstep vcan trace vs udp_multicast: largest difference {worst:.3g} ({column})"
        )
    for path in sorted((res / REALTIME).glob("watchdog-node*.txt")):
        lines.append(f"{path.stem}: {path.read_text().strip()}")
    for name, why in skipped:
        lines.append(f"NOT RUN: {name}: {why}")
    (out / "timings.txt").write_text("\n".join(lines) + "\n")
    for line in lines:
        print(f"test-vcan: {line}")

    if failed:
        fail(f"{len(failed)} failed in the VM: {', '.join(failed)} (see runs/vcan/pytest-*.log)")
    bad = [name for name, why in skipped if ALLOWED_SKIP not in why]
    if bad:
        fail(f"skipped in the VM, where they must run: {', '.join(bad)} (runs/vcan/pytest-*.log)")
    if not passed:
        fail("no socketcan test ran")
    rc = (out / "guest.rc").read_text().strip() if (out / "guest.rc").exists() else "?"
    if rc != "0":
        fail(f"the guest's pytest exited {rc}")
    extra = f", {len(skipped)} skipped" if skipped else ""  # the NOT RUN line above says why
    print(f"test-vcan: {len(passed)} passed, 0 failed{extra}")


if __name__ == "__main__":
    main(Path(sys.argv[1]), sys.argv[2], sys.argv[3])
