"""Seeded bus-fault injection at the emulator, and the lockstep protocol's answer to it."""

from __future__ import annotations

import re
import time

import can
import numpy as np
import pytest
from bench_helpers import bench, play

from dbc import Codec, EncoderEstimates, Frame, SimAxisTruth, SimStatus, SimStepDone
from dbc.transport.message import message_from_frame
from drive_emulator import EmulatorCore, load_scenario
from drive_emulator.babble import Babbler
from drive_emulator.faults import (
    COUNT_NAMES,
    BusOffSchedule,
    DelayLine,
    DriveEvent,
    FaultInjector,
    FaultSpec,
    FeedbackDelay,
    Window,
    parse_faults,
)
from host.arm.trajectories import load_trajectory
from host.config import HostConfig
from host.controllers import make_controller
from host.drives.client import ArmClient
from host.run.loop import RunRecord, RunSettings, run_loop

CODEC = Codec()


def _frames(n: int) -> list[Frame]:
    return [CODEC.encode(EncoderEstimates(0, float(i), 0.0)) for i in range(n)]


def test_parse_faults_names_what_is_wrong() -> None:
    assert parse_faults("drop=0.05, corrupt=0.001") == FaultSpec(drop=0.05, corrupt=0.001)
    assert parse_faults({"reorder": 0.5}) == FaultSpec(reorder=0.5)
    for bad, fragment in (
        ("bogus=1", "unknown fault 'bogus'"),
        ("drop", "expected NAME=VALUE"),
        ("drop=2", "probability in [0, 1]"),
        ("drop=lots", "must be a number"),
        ("drop=0.1,drop=0.2", "'drop' given twice"),
        ("drop=0.1,,", "an empty item"),
    ):
        with pytest.raises(ValueError, match=fragment.replace("[", r"\[").replace("]", r"\]")):
            parse_faults(bad)


def test_same_seed_same_faults_and_every_fault_counted() -> None:
    spec = FaultSpec(drop=0.1, duplicate=0.1, reorder=0.1, corrupt=0.1, short_dlc=0.1)
    a, b, c = FaultInjector(spec, 7), FaultInjector(spec, 7), FaultInjector(spec, 8)
    frames = _frames(2000)
    out_a = a.outgoing(list(frames))
    assert out_a == b.outgoing(list(frames))
    assert a.counts == b.counts
    assert c.outgoing(list(frames)) != out_a
    # 2000 frames at 0.1: each count is binomial(2000 or fewer, 0.1); 5 sigma bounds.
    for name in ("drop", "duplicate", "reorder", "corrupt", "short_dlc"):
        assert 100 < a.counts[name] < 330, (name, a.counts)


def test_each_fault_does_what_it_says() -> None:
    frames = _frames(3)
    assert FaultInjector(FaultSpec(drop=1.0), 1).outgoing(list(frames)) == []
    assert FaultInjector(FaultSpec(duplicate=1.0), 1).outgoing(list(frames)) == [
        f for f in frames for _ in range(2)
    ]
    reordered = FaultInjector(FaultSpec(reorder=1.0), 1)
    out = reordered.outgoing(list(frames)) + reordered.flush()
    assert out == [frames[1], frames[0], frames[2]]
    (flipped,) = FaultInjector(FaultSpec(corrupt=1.0), 1).outgoing(frames[:1])
    diff = int.from_bytes(flipped.data, "little") ^ int.from_bytes(frames[0].data, "little")
    assert bin(diff).count("1") == 1
    (cut,) = FaultInjector(FaultSpec(short_dlc=1.0), 1).outgoing(frames[:1])
    assert len(cut.data) < 8 and cut.data == frames[0].data[: len(cut.data)]
    assert not FaultInjector(FaultSpec(drop_in=1.0), 1).accept(frames[0])


