"""An interrupt never splits a frame's send, count and log entry: it is raised as the step
ends, so a stopped run's frame counts equal the frames in its bus.log."""

from __future__ import annotations

import os
import signal
import threading

import can
import pytest

from dbc import Codec, Heartbeat, SetInputTorque
from host.cli.options import sigterm_interrupts
from host.config import HostConfig
from host.drives import unsplit
from host.drives.client import ArmClient
from host.drives.unsplit import UNSPLIT, interrupt


def test_an_interrupt_inside_a_section_is_raised_as_the_outermost_one_ends() -> None:
    reached = []
    with pytest.raises(KeyboardInterrupt):
        with UNSPLIT:
            with UNSPLIT:
                interrupt()
                reached.append("inner")
            reached.append("outer")  # the inner section's end did not raise
    assert reached == ["inner", "outer"]
    assert unsplit._HELD.depth == 0 and not unsplit._HELD.pending
    with pytest.raises(KeyboardInterrupt):
        interrupt()  # outside any section: at once


def test_sigterm_during_a_section_waits_for_its_end() -> None:
    reached = []
    with sigterm_interrupts(), pytest.raises(KeyboardInterrupt):
        with UNSPLIT:
            os.kill(os.getpid(), signal.SIGTERM)
            signal.pthread_sigmask(signal.SIG_BLOCK, [])  # a C call: the handler has run
            reached.append("after the signal")
    assert reached == ["after the signal"]


def test_another_threads_section_does_not_hold_the_main_threads_interrupt() -> None:
    entered, release = threading.Event(), threading.Event()

    def hold() -> None:
        with UNSPLIT:
            entered.set()
            release.wait(10.0)

    worker = threading.Thread(target=hold)
    worker.start()
    try:
        assert entered.wait(10.0)
        with pytest.raises(KeyboardInterrupt):
            interrupt()
    finally:
        release.set()
        worker.join(10.0)


class _InterruptingBus(can.BusABC):
    """A virtual bus whose n-th send is hit by an interrupt (as a signal handler would)."""

    def __init__(self, channel: str, at: int) -> None:
        self._inner = can.Bus(interface="virtual", channel=channel)
        self._at = at
        self._sends = 0
        super().__init__(channel=channel)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._inner.send(msg, timeout)
        self._sends += 1
        if self._sends == self._at:
            interrupt()

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self._inner.recv(timeout), False

    def shutdown(self) -> None:
        self._inner.shutdown()
        super().shutdown()


@pytest.mark.parametrize("at", [1, 3])
def test_a_frame_interrupted_as_it_is_sent_is_counted_and_logged(at: int) -> None:
    channel = f"unsplit-send-{os.getpid()}-{at}"
    bus = _InterruptingBus(channel, at)
    logged: list[can.Message] = []
    try:
        client = ArmClient(bus, HostConfig().joints, log=logged.append)
        with pytest.raises(KeyboardInterrupt):
            for _ in range(5):
                client.send(SetInputTorque(0, 0.25))
        client.flush_log()
    finally:
        bus.shutdown()
    assert client.stats.frames_sent == at == len(logged)


def test_a_frame_interrupted_as_it_is_logged_is_counted_and_logged() -> None:
    channel = f"unsplit-recv-{os.getpid()}"
    host_bus = can.Bus(interface="virtual", channel=channel)
    drive_bus = can.Bus(interface="virtual", channel=channel)
    logged: list[can.Message] = []

    def log(cmsg: can.Message) -> None:
        interrupt()  # the signal arrives while the log line is written
        logged.append(cmsg)

    try:
        client = ArmClient(host_bus, HostConfig().joints, log=log)
        beat = Codec().encode(Heartbeat(0, 0, 8, 0, False))
        frame = can.Message(arbitration_id=beat.arbitration_id, data=beat.data)
        frame.is_extended_id = False
        for _ in range(3):
            drive_bus.send(frame)
        for _ in range(3):
            assert client.poll(1.0) is not None
        with pytest.raises(KeyboardInterrupt):
            client.flush_log()
    finally:
        host_bus.shutdown()
        drive_bus.shutdown()
    assert client.stats.frames_received == 3 == len(logged)
