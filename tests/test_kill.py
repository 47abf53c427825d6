"""The scripted kill tests (scripts/kill_test.py), one repetition of each: a SIGKILLed host
leaves both axes disarmed (its own emulator's parent check, or a standalone emulator's
watchdogs), and a SIGKILLed emulator stops the host with a parseable partial result. How soon
is the script's measurement (``python scripts/kill_test.py``: within the watchdog timeout
plus a control period, and 3 heartbeat periods), not a pass criterion here: wall times on a
shared machine are not behaviour."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.crossprocess
def test_kill_host_and_emulator_once_each(tmp_path: Path) -> None:
    res = subprocess.run(
        [
            sys.executable,
            "scripts/kill_test.py",
            "--reps",
            "1",
            "--kill-after",
            "0.1:0.5",
            "--out",
            str(tmp_path),
            "--no-time-limits",
        ],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    assert res.returncode == 0, res.stdout + res.stderr
    report = json.loads((tmp_path / "kill.json").read_text())
    kinds = {r["kind"]: r for r in report["results"]}
    assert set(kinds) == {"host, spawned emulator", "host, attached emulator", "emulator"}
    assert all(r["passed"] for r in report["results"])
    # A standalone emulator hears nothing: its watchdogs disarm it.
    attached = kinds["host, attached emulator"]
    assert attached["note"] == "WATCHDOG_TIMER_EXPIRED"
    assert "disarm_ms" in attached["figures"]
    assert "stop_ms" in kinds["emulator"]["figures"]  # the host sent IDLE after the kill
    assert "the emulator exited: killed by signal 9" in kinds["emulator"]["note"]
