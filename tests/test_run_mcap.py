"""run.mcap (host.run.runlog) and python-can's ``.mcap`` format (dbc.transport.mcap): every
channel's messages valid against its JSON schema, every frame of bus.log once (on its decoded
topic or /can/frames; converted back, byte for byte, in order by its sequence), every DBC
signal of every decodable frame, the per-cycle topics equal to trace.csv, the metadata, the
reader through python-can, a file that cannot be written, and the size of a 60 s run."""

from __future__ import annotations

import json
import subprocess
import sys
import tomllib
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import can
import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from dbc import load_database
from dbc.transport.mcap import (
    FRAME_FIELDS,
    FRAME_MARK,
    FRAME_SCHEMA,
    FRAMES_TOPIC,
    McapReader,
    McapWriter,
    carries_frames,
    frame_json,
)
from drive_emulator.inprocess import EmulatedDrives
from host.api import play
from host.config import HostConfig
from host.run import channels
from host.run.can_topics import DecodedTopics
from host.run.loop import RunRecord
from host.run.output import read_trace
from host.run.runlog import Timeline

ROOT = Path(__file__).resolve().parents[1]
CANARM = [sys.executable, "-c", "from host.cli.main import main; main()"]
SIZE_BUDGET_MB = 25.0
"""A 60 s, 1 kHz AT2FSMC run's run.mcap at most (measured 23.1 MB): about 11 messages a
cycle (6 frames on their decoded topics, 4 per-cycle topics, the controller's); the
payloads and the MCAP message records' own times and frame sequences (docs/run-logs.md)."""


