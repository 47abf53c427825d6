"""Truth off the bus: a lockstep run's true state through the emulator's truth record.

The steps ask the emulator (Sim_Step flag TRUTH_OFF_BUS) to write their truth frames to a
record instead of the bus; the host merges them after the run. The run must be the same,
to the bit, as with the truth on the bus, and an emulator without a record must go on
sending the frames.
"""

from __future__ import annotations

import math
import uuid
from pathlib import Path

import numpy as np

from dbc import Codec, Frame, SimAxisTruth, SimStep, SimStepFlag, is_sim_id
from drive_emulator import EmulatorCore, load_scenario
from drive_emulator.runner import TruthRecord
from host.run.loop import RunRecord
from host.run.truth import fill_truth, read_truth_record
from tests.bench_helpers import bench, play


def _truth_frames(frames: list[Frame], codec: Codec) -> list[SimAxisTruth]:
    return [m for f in frames if isinstance(m := codec.decode(f), SimAxisTruth)]


def test_the_flag_moves_the_truth_frames_to_the_sink_and_nothing_else_changes() -> None:
    codec = Codec()
    on_bus = EmulatorCore(load_scenario("default"), codec, "lockstep")
    off_bus = EmulatorCore(load_scenario("default"), codec, "lockstep")
    sink: list[tuple[int, Frame]] = []
    off_bus.truth_sink = lambda t_us, f: sink.append((t_us, f))
    for k in range(1, 6):
        a = on_bus.handle(codec.encode(SimStep(k, 1000, 0, 0)))
        b = off_bus.handle(codec.encode(SimStep(k, 1000, 0, int(SimStepFlag.TRUTH_OFF_BUS))))
        truth_a = [f for f in a if isinstance(codec.decode(f), SimAxisTruth)]
        assert len(truth_a) == 2 and _truth_frames(b, codec) == []
        assert [f for f in a if f not in truth_a][:-1] == b[:-1]  # the drives' frames
        assert codec.decode(b[-1]).n_frames == len(b) - 1  # Done counts what was sent
        # encoded after the answer, when the runner asks (or at the next frame at the latest)
        assert [f for t, f in sink if t == k * 1000] == []
        off_bus.flush_truth()
        assert [f for t, f in sink if t == k * 1000] == truth_a  # the same frames, recorded
    # A republish (retry) sends the step's frames again; its truth was recorded once.
    again = off_bus.handle(codec.encode(SimStep(5, 1000, 0, 3)))
    off_bus.flush_truth()
    assert _truth_frames(again, codec) == [] and len(sink) == 10


def test_a_step_whose_truth_was_not_flushed_hands_it_over_at_the_next_frame() -> None:
    codec = Codec()
    core = EmulatorCore(load_scenario("default"), codec, "lockstep")
    sink: list[tuple[int, Frame]] = []
    core.truth_sink = lambda t_us, f: sink.append((t_us, f))
    core.handle(codec.encode(SimStep(1, 1000, 0, int(SimStepFlag.TRUTH_OFF_BUS))))
    assert sink == []
    core.handle(codec.encode(SimStep(2, 1000, 0, int(SimStepFlag.TRUTH_OFF_BUS))))
    assert [t for t, _ in sink] == [1000, 1000]  # step 1's, before step 2 ran
    core.flush_truth()
    assert [t for t, _ in sink] == [1000, 1000, 2000, 2000]


def test_without_a_sink_the_flag_is_ignored() -> None:
    codec = Codec()
    core = EmulatorCore(load_scenario("default"), codec, "lockstep")
    frames = core.handle(codec.encode(SimStep(1, 1000, 0, int(SimStepFlag.TRUTH_OFF_BUS))))
    assert len(_truth_frames(frames, codec)) == 2


def test_a_run_with_its_truth_off_the_bus_is_the_same_run() -> None:
    world = load_scenario("default")
    with bench(world, f"truth-on-{uuid.uuid4().hex}") as b:
        on = play(b, duration_s=1.0).trimmed()
        frames_on = b.client.stats.frames_received - b.core.stats.step_retries * 5
    with bench(world, f"truth-off-{uuid.uuid4().hex}") as b:
        sink: list[tuple[int, Frame]] = []
        b.core.truth_sink = lambda t_us, f: sink.append((t_us, f))
        off = play(b, duration_s=1.0, truth_on_bus=False).trimmed()
        frames_off = b.client.stats.frames_received - b.core.stats.step_retries * 3
    assert not off.partial and off.cycles == on.cycles == 1000
    assert np.isnan(off.q[1:]).all() and not np.isnan(off.q[0]).any()  # cycle 0: the reset's
    assert fill_truth(off, sink, [0, 1], 1000) == 0
    for name in ("q", "dq", "q_meas", "dq_meas", "tau"):
        assert np.array_equal(getattr(off, name), getattr(on, name)), name
    # Two truth frames a step fewer on the bus (a republished answer, after a retry, is
    # 5 frames with the truth and 3 without).
    assert frames_on - frames_off == 2 * 1000


def test_the_record_file_round_trips_and_a_torn_line_is_skipped(tmp_path: Path) -> None:
    codec = Codec()
    path = tmp_path / "truth.csv"
    frames = [
        (k * 1000, codec.encode(SimAxisTruth(node, 0.1 * k + node, -0.2 * k)))
        for k in range(4)
        for node in (0, 1)
    ]
    record = TruthRecord(path)
    for t, frame in frames:
        record.sink(t, frame)
    record.close()
    with path.open("a", encoding="ascii") as f:
        f.write("4000,18ca07e0,00")  # a killed emulator's last line, cut short
    back = read_truth_record(path)
    assert [(t, f.arbitration_id, f.data) for t, f in back[:8]] == [
        (t, f.arbitration_id, f.data) for t, f in frames
    ]
    assert all(is_sim_id(f.arbitration_id) for _, f in back)
    assert read_truth_record(tmp_path / "none.csv") == []
    rec = RunRecord.empty(5)
    rec.cycles = 5
    rec.q[0] = rec.dq[0] = 7.0  # came over the bus: kept
    missing = fill_truth(rec, back, [0, 1], 1000)
    assert missing == 1  # cycle 4: its line was torn
    assert rec.q[0, 0] == 7.0
    assert rec.q[3, 1] == float(np.float32(0.1 * 3 + 1))  # what the frame carries
    assert math.isnan(rec.q[4, 0])


def test_the_runner_writes_the_record_after_each_answer(tmp_path: Path) -> None:
    """canarm-drive --truth-record: the file holds every step's truth once the emulator has
    stopped, and already while it runs (flushed after each answer is sent)."""
    world = load_scenario("default")
    with bench(world, f"truth-on-{uuid.uuid4().hex}") as b:
        on = play(b, duration_s=0.5).trimmed()
    path = tmp_path / "truth.csv"
    with bench(world, f"truth-file-{uuid.uuid4().hex}", truth_record=path) as b:
        off = play(b, duration_s=0.5, truth_on_bus=False).trimmed()
        while_running = read_truth_record(path)
    assert len(while_running) >= 2 * (off.cycles - 1)  # every answered step, flushed
    assert fill_truth(off, read_truth_record(path), [0, 1], 1000) == 0
    assert np.array_equal(off.q, on.q) and np.array_equal(off.dq, on.dq)
