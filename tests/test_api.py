"""host.api's play on a bus the caller opened, against drive_emulator.inprocess's drives on
python-can's virtual bus: the documented example, the caller's bus left open, the one-line
errors, and the in-process lockstep run equal, byte for byte, to ``canarm play``'s."""

from __future__ import annotations

import gc
import importlib.util
import math
import signal
import subprocess
import sys
import threading
from pathlib import Path
from types import ModuleType

import can
import numpy as np
import pytest

from drive_emulator.inprocess import STOP_REASON, EmulatedDrives
from drive_emulator.scenario import ScenarioError
from host.api import play
from host.config import HostConfig
from host.controllers import make_controller, resolve_controller
from host.errors import ConfigError, DriveNotFound

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "docs" / "examples" / "api_virtual.py"
CANARM = [sys.executable, "-c", "from host.cli.main import main; main()"]

IDEAL_RMS_BOUND_M = 0.5e-3
"""The ideal scenario's tracking bound (as test_cli's for ``canarm play``): the host's model
is the plant, so what is left is the encoders' quantisation and the 1 ms sample-and-hold of
the torque. The 0.5 s circle gives 0.245 mm."""


def _load_example() -> ModuleType:
    spec = importlib.util.spec_from_file_location("api_virtual", EXAMPLE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _drive_threads() -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t.name == "canarm in-process drives"]


def test_the_documented_example_tracks_the_circle() -> None:
    before = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    result, summary = _load_example().main()
    m = result.metrics
    assert m["cycles"] == 500  # 0.5 s at 1 kHz
    assert not m["partial"], m["stop_reason"]
    assert m["step_retries"] == 0 and m["scenario"] == "attached"
    assert math.isfinite(m["rms_cartesian_error_m"])
    assert 0.0 < m["rms_cartesian_error_m"] < IDEAL_RMS_BOUND_M
    assert len(result.trace["t"]) == 500 and result.out_dir is None
    np.testing.assert_array_equal(result.trace["t"], np.round(np.arange(500) / 1000.0, 6))
    # The emulator stopped cleanly: every step answered, axes IDLE at the host's request,
    # its thread gone, no signal handler of its own left behind.
    assert summary["reason"] == STOP_REASON
    assert summary["stats"]["steps"] == 500
    assert summary["disarms"] and {d["reason"] for d in summary["disarms"]} == {"requested"}
    assert _drive_threads() == []
    assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == before


def test_the_callers_bus_stays_open_and_a_second_play_repeats_the_first(
    virtual_channel: str, tmp_path: Path
) -> None:
    with (
        EmulatedDrives(virtual_channel) as drives,
        can.Bus(interface="virtual", channel=virtual_channel) as bus,
    ):
        assert gc.isenabled()  # the emulator's thread leaves this process's collector alone
        first = play(bus, "ctpd", duration_s=0.2, out=tmp_path / "a")
        second = play(bus, "ctpd", duration_s=0.2)
        ctpd = resolve_controller("ctpd")
        obj = make_controller("ctpd", ctpd.default_preset, HostConfig().arm, {})
        third = play(bus, obj, duration_s=0.2)
        assert drives.core.stats.steps == 600
        with can.Bus(interface="virtual", channel=virtual_channel) as listener:
            bus.send(can.Message(arbitration_id=0x7FF, data=b"open", is_extended_id=False))
            heard = listener.recv(5.0)
        assert heard is not None and bytes(heard.data) == b"open"
    assert first.out_dir == tmp_path / "a"
    assert {p.name for p in first.out_dir.iterdir()} == {
        "trace.csv", "metrics.json", "bus.log", "run.mcap"
    }  # fmt: skip
    assert first.trace.keys() == second.trace.keys()
    for column, values in first.trace.items():  # a fresh simulation reset each time
        np.testing.assert_array_equal(values, second.trace[column], err_msg=column)
        # the same controller handed in as an object: the same run
        np.testing.assert_array_equal(values, third.trace[column], err_msg=column)
    header = (first.out_dir / "trace.csv").read_text(encoding="utf-8").splitlines()[0]
    assert list(first.trace) == header.split(",")


