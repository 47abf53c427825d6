#!/usr/bin/env python3
"""Where one lockstep control cycle's time goes, measured piece by piece in one process.

Usage: .venv/bin/python scripts/profile_cycle.py [--cycles N]

Each row times one piece of a 1 kHz lockstep cycle on the default scenario (median over N
cycles, perf_counter), then the whole run over python-can's virtual bus in this process,
so the pieces can be read as shares of the whole. Cross-process udp_multicast adds socket
I/O and two process wake-ups per cycle on top; `canarm play` reports that run's
real_time_factor in metrics.json.
"""

from __future__ import annotations

import argparse
import io
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import bench_inprocess  # scripts/, beside this file
import can
import numpy as np

from dbc import Codec, EncoderEstimates, SetInputTorque, SimStep
from drive_emulator import EmulatorCore, load_scenario
from host.client import ArmClient
from host.config import HostConfig
from host.controllers import make_controller
from host.controllers.base import JointState, Reference
from host.trajectories import load_trajectory


class _Sink(can.BusABC):
    """A bus that swallows what is sent and hands out what a test queues."""

    def __init__(self) -> None:
        super().__init__(channel="sink")
        self.queue: list[can.Message] = []

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        pass

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return (self.queue.pop() if self.queue else None), False


def _median_us(fn, n: int) -> float:  # type: ignore[no-untyped-def]
    times = []
    for k in range(n):
        t0 = time.perf_counter()
        fn(k)
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e6


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--cycles", type=int, default=3000)
    n = ap.parse_args().cycles
    codec = Codec()
    world = load_scenario("default")
    cfg = HostConfig()
    ref = load_trajectory("circle", cfg.arm).sample(np.arange(n) / 1000.0)
    rows: list[tuple[str, float]] = []

    core = EmulatorCore(world, codec, "lockstep")
    frames_in = [codec.encode(SetInputTorque(node, 0.0)) for node in (0, 1)]

    def emulator_step(k: int) -> None:
        for f in frames_in:
            core.handle(f)
        core.handle(codec.encode(SimStep(k + 1, 1000, 2, 0)))

    rows.append(
        (
            "emulator: 2 commands + one 1 ms step (8 substeps) + feedback",
            _median_us(emulator_step, n),
        )
    )
    core2 = EmulatorCore(world, codec, "lockstep")
    rows.append(
        (
            "  of which physics+firmware (8 substeps, 2 axes)",
            _median_us(lambda k: core2._run(1000), n),
        )
    )
    ctrl = make_controller("ctpd", "default", cfg.arm)
    q, dq = ref.q[0].copy(), ref.dq[0].copy()
    rows.append(
        (
            "host: controller step (ctpd)",
            _median_us(
                lambda k: ctrl.step(
                    Reference(ref.q[k], ref.dq[k], ref.ddq[k]), JointState(q, dq), 1e-3
                ),
                n,
            ),
        )
    )
    enc = [codec.encode(SetInputTorque(0, 1.0)) for _ in range(8)]
    rows.append(
        (
            "codec: decode 8 frames (one cycle's traffic)",
            _median_us(lambda k: [codec.decode(f) for f in enc], n),
        )
    )
    bus_a = can.Bus(interface="virtual", channel="profile")
    bus_b = can.Bus(interface="virtual", channel="profile")
    msg = can.Message(arbitration_id=0x00E, data=bytes(8), is_extended_id=False)

    def virtual_io(k: int) -> None:
        for _ in range(8):
            bus_a.send(msg)
            bus_b.recv(0)

    rows.append(("python-can virtual: 8 send+recv", _median_us(virtual_io, n)))

    sink = _Sink()
    log = can.CanutilsLogWriter(io.StringIO(), channel="can0")
    host = ArmClient(sink, cfg.joints, codec, log=log.on_message_received, channel_name="can0")
    three = [SetInputTorque(0, 1.0), SetInputTorque(1, -1.0), SimStep(1, 1000, 2, 0)]
    reply = codec.encode(EncoderEstimates(0, 0.5, -0.25))
    reply_msg = can.Message(
        arbitration_id=reply.arbitration_id, data=reply.data, is_extended_id=False
    )
    client_send = host.send

    def client_poll() -> None:
        sink.queue.append(reply_msg)
        host.poll(0.0)

    rows.append(
        (
            "host: client send, 3 frames (encode, can.Message, echo record, bus.log line)",
            _median_us(lambda k: [client_send(m) for m in three], n),
        )
    )
    rows.append(
        (
            "host: client poll, 5 frames (can.Message in, bus.log line, decode, dispatch)",
            _median_us(lambda k: [client_poll() for _ in range(5)], n),
        )
    )
    for bus in (bus_a, bus_b, sink):
        bus.shutdown()
    whole = {}
    with tempfile.TemporaryDirectory() as tmp:
        for threaded in (False, True):
            row = bench_inprocess.measure(n / 1000, Path(tmp) / str(threaded), threaded=threaded)
            whole[threaded] = row["us_per_cycle"]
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


if __name__ == "__main__":
    main()
