"""Wire-time pacing: the emulator holds frames for the time a real CAN bus would take."""

from __future__ import annotations

import time
import uuid

import numpy as np
import pytest
from bench_helpers import bench, play

from dbc import Codec, EncoderEstimates, Frame, SetInputTorque, SimAxisTruth, SimStep
from dbc.wire import frame_bits, frame_bits_bounds
from drive_emulator import load_scenario
from drive_emulator.pacing import WirePacer

CODEC = Codec()


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0
        self.waits: list[float] = []

    def __call__(self) -> float:
        return self.now

    def wait_until(self, deadline: float) -> None:
        self.waits.append(deadline)
        self.now = max(self.now, deadline)


def _bits(frame: Frame) -> int:
    return frame_bits(frame.arbitration_id, frame.data, frame.is_extended, frame.is_remote)


def _pacer(bitrate: int = 500_000) -> tuple[WirePacer, FakeClock]:
    clock = FakeClock()
    return WirePacer(bitrate, clock=clock, wait_until=clock.wait_until), clock


def test_a_burst_goes_back_to_back_at_the_exact_bit_count() -> None:
    pacer, clock = _pacer(500_000)
    frames = [CODEC.encode(EncoderEstimates(n, 1.25 * n, -3.0)) for n in (0, 1)]
    out = list(pacer.paced(frames))
    assert out == frames
    t1 = 100.0 + _bits(frames[0]) / 500_000
    t2 = t1 + _bits(frames[1]) / 500_000
    assert clock.waits == [t1, t2]
    assert pacer.stats.bits == _bits(frames[0]) + _bits(frames[1])
    assert pacer.stats.busy_s == pytest.approx((t2 - 100.0), abs=1e-12)


def test_a_busy_wire_delays_the_next_frame_and_an_idle_one_does_not() -> None:
    pacer, clock = _pacer(1_000_000)
    f = CODEC.encode(SetInputTorque(0, 2.0))
    end1 = pacer.occupy(f)
    assert pacer.occupy(f) == pytest.approx(end1 + _bits(f) / 1e6, abs=1e-12)  # queued
    clock.now += 1.0  # the wire went idle long ago
    assert pacer.occupy(f) == pytest.approx(clock.now + _bits(f) / 1e6, abs=1e-12)


def test_received_frames_that_queued_while_we_were_busy_occupy_the_wire_back_to_back() -> None:
    pacer, clock = _pacer(1_000_000)
    f = CODEC.encode(SetInputTorque(1, -4.0))
    arrived = clock.now
    clock.now += 0.5  # we read them late; they were on the wire since `arrived`
    pacer.received(f, arrived)
    pacer.received(f, arrived)
    assert pacer.stats.busy_s == pytest.approx(2 * _bits(f) / 1e6, abs=1e-12)
    assert clock.waits == pytest.approx([arrived + k * _bits(f) / 1e6 for k in (1, 2)], abs=1e-12)
    assert clock.now == arrived + 0.5  # both transmissions had ended before we read them


def test_simulation_frames_are_not_on_the_wire() -> None:
    pacer, clock = _pacer()
    sim = [CODEC.encode(SimAxisTruth(0, 0.1, 0.2)), CODEC.encode(SimStep(1, 1000, 2, 0))]
    assert list(pacer.paced(sim)) == sim
    pacer.received(sim[1], clock.now)
    assert pacer.stats.frames == 0 and clock.waits == []


def test_a_frame_no_bus_can_carry_counts_as_the_longest_frame() -> None:
    pacer, _ = _pacer()
    pacer.occupy(Frame(0x001, bytes(9), False))
    assert pacer.stats.bits == frame_bits_bounds(8, False)[1]


@pytest.mark.parametrize("bitrate", [0, 5_000, 2_000_000])
def test_bitrate_outside_classic_can_is_refused(bitrate: int) -> None:
    with pytest.raises(ValueError, match="bitrate"):
        WirePacer(bitrate)


def test_a_paced_lockstep_run_is_the_same_run_and_takes_at_least_the_wire_time() -> None:
    """Pacing changes when frames go, never what they say: the lockstep run is bit-identical.

    Lower bound on the paced run's wall time: every cycle puts two torque commands and two
    encoder estimates (8-byte standard frames, at least 111 bits each without a stuff bit)
    on the wire, and each must have been transmitted before it is acted on.
    """
    scenario = load_scenario("default")
    bitrate, duration = 500_000, 0.3
    runs = {}
    for pace in (None, bitrate):
        with bench(scenario, f"pace-{uuid.uuid4().hex}", pace_bitrate=pace) as b:
            t0 = time.monotonic()
            runs[pace] = play(b, duration_s=duration)
            wall = time.monotonic() - t0
            if pace:
                assert b.runner.pacer is not None
                assert b.runner.pacer.stats.frames >= 4 * 300
    cycles = round(duration * 1000)
    assert wall >= cycles * 4 * 111 / bitrate
    plain, paced = runs[None], runs[bitrate]
    assert np.array_equal(plain.q_meas, paced.q_meas)
    assert np.array_equal(plain.q, paced.q) and np.array_equal(plain.tau, paced.tau)
