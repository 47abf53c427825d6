#!/usr/bin/env python3
"""`canarm bench`'s in-process lockstep figure: host and emulator in one process.

Usage: .venv/bin/python scripts/bench_inprocess.py DURATION_S OUT_DIR [--threaded]
(prints one JSON line). By default host and emulator share one thread; ``--threaded`` runs
the emulator in a thread of its own, as the earlier figure did, for comparison. The line
holds the floor of such a cycle too (``measure_floor``): what no cycle can do without, each
part at its cheapest, and the real-time factor that leaves at most.

It lives here, not in host/, because it imports both sides, which the host never does.
"""

from __future__ import annotations

import json
import statistics
import sys
import threading
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import can
import numpy as np

from dbc import Codec, EncoderEstimates, Frame, SetInputTorque, SimStep, SimStepDone
from dbc.transport.message import BenchMessage
from drive_emulator import EmulatorCore, load_scenario
from drive_emulator.arm import _cp, _ffi
from drive_emulator.runner import EmulatorRunner, RunnerConfig
from host.arm.trajectories import load_trajectory
from host.config import HostConfig
from host.controllers import make_controller
from host.controllers.base import JointState, Reference
from host.drives.client import ArmClient
from host.run.loop import run_loop
from host.run.truth import fill_truth
from host.studies.bench.common import playback, rtf


class _EmulatorTurnBus(can.BusABC):
    """The host's end of an in-process virtual bus that gives the emulator its turn.

    Frames still travel through python-can's ``virtual`` bus; this wrapper only decides
    *when* the emulator runs: whenever the host looks for a frame and none is waiting, the
    emulator handles everything it has received (``EmulatorRunner.drain``) in this thread.
    One thread, no GIL hand-off per cycle, and the same frames in the same order as two
    processes would exchange.
    """

    canarm_echoes = False  # python-can's virtual bus does not hand a sender its frames back

    def __init__(self, inner: can.BusABC, runner: EmulatorRunner) -> None:
        self._inner = inner
        self._runner = runner
        super().__init__(channel=inner.channel_info)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        msg = self._inner.recv(0.0)
        if msg is None and self._runner.drain():
            msg = self._inner.recv(0.0)
        return msg, False


def median_us(fn: Callable[[int], object], n: int) -> float:
    """The median time of ``fn(k)`` over k = 0..n-1, in microseconds (perf_counter)."""
    times = []
    clock = time.perf_counter
    for k in range(n):
        t0 = clock()
        fn(k)
        times.append(clock() - t0)
    return statistics.median(times) * 1e6


def measure_floor(n: int = 3000) -> dict[str, Any]:
    """What an in-process 1 kHz lockstep cycle (default scenario, ctpd) cannot do without,
    each part alone at its cheapest, median over ``n``: the cycle's six frames made, sent and
    received on python-can's virtual bus; Chipmunk's eight substeps of the default arm,
    called directly; each frame encoded and decoded once by the codec; the controller's
    step. Their sum bounds the real-time factor from above, before any of the rest of host
    and emulator (firmware, dispatch, the record, the bus log, the loops)."""
    codec = Codec()
    world = load_scenario("default")
    cfg = HostConfig()
    ref = load_trajectory("circle", cfg.arm).sample(np.arange(n) / 1000.0)
    messages = (
        SetInputTorque(0, 1.0),
        SetInputTorque(1, -1.0),
        SimStep(1, 1000, 2, 0),
        EncoderEstimates(0, 0.5, -0.25),
        EncoderEstimates(1, 0.1, 0.2),
        SimStepDone(1, 0, 2),
    )
    frames = [codec.encode(m) for m in messages]
    channel = f"canarm-floor-{uuid.uuid4().hex}"
    a = can.Bus(interface="virtual", channel=channel)
    b = can.Bus(interface="virtual", channel=channel)
    try:

        def six_frames(k: int) -> None:
            for f in frames:
                a.send(
                    BenchMessage.make(f.arbitration_id, f.data, f.is_extended, False, len(f.data))
                )
                b.recv(0.0)

        parts: dict[str, float] = {"virtual_bus_6_frames_us": median_us(six_frames, n)}
    finally:
        a.shutdown()
        b.shutdown()
    core = EmulatorCore(world, codec, "lockstep", compiled=False)
    fast = core._arm.fast_handles()
    if _cp is not None and _ffi is not None and fast is not None:
        space = _ffi.cast("cpSpace *", fast.addresses[0])
        h = 1.0 / world.substep_hz
        substeps = round(world.substep_hz / 1000.0)

        def chipmunk(k: int) -> None:
            for _ in range(substeps):
                _cp.cpSpaceStep(space, h)

        parts["chipmunk_8_substeps_us"] = median_us(chipmunk, n)
    parts["codec_6_frames_us"] = median_us(
        lambda k: [codec.decode(codec.encode(m)) for m in messages], n
    )
    ctrl = make_controller("ctpd", "default", cfg.arm)
    q, dq = ref.q[0].copy(), ref.dq[0].copy()
    parts["controller_step_us"] = median_us(
        lambda k: ctrl.step(Reference(ref.q[k], ref.dq[k], ref.ddq[k]), JointState(q, dq), 1e-3),
        n,
    )
    total = sum(parts.values())
    return {
        **{k: round(v, 2) for k, v in parts.items()},
        "sum_us": round(total, 2),
        "rtf_were_all_else_free": round(1000.0 / total, 2),
        "complete": "chipmunk_8_substeps_us" in parts,
        "method": f"each part alone, median of {n} repetitions (perf_counter), in the same "
        f"process just after the run (scripts/bench_inprocess.py measure_floor)",
    }


