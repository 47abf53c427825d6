"""Classic CAN frames on the wire: exact bit counts with bit stuffing, and bus load.

A pure module (stdlib only; never python-can). :func:`frame_bits` builds the frame's actual
bit sequence, as a transmitter would put it on the bus, and counts it (each field's size:
its docstring).

Bus load: :func:`bus_load` (bits per second over the bitrate), :func:`schedule_load` (a list
of frames sent in ``duration_s``) and :func:`max_control_rate_hz` (how many control cycles of
a given bit count fit in a second).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Protocol, TypeAlias, runtime_checkable

__all__ = [
    "CRC15_POLYNOMIAL",
    "INTERFRAME_SPACE_BITS",
    "FrameLike",
    "FrameTuple",
    "bus_load",
    "crc15",
    "frame_bits",
    "frame_bits_bounds",
    "max_control_rate_hz",
    "schedule_load",
    "stuff",
    "stuffed_region",
    "wire_bits",
]

CRC15_POLYNOMIAL = 0x4599
"""CAN's CRC-15 generator x^15 + x^14 + x^10 + x^8 + x^7 + x^4 + x^3 + 1, top bit implied."""

INTERFRAME_SPACE_BITS = 3
"""The intermission, counted in :func:`frame_bits`."""

_TAIL_BITS = 1 + 2 + 7  # CRC delimiter, ACK slot + delimiter, EOF: fixed form, recessive
_STD_ID_MAX = 0x7FF
_EXT_ID_MAX = 0x1FFFFFFF
_CRC_GENERATOR = (1 << 15) | CRC15_POLYNOMIAL


@runtime_checkable
class FrameLike(Protocol):
    """Anything with a frame's fields (``dbc.Frame`` is one); ``dlc`` is read if present."""

    @property
    def arbitration_id(self) -> int: ...

    @property
    def data(self) -> bytes: ...

    @property
    def is_extended(self) -> bool: ...

    @property
    def is_remote(self) -> bool: ...


FrameTuple: TypeAlias = tuple[int, bytes, bool, bool]
"""``(arbitration_id, data, is_extended, is_remote)``."""


# --- building the bits ------------------------------------------------------------------


def _check(
    arbitration_id: int, data: bytes, is_extended: bool, is_remote: bool, dlc: int | None
) -> int:
    """Validate a frame; return its DLC field value."""
    limit = _EXT_ID_MAX if is_extended else _STD_ID_MAX
    if not 0 <= arbitration_id <= limit:
        kind = "29-bit extended" if is_extended else "11-bit standard"
        raise ValueError(f"arbitration id {arbitration_id:#x} is not a {kind} identifier")
    if len(data) > 8:
        raise ValueError(f"a classic CAN frame carries at most 8 data bytes, got {len(data)}")
    if is_remote:
        if data:
            raise ValueError("a remote (RTR) frame carries no data")
        code = 0 if dlc is None else dlc
    else:
        code = len(data) if dlc is None else dlc
    if not 0 <= code <= 15:
        raise ValueError(f"DLC must be 0..15, got {code}")
    if not is_remote and min(code, 8) != len(data):
        raise ValueError(f"DLC {code} does not match {len(data)} data byte(s)")
    return code


def _bits(value: int, width: int) -> str:
    return format(value, f"0{width}b") if width else ""


def crc15(bits: str) -> int:
    """CRC-15/CAN of a string of ``0``/``1`` characters (first character sent first).

    Computed as the remainder of ``M(x) * x^15`` modulo the generator polynomial, by long
    division on one integer. The CRC catalogue's check value: the 72 bits of ASCII
    ``"123456789"`` give 0x059E.
    """
    if not bits:
        return 0
    rem = int(bits, 2) << 15
    top = rem.bit_length() - 1
    while top >= 15:
        rem ^= _CRC_GENERATOR << (top - 15)
        top = rem.bit_length() - 1
    return rem


