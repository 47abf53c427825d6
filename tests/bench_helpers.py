"""Test helpers: the emulator and the host back to back in one process."""

from __future__ import annotations

import subprocess
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can

from dbc import Codec
from drive_emulator import EmulatorCore, Scenario
from drive_emulator.faults import FaultSpec
from drive_emulator.runner import EmulatorRunner, RunnerConfig
from host.config import HostConfig
from host.drives.client import ArmClient
from host.run.loop import RunRecord, RunSettings, run_loop
from host.run.plan import plan_run


class LossyBus(can.BusABC):
    """A bus that silently drops every ``every``-th frame it is asked to send."""

    def __init__(self, inner: can.BusABC, every: int, **kwargs: Any) -> None:
        self.inner = inner
        self.every = every
        self.sent = 0
        self.dropped = 0
        super().__init__(channel=None, **kwargs)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent += 1
        if self.sent % self.every == 0:
            self.dropped += 1
            return
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.inner.recv(timeout), False

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()


@dataclass
class Bench:
    core: EmulatorCore
    runner: EmulatorRunner
    client: ArmClient


@contextmanager
def bench(
    scenario: Scenario,
    channel: str,
    host_config: HostConfig | None = None,
    drop_host_every: int = 0,
    drop_emulator_every: int = 0,
    faults: FaultSpec | None = None,
    pace_bitrate: int | None = None,
    truth_record: Path | None = None,
    keepalive: bool = False,
) -> Iterator[Bench]:
    """Host and emulator back to back on a virtual bus; the emulator sends no lockstep
    keep-alives unless asked (frame counts stay those of the protocol alone)."""
    ebus: can.BusABC = can.Bus(interface="virtual", channel=channel)
    hbus: can.BusABC = can.Bus(interface="virtual", channel=channel)
    if drop_emulator_every:
        ebus = LossyBus(ebus, drop_emulator_every)
    if drop_host_every:
        hbus = LossyBus(hbus, drop_host_every)
    core = EmulatorCore(scenario, Codec(), "lockstep")
    runner = EmulatorRunner(
        ebus,
        core,
        RunnerConfig(
            host_timeout_s=10.0,
            once=True,
            faults=faults or FaultSpec(),
            pace_bitrate=pace_bitrate,
            truth_record_path=truth_record,
            keepalive=keepalive,
        ),
    )
    thread = threading.Thread(target=runner.run, daemon=True)
    thread.start()
    cfg = host_config or HostConfig()
    client = ArmClient(hbus, cfg.joints)
    try:
        yield Bench(core, runner, client)
    finally:
        runner.request_stop()
        thread.join(5.0)
        hbus.shutdown()
        ebus.shutdown()


def play(
    b: Bench,
    trajectory: str = "circle",
    duration_s: float = 2.0,
    host_config: HostConfig | None = None,
    controller: str = "ctpd",
    preset: str = "default",
    truth_on_bus: bool = True,
) -> RunRecord:
    cfg = host_config or HostConfig()
    settings = RunSettings(duration_s=duration_s)
    plan = plan_run(cfg, settings, controller, preset, trajectory=trajectory)
    ref = plan.ref
    b.client.wait_present(5.0)
    b.client.sim_reset(ref.q[0], ref.dq[0])
    b.client.bring_up()
    rec = run_loop(
        b.client,
        plan.controller,
        ref,
        settings,
        truth_on_bus=truth_on_bus,
    )
    b.client.idle_all()
    return rec


def wait_for_truth(proc: subprocess.Popen[Any], out: Path, size: int, timeout: float) -> None:
    """Wait until the spawned lockstep emulator's truth record in ``out`` holds more than
    ``size`` bytes (it grows by two lines of ~29 bytes with every step answered), failing
    if ``proc`` ends first or ``timeout`` passes."""
    truth = out / "emulator-truth.csv"
    deadline = time.monotonic() + timeout
    while not (truth.exists() and truth.stat().st_size > size):
        assert proc.poll() is None, "the run ended before it got that far"
        assert time.monotonic() < deadline, f"no {size} bytes of truth within {timeout:g} s"
        time.sleep(0.02)