def _play(out: Path, *args: str) -> None:
    done = subprocess.run(
        [*CANARM, "play", "--out", str(out), "--quiet", *args],
        capture_output=True, text=True, timeout=600, cwd=ROOT,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr


def _messages(path: Path) -> dict[str, list[Any]]:
    """topic -> [(schema, channel, message)] in file order."""
    out: dict[str, list[Any]] = defaultdict(list)
    with open(path, "rb") as fh:
        for schema, channel, message in make_reader(fh).iter_messages(log_time_order=False):
            out[channel.topic].append((schema, channel, message))
    return out


_TYPES = {
    "number": (int, float),
    "integer": (int,),
    "string": (str,),
    "boolean": (bool,),
    "null": (type(None),),
    "object": (dict,),
}


def _check(value: Any, schema: dict[str, Any], where: str) -> None:
    """A small JSON Schema check (jsonschema is not installed): types, required fields,
    patternProperties' types (booleans are not numbers)."""
    types = schema.get("type")
    if types is not None:
        names = [types] if isinstance(types, str) else types
        ok = any(
            isinstance(value, _TYPES[n]) and not (n in ("number", "integer") and value is True)
            and not (n in ("number", "integer") and value is False)
            for n in names
        )  # fmt: skip
        assert ok, f"{where}: {value!r} is not {names}"
    if isinstance(value, dict):
        for name in schema.get("required", []):
            assert name in value, f"{where}: {name} missing"
        props = schema.get("properties", {})
        for name, v in value.items():
            if name in props:
                _check(v, props[name], f"{where}.{name}")
                continue
            patterns = [s for p, s in schema.get("patternProperties", {}).items() if p[1:] in name]
            assert patterns or schema.get("additionalProperties", True), f"{where}: {name}"
            for sub in patterns:
                _check(v, sub, f"{where}.{name}")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("run") / "at2fsmc"
    _play(out, "--duration", "0.5", "--controller", "at2fsmc")
    return out


@pytest.mark.crossprocess
def test_every_message_of_every_channel_validates_against_its_schema(run_dir: Path) -> None:
    topics = _messages(run_dir / "run.mcap")
    for required in (*channels.CYCLE_TOPICS, FRAMES_TOPIC, channels.TOPIC_DRIVES, "/faults",
                     "/run/info", "/controller/at2fsmc", "/controller/at2fsmc/fuzzy",
                     "/can/axis0/Get_Encoder_Estimates", "/can/sim/Step_Done"):  # fmt: skip
        assert required in topics, required
    for topic, items in topics.items():
        schema_record, channel, _ = items[0]
        assert schema_record.encoding == "jsonschema" and channel.message_encoding == "json"
        schema = json.loads(schema_record.data)
        assert schema["type"] == "object" and schema["properties"], topic
        for _, _, message in items:
            _check(json.loads(message.data), schema, topic)
    # the fuzzy system's wide signals: every 20th cycle, 25 rules a joint
    fuzzy = [json.loads(m.data) for _, _, m in topics["/controller/at2fsmc/fuzzy"]]
    assert [round(f["t"] * 1000) for f in fuzzy] == list(range(0, 500, 20))
    assert {"f_lo_2_25", "f_hi_1_1", "q_hat_2_25", "y_l_1", "y_r_2"} <= fuzzy[0].keys()
    assert all(f["f_lo_1_1"] <= f["f_hi_1_1"] for f in fuzzy)


@pytest.mark.crossprocess
def test_the_frames_convert_back_to_bus_log_byte_for_byte(run_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "back.log"
    writer = can.CanutilsLogWriter(out, channel="elsewhere")  # each frame's own channel wins
    with McapReader(run_dir / "run.mcap") as reader:
        for msg in reader:
            writer.on_message_received(msg)
    writer.stop()
    assert out.read_bytes() == (run_dir / "bus.log").read_bytes()


@pytest.mark.crossprocess
def test_every_signal_of_every_decodable_frame_is_on_its_topic(run_dir: Path) -> None:
    db = load_database()
    want: Counter[str] = Counter()
    for msg in can.LogReader(str(run_dir / "bus.log")):
        if msg.is_remote_frame:
            continue
        try:
            dbc_msg = db.get_message_by_frame_id(msg.arbitration_id)
        except KeyError:
            continue
        want[dbc_msg.name] += len(dbc_msg.decode(bytes(msg.data)))
    topics = _messages(run_dir / "run.mcap")
    got: Counter[str] = Counter()
    carrying: dict[str, int] = {}  # topic -> frames on it
    sequences: list[int] = []
    for topic, items in topics.items():
        if carries_frames(items[0][0], topic):
            carrying[topic] = len(items)
            sequences += [m.sequence for _, _, m in items]
        else:
            assert {m.sequence for _, _, m in items} == {0}, topic  # unused: 0
        if topic.startswith("/can/") and topic != FRAMES_TOPIC:
            assert topic in carrying, topic
            for _, _, m in items:
                fields = json.loads(m.data)
                assert set(FRAME_FIELDS) <= fields.keys(), topic  # the frame itself
                got[topic] += sum(1 for k in fields if k != "t" and k not in FRAME_FIELDS
                                  and not k.endswith("_name"))  # fmt: skip
    assert sum(got.values()) == sum(want.values()) > 0
    assert got["/can/axis1/Get_Encoder_Estimates"] == want["Axis1_Get_Encoder_Estimates"]
    assert got["/can/sim/Step"] == want["Sim_Step"]
    meta = _metadata(run_dir / "run.mcap")
    counts = {k: int(v) for k, v in meta["run_mcap"].items()}
    assert counts["decoded_signals"] == sum(want.values())
    assert counts["decoded"] + counts["remote"] + counts["unknown_id"] + counts["undecodable"] \
        == counts["frames"] == sum(carrying.values())  # fmt: skip
    # each frame once: /can/frames holds the frames that do not decode, the sequences count
    # the bus log's frames
    assert len(topics[FRAMES_TOPIC]) == counts["frames"] - counts["decoded"] > 0
    assert sorted(sequences) == list(range(counts["frames"]))
    assert all(json.loads(m.data)["is_remote_frame"] for _, _, m in topics[FRAMES_TOPIC])


@pytest.mark.crossprocess
def test_the_per_cycle_topics_equal_the_trace_row_by_row(run_dir: Path) -> None:
    trace = read_trace(run_dir / "trace.csv")
    topics = _messages(run_dir / "run.mcap")
    n = len(trace["t"])

    def column(topic: str, field: str) -> np.ndarray:
        rows = [json.loads(m.data)[field] for _, _, m in topics[topic]]
        return np.array([np.nan if v is None else v for v in rows], dtype=float)

    assert len(topics[channels.TOPIC_STATE]) == n == 500
    np.testing.assert_array_equal(np.round(column(channels.TOPIC_STATE, "t"), 6), trace["t"])

    def same(got: np.ndarray, want: np.ndarray, name: str) -> None:
        """run.mcap's floats have 9 significant digits: a relative error of at most 5e-9."""
        np.testing.assert_allclose(got, want, rtol=5e-9, atol=0.0, err_msg=name)
        assert np.array_equal(np.isnan(got), np.isnan(want)), name

    for name in ("q1", "q2", "dq1", "dq2", "q1_meas", "q2_meas", "dq1_meas", "dq2_meas"):
        same(column(channels.TOPIC_STATE, name), trace[name], name)
    for j in ("1", "2"):
        same(column(channels.TOPIC_REFERENCE, f"q{j}"), trace[f"q{j}_ref"], f"q{j}_ref")
        same(column(channels.TOPIC_TORQUE, f"tau{j}"), trace[f"tau{j}"], f"tau{j}")
        e = column(channels.TOPIC_ERROR, f"e{j}")
        same(e, trace[f"q{j}"] - trace[f"q{j}_ref"], f"e{j}")
    # log_time: the first cycle's wall clock + simulated time; publish_time: each one's
    state = [m for _, _, m in topics[channels.TOPIC_STATE]]
    steps = np.diff([m.log_time for m in state])
    assert set(steps.tolist()) == {1_000_000}  # 1 ms apart exactly, in ns
    assert state[0].publish_time == state[0].log_time
    assert all(b.publish_time >= a.publish_time for a, b in zip(state, state[1:], strict=False))


def _metadata(path: Path) -> dict[str, dict[str, str]]:
    with open(path, "rb") as fh:
        return {m.name: dict(m.metadata) for m in make_reader(fh).iter_metadata()}


@pytest.mark.crossprocess
def test_the_metadata_is_there(run_dir: Path) -> None:
    meta = _metadata(run_dir / "run.mcap")
    assert meta["run"]["controller"] == "at2fsmc" and meta["run"]["scenario"] == "default"
    assert meta["run"]["seed"] == "0" and meta["run"]["preset"] == "paper"
    for name in ("canarm", "python-can", "numpy", "pymunk"):
        assert meta["versions"][name]
    assert float(meta["arm"]["l1_m"]) == HostConfig().arm.l1_m  # the arm the host ran with
    assert float(meta["arm"]["m2_kg"]) == HostConfig().arm.m2_kg
    metrics = json.loads((run_dir / "metrics.json").read_text(encoding="utf-8"))
    assert float(meta["metrics"]["rms_cartesian_error_m"]) == metrics["rms_cartesian_error_m"]
    assert metrics["run_mcap"] == "run.mcap"
    with open(run_dir / "run.mcap", "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_header().library.startswith("canarm")
        assert reader.get_header().profile == ""
    info = json.loads(_messages(run_dir / "run.mcap")["/run/info"][0][2].data)
    assert info["run"]["controller"] == "at2fsmc"
    faults = [json.loads(m.data) for _, _, m in _messages(run_dir / "run.mcap")["/faults"]]
    assert faults[0]["event"] == "summary" and faults[0]["count_drop"] == 0
    assert {f["node"] for f in faults if f["event"] == "disarm"} == {0, 1}


def _handmade() -> list[can.Message]:
    return [
        can.Message(timestamp=1797889035.10178, arbitration_id=0x001, is_extended_id=False,
                    is_remote_frame=True, dlc=8, channel="can0", is_rx=False),
        can.Message(timestamp=1797889035.2, arbitration_id=0x18CA0001, is_extended_id=True,
                    data=b"\x01\x02\x03\x04\xe8\x03\x02\x00", channel=None),
        can.Message(timestamp=1797889035.25, is_error_frame=True, channel=1, dlc=0),
        can.Message(timestamp=1797889035.3, arbitration_id=0x123, is_fd=True, bitrate_switch=True,
                    error_state_indicator=True, data=bytes(range(64)), channel="vcan1"),
        can.Message(timestamp=0.1 + 0.2, arbitration_id=0x7FF, is_extended_id=False,
                    data=b"", dlc=0, is_rx=True),
    ]  # fmt: skip


def test_the_python_can_writer_and_reader_round_trip_every_field(tmp_path: Path) -> None:
    sent = _handmade()
    with McapWriter(tmp_path / "x.mcap") as writer:
        for msg in sent:
            writer.on_message_received(msg)
    with McapReader(tmp_path / "x.mcap") as reader:
        back = list(reader)
    assert len(back) == len(sent)
    for a, b in zip(sent, back, strict=True):
        for field in ("timestamp", "arbitration_id", "is_extended_id", "is_remote_frame",
                      "is_error_frame", "is_rx", "dlc", "channel", "is_fd", "bitrate_switch",
                      "error_state_indicator"):  # fmt: skip
            assert getattr(a, field) == getattr(b, field), field
        assert bytes(a.data) == bytes(b.data)
    with open(tmp_path / "x.mcap", "rb") as fh:  # log and publish time: the timestamp, ns
        found = list(make_reader(fh).iter_messages(log_time_order=False))
    assert [m.sequence for _, _, m in found] == list(range(5))
    assert found[1][2].log_time == found[1][2].publish_time == 1797889035_200000000


def test_the_reader_takes_the_frames_of_every_marked_topic_in_sequence_order(
    tmp_path: Path,
) -> None:
    sent = _handmade()
    marked = {**FRAME_SCHEMA, "title": "mine"}
    unmarked = {k: v for k, v in FRAME_SCHEMA.items() if k != FRAME_MARK}
    with open(tmp_path / "z.mcap", "wb") as fh:
        w = Writer(fh)
        w.start(profile="", library="test")
        ids = []
        for topic, schema in (("/a", marked), ("/b", marked), ("/c", unmarked)):
            sid = w.register_schema(str(schema["title"]), "jsonschema", json.dumps(schema).encode())
            ids.append(w.register_channel(topic, "json", sid))
        # frames 4, 0, 2 on /a, then 3, 1 on /b, written with log times backwards
        for n, (cid, i) in enumerate([(0, 4), (0, 0), (0, 2), (1, 3), (1, 1), (2, 0)]):
            w.add_message(ids[cid], 10**9 - n, frame_json(sent[i]), 0, i)
        w.finish()
    back = list(McapReader(tmp_path / "z.mcap"))
    assert [m.timestamp for m in back] == [m.timestamp for m in sent]  # /c ignored


def test_python_can_finds_the_format_by_its_suffix(tmp_path: Path) -> None:
    points = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    groups = points["project"]["entry-points"]
    assert groups["can.io.message_writer"] == {".mcap": "dbc.transport.mcap:McapWriter"}
    assert groups["can.io.message_reader"] == {".mcap": "dbc.transport.mcap:McapReader"}
    # python-can's own lookup, as the installed entry points feed it
    from can.io import logger, player

    logger.MESSAGE_WRITERS.setdefault(".mcap", McapWriter)
    player.MESSAGE_READERS.setdefault(".mcap", McapReader)
    with can.Logger(str(tmp_path / "y.mcap")) as log:
        assert isinstance(log, McapWriter)
        for msg in _handmade():
            log.on_message_received(msg)
    read = list(can.LogReader(str(tmp_path / "y.mcap")))
    assert [m.arbitration_id for m in read] == [m.arbitration_id for m in _handmade()]


def test_an_in_process_run_holds_its_bus_log_and_a_failed_write_is_one_line(
    virtual_channel: str, tmp_path: Path
) -> None:
    blocked = tmp_path / "b"
    (blocked / "run.mcap.part").mkdir(parents=True)  # run.mcap cannot be written there
    with (
        EmulatedDrives(virtual_channel),
        can.Bus(interface="virtual", channel=virtual_channel) as bus,
    ):
        good = play(bus, "ctpd", duration_s=0.2, out=tmp_path / "a")
        bad = play(bus, "ctpd", duration_s=0.2, out=blocked)
    assert good.metrics["run_mcap"] == "run.mcap"
    frames = list(McapReader(tmp_path / "a" / "run.mcap"))
    logged = list(can.LogReader(str(tmp_path / "a" / "bus.log")))
    assert [(m.timestamp, m.arbitration_id, bytes(m.data), m.is_rx) for m in frames] == [
        (m.timestamp, m.arbitration_id, bytes(m.data), m.is_rx) for m in logged
    ]
    why = bad.metrics["run_mcap"]
    assert why.startswith("not written: ") and "\n" not in why
    assert not (blocked / "run.mcap").exists() and (blocked / "trace.csv").exists()
    np.testing.assert_array_equal(good.trace["tau1"], bad.trace["tau1"])


def test_the_decoder_counts_what_it_cannot_decode() -> None:
    topics = DecodedTopics()
    assert topics.decode(can.Message(arbitration_id=0x001, is_remote_frame=True,
                                     is_extended_id=False)) is None  # fmt: skip
    assert topics.decode(can.Message(arbitration_id=0x1FFFFFFF, data=b"1")) is None
    assert topics.decode(can.Message(arbitration_id=0x009, is_extended_id=False,
                                     data=b"\x00")) is None  # fmt: skip
    node5 = topics.decode(can.Message(arbitration_id=5 << 5 | 0x01, is_extended_id=False,
                                      data=bytes([0, 0, 0, 0, 8, 0, 0, 0])))  # fmt: skip
    assert node5 is not None and node5.topic == "/can/axis5/Heartbeat"
    assert '"Axis_State":8,"Axis_State_name":"CLOSED_LOOP_CONTROL"' in node5.json_fields
    assert topics.counts == {"decoded": 1, "remote": 1, "unknown_id": 1, "undecodable": 1}


@pytest.mark.crossprocess
def test_a_60_s_run_mcap_stays_within_its_budget(tmp_path: Path) -> None:
    out = tmp_path / "long"
    _play(out, "--duration", "60", "--controller", "at2fsmc")
    size_mb = (out / "run.mcap").stat().st_size / 1e6
    metrics = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    print(
        f"run.mcap of a 60 s run: {size_mb:.1f} MB, written in {metrics['run_mcap_write_s']:.1f} s"
    )
    assert metrics["cycles"] == 60000 and metrics["run_mcap"] == "run.mcap"
    assert size_mb <= SIZE_BUDGET_MB
    with open(out / "run.mcap", "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert summary is not None and summary.statistics is not None
    by_topic = {summary.channels[c].topic: n for c, n in
                summary.statistics.channel_message_counts.items()}  # fmt: skip
    assert by_topic[channels.TOPIC_STATE] == 60000


def test_a_frames_simulated_time_stays_in_its_cycle() -> None:
    rec = RunRecord.empty(3)
    rec.t[:] = [0.0, 0.001, 0.002]
    rec.wall_t[:] = [100.0, 100.0105, 100.0107]  # cycle 0 took 10.5 ms of wall time
    rec.cycles = 3
    line = Timeline.of(rec, 0.001, 0.0)
    assert line.anchor_ns == 100_000_000_000
    walls = np.array([99.9995, 100.0002, 100.009, 100.0106, 100.0108, 100.5])
    np.testing.assert_allclose(
        line.sim_times(walls),
        [-0.0005, 0.0002, 0.000999, 0.0011, 0.0021, 0.4913],  # capped at 0.999 of a period
        rtol=0,
        atol=1e-9,  # float rounding of the wall clocks' differences only
    )
    assert line.log_ns(0.002) == 100_002_000_000


@pytest.mark.crossprocess
def test_canarm_replay_takes_the_run_mcap(run_dir: Path, tmp_path: Path) -> None:
    done = subprocess.run(
        [*CANARM, "replay", str(run_dir / "run.mcap"), "--out", str(tmp_path / "replay")],
        capture_output=True, text=True, timeout=300, cwd=ROOT,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "replay identical: 1 reset(s), 500 steps" in done.stdout


def test_the_chunks_are_compressed_at_canarm_level_and_mcap_is_left_as_it_was() -> None:
    """While run.mcap is written, mcap's writer compresses at ZSTD_LEVEL (its own default is
    zstd's 3); afterwards its module is its own again, and the level's chunks decompress."""
    import mcap.writer as mcap_writer
    import zstandard

    from host.run import runlog

    chunk = b"".join(b'{"t":%d,"q1":0.%09d}' % (i, i * 7919 % 10**9) for i in range(20_000))
    with runlog._zstd_level(runlog.ZSTD_LEVEL):
        at_level = mcap_writer.zstandard.compress(chunk)
    assert mcap_writer.zstandard is zstandard
    assert zstandard.decompress(at_level) == chunk
    assert len(at_level) < len(zstandard.compress(chunk))  # level 9 against the default 3