def stuffed_region(
    arbitration_id: int,
    data: bytes,
    is_extended: bool,
    is_remote: bool = False,
    dlc: int | None = None,
) -> str:
    """The bits subject to stuffing, before stuffing: SOF through the CRC sequence."""
    code = _check(arbitration_id, bytes(data), is_extended, is_remote, dlc)
    rtr = "1" if is_remote else "0"
    if is_extended:
        head = (
            "0"  # SOF
            + _bits(arbitration_id >> 18, 11)  # identifier A
            + "11"  # SRR, IDE (both recessive)
            + _bits(arbitration_id & 0x3FFFF, 18)  # identifier B
            + rtr
            + "00"  # r1, r0
        )
    else:
        head = "0" + _bits(arbitration_id, 11) + rtr + "00"  # SOF, ID, RTR, IDE, r0
    body = head + _bits(code, 4)
    if not is_remote:
        body += _bits(int.from_bytes(data, "big"), 8 * len(data))
    return body + _bits(crc15(body), 15)


def stuff(bits: str) -> str:
    """Insert a complementary bit after every run of five equal bits (stuff bits count
    towards the next run, as on the wire)."""
    out: list[str] = []
    last = ""
    run = 0
    for b in bits:
        out.append(b)
        if b == last:
            run += 1
        else:
            last, run = b, 1
        if run == 5:
            last = "1" if b == "0" else "0"
            out.append(last)
            run = 1
    return "".join(out)


def wire_bits(
    arbitration_id: int,
    data: bytes,
    is_extended: bool,
    is_remote: bool = False,
    dlc: int | None = None,
) -> str:
    """The whole frame as transmitted, stuff bits included, followed by the intermission."""
    stuffed = stuff(stuffed_region(arbitration_id, data, is_extended, is_remote, dlc))
    return stuffed + "1" * (_TAIL_BITS + INTERFRAME_SPACE_BITS)


def frame_bits(
    arbitration_id: int,
    data: bytes,
    is_extended: bool,
    is_remote: bool = False,
    dlc: int | None = None,
) -> int:
    """Exact bits the frame occupies on the bus, stuff bits and the 3-bit IFS included.

    ``dlc`` defaults to ``len(data)`` for a data frame and 0 for a remote frame (which
    carries no data; its DLC is the length asked for). Raises ValueError for a frame that
    cannot exist (id out of range, more than 8 bytes, a DLC that does not match the data).

    ====================  ==========================  =========================================
    field                 standard (CAN 2.0A)          extended (CAN 2.0B)
    ====================  ==========================  =========================================
    SOF                   1 (dominant)                 1
    arbitration           ID 11, RTR 1                 ID-A 11, SRR 1 (recessive), IDE 1
                                                       (recessive), ID-B 18, RTR 1
    control               IDE 1 (dominant), r0 1,      r1 1, r0 1, DLC 4
                          DLC 4
    data                  8 x data bytes (none in a remote frame), MSB first
    CRC sequence          15, CRC-15 (polynomial 0x4599, initial value 0) over SOF .. data
    --------------------  -----------------------------------------------------------------------
    bit stuffing          from SOF through the last CRC bit: after five equal bits in a row
                          (stuff bits included) the transmitter inserts one complementary bit
    --------------------  -----------------------------------------------------------------------
    CRC delimiter         1            (not stuffed: fixed form)
    ACK slot, delimiter   2
    EOF                   7
    intermission (IFS)    3            COUNTED: the minimum gap before the next frame may start
    ====================  ==========================  =========================================

    So an 8-byte standard data frame is 47 + 64 = 111 bits without any stuff bit (44 bits of
    frame overhead + 64 data bits + 3 IFS, the figure of Linux's ``can/length.h``), and an
    8-byte extended one 131. Stuffing adds at most ``(g - 1) // 4`` bits, where ``g`` is the
    number of bits subject to stuffing (34 + 8n standard, 54 + 8n extended): 135 and 160 bits
    for 8 bytes (:func:`frame_bits_bounds`). Bits are written as ``0`` dominant, ``1``
    recessive. Error frames, overload frames and suspend transmission (error-passive nodes)
    are not modelled.
    """
    region = stuffed_region(arbitration_id, data, is_extended, is_remote, dlc)
    return len(stuff(region)) + _TAIL_BITS + INTERFRAME_SPACE_BITS


