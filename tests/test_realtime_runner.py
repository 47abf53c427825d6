"""The emulator's real-time pacer on a machine too slow for real time."""

from __future__ import annotations

import threading
import time
import uuid

import can

from dbc import Codec
from drive_emulator import EmulatorCore, load_scenario
from drive_emulator.runner import EmulatorRunner, RunnerConfig


def test_a_too_slow_emulator_loses_time_instead_of_falling_ever_further_behind() -> None:
    """Each simulated ms costs 2 ms of wall time here. Catching up all the lag each time would
    make every pass twice as long as the one before and the runner would stop answering; it
    simulates at most 10 periods per pass, counts the rest as lost, and stays responsive."""
    core = EmulatorCore(load_scenario("default"), Codec(), "realtime")
    real_advance = core.advance

    def slow_advance(dt_us: int) -> list:  # type: ignore[type-arg]
        time.sleep(2e-6 * dt_us)
        return real_advance(dt_us)

    core.advance = slow_advance  # type: ignore[method-assign]
    bus = can.Bus(interface="virtual", channel=f"rt-{uuid.uuid4().hex}")
    runner = EmulatorRunner(bus, core, RunnerConfig(host_timeout_s=10.0))
    thread = threading.Thread(target=runner.run, daemon=True)
    try:
        thread.start()
        time.sleep(0.6)
        runner.request_stop()
        thread.join(10.0)
        assert not thread.is_alive()  # a catching-up loop still sees the stop request
        assert runner.overruns > 0 and runner.lost_periods > 0
        assert core.time_us < 600_000  # simulated time fell behind wall time, boundedly
    finally:
        bus.shutdown()