def test_a_bus_without_drives_is_a_one_line_error(virtual_channel: str) -> None:
    with can.Bus(interface="virtual", channel=virtual_channel) as bus:
        with pytest.raises(DriveNotFound) as caught:
            play(bus, "ctpd", duration_s=0.1)
        bus.send(can.Message(arbitration_id=0x7FF, is_extended_id=False))  # still open
    assert str(caught.value) == "no heartbeat from node(s) 0, 1 within 3 s"


def test_bad_input_is_refused_before_the_bus_is_used(virtual_channel: str) -> None:
    class NoStep:
        def reset(self) -> None:
            pass

    with can.Bus(interface="virtual", channel=virtual_channel) as bus:
        for kwargs, message in [
            ({"duration_s": 0.0}, "duration_s must be a number in 0.01..3600, not 0.0"),
            ({"mode": "fast"}, "mode must be 'lockstep' or 'realtime', not 'fast'"),
            ({"hardware": True}, "real drives run in real time: use mode='realtime' with hardware"),
            ({"controller": NoStep()}, "NoStep has no step(): a controller needs reset() and "
             "step(ref, meas, dt)"),
        ]:  # fmt: skip
            with pytest.raises(ConfigError) as caught:
                play(bus, **kwargs)  # type: ignore[arg-type]
            assert str(caught.value) == message
        with pytest.raises(ConfigError, match="unknown gain 'kz'"):
            play(bus, "ctpd", gains={"kz": 1.0})
        with pytest.raises(ConfigError, match="bus must be an open python-can bus"):
            play(virtual_channel)  # type: ignore[arg-type]


def test_in_process_drives_refuse_real_time_and_bad_input() -> None:
    with pytest.raises(ValueError, match="lockstep only"):
        EmulatedDrives(mode="realtime")
    with pytest.raises(ScenarioError):
        EmulatedDrives(scenario="no-such-scenario")
    with pytest.raises(ValueError, match="drop"):
        EmulatedDrives(faults="drop=2")
    assert _drive_threads() == []


@pytest.mark.crossprocess
@pytest.mark.parametrize(
    ("controller", "preset", "scenario", "faults"),
    [("ctpd", None, "ideal", None), ("smc", "paper", "case1", "drop=0.02,reorder=0.01")],
    ids=["ctpd-ideal", "smc-case1-faults"],
)
def test_the_in_process_run_is_canarm_plays_byte_for_byte(
    virtual_channel: str,
    tmp_path: Path,
    controller: str,
    preset: str | None,
    scenario: str,
    faults: str | None,
) -> None:
    """Same core, scenario and seed: the lockstep run does not depend on the emulator being
    a process of its own on the udp bus (compiled kernel, truth record) or a thread here on
    the virtual bus (Python substeps, truth frames on the bus). Frames the faults drop or
    reorder cost retries, never a different trace (the faults' counts differ: the truth
    frames on the bus are faulted too)."""
    args = ["circle", "--controller", controller, "--scenario", scenario, "--duration", "0.5"]
    args += ["--preset", preset] if preset else []
    args += ["--fault", faults] if faults else []
    spawned = subprocess.run(
        [*CANARM, "play", *args, "--out", str(tmp_path / "cli"), "-q"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )
    assert spawned.returncode == 0, spawned.stderr
    with (
        EmulatedDrives(virtual_channel, scenario=scenario, faults=faults) as drives,
        can.Bus(interface="virtual", channel=virtual_channel) as bus,
    ):
        result = play(bus, controller, preset=preset, duration_s=0.5, out=tmp_path / "api")
    assert drives.summary is not None and drives.summary["stats"]["steps"] == 500
    assert not result.metrics["partial"], result.metrics["stop_reason"]
    if faults:
        assert drives.summary["fault_counts"]["drop"] > 0 and result.metrics["step_retries"] > 0
    ours = (tmp_path / "api" / "trace.csv").read_bytes()
    theirs = (tmp_path / "cli" / "trace.csv").read_bytes()
    assert ours == theirs