def test_a_scenario_can_carry_faults(tmp_path) -> None:  # type: ignore[no-untyped-def]
    p = tmp_path / "lossy.toml"
    p.write_text('base = "default"\n[faults]\ndrop = 0.02\nreorder = 0.01\n')
    assert load_scenario(str(p)).faults == FaultSpec(drop=0.02, reorder=0.01)
    p.write_text('base = "default"\n[faults]\nsmoke = 0.02\n')
    with pytest.raises(ValueError, match="unknown fault 'smoke'"):
        load_scenario(str(p))


def test_lost_duplicated_reordered_and_cut_frames_do_not_change_a_lockstep_run(
    virtual_channel: str,
) -> None:
    """Each of these faults costs a retry; the run is the fault-free run, bit for bit."""
    world = load_scenario("default")
    with bench(world, virtual_channel + "a") as b:
        clean = play(b, duration_s=0.3)
    spec = FaultSpec(drop=0.02, drop_in=0.02, duplicate=0.02, reorder=0.02, short_dlc=0.02)
    with bench(world, virtual_channel + "b", faults=spec) as b:
        faulty = play(b, duration_s=0.3)
        retries = b.client.stats.step_retries
        counts = b.runner.faults.counts if b.runner.faults else {}
    assert not faulty.partial, faulty.stop_reason
    assert retries > 0 and all(counts[k] > 0 for k in ("drop", "duplicate", "reorder"))
    np.testing.assert_array_equal(faulty.q, clean.q)
    np.testing.assert_array_equal(faulty.tau, clean.tau)


def test_corrupted_feedback_is_survived_or_stopped_safely(virtual_channel: str) -> None:
    """A bit flipped at the source cannot be told from data: the run goes on (or a drive
    faults and the run stops, marked partial); it never crashes."""
    with bench(load_scenario("default"), virtual_channel, faults=FaultSpec(corrupt=0.01)) as b:
        rec = play(b, duration_s=0.5)
        assert b.runner.faults is not None and b.runner.faults.counts["corrupt"] > 0
    assert rec.cycles > 0
    assert rec.partial or rec.cycles == 500


# --- the fault options beyond frame faults --------------------------------------------------


def test_every_fault_option_parses_and_prints_back() -> None:
    text = (
        "drop=0.05,delay_s=0.002,jitter_s=0.001,bus_off=2:0.3+0.5/s:0.05,babble_hz=2000,"
        "babble_id=0x10,babble_count=500,encoder_noise_counts=2,stuck_encoder=2@1,"
        "encoder_dropout=1.5:0.1,feedback_dropout=3@0,torque_limit=3:20@0,payload=4:5"
    )
    spec = parse_faults(text)
    assert spec.bus_off == (Window(2.0, 0.3),)
    assert (spec.bus_off_rate_hz, spec.bus_off_rate_duration_s) == (0.5, 0.05)
    assert spec.babble_id == 0x10 and spec.babble_count == 500
    assert spec.stuck_encoder == DriveEvent(2.0, node=1)
    assert spec.encoder_dropout == DriveEvent(1.5, duration_s=0.1)
    assert spec.feedback_dropout == DriveEvent(3.0, node=0)
    assert spec.torque_limit == DriveEvent(3.0, value=20.0, node=0)
    assert spec.payload == DriveEvent(4.0, value=5.0)
    assert parse_faults(spec.as_text()) == spec
    assert spec.as_text() == text
    assert FaultSpec(drop=0.1).as_text() == "drop=0.1"


def test_bad_fault_values_are_named() -> None:
    for bad, fragment in (
        ("bus_off=2", "expects START:DURATION"),
        ("bus_off=2:0", "duration must be in (0, 3600] s"),
        ("bus_off=-1:0.1", "bus_off start must be in 0..1e6 s"),
        ("delay_s=2", "delay_s must be in [0, 1] s"),
        ("babble_hz=1e6", "babble_hz must be in [0, 20000]"),
        ("babble_count=2.5", "babble_count must be an integer"),
        ("babble_id=0x800", "11-bit identifier"),
        ("stuck_encoder=2:1", "expects T[@NODE]"),
        ("stuck_encoder=2@x", "node after '@' must be an integer"),
        ("torque_limit=3", "expects T:NM"),
        ("payload=1:2@0", "whole arm: no '@NODE'"),
        ("encoder_dropout=nan", "must be finite"),
    ):
        with pytest.raises(ValueError, match=re.escape(fragment)):
            parse_faults(bad)
    assert parse_faults("stuck_encoder=1@7").node_problem([0, 1]) == (
        "stuck_encoder names node 7, but the drives are [0, 1]"
    )


