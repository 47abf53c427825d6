"""dbc.endpoints: ODrive's flat_endpoints.json and the RxSdo / TxSdo frames of its
can_param_access.py, byte for byte."""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path

import pytest

from dbc import Frame
from dbc.endpoints import (
    DriveVersion,
    Endpoint,
    EndpointTableError,
    SdoValueError,
    decode_tx_sdo,
    decode_version,
    encode_read,
    encode_write,
    float32,
    load_table,
    parse_table,
    same_value,
    version_request,
)

EXCERPT = Path(__file__).parent / "data" / "odrive-micro-0.6.10-flat_endpoints-excerpt.json"


def test_odrives_published_file_loads() -> None:
    table = load_table(EXCERPT)
    doc = json.loads(EXCERPT.read_text(encoding="utf-8"))
    assert (table.fw_version, table.hw_version) == ("0.6.10", "6.2.0")
    assert len(table) == len(doc["endpoints"])
    assert table.get("axis0.config.motor.torque_constant") == Endpoint(
        "axis0.config.motor.torque_constant", 259, "float"
    )
    save = table.get("save_configuration")
    assert save is not None and save.is_function and save.outputs == (("success", "bool"),)
    assert [e.id for e in table.endpoints] == sorted(e["id"] for e in doc["endpoints"].values())
    serial = table.get("serial_number")
    assert serial is not None and serial.size_bytes == 8 and not serial.sdo_readable
    assert "ibus" in table and "no.such" not in table and table.get("no.such") is None


@pytest.mark.parametrize(
    ("doc", "problem"),
    [
        ([], "not a flat_endpoints.json (the top level is no object)"),
        ({"hw_version": "6.2.0", "endpoints": {}}, "'fw_version' missing or not a string"),
        ({"fw_version": "0.6.10", "hw_version": "6.2.0"}, "'endpoints' missing, empty or not"),
        (
            {"fw_version": "0.6.10", "hw_version": "6.2.0", "endpoints": {"a": {"id": -1}}},
            "endpoint 'a': 'id' must be an integer 0..65535, got -1",
        ),
        (
            {"fw_version": "0.6.10", "hw_version": "6.2.0", "endpoints": {"a": {"id": True}}},
            "endpoint 'a': 'id' must be an integer 0..65535, got True",
        ),
        (
            {"fw_version": "0.6.10", "hw_version": "6.2.0", "endpoints": {"a": {"id": 3}}},
            "endpoint 'a': 'type' must be a string, got None",
        ),
        (
            {
                "fw_version": "0.6.10",
                "hw_version": "6.2.0",
                "endpoints": {"a": {"id": 3, "type": "float"}, "b": {"id": 3, "type": "bool"}},
            },
            "endpoints 'a' and 'b' share ID 3",
        ),
        (
            {
                "fw_version": "0.6.10",
                "hw_version": "6.2.0",
                "endpoints": {"f": {"id": 3, "type": "function", "inputs": [{"name": 1}]}},
            },
            "function 'f': 'inputs' must be a list of {name, type}",
        ),
    ],
)
def test_a_malformed_table_is_refused_in_one_line_naming_the_file(
    doc: object, problem: str
) -> None:
    with pytest.raises(EndpointTableError) as err:
        parse_table(doc, "x.json")
    assert str(err.value).startswith(f"x.json: {problem}")


def test_an_unreadable_or_non_json_file_is_refused(tmp_path: Path) -> None:
    with pytest.raises(EndpointTableError, match=r"missing\.json: cannot read: "):
        load_table(tmp_path / "missing.json")
    (tmp_path / "t.json").write_text("{", encoding="utf-8")
    with pytest.raises(EndpointTableError, match=r"t\.json: not JSON: "):
        load_table(tmp_path / "t.json")


def test_get_version_request_and_reply() -> None:
    assert version_request(3) == Frame(3 << 5, b"", is_remote=True, dlc=8)  # RTR
    reply = Frame(3 << 5, bytes([2, 6, 2, 0, 0, 6, 11, 0]))
    assert decode_version(reply, 3) == DriveVersion(3, "0.6.11", "6.2.0", 0)
    assert decode_version(reply, 4) is None
    assert decode_version(Frame(3 << 5, b""), 3) is None  # the request (our echo)
    assert decode_version(Frame(3 << 5, b"", is_remote=True, dlc=8), 3) is None
    assert DriveVersion(3, "0.6.11", "6.2.0").fw_tuple == (0, 6, 11)