def _bring_up_one_thread(
    ref: Any, cfg: HostConfig
) -> tuple[can.BusABC, can.BusABC, EmulatorCore, _EmulatorTurnBus, ArmClient]:
    """Two ends of a fresh virtual bus, an emulator core (compiled kernel) taking its turn in
    this thread, and a host client that has reset the arm to the trajectory's start and
    brought both drives up, as :func:`measure`'s one-thread run begins."""
    channel = f"canarm-lean-{uuid.uuid4().hex}"
    ebus = can.Bus(interface="virtual", channel=channel)
    vbus = can.Bus(interface="virtual", channel=channel)
    try:
        core = EmulatorCore(load_scenario("default"), Codec(), "lockstep")
        runner = EmulatorRunner(ebus, core, RunnerConfig(host_timeout_s=10.0, once=True))
        runner.announce()
        hbus = _EmulatorTurnBus(vbus, runner)
        client = ArmClient(hbus, cfg.joints, core.codec, channel_name="can0")
        client.wait_present(5.0)
        client.sim_reset(ref.q[0], ref.dq[0])
        client.bring_up()
    except BaseException:
        vbus.shutdown()
        ebus.shutdown()
        raise
    return ebus, vbus, core, hbus, client


def measure_lean(duration_s: float) -> dict[str, Any]:
    """The leanest cycle this design allows, run for real: an upper bound on what any Python
    host and emulator could reach on python-can's virtual bus.

    After the ordinary reset and bring-up, each 1 kHz cycle does only what a cycle cannot do
    without: the controller's step (ctpd) and the host's torque clip; the two torque commands
    and the step, encoded, made into messages, sent and received on the virtual bus and
    decoded; each torque applied to its axis; the period's firmware and physics (the
    emulator's compiled kernel, ``EmulatorCore._run``); the two encoder estimates and the
    step's answer encoded, sent, received, decoded and turned into joint angles. Nothing
    else: no bus log, no record beyond the feedback, no sequence checks, retries, stats,
    heartbeats, truth, watchdogs or safe stops. ``feedback`` is every cycle's joint angles as
    the controller saw them, for comparison with the full run's (the same physics must give
    the same numbers)."""
    ctrl, ref, settings, cfg = playback(duration_s, "lockstep")
    n = settings.cycles
    ebus, vbus, core, hbus, client = _bring_up_one_thread(ref, cfg)
    try:
        while vbus.recv(0.0) is not None:  # bring-up's last answers: already handled
            pass
        codec = core.codec
        encode, decode = codec.encode, codec.decode
        make = BenchMessage.make
        joints = cfg.joints
        nodes = [j.node_id for j in joints]
        index = {node: i for i, node in enumerate(nodes)}
        axes = [core.axis(node) for node in nodes]
        dt_us = settings.period_us
        first = core._last_step + 1
        q, dq = np.empty(2), np.empty(2)
        client.measured(q, dq)
        feedback = np.empty((n, 2))

        def send(bus: can.BusABC, frame: Frame) -> None:
            bus.send(
                make(frame.arbitration_id, frame.data, frame.is_extended, False, len(frame.data))
            )

        def received(bus: can.BusABC) -> object:
            msg = bus.recv(0.0)
            if msg is None:
                raise RuntimeError("lean cycle: a frame sent in this cycle did not arrive")
            return decode(
                Frame(msg.arbitration_id, bytes(msg.data), msg.is_extended_id, False, msg.dlc)
            )

        start = time.perf_counter()
        for k in range(n):
            feedback[k] = q
            raw = ctrl.step(Reference(ref.q[k], ref.dq[k], ref.ddq[k]), JointState(q, dq), 1e-3)
            tau = client.clip_torques(raw)
            for joint, t in zip(joints, tau, strict=True):
                send(vbus, encode(SetInputTorque(joint.node_id, joint.motor_torque_nm(float(t)))))
            send(vbus, encode(SimStep(first + k, dt_us, 2, 0)))
            for _ in range(3):  # the emulator's turn
                msg = received(ebus)
                if type(msg) is SetInputTorque:
                    core.axis(msg.node_id).set_input_torque(msg.torque_nm)
                else:
                    core._run(dt_us)
            for node, axis in zip(nodes, axes, strict=True):
                send(ebus, encode(EncoderEstimates(node, *axis.estimates())))
            send(ebus, encode(SimStepDone(first + k, 0, 2)))
            for _ in range(3):  # the host's turn
                msg = received(vbus)
                if type(msg) is EncoderEstimates:
                    i = index[msg.node_id]
                    q[i] = joints[i].joint_angle_rad(msg.position_rad)
                    dq[i] = joints[i].joint_velocity_rad_s(msg.velocity_rad_s)
        wall = time.perf_counter() - start
    finally:
        core.disarm_all()
        hbus.shutdown()
        vbus.shutdown()
        ebus.shutdown()
    return {
        "rtf": round(n * settings.period_s / wall, 2),
        "us_per_cycle": round(wall / n * 1e6, 1),
        "cycles": n,
        "feedback": feedback,
        "method": "the same run's cycle stripped to what it cannot do without (controller, "
        "torque clip, 6 frames encoded/sent/received/decoded on the virtual bus, firmware and "
        "physics in the compiled kernel) in one plain loop; no log, record, checks, retries, "
        "heartbeats or truth (scripts/bench_inprocess.py measure_lean)",
    }


