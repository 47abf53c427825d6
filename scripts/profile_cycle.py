#!/usr/bin/env python3
"""Where one lockstep control cycle's time goes, measured piece by piece in one process.

Usage: .venv/bin/python scripts/profile_cycle.py [--cycles N]

Each row times one piece of a 1 kHz lockstep cycle on the default scenario (median over N
cycles, perf_counter), then the whole run over python-can's virtual bus in this process,
so the pieces can be read as shares of the whole. Cross-process udp_multicast adds socket
I/O and two process wake-ups per cycle on top; `canarm play` reports that run's
real_time_factor in metrics.json.

Then the floor: the parts no cycle can do without (the six frames through python-can's
virtual bus, Chipmunk's eight substeps, the codec on the six frames, the controller), each
measured at its cheapest, against the 66.7 us a cycle that a real-time factor of 15 allows.
"""

from __future__ import annotations

import argparse
import io
import os
import platform
import tempfile
from pathlib import Path

import bench_inprocess  # scripts/, beside this file
import can
import numpy as np
from bench_inprocess import median_us

from dbc import Codec, EncoderEstimates, SetInputTorque, SimStep, SimStepDone
from dbc.transport.message import BenchMessage
from drive_emulator import EmulatorCore, load_scenario
from host.arm.trajectories import load_trajectory
from host.config import HostConfig
from host.controllers import make_controller
from host.controllers.base import JointState, Reference
from host.drives.client import ArmClient


class _Sink(can.BusABC):
    """A bus that swallows what is sent and hands out what a test queues."""

    def __init__(self) -> None:
        super().__init__(channel="sink")
        self.queue: list[can.Message] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return (self.queue.pop() if self.queue else None), False


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cycles", type=int, default=3000)
    n = ap.parse_args().cycles
    codec = Codec()
    world = load_scenario("default")
    cfg = HostConfig()
    ref = load_trajectory("circle", cfg.arm).sample(np.arange(n) / 1000.0)
    rows: list[tuple[str, float]] = []

    # --- the pieces of one cycle, each alone -------------------------------------------
    core = EmulatorCore(world, codec, "lockstep")  # compiled kernel, as the bench's run
    frames_in = [codec.encode(SetInputTorque(node, 0.0)) for node in (0, 1)]

    def emulator_step(k: int) -> None:
        for f in frames_in:
            core.handle(f)
        core.handle(codec.encode(SimStep(k + 1, 1000, 2, 0)))

    rows.append(
        (
            "emulator: 2 commands + one 1 ms step (8 substeps) + its answer frames",
            median_us(emulator_step, n),
        )
    )
    core2 = EmulatorCore(world, codec, "lockstep")
    rows.append(
        (
            "  of which physics+firmware (8 substeps, 2 axes, compiled kernel)",
            median_us(lambda k: core2._run(1000), n),
        )
    )
    core3 = EmulatorCore(world, codec, "lockstep", compiled=False)
    rows.append(
        (
            "  the same on the Python path (compiled=False)",
            median_us(lambda k: core3._run(1000), n),
        )
    )
    ctrl = make_controller("ctpd", "default", cfg.arm)
    q, dq = ref.q[0].copy(), ref.dq[0].copy()

    def controller_step(k: int) -> None:
        ctrl.step(Reference(ref.q[k], ref.dq[k], ref.ddq[k]), JointState(q, dq), 1e-3)

    rows.append(("host: controller step (ctpd)", median_us(controller_step, n)))

    sink = _Sink()
    log = can.CanutilsLogWriter(io.StringIO(), channel="can0")
    host = ArmClient(sink, cfg.joints, codec, log=log.on_message_received, channel_name="can0")
    three = [SetInputTorque(0, 1.0), SetInputTorque(1, -1.0), SimStep(1, 1000, 2, 0)]
    answer = [EncoderEstimates(0, 0.5, -0.25), EncoderEstimates(1, 0.1, 0.2), SimStepDone(1, 0, 2)]
    answer_msgs = [
        BenchMessage.make(
            f.arbitration_id, f.data, f.is_extended, False, len(f.data), None, 0.0, True
        )
        for f in map(codec.encode, answer)
    ]

    def client_poll(k: int) -> None:
        sink.queue.extend(reversed(answer_msgs))
        for _ in answer_msgs:
            host.poll(0.0)
        host.flush_log()

    rows.append(
        (
            "host: client send, 3 frames (encode, message, bus.log queue)",
            median_us(lambda k: [host.send(m) for m in three], n),
        )
    )
    rows.append(
        (
            "host: client poll, the 3 answer frames (decode, dispatch, bus.log lines)",
            median_us(client_poll, n),
        )
    )

    sink.shutdown()
    floor = bench_inprocess.measure_floor(n)

    whole = {}
    lean: dict[str, object] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for threaded in (False, True):
            row = bench_inprocess.measure(n / 1000, Path(tmp) / str(threaded), threaded=threaded)
            whole[threaded] = row["us_per_cycle"]
            if not threaded:
                lean = row["lean_cycle"]
    rows.append(
        (
            "whole cycle, in-process virtual bus, one thread (scripts/bench_inprocess.py)",
            whole[False],
        )
    )
    rows.append(("whole cycle, in-process virtual bus, emulator in its own thread", whole[True]))
    print(
        f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, Python {platform.python_version()}; {n} cycles; load average {os.getloadavg()[0]:.2f}"
    )
    for name, us in rows:
        print(f"{name:<80} {us:8.1f} us")
    print(
        f"in-process real-time factor: {1000.0 / whole[False]:.2f} (one thread), {1000.0 / whole[True]:.2f} (two threads)"
    )
    print("the floor: what a cycle cannot do without, each at its cheapest")
    names = {
        "virtual_bus_6_frames_us": "python-can virtual bus: the cycle's 6 frames, made, sent, received",
        "chipmunk_8_substeps_us": "Chipmunk alone: 8 cpSpaceStep of the default arm",
        "codec_6_frames_us": "codec: each of the 6 frames encoded and decoded once",
        "controller_step_us": "controller step (ctpd)",
    }
    for key, name in names.items():
        if key in floor:
            print(f"  {name:<78} {floor[key]:8.1f} us")
    total = floor["sum_us"]
    print(f"  {'sum':<78} {total:8.1f} us")
    print(
        f"  {'RTF 15 allows a cycle 66.7 us; left for all else of host and emulator':<78} {66.7 - total:8.1f} us"
    )
    print(f"  {'the one-thread cycle spends on all else':<78} {whole[False] - total:8.1f} us")
    same = "the same" if lean["same_feedback_as_run"] else "NOT the same"
    print(
        f"the leanest loop: only the floor's parts, the firmware and the physics "
        f"(bench_inprocess.measure_lean)\n  {'its cycle':<78} {lean['us_per_cycle']:8.1f} us\n"
        f"  real-time factor {lean['rtf']:.2f}; its controller's feedback {same} as the run's"
    )


if __name__ == "__main__":
    main()
