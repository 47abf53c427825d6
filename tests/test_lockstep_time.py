"""Lockstep means simulated time: a paused, starved or debugged peer is slow, never a fault.

In-process (virtual bus, real threads): a standalone emulator and an attached host keep each
other informed with keep-alives, so a host stopped at a "breakpoint" between steps is not
disarmed, and an emulator busy in one step for longer than the host's peer timeout is
waited for. Across processes (``canarm play`` and the emulator it starts): SIGSTOP either
one for seconds and the run completes with the trace of an undisturbed run, byte for byte;
SIGKILL either one and the other notices. The pauses are stimuli, not bounds: nothing here
asserts how long anything took.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest

from dbc import Codec, SimStep
from drive_emulator import EmulatorCore, load_scenario
from drive_emulator.runner import EmulatorRunner, RunnerConfig
from host.config import HostConfig
from host.controllers.base import Controller, JointState, Reference
from host.drives.client import ArmClient
from host.drives.spawn import emulator_pids, fresh_local_bus
from host.run.loop import RunSettings, run_loop
from host.run.plan import plan_run
from tests.bench_helpers import bench, wait_for_truth

ROOT = Path(__file__).resolve().parents[1]
CANARM = [sys.executable, "-c", "from host.cli.main import main; main()"]
PAUSE_S = 3.0
"""Longer than every limit the pause could trip: the old 1 s step bound, the emulator's 1 s
host timeout, the host's 1.5 s peer timeout."""


class _Breakpoint:
    """A controller that stops its host's main thread once, as a debugger would."""

    def __init__(self, inner: Controller, at_cycle: int, pause_s: float) -> None:
        self.inner, self.at, self.pause_s, self.k = inner, at_cycle, pause_s, 0
        self.name = inner.name

    def reset(self) -> None:
        self.inner.reset()

    def step(self, ref: Reference, meas: JointState, dt: float) -> np.ndarray:
        self.k += 1
        if self.k == self.at:
            time.sleep(self.pause_s)
        return self.inner.step(ref, meas, dt)


def _play_in_process(pause: str) -> tuple[Any, Any]:
    """0.2 s of the circle on a standalone emulator (1 s host timeout, no parent) with an
    attached host (1.5 s peer timeout, keep-alives on); ``pause`` the host or the
    emulator for PAUSE_S at cycle 60 (or nothing)."""
    cfg = HostConfig()
    settings = RunSettings(duration_s=0.2)
    plan = plan_run(cfg, settings, "ctpd")
    with bench(
        load_scenario("default"), f"lockstep-time-{uuid.uuid4().hex}", keepalive=True
    ) as b:
        b.runner.config = type(b.runner.config)(host_timeout_s=1.0, once=True, keepalive=True)
        if pause == "emulator":
            handle = b.core.handle

            def busy(frame: Any) -> list[Any]:
                msg = b.core.codec.decode(frame)
                if isinstance(msg, SimStep) and msg.step_index == 60 and not msg.flags:
                    time.sleep(PAUSE_S)  # a long step: the main thread is busy
                return handle(frame)

            b.core.handle = busy  # type: ignore[method-assign]
        ctrl = _Breakpoint(plan.controller, 60, PAUSE_S) if pause == "host" else plan.controller
        b.client.start_keepalive()
        try:
            b.client.wait_present(5.0)
            b.client.sim_reset(plan.ref.q[0], plan.ref.dq[0])
            b.client.bring_up()
            rec = run_loop(b.client, ctrl, plan.ref, settings)
        finally:
            b.client.stop_keepalive()
        return rec, b


def test_a_busy_emulator_is_waited_for_and_a_paused_host_is_not_disarmed() -> None:
    clean, _ = _play_in_process("none")
    assert not clean.partial, clean.stop_reason
    for pause in ("emulator", "host"):
        rec, b = _play_in_process(pause)
        assert not rec.partial, (pause, rec.stop_reason)
        assert b.core.disarms == [] or all(e.time_us >= 200_000 for e in b.core.disarms)
        np.testing.assert_array_equal(rec.q, clean.q)  # simulated time stood still
        np.testing.assert_array_equal(rec.tau, clean.tau)
        assert b.runner.keepalive is not None and b.runner.keepalive.sent > 0
    assert b.client.stats.foreign_host_frames == 0  # our own keep-alives are not a host


def _start_play(out: Path, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [*CANARM, "play", "--out", str(out), "--quiet", "--duration", "4", *args],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )


def _metrics(out: Path) -> dict[str, Any]:
    return json.loads((out / "metrics.json").read_text())