def measure(duration_s: float, out: Path, threaded: bool = False) -> dict[str, Any]:
    how = (
        "the emulator's EmulatorRunner.run in a thread of its own, host.run.loop.run_loop in the "
        "main thread"
        if threaded
        else "one thread: the emulator's EmulatorRunner.drain runs whenever the host waits for "
        "a frame and none is queued"
    )
    method = (
        f"one {duration_s:g} s run, 1 kHz lockstep, default scenario, circle, ctpd (default "
        f"preset) in this process: python-can virtual bus, {how}; bus.log written by the host "
        f"as run_session does (so the host's work matches the udp run); rtf = simulated time / "
        f"RunRecord.wall_time_s; the truth frames are kept off the bus and merged after the run, "
        f"as run_session does"
    )
    ctrl, ref, settings, cfg = playback(duration_s, "lockstep")
    channel = f"canarm-bench-{uuid.uuid4().hex}"
    ebus = can.Bus(interface="virtual", channel=channel)
    try:
        vbus = can.Bus(interface="virtual", channel=channel)
    except BaseException:
        ebus.shutdown()
        raise
    core = EmulatorCore(load_scenario("default"), Codec(), "lockstep")
    truth: list[tuple[int, Frame]] = []
    core.truth_sink = lambda t_us, frame: truth.append((t_us, frame))
    runner = EmulatorRunner(ebus, core, RunnerConfig(host_timeout_s=10.0, once=True))
    thread: threading.Thread | None = None
    if threaded:
        hbus: can.BusABC = vbus
        thread = threading.Thread(target=runner.run, name="canarm-bench-emulator", daemon=True)
        thread.start()
    else:
        runner.announce()
        hbus = _EmulatorTurnBus(vbus, runner)
    out.mkdir(parents=True, exist_ok=True)
    writer = can.CanutilsLogWriter(out / "bus.log", channel="can0")
    try:
        client = ArmClient(hbus, cfg.joints, log=writer.on_message_received, channel_name="can0")
        client.wait_present(5.0)
        client.sim_reset(ref.q[0], ref.dq[0])
        client.bring_up()
        # As run_session does with its own emulator: the truth stays off the bus.
        rec = run_loop(client, ctrl, ref, settings, truth_on_bus=False)
        client.idle_all()
        client.flush_log()
    finally:
        if thread is not None:
            runner.request_stop()
            thread.join(5.0)
        else:
            runner.drain()
            core.disarm_all()
            hbus.shutdown()
        vbus.shutdown()
        ebus.shutdown()
        writer.stop()
    missing = fill_truth(rec, truth, [j.node_id for j in cfg.joints], settings.period_us)
    row = rtf(rec, settings)
    row["cycles_without_truth"] = missing
    row["step_retries"] = client.stats.step_retries
    row["emulator_steps"] = core.stats.steps
    row["method"] = method
    floor = measure_floor()
    if row.get("us_per_cycle") is not None:
        floor["all_else_us"] = round(row["us_per_cycle"] - floor["sum_us"], 1)
    row["floor"] = floor
    if threaded:  # the leanest loop is one thread's: measured with that run
        return row
    lean = measure_lean(duration_s)
    seen = lean.pop("feedback")
    cycles = min(len(seen), rec.cycles)
    # The lean loop must be doing the run's work: the same physics, the same feedback.
    lean["same_feedback_as_run"] = bool(
        cycles == rec.cycles and np.array_equal(seen[:cycles], rec.q_meas[:cycles])
    )
    row["lean_cycle"] = lean
    return row


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if a != "--threaded"]
    print(json.dumps(measure(float(args[0]), Path(args[1]), threaded="--threaded" in sys.argv)))
