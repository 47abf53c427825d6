#!/usr/bin/env python3
"""`canarm bench`'s in-process lockstep figure: host and emulator in one process.

Usage: .venv/bin/python scripts/bench_inprocess.py DURATION_S OUT_DIR [--threaded]
(prints one JSON line). By default host and emulator share one thread; ``--threaded`` runs
the emulator in a thread of its own, as the earlier figure did, for comparison.

It lives here, not in host/, because it imports both sides, which the host never does.
"""

from __future__ import annotations

import json
import sys
import threading
import uuid
from pathlib import Path
from typing import Any

import can

from dbc import Codec, Frame
from drive_emulator import EmulatorCore, load_scenario
from drive_emulator.runner import EmulatorRunner, RunnerConfig
from host.bench import _playback, _rtf
from host.client import ArmClient
from host.runner import run_loop
from host.truth import fill_truth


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


def measure(duration_s: float, out: Path, threaded: bool = False) -> dict[str, Any]:
    how = (
        "the emulator's EmulatorRunner.run in a thread of its own, host.runner.run_loop in the "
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
    ctrl, ref, settings, cfg = _playback(duration_s, "lockstep")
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
    row = _rtf(rec, settings)
    row["cycles_without_truth"] = missing
    row["step_retries"] = client.stats.step_retries
    row["emulator_steps"] = core.stats.steps
    row["method"] = method
    return row


if __name__ == "__main__":
    args = [a for a in sys.argv[1:] if a != "--threaded"]
    print(json.dumps(measure(float(args[0]), Path(args[1]), threaded="--threaded" in sys.argv)))
