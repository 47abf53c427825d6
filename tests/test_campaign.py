"""``canarm faults``: the fault campaign through the real bench, and the fault counts that a
run's metrics.json carries (separate processes over udp_multicast)."""

from __future__ import annotations

import csv
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CANARM = [sys.executable, "-c", "from host.cli.main import main; main()"]


def _canarm(*args: str, timeout: float = 300.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*CANARM, *args], capture_output=True, text=True, timeout=timeout, cwd=ROOT
    )


@pytest.mark.crossprocess
def test_quick_campaign_every_run_survives_or_stops_safely(tmp_path: Path) -> None:
    res = _canarm("faults", "--quick", "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    with open(tmp_path / "faults.csv", newline="") as fh:
        rows = {(r["mode"], r["fault"], r["level"]): r for r in csv.DictReader(fh)}
    assert len(rows) == 11
    assert {r["status"] for r in rows.values()} <= {"survived", "safe-stopped"}
    lock = {(f, lv): r for (m, f, lv), r in rows.items() if m == "lockstep"}
    # Lost frames and a babbling node cost retries or time, never a different run.
    for key in (("drop", "0.05"), ("babble", "2 kHz")):
        assert (
            lock[key]["rms_cartesian_error_mm"]
            == lock[("none", "baseline")]["rms_cartesian_error_mm"]
        ), key
        assert float(lock[key]["rms_ratio"]) == 1.0
    assert int(lock[("drop", "0.05")]["frames_lost"]) > 0
    assert int(lock[("drop", "0.05")]["step_retries"]) > 0
    # A 20 ms bus-off is held through, cycle for cycle; 300 ms ends in a safe stop 0.1 s in
    # (the drives' watchdogs disarm them a step earlier: no command reaches them).
    short, long = lock[("bus_off", "20 ms")], lock[("bus_off", "300 ms")]
    assert short["status"] == "survived" and int(short["held_cycles"]) == 20
    assert long["status"] == "safe-stopped" and int(long["held_cycles"]) == 100
    assert float(long["detect_s"]) == 0.0 and float(long["safe_s"]) == pytest.approx(0.099)
    # The drive disarms itself on a failed encoder; the host hears it from the next
    # heartbeat, at most one heartbeat period (0.1 s) later.
    dropout = lock[("encoder_dropout", "node 0")]
    assert dropout["status"] == "safe-stopped" and float(dropout["detect_s"]) <= 0.1
    assert "MISSING_ESTIMATE" in dropout["stop_reason"]
    assert lock[("feedback_dropout", "node 0")]["status"] == "safe-stopped"
    for key in (("stuck_encoder", "node 1"), ("torque_limit", "100 N·m node 0")):
        assert "following error" in lock[key]["stop_reason"], key
    report = (tmp_path / "report.md").read_text()
    assert report.count("\n| ") == 12  # the header and one row per run
    for r in rows.values():
        assert (tmp_path / "scenarios" / f"{r['run_id']}.toml").exists()


@pytest.mark.crossprocess
def test_a_runs_metrics_count_the_faults_and_the_emulator_logs_its_disarms(
    tmp_path: Path,
) -> None:
    res = _canarm(
        "play",
        "--quiet",
        "--duration",
        "0.5",
        "--out",
        str(tmp_path),
        "--fault",
        "bus_off=0.2:0.03,babble_hz=1000,babble_count=50,encoder_noise_counts=1",
        timeout=120,
    )
    assert res.returncode == 0, res.stderr
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["held_cycles"] == 30 and m["max_held_cycles"] == 30
    injected = m["faults_injected"]
    assert injected["bus_off_windows"] == 1 and injected["babble"] == 50
    assert injected["encoder_noise"] == 2 * 8 * 500  # both axes, 8 ticks a step
    assert m["faults"] == {
        "bus_off": "0.2:0.03",
        "babble_hz": "1000",
        "babble_count": "50",
        "encoder_noise_counts": "1",
    }
    disarms = m["emulator"]["disarms"]
    assert [(d["node"], d["t_s"]) for d in disarms] == [(0, 0.5), (1, 0.5)]
    log = (tmp_path / "emulator.log").read_text()
    lines = re.findall(
        r"node (\d) disarmed at t = 0\.500000 s \(monotonic [\d.]+\): requested", log
    )
    assert lines == ["0", "1"]
    assert json.loads((tmp_path / "emulator.json").read_text())["fault_counts"]["babble"] == 50