def test_a_command_line_overrides_only_what_it_names() -> None:
    scenario = parse_faults({"drop": 0.1, "bus_off": ["1:0.1", "2:0.2"]})
    merged = scenario.merged(parse_faults("drop=0,delay_s=0.003"))
    assert merged.drop == 0.0 and merged.delay_s == 0.003
    assert merged.bus_off == (Window(1.0, 0.1), Window(2.0, 0.2))
    assert merged.merged(FaultSpec()) == merged


def test_a_scenario_can_carry_every_kind_of_fault(tmp_path) -> None:  # type: ignore[no-untyped-def]
    p = tmp_path / "faulty.toml"
    p.write_text(
        'base = "default"\n[faults]\nbus_off = ["0.5:0.1"]\nstuck_encoder = 1.5\n'
        'torque_limit = "1:50@0"\nbabble_hz = 100\n'
    )
    faults = load_scenario(str(p)).faults
    assert faults.bus_off == (Window(0.5, 0.1),) and faults.stuck_encoder == DriveEvent(1.5)
    assert faults.torque_limit == DriveEvent(1.0, 50.0, node=0) and faults.babble_hz == 100.0
    p.write_text('base = "default"\n[faults]\nstuck_encoder = "1@5"\n')
    with pytest.raises(ValueError, match="stuck_encoder names node 5"):
        load_scenario(str(p))


def test_delay_line_holds_every_frame_delay_plus_minus_jitter_in_order() -> None:
    counts = dict.fromkeys(COUNT_NAMES, 0)
    line = DelayLine(0.004, 0.002, seed=3, counts=counts)
    frames = _frames(200)
    released: list[tuple[float, Frame]] = []
    for i, frame in enumerate(frames):
        now = i * 1e-4
        line.push([frame], now)
        released += [(now, f) for f in line.due(now)]
    t = 1.0
    released += [(t, f) for f in line.due(t)]
    assert [f for _, f in released] == frames  # first in, first out
    assert counts["delay"] == 200 and len(line) == 0
    # Each frame waits at least delay - jitter, and at most delay + jitter plus the 0.1 ms
    # polling step (FIFO can only make a frame wait for its predecessor, itself in bounds).
    waits = [t_out - frames.index(f) * 1e-4 for t_out, f in released[:-1] if t_out < t]
    assert min(waits) >= 0.002 - 1e-12 and max(waits) <= 0.006 + 1e-4 + 1e-12


def test_feedback_delay_publishes_the_sample_of_delay_earlier() -> None:
    counts = dict.fromkeys(COUNT_NAMES, 0)
    delay = FeedbackDelay(0.003, 0.0, seed=1, counts=counts)
    frames = _frames(10)
    got = [delay.select(k * 1000, [frames[k]]) for k in range(10)]
    assert got == [[frames[max(0, k - 3)]] for k in range(10)]
    assert counts["delay"] == 9  # every step after the first published an older sample
    jittery = FeedbackDelay(0.003, 0.002, seed=1, counts=counts)
    picks = [frames.index(jittery.select(k * 1000, [frames[k]])[0]) for k in range(10)]
    assert picks == sorted(picks)  # never older than the previous step's
    assert all(k - 5 <= p <= k - 1 or p == 0 for k, p in enumerate(picks) if k)


