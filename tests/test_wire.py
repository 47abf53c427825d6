"""dbc.wire: exact classic-CAN bit counts, checked by hand, against an independent
implementation written here in another style, and against the known bounds."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbc import Codec, EncoderEstimates, Estop, Frame, Heartbeat, RemoteRequest, SetInputTorque
from dbc.ids import CMD_GET_ENCODER_ESTIMATES
from dbc.wire import (
    INTERFRAME_SPACE_BITS,
    bus_load,
    crc15,
    frame_bits,
    frame_bits_bounds,
    max_control_rate_hz,
    schedule_load,
    stuff,
    stuffed_region,
    wire_bits,
)

# --------------------------------------------------------------------------------------------
# A second implementation: bit lists, the Bosch CAN 2.0 spec's CRC shift register, and
# stuffing by looking back at the last five bits sent.
# --------------------------------------------------------------------------------------------


def msb_first(value: int, width: int) -> list[int]:
    return [(value >> (width - 1 - i)) & 1 for i in range(width)]


def crc_register(bits: list[int]) -> int:
    """CAN 2.0 part A, section 3.1.1.6: CRC_RG shifted left, XOR 0x4599 when CRCNXT."""
    reg = 0
    for nxt in bits:
        crc_nxt = nxt ^ ((reg >> 14) & 1)
        reg = (reg << 1) & 0x7FFF
        if crc_nxt:
            reg ^= 0x4599
    return reg


def reference_frame(ident: int, data: bytes, ext: bool, rtr: bool, dlc: int) -> list[int]:
    fields: list[list[int]] = [[0]]  # SOF
    if ext:
        fields += [msb_first(ident >> 18, 11), [1], [1], msb_first(ident & 0x3FFFF, 18)]
        fields += [[int(rtr)], [0], [0]]  # RTR, r1, r0
    else:
        fields += [msb_first(ident, 11), [int(rtr)], [0], [0]]  # ID, RTR, IDE, r0
    fields.append(msb_first(dlc, 4))
    if not rtr:
        fields += [msb_first(byte, 8) for byte in data]
    region = [b for f in fields for b in f]
    region += msb_first(crc_register(region), 15)
    sent: list[int] = []
    for bit in region:
        sent.append(bit)
        if len(sent) >= 5 and len(set(sent[-5:])) == 1:
            sent.append(1 - bit)  # the stuff bit
    # CRC delimiter, ACK slot (recessive as sent), ACK delimiter, EOF, intermission
    return sent + [1] + [1, 1] + [1] * 7 + [1] * 3


def reference_bits(
    ident: int, data: bytes, ext: bool, rtr: bool = False, dlc: int | None = None
) -> int:
    code = dlc if dlc is not None else (0 if rtr else len(data))
    return len(reference_frame(ident, data, ext, rtr, code))


# --------------------------------------------------------------------------------------------
# By hand
# --------------------------------------------------------------------------------------------


def test_crc15_catalogue_check_value() -> None:
    # CRC-15/CAN in the CRC catalogue: width 15, poly 0x4599, init 0, no reflection, check 0x059E
    message = "".join(format(c, "08b") for c in b"123456789")
    assert crc15(message) == 0x059E
    assert crc_register([int(b) for b in message]) == 0x059E
    assert crc15("") == 0 and crc15("0" * 40) == 0


def test_all_dominant_frame_by_hand() -> None:
    # ID 0, data frame, DLC 0: SOF, 11 ID bits, RTR, IDE, r0, 4 DLC bits are all dominant
    # (19 zeros) and the CRC of zeros is zero (15 more): 34 zeros, a stuff bit after every
    # five of them (the stuff bit starts the next run), so 6 stuff bits; then the 13
    # recessive bits of CRC delimiter, ACK, EOF and IFS. 34 + 6 + 13 = 53.
    assert stuffed_region(0, b"", False) == "0" * 34
    expected = "000001" * 6 + "0000" + "1" * 13
    assert wire_bits(0, b"", False) == expected
    assert frame_bits(0, b"", False) == 53 == len(expected)


def test_stuff_bit_after_the_last_crc_bit() -> None:
    # ID 0x009, DLC 0: SOF 0, ID 00000001001, RTR/IDE/r0 000, DLC 0000, and the CRC
    # 111110000100000 (from the register above). Stuffing by hand:
    #   00000|1 0001001 00000|1 00 11111|0 0000|1 1 00000|1
    # the stuff 0 after 11111 counts towards the next run of zeros, and the CRC's last
    # five zeros get a stuff bit too: stuffing runs through the CRC's last bit.
    region = "0" + "00000001001" + "000" + "0000"
    assert format(crc_register([int(b) for b in region]), "015b") == "111110000100000"
    assert stuffed_region(0x009, b"", False) == region + "111110000100000"
    stuffed = "000001" + "0001001" + "000001" + "00" + "111110" + "00001" + "1" + "000001"
    assert stuff(stuffed_region(0x009, b"", False)) == stuffed
    assert frame_bits(0x009, b"", False) == len(stuffed) + 13 == 52


def test_stuff_runs() -> None:
    assert stuff("0000") == "0000"
    assert stuff("00000") == "000001"
    assert stuff("000001111") == "0000011111" + "0"  # the stuff 1 starts a run of five ones
    # five ones, stuff 0; that 0 and four zeros make five: stuff 1; the last zero follows
    assert stuff("1111100000") == "11111" + "0" + "0000" + "1" + "0"
    assert stuff("0101010101") == "0101010101"


def test_eight_zero_bytes() -> None:
    # 15 zeros (SOF..r0): stuff after 5, 10, 15; DLC 1000 breaks the run; 3 + 64 zeros: a
    # stuff bit per five (13); then the CRC (checked against the register).
    region = stuffed_region(0, bytes(8), False)
    assert region[:19] == "0" * 15 + "1000"
    assert region[19:83] == "0" * 64
    head = stuff(region[:83])
    assert head.count("000001") == 3 + 13 and len(head) == 83 + 16
    bits = frame_bits(0, bytes(8), False)
    assert bits == reference_bits(0, bytes(8), False) == 127
    assert 111 < bits <= 135


def test_fixed_fields() -> None:
    # SRR and IDE recessive in an extended frame, IDE dominant in a standard one
    ext = stuffed_region(0x18CA07E1, bytes(8), True)
    assert ext[0] == "0" and ext[12:14] == "11"
    assert ext[1:12] == format(0x18CA07E1 >> 18, "011b")
    assert ext[14:32] == format(0x18CA07E1 & 0x3FFFF, "018b")
    assert ext[32:35] == "000"  # RTR (data frame), r1, r0
    std = stuffed_region(0x02E, bytes(8), False)
    assert std[12:15] == "000"  # RTR, IDE, r0
    rtr = stuffed_region(0x029, b"", False, is_remote=True, dlc=8)
    assert rtr[12] == "1" and rtr[15:19] == "1000" and len(rtr) == 19 + 15
    assert wire_bits(0x02E, bytes(8), False).endswith("1" * (10 + INTERFRAME_SPACE_BITS))


def test_nominal_is_reachable() -> None:
    # 111 bits (no stuff bit at all) happens: e.g. ID 0x086, eight 0x66 bytes
    assert frame_bits(0x086, b"\x66" * 8, False) == 111 == reference_bits(0x086, b"\x66" * 8, False)
    assert "00000" not in wire_bits(0x086, b"\x66" * 8, False)[:-13]


# --------------------------------------------------------------------------------------------
# Against the second implementation, and the bounds
# --------------------------------------------------------------------------------------------

std_ids = st.integers(0, 0x7FF)
ext_ids = st.integers(0, 0x1FFFFFFF)
payloads = st.binary(min_size=0, max_size=8)


@settings(max_examples=300, deadline=None)
@given(ident=ext_ids, data=payloads, ext=st.booleans())
def test_matches_reference_data_frames(ident: int, data: bytes, ext: bool) -> None:
    ident = ident if ext else ident & 0x7FF
    assert frame_bits(ident, data, ext) == reference_bits(ident, data, ext)
    assert wire_bits(ident, data, ext) == "".join(
        map(str, reference_frame(ident, data, ext, False, len(data)))
    )


@settings(max_examples=200, deadline=None)
@given(ident=ext_ids, ext=st.booleans(), dlc=st.integers(0, 15))
def test_matches_reference_remote_frames(ident: int, ext: bool, dlc: int) -> None:
    ident = ident if ext else ident & 0x7FF
    assert frame_bits(ident, b"", ext, True, dlc) == reference_bits(ident, b"", ext, True, dlc)


@settings(max_examples=300, deadline=None)
@given(ident=std_ids, data=st.binary(min_size=8, max_size=8))
def test_standard_8_byte_frames_are_111_to_135_bits(ident: int, data: bytes) -> None:
    assert 111 <= frame_bits(ident, data, False) <= 135


@settings(max_examples=300, deadline=None)
@given(ident=ext_ids, data=st.binary(min_size=8, max_size=8))
def test_extended_8_byte_frames_are_131_to_160_bits(ident: int, data: bytes) -> None:
    assert 131 <= frame_bits(ident, data, True) <= 160


@settings(max_examples=200, deadline=None)
@given(ident=ext_ids, ext=st.booleans(), data=payloads)
def test_every_frame_within_its_bounds(ident: int, ext: bool, data: bytes) -> None:
    ident = ident if ext else ident & 0x7FF
    lo, hi = frame_bits_bounds(len(data), ext)
    assert lo <= frame_bits(ident, data, ext) <= hi


def test_bounds_known_figures() -> None:
    assert frame_bits_bounds(8, False) == (111, 135)  # Linux can/length.h
    assert frame_bits_bounds(8, True) == (131, 160)
    assert frame_bits_bounds(0, False) == (47, 55)  # DLC 0 (Estop), RTR frames
    assert frame_bits_bounds(0, True) == (67, 80)
    assert frame_bits_bounds(8, False, is_remote=True) == (47, 55)


@pytest.mark.parametrize("ident", [0x000, 0x002, 0x022, 0x555, 0x7FF])
def test_dlc_0_frames(ident: int) -> None:
    bits = frame_bits(ident, b"", False)
    assert 47 <= bits <= 55 and bits == reference_bits(ident, b"", False)
    assert frame_bits(ident, b"", False, is_remote=True) == reference_bits(ident, b"", False, True)


def test_dlc_above_8_means_8_bytes() -> None:
    assert frame_bits(0x10, bytes(8), False, dlc=15) == reference_bits(
        0x10, bytes(8), False, dlc=15
    )
    assert frame_bits(0x10, bytes(8), False, dlc=8) == frame_bits(0x10, bytes(8), False)


def test_bad_frames() -> None:
    with pytest.raises(ValueError):
        frame_bits(0x800, b"", False)
    with pytest.raises(ValueError):
        frame_bits(0x20000000, b"", True)
    with pytest.raises(ValueError):
        frame_bits(-1, b"", False)
    with pytest.raises(ValueError):
        frame_bits(1, bytes(9), False)
    with pytest.raises(ValueError):
        frame_bits(1, b"\x01", False, is_remote=True)
    with pytest.raises(ValueError):
        frame_bits(1, bytes(4), False, dlc=8)
    with pytest.raises(ValueError):
        frame_bits(1, b"", False, is_remote=True, dlc=16)


# --------------------------------------------------------------------------------------------
# canarm's own frames and bus load
# --------------------------------------------------------------------------------------------


def test_canarm_frames() -> None:
    codec = Codec()
    torque = codec.encode(SetInputTorque(1, 2.5))
    encoder = codec.encode(EncoderEstimates(0, 1.0, -0.5))
    rtr = codec.encode(RemoteRequest(1, CMD_GET_ENCODER_ESTIMATES))
    estop = codec.encode(Estop(0))
    for f in (torque, encoder):
        assert 111 <= frame_bits(f.arbitration_id, f.data, f.is_extended) <= 135
    assert rtr.is_remote and rtr.dlc == 8
    assert frame_bits(rtr.arbitration_id, rtr.data, False, True, rtr.dlc) == reference_bits(
        rtr.arbitration_id, b"", False, True, 8
    )
    assert 47 <= frame_bits(estop.arbitration_id, estop.data, False) <= 55
    hb = codec.encode(Heartbeat(0, 0, 8, 0, False))
    assert frame_bits(hb.arbitration_id, hb.data, False) == reference_bits(
        hb.arbitration_id, hb.data, False
    )


def test_bus_load() -> None:
    assert bus_load([111 * 1000] * 4, 1_000_000) == pytest.approx(0.444)
    assert bus_load([], 500_000) == 0.0
    assert bus_load([135_000, 135_000, 135_000, 135_000], 500_000) == pytest.approx(1.08)
    with pytest.raises(ValueError):
        bus_load([1], 0)


def test_protocol_md_capacity_figures() -> None:
    # two axes at 1 kHz, one torque and one encoder frame per axis: 44-54 % of 1 Mbit/s,
    # 89-108 % of 500 kbit/s; heartbeats (2 x 10 Hz) about 0.2 %
    lo, hi = frame_bits_bounds(8, False)
    assert bus_load([4 * lo * 1000], 1e6) == pytest.approx(0.444)
    assert bus_load([4 * hi * 1000], 1e6) == pytest.approx(0.54)
    assert bus_load([4 * lo * 1000], 5e5) == pytest.approx(0.888)
    assert bus_load([4 * hi * 1000], 5e5) == pytest.approx(1.08)
    assert 0.002 <= bus_load([2 * 10 * lo], 1e6) <= 0.003


def test_schedule_load() -> None:
    codec = Codec()
    frames = [codec.encode(SetInputTorque(n, 0.0)) for n in (0, 1)] * 500
    bits = frame_bits(frames[0].arbitration_id, frames[0].data, False) + frame_bits(
        frames[1].arbitration_id, frames[1].data, False
    )
    assert schedule_load(frames, 0.5, 1e6) == pytest.approx(500 * bits / 0.5 / 1e6)
    as_tuples = [(f.arbitration_id, f.data, f.is_extended, f.is_remote) for f in frames]
    assert schedule_load(as_tuples, 0.5, 1e6) == schedule_load(frames, 0.5, 1e6)
    rtr = Frame(0x029, b"", False, True, 8)
    assert schedule_load([rtr], 1.0, 1.0) == reference_bits(0x029, b"", False, True, 8)
    assert schedule_load([], 1.0, 1e6) == 0.0
    with pytest.raises(ValueError):
        schedule_load(frames, 0.0, 1e6)


def test_max_control_rate() -> None:
    assert max_control_rate_hz(4 * 111, 1e6) == pytest.approx(1e6 / 444)
    assert max_control_rate_hz(4 * 135, 5e5) == pytest.approx(5e5 / 540)
    assert max_control_rate_hz(400, 1e6, utilisation=0.5) == pytest.approx(1250.0)
    assert max_control_rate_hz(400, 1e6, background_bits_per_s=200_000) == pytest.approx(2000.0)
    assert max_control_rate_hz(400, 1e6, background_bits_per_s=2e6) == 0.0
    rate = max_control_rate_hz(500, 1e6)
    assert bus_load([500 * rate], 1e6) == pytest.approx(1.0)
    for bad in ({"utilisation": 0.0}, {"utilisation": 1.5}, {"background_bits_per_s": -1.0}):
        with pytest.raises(ValueError):
            max_control_rate_hz(400, 1e6, **bad)
    with pytest.raises(ValueError):
        max_control_rate_hz(0, 1e6)
    assert math.isfinite(max_control_rate_hz(1, 1e6))