def test_a_table_is_for_exactly_one_firmware_and_hardware() -> None:
    table = load_table(EXCERPT)
    assert table.mismatch(DriveVersion(0, "0.6.10", "6.2.0")) is None
    assert table.mismatch(DriveVersion(0, "0.6.11", "6.2.0")) == (
        f"the drive reports firmware 0.6.11, hardware 6.2.0; {EXCERPT} is for firmware 0.6.10, "
        "hardware 6.2.0"
    )
    assert table.mismatch(DriveVersion(0, "0.6.10", "4.4.58")) is not None
    assert "unreleased build" in str(table.mismatch(DriveVersion(0, "0.6.10", "6.2.0", 1)))


KT = Endpoint("axis0.config.motor.torque_constant", 259, "float")
WATCHDOG = Endpoint("axis0.config.enable_watchdog", 201, "bool")
RATE = Endpoint("axis0.config.can.heartbeat_msg_rate_ms", 231, "uint32")
MODE = Endpoint("axis0.controller.config.control_mode", 382, "uint8")


def test_reads_are_dlc_4_and_writes_4_plus_the_types_size() -> None:
    assert encode_read(1, KT) == Frame(1 << 5 | 4, bytes([0, 3, 1, 0]))
    assert encode_write(1, KT, 2.5) == Frame(
        1 << 5 | 4, b"\x01\x03\x01\x00" + struct.pack("<f", 2.5)
    )
    assert encode_write(1, WATCHDOG, True).data == bytes([1, 201, 0, 0, 1])
    assert encode_write(1, RATE, 50).data == bytes([1, 231, 0, 0, 50, 0, 0, 0])
    assert encode_write(1, MODE, 1).data == bytes([1, 0x7E, 1, 0, 1])


@pytest.mark.parametrize(
    ("endpoint", "value", "problem"),
    [
        (WATCHDOG, 2, " is a bool (0 or 1), got 2"),
        (MODE, 256, ": 256 is out of a uint8's range"),
        (RATE, -1, ": -1 is out of a uint32's range"),
        (RATE, 1.5, " is a uint32, got 1.5"),
        (KT, "4", " is a float, got '4'"),
        (Endpoint("reboot", 609, "function"), 0, " is a function: no value to read or write"),
    ],
)
def test_a_value_the_type_cannot_carry_is_refused(
    endpoint: Endpoint, value: object, problem: str
) -> None:
    with pytest.raises(SdoValueError) as err:
        encode_write(0, endpoint, value)  # type: ignore[arg-type]
    assert str(err.value) == endpoint.name + problem


def test_a_uint64_cannot_be_read_through_a_txsdo() -> None:
    with pytest.raises(SdoValueError, match="wider than a TxSdo's 4 value bytes"):
        encode_read(0, Endpoint("serial_number", 5, "uint64"))


def test_txsdo_values_by_type() -> None:
    def tx(node: int, eid: int, value: bytes) -> Frame:
        return Frame(node << 5 | 5, bytes([0]) + eid.to_bytes(2, "little") + bytes([0]) + value)

    assert decode_tx_sdo(tx(0, 259, struct.pack("<f", 4.0)), 0, KT) == 4.0
    assert decode_tx_sdo(tx(0, 201, b"\x01\x00\x00\x00"), 0, WATCHDOG) is True
    assert decode_tx_sdo(tx(0, 231, (100).to_bytes(4, "little")), 0, RATE) == 100
    assert decode_tx_sdo(tx(0, 382, b"\x01"), 0, MODE) == 1  # a reply as long as its type
    assert decode_tx_sdo(tx(0, 259, b"\x00\x00"), 0, KT) is None  # too short for a float
    assert decode_tx_sdo(tx(0, 260, struct.pack("<f", 4.0)), 0, KT) is None  # another endpoint
    assert decode_tx_sdo(tx(1, 259, struct.pack("<f", 4.0)), 0, KT) is None  # another node
    assert decode_tx_sdo(encode_read(0, KT), 0, KT) is None  # our own RxSdo (an echo)


def test_values_compare_as_the_drive_stores_them() -> None:
    assert same_value(KT, 0.1, float32(0.1)) and not same_value(KT, 0.1, 0.1000001)
    assert same_value(KT, math.nan, math.nan)
    assert same_value(WATCHDOG, True, 1) and not same_value(RATE, 100, 50)
    assert float32(1e39) == math.inf and float32(-1e39) == -math.inf