def test_bus_off_windows_fixed_and_random() -> None:
    counts = dict.fromkeys(COUNT_NAMES, 0)
    sched = BusOffSchedule(parse_faults("bus_off=0.002:0.003"), 1, counts)
    assert [sched.active(t) for t in range(0, 7000, 1000)] == [
        False,
        False,
        True,
        True,
        True,
        False,
        False,
    ]
    assert counts["bus_off_windows"] == 1
    spec = parse_faults("bus_off=0.5/s:0.01")
    a = dict.fromkeys(COUNT_NAMES, 0)
    b = dict.fromkeys(COUNT_NAMES, 0)
    sa, sb = BusOffSchedule(spec, 9, a), BusOffSchedule(spec, 9, b)
    ticks = range(0, 200 * 10**6, 1000)  # 200 s at 1 ms
    on_a = [t for t in ticks if sa.active(t)]
    assert on_a == [t for t in ticks if sb.active(t)]  # seeded: the same windows
    # Poisson at 0.5/s over ~200 s: 100 +- 5 sigma (sqrt(100) = 10).
    assert 50 < a["bus_off_windows"] < 150
    assert len(on_a) == pytest.approx(10 * a["bus_off_windows"], abs=a["bus_off_windows"])
    sa.reset()
    assert [t for t in range(0, 10**8, 1000) if sa.active(t)] == [t for t in on_a if t < 10**8]


def test_a_babbling_node_is_bounded_in_count(virtual_channel: str) -> None:
    listener = can.Bus(interface="virtual", channel=virtual_channel)
    spec = parse_faults("babble_hz=20000,babble_count=300,babble_id=0x7,babble_duration_s=5")
    try:
        with Babbler(
            lambda: can.Bus(interface="virtual", channel=virtual_channel), spec, 1, lambda: 0
        ) as babbler:
            deadline = time.monotonic() + 5
            while babbler.sent < 300 and time.monotonic() < deadline:
                time.sleep(0.01)
        got = []
        while (msg := listener.recv(0.0)) is not None:
            got.append(msg)
    finally:
        listener.shutdown()
    assert babbler.sent == 300 and len(got) == 300
    assert {(m.arbitration_id, m.dlc, m.is_extended_id) for m in got} == {(0x7, 8, False)}


def test_a_babbling_node_waits_for_its_start_and_stops_at_its_duration(
    virtual_channel: str,
) -> None:
    spec = parse_faults("babble_hz=1000,babble_count=100000,babble_duration_s=0.2,babble_start_s=1")
    sim_us = [0]
    babbler = Babbler(
        lambda: can.Bus(interface="virtual", channel=virtual_channel), spec, 1, lambda: sim_us[0]
    )
    with babbler:
        time.sleep(0.1)
        assert babbler.sent == 0 and babbler.started_at is None
        sim_us[0] = 1_000_000
        deadline = time.monotonic() + 5
        while babbler._thread is not None and babbler._thread.is_alive():
            assert time.monotonic() < deadline
            time.sleep(0.01)
    # At most rate x duration (+1 for the frame due at the start), whatever the scheduler did.
    assert 0 < babbler.sent <= 201


# --- the faults through the bench (lockstep, in one process) ------------------------------


def _run(
    world_faults: str,
    channel: str,
    duration_s: float = 0.4,
    following: float | None = None,
    babble: str | None = None,
) -> tuple[RunRecord, EmulatorCore]:
    """A lockstep run of the circle with ``world_faults`` injected at the emulator."""
    cfg = HostConfig()
    settings = RunSettings(duration_s=duration_s, max_following_error_rad=following)
    ref = load_trajectory("circle", cfg.arm).sample(np.arange(settings.cycles) / 1000.0)
    spec = parse_faults(world_faults) if world_faults else FaultSpec()
    with bench(load_scenario("default"), channel, faults=spec) as b:
        babbler = None
        if babble:
            babbler = Babbler(
                lambda: can.Bus(interface="virtual", channel=channel),
                parse_faults(babble),
                1,
                lambda: b.core.time_us,
            )
            babbler.__enter__()
        try:
            b.client.wait_present(5.0)
            b.client.sim_reset(ref.q[0], ref.dq[0])
            b.client.bring_up()
            rec = run_loop(b.client, make_controller("ctpd", "default", cfg.arm), ref, settings)
            b.client.idle_all()
        finally:
            if babbler is not None:
                babbler.stop()
                b.core.fault_counts["babble"] = babbler.sent
    return rec, b.core


