"""host.studies.bench: the bench runs end to end and reports plausible figures. Nothing here judges
a timing: speeds are reported by the bench, never asserted."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest

from dbc import (
    Codec,
    EncoderEstimates,
    Heartbeat,
    SetInputTorque,
    SimAxisTruth,
    SimStep,
    SimStepDone,
)
from dbc.ids import CMD_HEARTBEAT
from dbc.wire import frame_bits
from host.controllers import CONTROLLERS
from host.studies.bench import BENCH_FILE, bench_bus_load, format_table, period_stats, run_bench

SECTIONS = (
    "controller_step_us",
    "it2fls_speedup_vs_pyit2fls",
    "lockstep_rtf_udp",
    "lockstep_rtf_udp_python",
    "lockstep_rtf_inprocess",
    "realtime",
    "bus_load",
)
TITLES = ("Controller step", "IT2 fuzzy system", "Lockstep", "Real time", "Bus load")


def has_pyit2fls() -> bool:
    return importlib.util.find_spec("pyit2fls") is not None


@pytest.mark.crossprocess
def test_quick_bench(tmp_path: Path) -> None:
    result = run_bench(tmp_path, quick=True, realtime_duration_s=1.0)
    written = json.loads((tmp_path / BENCH_FILE).read_text(encoding="utf-8"))
    assert written == result
    for key in ("machine", "schema", "total_wall_s", *SECTIONS):
        assert key in result, key
    for key in SECTIONS:
        assert "error" not in result[key], result[key]
        assert isinstance(result[key]["method"], str) and result[key]["method"], key

    m = result["machine"]
    assert m["cores"] >= 1 and m["cpu_model"] and m["python"]
    assert {"numpy", "python-can", "cantools", "pymunk"} <= set(m["packages"])

    ctl = result["controller_step_us"]["controllers"]
    assert set(ctl) == set(CONTROLLERS)
    for name, row in ctl.items():
        assert row["preset"] in CONTROLLERS[name].presets
        assert 0 < row["median"] <= row["p99"] <= row["max"], name
        assert row["n"] == result["controller_step_us"]["steps"]
    assert ctl["ctpd"]["median_vs_ctpd"] == 1.0

    fls = result["it2fls_speedup_vs_pyit2fls"]
    if has_pyit2fls():
        assert fls["speedup"] > 0
        assert fls["max_abs_output_difference"] < 1e-9  # the same system, to rounding
        assert fls["ours_us_per_joint"]["median"] > 0 and fls["theirs_us_per_joint"]["median"] > 0
    else:
        assert fls["speedup"] is None and fls["reason"]

    for key in ("lockstep_rtf_udp", "lockstep_rtf_udp_python", "lockstep_rtf_inprocess"):
        row = result[key]
        assert not row["partial"], row["stop_reason"]
        assert row["rtf"] > 0 and row["cycles"] == 2000 and row["us_per_cycle"] > 0
    floor = result["lockstep_rtf_inprocess"]["floor"]
    parts = [k for k in floor if k.endswith("_us") and k not in ("sum_us", "all_else_us")]
    assert len(parts) == 4 and floor["complete"] is True
    assert floor["sum_us"] == pytest.approx(sum(floor[k] for k in parts), abs=0.05)
    assert floor["rtf_were_all_else_free"] == pytest.approx(1000 / floor["sum_us"], rel=1e-3)
    # what the cycle spends beyond the floor is reported (a timing: not judged here)
    row = result["lockstep_rtf_inprocess"]
    assert floor["all_else_us"] == pytest.approx(row["us_per_cycle"] - floor["sum_us"], abs=0.1)
    # the leanest loop ran every cycle of the run and its controller saw, bit for bit, the
    # joint angles the full run's did: it does the same physics, with nothing else
    lean = row["lean_cycle"]
    assert lean["cycles"] == row["cycles"] and lean["same_feedback_as_run"] is True
    assert lean["rtf"] > 0 and lean["us_per_cycle"] > 0

    rt = result["realtime"]
    # A real-time run can end early on a loaded machine (a host stall longer than the
    # drives' 50 ms watchdog): that is a finding the bench reports, not a test failure.
    assert rt["cycles"] == 1000 or (rt["partial"] and rt["stop_reason"])
    assert rt["cycles"] > 1 and rt["cycles_planned"] == 1000
    j = rt["period_jitter_us"]
    assert 0 <= j["p50"] <= j["p99"] <= j["max"] and j["n"] in (rt["cycles"] - 1, rt["cycles"])
    assert 0 <= rt["deadline_miss_share"] <= 1 and rt["deadline_misses"] >= 0
    base = rt["timer_baseline"]
    assert "error" not in base and base["method"]
    assert base["duration_s"] == 1.0 and base["period_jitter_us"]["n"] == 999
    bj = base["period_jitter_us"]
    assert 0 <= bj["p50"] <= bj["p99"] <= bj["max"] and 0 <= base["deadline_miss_share"] <= 1
    for key in ("round_trip_us", "round_trip_under_load_us"):
        r = rt[key]
        assert r["requests"] == 200 and r["n"] + r["lost"] == 200
        assert r["n"] > 0 and 0 < r["median"] <= r["p99"] <= r["max"]

    bl = result["bus_load"]
    assert bl["cycles"] == 2000
    hw, sim = bl["hardware_schedule"], bl["simulation_schedule"]
    assert hw["frames_per_cycle"]["Set_Input_Torque"] >= 2.0
    assert hw["frames_per_cycle"]["Get_Encoder_Estimates"] >= 2.0
    assert "Sim_Step" not in hw["frames_per_cycle"] and sim["frames_per_cycle"]["Sim_Step"] >= 1.0
    for schedule, top in ((hw, 2.0), (sim, 3.0)):  # the sim frames do not fit 500 kbit/s
        b = schedule["bits_per_cycle"]
        assert b["nominal"] <= b["exact"] <= b["worst"]
        for bitrate in ("1000000", "500000"):
            load = schedule["load"][bitrate]
            assert 0 < load["nominal"] <= load["exact"] <= load["worst"] < top
            rate = schedule["max_control_rate_hz"][bitrate]
            assert 0 < rate["worst"] <= rate["exact"]
    assert hw["load"]["500000"]["exact"] == pytest.approx(
        2 * hw["load"]["1000000"]["exact"], abs=2e-4
    )
    assert sim["load"]["1000000"]["exact"] > hw["load"]["1000000"]["exact"]

    table = format_table(result)
    for title in TITLES:
        assert title in table, title
    for name in CONTROLLERS:
        assert name in table
    assert "FAILED" not in table


def test_period_statistics_count_as_the_run_loop_does() -> None:
    # Starts on time but for cycle 3, 1.5 ms late: two periods off by 1.5 ms, one miss
    # (late by more than a period); cycle 6 is 0.9 ms late: off by 0.9 ms twice, no miss.
    period = 1e-3
    starts = 100.0 + np.arange(10) * period
    starts[3] += 1.5e-3
    starts[6] += 0.9e-3
    row = period_stats(starts, 100.0, period)
    j = row["period_jitter_us"]
    assert j["n"] == 9 and j["max"] == pytest.approx(1500.0, abs=1e-3)
    assert j["p50"] == pytest.approx(0.0, abs=1e-3)
    assert row["deadline_misses"] == 1 and row["deadline_miss_share"] == 0.1


def test_bad_duration(tmp_path: Path) -> None:
    with pytest.raises(ValueError):
        run_bench(tmp_path, quick=True, realtime_duration_s=0.0)
    assert not (tmp_path / BENCH_FILE).exists()


def test_table_of_failed_sections() -> None:
    failed: dict[str, Any] = {"machine": {"packages": {}}, "quick": True}
    for key in SECTIONS:
        failed[key] = {"error": f"BusError: {key} went wrong"}
    failed["it2fls_speedup_vs_pyit2fls"] = {"speedup": None, "reason": "pyit2fls missing"}
    table = format_table(failed)
    assert "pyit2fls missing" in table
    for key in SECTIONS:
        if key != "it2fls_speedup_vs_pyit2fls":
            assert f"{key} went wrong" in table


def test_bus_load_of_a_known_log(tmp_path: Path) -> None:
    # start-up frames, then 100 cycles of the lockstep schedule, then shut-down frames: only
    # the cycles count, each frame at its exact bit count
    codec = Codec()
    start = [codec.encode(SetInputTorque(n, 0.0)) for n in (0, 1)]
    start.append(codec.encode(Heartbeat(0, 0, 8, 0, False)))
    cycles = 100
    loop = []
    for k in range(1, cycles + 1):
        loop += [codec.encode(SetInputTorque(n, 0.01 * k * (n + 1))) for n in (0, 1)]
        loop.append(codec.encode(SimStep(k, 1000, 2, 0)))
        loop += [codec.encode(EncoderEstimates(n, 0.001 * k, -0.5)) for n in (0, 1)]
        loop += [codec.encode(SimAxisTruth(n, 0.001 * k, -0.5)) for n in (0, 1)]
        beats = [codec.encode(Heartbeat(n, 0, 8, 0, False)) for n in (0, 1)] if k % 100 == 0 else []
        loop += beats
        loop.append(codec.encode(SimStepDone(k, 0, 4 + len(beats))))
    end = [codec.encode(SetInputTorque(n, 0.0)) for n in (0, 1)]
    path = tmp_path / "bus.log"
    writer = can.CanutilsLogWriter(path, channel="can0")
    for t, f in enumerate(start + loop + end):
        writer.on_message_received(
            can.Message(
                timestamp=float(t),
                arbitration_id=f.arbitration_id,
                data=f.data,
                is_extended_id=f.is_extended,
                dlc=len(f.data),
            )
        )
    writer.stop()
    result = bench_bus_load(path, cycles, 1e-3)
    hw, sim = result["hardware_schedule"], result["simulation_schedule"]
    assert hw["frames_per_cycle"] == {
        "Get_Encoder_Estimates": 2.0,
        "Heartbeat": 0.02,
        "Set_Input_Torque": 2.0,
    }
    assert sim["frames_per_cycle"]["Sim_Step"] == 1.0
    assert sim["frames_per_cycle"]["Sim_Axis_Truth"] == 2.0
    all_bits = sum(frame_bits(f.arbitration_id, f.data, f.is_extended) for f in loop)
    hw_bits = sum(frame_bits(f.arbitration_id, f.data, False) for f in loop if not f.is_extended)
    beats = [f for f in loop if not f.is_extended and f.arbitration_id & 0x1F == CMD_HEARTBEAT]
    beat_bits = sum(frame_bits(f.arbitration_id, f.data, False) for f in beats)
    assert hw["bits_per_cycle"]["exact"] == pytest.approx((hw_bits - beat_bits) / cycles, abs=0.01)
    assert hw["heartbeat_bits_per_s"]["exact"] == pytest.approx(beat_bits / 0.1, abs=0.1)
    assert hw["load"]["1000000"]["exact"] == pytest.approx(hw_bits / 0.1 / 1e6, abs=1e-4)
    assert sim["load"]["1000000"]["exact"] == pytest.approx(all_bits / 0.1 / 1e6, abs=1e-4)
    rate = hw["max_control_rate_hz"]["1000000"]["exact"]
    per_cycle = (hw_bits - beat_bits) / cycles
    assert rate == pytest.approx((1e6 - beat_bits / 0.1) / per_cycle, abs=0.1)