def frame_bits_bounds(n_bytes: int, is_extended: bool, is_remote: bool = False) -> tuple[int, int]:
    """``(fewest, most)`` bits of a frame with ``n_bytes`` data bytes (IFS included).

    The fewest is the frame without a single stuff bit; the most adds the worst case
    ``(g - 1) // 4`` stuff bits over the ``g`` bits subject to stuffing (a bound: the fixed
    bits of a real frame may not allow every stuff bit). A remote frame has no data field.
    """
    if not 0 <= n_bytes <= 8:
        raise ValueError(f"n_bytes must be 0..8, got {n_bytes}")
    data_bits = 0 if is_remote else 8 * n_bytes
    stuffable = (54 if is_extended else 34) + data_bits
    fewest = stuffable + _TAIL_BITS + INTERFRAME_SPACE_BITS
    return fewest, fewest + (stuffable - 1) // 4


# --- bus load ---------------------------------------------------------------------------


def _check_bitrate(bitrate: float) -> None:
    if not bitrate > 0:
        raise ValueError(f"bitrate must be positive, got {bitrate}")


def bus_load(bits_per_second: Iterable[float], bitrate: float) -> float:
    """Share of the bus's bit time used: ``sum(bits_per_second) / bitrate``.

    Each item is the bits one stream puts on the bus per second (a frame's
    :func:`frame_bits` times its rate), or the :func:`frame_bits` of each frame sent within
    one second. Above 1.0 the traffic does not fit.
    """
    _check_bitrate(bitrate)
    return float(sum(bits_per_second)) / bitrate


def _frame_bits_of(frame: FrameLike | FrameTuple) -> int:
    if isinstance(frame, FrameLike):  # attributes first: a dbc.Frame is a tuple too
        dlc = getattr(frame, "dlc", None)
        return frame_bits(frame.arbitration_id, frame.data, frame.is_extended, frame.is_remote, dlc)
    arbitration_id, data, is_extended, is_remote = frame
    return frame_bits(arbitration_id, data, is_extended, is_remote)


def schedule_load(
    frames: Iterable[FrameLike | FrameTuple], duration_s: float, bitrate: float
) -> float:
    """Bus load of ``frames`` all sent within ``duration_s`` seconds, at ``bitrate``."""
    _check_bitrate(bitrate)
    if not duration_s > 0:
        raise ValueError(f"duration_s must be positive, got {duration_s}")
    total = sum(_frame_bits_of(f) for f in frames)
    return total / duration_s / bitrate


def max_control_rate_hz(
    frames_per_cycle_bits: int | float,
    bitrate: float,
    utilisation: float = 1.0,
    background_bits_per_s: float = 0.0,
) -> float:
    """The highest control rate whose per-cycle traffic (``frames_per_cycle_bits``: the
    bits of every frame of one cycle) fits in ``utilisation`` of the bus, next to traffic
    that does not scale with the rate (``background_bits_per_s``, e.g. heartbeats).

    0.0 if the background alone fills the allowed share. ``utilisation = 1.0`` is the
    theoretical ceiling (frames back to back, no arbitration loss, no error frames).
    """
    _check_bitrate(bitrate)
    if not frames_per_cycle_bits > 0:
        raise ValueError(f"frames_per_cycle_bits must be positive, got {frames_per_cycle_bits}")
    if not 0 < utilisation <= 1:
        raise ValueError(f"utilisation must be in (0, 1], got {utilisation}")
    if background_bits_per_s < 0:
        raise ValueError(f"background_bits_per_s must be >= 0, got {background_bits_per_s}")
    room = utilisation * bitrate - background_bits_per_s
    return max(0.0, room / frames_per_cycle_bits)