def test_a_short_bus_off_is_held_through_and_a_long_one_stops_the_run(
    virtual_channel: str,
) -> None:
    short, core = _run("bus_off=0.1:0.02", virtual_channel + "a")
    # Steps 100..119 publish at t = 100..119 ms, inside the window: cycles 100..119 (each
    # reads its step's answer) run on held estimates, 1..20 cycles old, on both axes.
    assert not short.partial, short.stop_reason
    held = np.flatnonzero(short.held[:, 0])
    np.testing.assert_array_equal(held, np.arange(100, 120))
    np.testing.assert_array_equal(short.held[100:120, 0], np.arange(1, 21))
    np.testing.assert_array_equal(short.held[:, 0], short.held[:, 1])
    assert core.fault_counts["bus_off_windows"] == 1
    assert core.fault_counts["bus_off_frames"] >= 40 + 40  # 20 steps' estimates and commands
    long, core = _run("bus_off=0.1:0.3", virtual_channel + "b")
    # 100 held cycles are allowed (0.1 s at 1 kHz); the 101st, cycle 200, stops the run.
    assert long.partial and long.stop_kind == "feedback" and long.cycles == 200
    assert "no feedback from node 0 for 0.101 s" in long.stop_reason
    assert long.held[:, 0].max() == 100
    # No command reaches a bus-off drive: the last one (for step 100) arrived at 99 ms, so
    # each drive's own 100 ms watchdog disarms it at 199 ms, a step before the host stops.
    assert sorted((e.node_id, e.time_us, e.reason) for e in core.disarms) == [
        (0, 199_000, "WATCHDOG_TIMER_EXPIRED"),
        (1, 199_000, "WATCHDOG_TIMER_EXPIRED"),
    ]


def test_drive_faults_are_detected_and_end_in_a_safe_stop(virtual_channel: str) -> None:
    dropout, core = _run("encoder_dropout=0.1@0", virtual_channel + "a")
    # The encoder fails at t = 0.1 s: the drive disarms with MISSING_ESTIMATE in the next
    # step; the host hears of it from the next heartbeat (every 100 ms of simulated time).
    assert dropout.stop_kind == "drive-fault" and "MISSING_ESTIMATE" in dropout.stop_reason
    assert (core.disarms[0].node_id, core.disarms[0].time_us) == (0, 101_000)
    assert core.disarms[0].reason == "MISSING_ESTIMATE" and dropout.cycles == 200
    stuck, core = _run("stuck_encoder=0.1@0", virtual_channel + "b", 0.6, following=0.1)
    # The host runs on a frozen joint 1 until the reference is 0.1 rad away.
    assert stuck.stop_kind == "following-error" and "joint 1" in stuck.stop_reason
    assert 400 < stuck.cycles < 600
    assert core.fault_counts["stuck_encoder"] == 8 * (stuck.cycles - 100)  # 8 ticks a step
    # From a few PLL time constants after the freeze the estimate stands still (1 count).
    assert np.ptp(stuck.q_meas[120 : stuck.cycles, 0]) < 2 * np.pi / 65536
    assert np.ptp(stuck.q[120 : stuck.cycles, 0]) > 0.1  # while the arm moves on
    silent, core = _run("feedback_dropout=0.1@1", virtual_channel + "c")
    assert silent.stop_kind == "feedback" and "node 1" in silent.stop_reason
    assert silent.cycles == 201 and core.fault_counts["feedback_dropout"] == 101


