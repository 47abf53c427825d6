"""The bus load of the lockstep run's frames as logged, counted bit-exactly with stuffing
(dbc.wire), and the highest control rate that fits."""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import can

from dbc import Frame
from dbc.ids import (
    CMD_GET_ENCODER_ESTIMATES,
    CMD_HEARTBEAT,
    CMD_MASK,
    CMD_SET_INPUT_TORQUE,
    SIM_GLOBAL_NODE,
    SIM_KIND_AXIS_TRUTH,
    SIM_KIND_STEP,
    SIM_KIND_STEP_DONE,
    is_sim_id,
    sim_arbitration_id,
)
from dbc.transport.message import frame_from_message
from dbc.wire import frame_bits, frame_bits_bounds, max_control_rate_hz
from host.errors import CanarmError
from host.studies.bench.common import (
    BITRATES,
    num,
)

__all__ = ["bench_bus_load"]

_STEP_ID = sim_arbitration_id(SIM_GLOBAL_NODE, SIM_KIND_STEP)
_DONE_ID = sim_arbitration_id(SIM_GLOBAL_NODE, SIM_KIND_STEP_DONE)


def _logged_frames(path: Path) -> list[Frame]:
    with can.CanutilsLogReader(path) as reader:
        return [frame_from_message(m) for m in reader]


def _loop_window(frames: list[Frame]) -> list[Frame]:
    """The control loop's frames: from the first cycle's torque commands (just before the
    first Sim_Step) through the last Sim_Step_Done; start-up and shut-down left out."""
    steps = [i for i, f in enumerate(frames) if f.is_extended and f.arbitration_id == _STEP_ID]
    dones = [i for i, f in enumerate(frames) if f.is_extended and f.arbitration_id == _DONE_ID]
    if not steps or not dones:
        return []
    start = steps[0]
    while start > 0 and _is_torque(frames[start - 1]):
        start -= 1
    return frames[start : dones[-1] + 1]


def _is_torque(f: Frame) -> bool:
    return (
        not f.is_extended
        and not f.is_remote
        and f.arbitration_id & CMD_MASK == CMD_SET_INPUT_TORQUE
    )


def _schedule(frames: Iterable[Frame], cycles: int, period_s: float) -> dict[str, Any]:
    """Bits of a schedule, split into per-cycle frames and the heartbeats (fixed 10 Hz)."""
    cycle_bits = cycle_lo = cycle_hi = 0
    hb_bits = hb_lo = hb_hi = 0
    counts: dict[str, int] = {}
    for ident, data, ext, rtr, frame_dlc in frames:
        dlc = len(data) if frame_dlc is None else frame_dlc  # a logged frame always has one
        bits = frame_bits(ident, data, ext, rtr, dlc)
        lo, hi = frame_bits_bounds(min(dlc, 8), ext, rtr)
        name = _frame_name(ident, ext, rtr)
        counts[name] = counts.get(name, 0) + 1
        if name == "Heartbeat":
            hb_bits, hb_lo, hb_hi = hb_bits + bits, hb_lo + lo, hb_hi + hi
        else:
            cycle_bits, cycle_lo, cycle_hi = cycle_bits + bits, cycle_lo + lo, cycle_hi + hi
    sim_s = cycles * period_s
    per_cycle = {
        "exact": cycle_bits / cycles,
        "nominal": cycle_lo / cycles,
        "worst": cycle_hi / cycles,
    }
    background = {"exact": hb_bits / sim_s, "nominal": hb_lo / sim_s, "worst": hb_hi / sim_s}
    loads: dict[str, Any] = {}
    rates: dict[str, Any] = {}
    for bitrate in BITRATES:
        key = str(bitrate)
        loads[key] = {
            k: num((per_cycle[k] / period_s + background[k]) / bitrate, 4)
            for k in ("exact", "nominal", "worst")
        }
        rates[key] = {
            k: num(max_control_rate_hz(per_cycle[k], bitrate, 1.0, background[k]), 1)
            for k in ("exact", "worst")
        }
    return {
        "frames_per_cycle": {k: num(v / cycles, 3) for k, v in sorted(counts.items())},
        "bits_per_cycle": {k: num(v, 2) for k, v in per_cycle.items()},
        "heartbeat_bits_per_s": {k: num(v, 1) for k, v in background.items()},
        "bits_per_s_exact": num(per_cycle["exact"] / period_s + background["exact"], 0),
        "load": loads,
        "max_control_rate_hz": rates,
    }


def _frame_name(ident: int, ext: bool, rtr: bool) -> str:
    if ext:
        if ident == _STEP_ID:
            return "Sim_Step"
        if ident == _DONE_ID:
            return "Sim_Step_Done"
        if is_sim_id(ident) and ident & CMD_MASK == SIM_KIND_AXIS_TRUTH:
            return "Sim_Axis_Truth"
        return f"extended {ident:#x}"
    cmd = ident & CMD_MASK
    if rtr:
        return f"RTR cmd {cmd:#x}"
    return {
        CMD_SET_INPUT_TORQUE: "Set_Input_Torque",
        CMD_GET_ENCODER_ESTIMATES: "Get_Encoder_Estimates",
        CMD_HEARTBEAT: "Heartbeat",
    }.get(cmd, f"cmd {cmd:#x}")


def bench_bus_load(bus_log: Path, cycles: int, period_s: float) -> dict[str, Any]:
    frames = _loop_window(_logged_frames(bus_log))
    if not frames or cycles <= 0:
        raise CanarmError(f"no control-loop frames in {bus_log}")
    hardware = [f for f in frames if not f.is_extended]
    return {
        "source": str(bus_log),
        "cycles": cycles,
        "control_rate_hz": num(1.0 / period_s, 1),
        "frames_counted": len(frames),
        "hardware_schedule": _schedule(hardware, cycles, period_s),
        "simulation_schedule": _schedule(frames, cycles, period_s),
        "method": (
            "every frame of the lockstep udp run's control loop as logged in its bus.log "
            "(from the first cycle's torque commands to the last Sim_Step_Done; start-up and "
            "shut-down left out; retries included, as they were on the bus), each counted "
            "with dbc.wire.frame_bits: exact classic-CAN bits with bit stuffing and the 3-bit "
            "intermission, over the run's actual payloads. 'hardware schedule': standard-id "
            "frames only (2 Set_Input_Torque + 2 Get_Encoder_Estimates a cycle, heartbeats at "
            "10 Hz per axis in simulated time), what real drives would carry; 'simulation "
            "schedule': plus Sim_Step, Sim_Step_Done and 2 Sim_AxisN_Truth a cycle. Load per "
            "simulated second; nominal = the same frames without stuff bits, worst = every "
            "frame at its stuffing bound. max_control_rate_hz: the rate at which the "
            "per-cycle frames plus the (rate-independent) heartbeats fill 100 % of the bus: "
            "the theoretical ceiling (no arbitration gaps, error frames or other traffic)"
        ),
    }