@pytest.mark.crossprocess
@pytest.mark.parametrize("who", ["emulator", "host"])
def test_sigstop_of_either_peer_leaves_the_run_as_if_nothing_happened(
    tmp_path: Path, who: str
) -> None:
    ref = tmp_path / "ref"
    done = subprocess.run(
        [*CANARM, "play", "--out", str(ref), "--quiet", "--duration", "4"],
        capture_output=True, text=True, cwd=ROOT, timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    out = tmp_path / "paused"
    proc = _start_play(out)
    try:
        wait_for_truth(proc, out, 30_000, timeout=120)
        (emu,) = emulator_pids(_group(out))
        pid = emu if who == "emulator" else proc.pid
        os.kill(pid, signal.SIGSTOP)
        time.sleep(PAUSE_S)
        os.kill(pid, signal.SIGCONT)
        _, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    m = _metrics(out)
    assert m["partial"] is False and not m["stop_reason"]
    assert (out / "trace.csv").read_bytes() == (ref / "trace.csv").read_bytes()
    if who == "emulator":
        assert "waiting for the emulator" in err and "its process is stopped" in err, err
        assert m["long_step_waits"] == 1 and m["longest_step_wait_s"] > 1.0
    summary = json.loads((out / "emulator.json").read_text())
    assert summary["disarms"] and all(d["t_s"] == pytest.approx(4.0) for d in summary["disarms"])


def _group(out: Path) -> str:
    first = (out / "emulator.log").read_text().splitlines()[0]
    return first.split(" on canarm_udp group ")[1].split()[0]


@pytest.mark.crossprocess
def test_an_attached_host_notices_a_killed_standalone_emulator(tmp_path: Path) -> None:
    """A standalone emulator is known only by its frames: SIGKILLed, its keep-alives stop
    and the host ends the run once --peer-timeout has passed without them."""
    local = fresh_local_bus()
    bus = ["--channel", local.group, "--port", str(local.port)]
    drive = subprocess.Popen(
        [sys.executable, "-m", "drive_emulator", *bus, "--idle-timeout", "60"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT,
    )  # fmt: skip
    try:
        proc = subprocess.Popen(
            [*CANARM, "play", "--attach", *bus, "--out", str(tmp_path), "--duration", "60",
             "--peer-timeout", "1.5"],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, cwd=ROOT,
        )  # fmt: skip
        try:
            log = tmp_path / "bus.log"
            deadline = time.monotonic() + 120
            while not (log.exists() and log.stat().st_size > 200_000):
                assert proc.poll() is None and time.monotonic() < deadline, "no run"
                time.sleep(0.05)
            drive.kill()
            _, err = proc.communicate(timeout=120)
        finally:
            if proc.poll() is None:
                proc.kill()
    finally:
        drive.kill()
        drive.wait()
    assert proc.returncode == 1, err
    m = _metrics(tmp_path)
    assert m["partial"] is True
    assert "nothing from the emulator for" in m["stop_reason"], m["stop_reason"]
    assert "--peer-timeout 1.5 s" in m["stop_reason"]
    frames = (tmp_path / "bus.log").read_text()
    assert " 18CA07E6#" in frames and " 18CA07E5#" in frames  # both sides' keep-alives


def test_an_echoing_bus_hands_neither_side_its_own_keep_alives(virtual_channel: str) -> None:
    """On a bus that echoes (python-can's virtual bus with receive_own_messages), each
    side's own keep-alives come back: dropped as echoes, never counted as received, never
    another host, and the host's are in its bus log once, as sent."""
    import can


    logged: list[can.Message] = []
    ebus = can.Bus(interface="virtual", channel=virtual_channel, receive_own_messages=True)
    hbus = can.Bus(interface="virtual", channel=virtual_channel, receive_own_messages=True)
    core = EmulatorCore(load_scenario("ideal"), Codec(), "lockstep")
    runner = EmulatorRunner(ebus, core, RunnerConfig(host_timeout_s=10.0, once=True))
    thread = threading.Thread(target=runner.run, daemon=True)
    thread.start()
    client = ArmClient(hbus, HostConfig().joints, log=logged.append)
    try:
        client.start_keepalive(period_s=0.01)
        client.wait_present(5.0)
        while runner.keepalive is None or runner.keepalive.sent < 5:
            client.poll(0.01)
        while sum(m.arbitration_id == 0x18CA07E5 for m in logged) < 5:
            client.poll(0.01)
        client.stop_keepalive()
    finally:
        runner.request_stop()
        thread.join(5.0)
        hbus.shutdown()
        ebus.shutdown()
    host_alive = [m for m in logged if m.arbitration_id == 0x18CA07E5]
    assert host_alive and all(not m.is_rx for m in host_alive)  # logged once each, as sent
    assert client.stats.foreign_host_frames == 0
    assert client.protocol.peer_heard > 0  # the emulator's keep-alives reached the host
    # The emulator's own keep-alives never reached its core: all it was handed were the
    # host's frames (heartbeat requests, keep-alives: liveness).
    assert core.stats.frames_in == core.host_frames >= len(host_alive)
    assert core.stats.foreign_frames == 0


def test_a_batch_runs_step_limit_ends_a_run_on_a_wedged_emulator(virtual_channel: str) -> None:
    """An emulator that lives but never answers a step would hold its run for ever; a batch
    study's runs carry a limit (``max_step_wait_s``) and end as a bus error naming it."""
    cfg = HostConfig()
    settings = RunSettings(duration_s=0.05, max_step_wait_s=0.5)
    plan = plan_run(cfg, settings, "ctpd")
    with bench(load_scenario("ideal"), virtual_channel) as b:
        handle = b.core.handle

        def wedged(frame: Any) -> list[Any]:
            msg = b.core.codec.decode(frame)
            if isinstance(msg, SimStep) and msg.step_index >= 20:
                return []  # alive, keeping alive, never answering
            return handle(frame)

        b.core.handle = wedged  # type: ignore[method-assign]
        b.client.wait_present(5.0)
        b.client.sim_reset(plan.ref.q[0], plan.ref.dq[0])
        b.client.bring_up()
        rec = run_loop(b.client, plan.controller, plan.ref, settings)
    assert rec.partial and rec.cycles == 20
    assert rec.stop_reason == "step 20: no answer within 0.5 s (the limit of a batch run)"