def test_torque_limit_and_payload_change_act_on_the_arm(virtual_channel: str) -> None:
    clean, _ = _run("", virtual_channel + "a", duration_s=0.6)
    weak, core = _run("torque_limit=0.1:100@0", virtual_channel + "b", 0.6, following=0.1)
    # ~160 N·m of gravity on joint 1 against 100 N·m: the arm sags until the following
    # error stops the run.
    assert core.fault_counts["torque_limit"] > 0
    assert weak.stop_kind == "following-error" and weak.cycles < 600
    assert abs(weak.q[-1, 0] - weak.q_ref[-1, 0]) > 0.05  # joint 1 sagged
    heavy, core = _run("payload=0.1:10", virtual_channel + "c", duration_s=0.6)
    assert core.fault_counts["payload"] == 1 and not heavy.partial
    # Bit for bit the same run until the payload lands, different after.
    np.testing.assert_array_equal(heavy.q[:100], clean.q[:100])
    e_clean = np.abs(clean.q - clean.q_ref).max()
    assert np.abs(heavy.q[100:] - heavy.q_ref[100:]).max() > 2 * e_clean


def test_a_delayed_feedback_path_and_noise_repeat_exactly(virtual_channel: str) -> None:
    clean, _ = _run("", virtual_channel + "a")
    a, core = _run("delay_s=0.005,jitter_s=0.002,encoder_noise_counts=5", virtual_channel + "b")
    b, _ = _run("delay_s=0.005,jitter_s=0.002,encoder_noise_counts=5", virtual_channel + "c")
    assert core.fault_counts["delay"] == 400 and core.fault_counts["encoder_noise"] > 0
    np.testing.assert_array_equal(a.q, b.q)
    np.testing.assert_array_equal(a.tau, b.tau)
    assert not np.array_equal(a.q, clean.q)
    # The first estimates are the reset's, held until the delay has passed (3-7 steps).
    assert np.all(a.q_meas[1:3] == a.q_meas[0])


def test_a_babbling_node_costs_time_never_a_different_run(virtual_channel: str) -> None:
    clean, _ = _run("", virtual_channel + "a")
    babbled, core = _run(
        "", virtual_channel + "b", babble="babble_hz=5000,babble_count=1000,babble_duration_s=2"
    )
    assert core.fault_counts["babble"] > 100
    # Junk on 0x000 (node 0's Get_Version, which only drives send): ignored by the drive.
    junk = sum(n for e, n in core.cansimple.counts.items() if e.message == "Get_Version")
    assert core.stats.foreign_frames + junk >= core.fault_counts["babble"] - 10
    np.testing.assert_array_equal(babbled.q, clean.q)
    np.testing.assert_array_equal(babbled.tau, clean.tau)


def test_a_late_answer_to_a_retry_never_stands_in_for_a_lost_frame(
    bus_pair: tuple[can.BusABC, can.BusABC],
) -> None:
    """The emulator republishes step 1 (a retry answered late) while the host waits for
    step 2, whose answer lacks node 0's estimate: the stale estimate must not be used."""
    host_bus, drive_bus = bus_pair
    client = ArmClient(host_bus, HostConfig().joints)
    send = lambda m: drive_bus.send(message_from_frame(CODEC.encode(m)))  # noqa: E731
    for pos in (1.0, 1.0):  # step 1's answer, then its republication
        for node in (0, 1):
            send(EncoderEstimates(node, pos, 0.0))
            send(SimAxisTruth(node, pos, 0.0))
        send(SimStepDone(1, SimStatus.OK, 4))
    client.sim_step(1, 1000)
    send(EncoderEstimates(0, 5.0, 0.0))  # the late republication of step 1 ...
    send(SimAxisTruth(0, 5.0, 0.0))
    send(EncoderEstimates(1, 5.0, 0.0))
    send(SimAxisTruth(1, 5.0, 0.0))
    send(SimStepDone(1, SimStatus.OK, 4))
    send(SimAxisTruth(0, 2.0, 0.0))  # ... then step 2, node 0 silent (3 frames)
    send(EncoderEstimates(1, 2.0, 0.0))
    send(SimAxisTruth(1, 2.0, 0.0))
    send(SimStepDone(2, SimStatus.OK, 3))
    client.sim_step(2, 1000)
    # Both copies of step 1 that arrive while step 2 is awaited are stale: 8 frames.
    assert client.stats.stale_frames == 8 and client.stats.step_retries == 0
    a0, a1 = client.axes
    assert a0.encoder_frames == 1 and a0.motor_pos_rad == pytest.approx(1.0, abs=1e-6)
    assert a1.motor_pos_rad == pytest.approx(2.0, abs=1e-6)
    assert a0.truth_pos_rad == pytest.approx(2.0, abs=1e-6)


class _Absurd:
    """A controller whose output no frame can carry after 5 cycles (a corrupted estimate
    through a high-gain law does this: the campaign found it)."""

    name = "absurd"

    def __init__(self) -> None:
        self.k = 0

    def reset(self) -> None:
        self.k = 0

    def step(self, ref: object, meas: object, dt: float) -> np.ndarray:
        self.k += 1
        return np.array([1e40 if self.k > 5 else 0.0, 0.0])


def test_a_command_no_frame_can_carry_stops_the_run_safely(virtual_channel: str) -> None:
    cfg = HostConfig()
    settings = RunSettings(duration_s=0.05)
    ref = load_trajectory("circle", cfg.arm).sample(np.arange(settings.cycles) / 1000.0)
    with bench(load_scenario("default"), virtual_channel) as b:
        b.client.wait_present(5.0)
        b.client.sim_reset(ref.q[0], ref.dq[0])
        b.client.bring_up()
        rec = run_loop(b.client, _Absurd(), ref, settings)  # type: ignore[arg-type]
        b.client.idle_all()
    assert rec.stop_kind == "controller" and rec.cycles == 6
    assert "cannot be sent at t = 0.005 s" in rec.stop_reason


def test_an_estimate_that_cannot_be_true_is_held_like_a_missing_one() -> None:
    """A bit flip in a float's exponent turns 1 rad into 1e30; a flipped sign, into -1 rad:
    neither can follow from the last estimate at under 100 rad/s, so both are held."""
    from types import SimpleNamespace

    from host.run.hold import FeedbackHold

    axis = SimpleNamespace(encoder_frames=1, encoder_time=0.0, node_id=0)
    hold = FeedbackHold(SimpleNamespace(axes=[axis]), RunSettings())  # type: ignore[arg-type]
    held = np.zeros((6, 1), dtype=np.int32)
    got = []
    for k, (pos, vel) in enumerate(
        [(1.0, 0.5), (1.0005, 0.5), (1e30, 0.5), (-1.0, 0.5), (1.002, 1e4), (1.002, 0.5)]
    ):
        axis.encoder_frames += 1  # a new frame every cycle
        q, dq = np.array([pos]), np.array([vel])
        assert hold.update(q, dq, held[k]) is None
        got.append((float(q[0]), float(dq[0])))
    assert hold.implausible == 3
    np.testing.assert_array_equal(held[:, 0], [0, 0, 1, 2, 3, 0])
    assert got[2] == pytest.approx((1.0005 + 0.5 * 0.001, 0.5))
    assert got[4] == pytest.approx((1.0005 + 0.5 * 0.003, 0.5))
    assert got[5] == (1.002, 0.5)  # believable again: 1.5 mrad in 4 ms


def test_a_step_whose_feedback_no_frame_can_carry_is_answered_once() -> None:
    """The step has advanced physics when its feedback fails to encode: its answer is its
    Done alone, and a retry republishes that, never stepping again (a known gap, closed)."""
    from dbc import CodecError, SimStep

    core = EmulatorCore(load_scenario("default"), CODEC, "lockstep")

    def unencodable(*_: object, **__: object) -> list[Frame]:
        raise CodecError("no frame carries this")

    core._feedback_frames = unencodable  # type: ignore[method-assign]
    step = CODEC.encode(SimStep(1, 1000, 0))
    first = core.handle(step)
    again = core.handle(step)
    assert first == again and len(first) == 1
    assert CODEC.decode(first[0]) == SimStepDone(1, SimStatus.OK, 0)
    assert core.time_us == 1000 and core.stats.steps == 1 and core.stats.encode_failures == 1
