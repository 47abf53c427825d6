"""python-can's udp_multicast datagram, packed fast, and the kernel filter for own echoes.

A datagram is a msgpack map of a frame's fields (python-can's ``pack_message``); the bench
puts a random sender tag in its ``channel`` field. ``ClassicPacker`` packs plain classic
frames to the same bytes without msgpack's generic walk. ``echo_filter_program`` is a
classic BPF program that drops datagrams carrying one's own tag: multicast loopback hands
every sender its frames back, and the filter keeps a process from being woken for them.
Anything not laid out exactly as expected is let through, so only an exact own echo is
ever dropped.
"""

from __future__ import annotations

import ctypes
import socket
import struct

import can
import msgpack

__all__ = ["TAG_LEN", "ClassicPacker", "attach_filter", "echo_filter_program"]

_FIELDS = (
    "timestamp",
    "arbitration_id",
    "is_extended_id",
    "is_remote_frame",
    "is_error_frame",
    "channel",
    "dlc",
    "data",
    "is_fd",
    "bitrate_switch",
    "error_state_indicator",
)
"""python-can's datagram: a msgpack map of these fields, in this order (``pack_message``)."""
_KEY = {name: msgpack.packb(name) for name in _FIELDS}
_BYTE = [bytes((i,)) for i in range(256)]
_FALSE, _TRUE = msgpack.packb(False), msgpack.packb(True)


def _uint(v: int) -> bytes:
    """msgpack's encoding of an int 0 <= v < 2**32: the shortest it has (as ``packb``)."""
    if v < 0x80:
        return _BYTE[v]
    if v < 0x100:
        return b"\xcc" + _BYTE[v]
    if v < 0x10000:
        return b"\xcd" + v.to_bytes(2, "big")
    return b"\xce" + v.to_bytes(4, "big")


class ClassicPacker:
    """``pack_message(msg)`` with ``channel`` in place of ``msg.channel``, byte for byte,
    for plain classic frames, without msgpack's generic walk over a dict (~0.9 against ~2.0 us).

    ``pack`` returns None for anything else (an FD or error frame, a field of an unusual
    type or range), which python-can's own ``pack_message`` then packs. tests/test_udp_bus.py
    checks the bytes against ``pack_message`` on generated messages.
    """

    __slots__ = ("_flags", "_head", "_tail")

    def __init__(self, channel: str) -> None:
        k = _KEY
        self._head = bytes((0x80 | len(_FIELDS),)) + k["timestamp"] + b"\xcb"  # float 64
        mid = k["is_error_frame"] + _FALSE + k["channel"] + msgpack.packb(channel) + k["dlc"]
        self._flags = [  # by is_extended_id * 2 + is_remote_frame: the two flags to dlc's key
            k["is_extended_id"]
            + (_TRUE if ext else _FALSE)
            + k["is_remote_frame"]
            + (_TRUE if rtr else _FALSE)
            + mid
            for ext in (False, True)
            for rtr in (False, True)
        ]
        self._tail = b"".join(
            k[name] + _FALSE for name in ("is_fd", "bitrate_switch", "error_state_indicator")
        )

    def pack(self, msg: can.Message) -> bytes | None:
        ts, ident, data, dlc = msg.timestamp, msg.arbitration_id, msg.data, msg.dlc
        ext, rtr = msg.is_extended_id, msg.is_remote_frame
        if (
            type(ts) is not float
            or type(ident) is not int
            or not 0 <= ident < 0x1_0000_0000
            or type(dlc) is not int
            or not 0 <= dlc < 0x80
            or type(ext) is not bool
            or type(rtr) is not bool
            or type(data) not in (bytearray, bytes)
            or len(data) > 0xFF
            or msg.is_error_frame is not False
            or msg.is_fd is not False
            or msg.bitrate_switch is not False
            or msg.error_state_indicator is not False
        ):
            return None
        return b"".join(
            (
                self._head,
                _F64(ts),
                _ARBITRATION_ID,
                _uint(ident),
                self._flags[ext * 2 + rtr],
                _BYTE[dlc],
                _DATA_BIN8,
                _BYTE[len(data)],
                data,
                self._tail,
            )
        )


_ARBITRATION_ID = _KEY["arbitration_id"]
_DATA_BIN8 = _KEY["data"] + b"\xc4"
_F64 = struct.Struct(">d").pack


SO_ATTACH_FILTER = 26

# Payload offsets in python-can's msgpack layout (udp_multicast/utils.py pack_message): a
# fixmap of 11 entries; "timestamp" (fixstr 9) -> float64; "arbitration_id" (fixstr 14) ->
# an unsigned int in 1, 2, 3 or 5 bytes; then, X bytes later (X = the int's extra bytes),
# "is_extended_id" (fixstr 14) -> bool, "is_remote_frame" (15) -> bool, "is_error_frame" (14)
# -> bool, "channel" (7) -> the tag as fixstr 8.
_MAP11, _STR9, _FLOAT64, _STR14, _STR15, _STR7, _STR8 = 0x8B, 0xA9, 0xCB, 0xAE, 0xAF, 0xA7, 0xA8
_ID_AT = 35
TAG_LEN = 8
_UDP_HEADER = 8
"""A UDP socket's filter sees the datagram from its UDP header on."""

# cBPF opcodes (linux/filter.h)
_LD_B_ABS, _LD_B_IND, _LD_W_IND, _LD_W_LEN = 0x30, 0x50, 0x40, 0x80
_LDX_IMM, _JA, _JEQ, _JGE, _RET = 0x01, 0x05, 0x15, 0x35, 0x06
_ACCEPT_ALL = 0xFFFFFFFF


class _SockFilter(ctypes.Structure):
    _fields_ = [
        ("code", ctypes.c_uint16),
        ("jt", ctypes.c_uint8),
        ("jf", ctypes.c_uint8),
        ("k", ctypes.c_uint32),
    ]


class _SockFprog(ctypes.Structure):
    _fields_ = [("len", ctypes.c_uint16), ("filter", ctypes.POINTER(_SockFilter))]


class _Program:
    """A tiny cBPF assembler: instructions with forward jumps to named labels."""

    def __init__(self) -> None:
        self._code: list[tuple[int, str | int, str | int, int]] = []
        self._labels: dict[str, int] = {}

    def op(self, code: int, k: int = 0, jt: str | int = 0, jf: str | int = 0) -> None:
        self._code.append((code, jt, jf, k))

    def label(self, name: str) -> None:
        self._labels[name] = len(self._code)

    def assemble(self) -> list[tuple[int, int, int, int]]:
        out = []
        for at, (code, jt, jf, k) in enumerate(self._code):
            rel = []
            for j in (jt, jf):
                if isinstance(j, str):
                    j = self._labels[j] - at - 1
                if not 0 <= j <= 255:
                    raise ValueError("BPF jump out of range")
                rel.append(j)
            if code == _JA and isinstance(jt, str):  # JA jumps by k
                k, rel = rel[0], [0, 0]
            out.append((code, rel[0], rel[1], k))
        return out


def echo_filter_program(tag: bytes, base: int = _UDP_HEADER) -> list[tuple[int, int, int, int]]:
    """The filter dropping python-can udp_multicast datagrams whose channel is ``tag``.

    Instructions as (code, jt, jf, k). ``base`` is where the payload starts in what the
    filter sees. Anything not laid out exactly as expected is accepted.
    """
    if len(tag) != TAG_LEN:
        raise ValueError(f"the tag must be {TAG_LEN} bytes")
    p = _Program()
    nxt = base + _ID_AT + 1  # the key after arbitration_id, X (0..4) bytes further
    # The furthest read: the tag's second word, ending at nxt + X + 66 (X = 4 at most). A
    # read past the end would make the filter drop the datagram, so a short one is let in.
    p.op(_LD_W_LEN)
    p.op(_JGE, nxt + 70, 0, "accept")
    for at, want in ((0, _MAP11), (1, _STR9), (11, _FLOAT64), (20, _STR14)):
        p.op(_LD_B_ABS, base + at)
        p.op(_JEQ, want, 0, "accept")
    p.op(_LD_B_ABS, base + _ID_AT)
    p.op(_JGE, 0x80, 0, "fixint")
    for code, extra in ((0xCC, 1), (0xCD, 2), (0xCE, 4)):
        p.op(_JEQ, code, 0, f"not{code}")
        p.op(_LDX_IMM, extra)
        p.op(_JA, 0, "fields")
        p.label(f"not{code}")
    p.op(_RET, _ACCEPT_ALL)  # some other encoding: not ours to judge
    p.label("fixint")
    p.op(_LDX_IMM, 0)
    p.label("fields")
    for off, want in ((0, _STR14), (16, _STR15), (33, _STR14), (49, _STR7), (57, _STR8)):
        p.op(_LD_B_IND, nxt + off)
        p.op(_JEQ, want, 0, "accept")
    hi, lo = int.from_bytes(tag[:4], "big"), int.from_bytes(tag[4:], "big")
    p.op(_LD_W_IND, nxt + 58)
    p.op(_JEQ, hi, 0, "accept")
    p.op(_LD_W_IND, nxt + 62)
    p.op(_JEQ, lo, 0, "accept")
    p.op(_RET, 0)  # our own frame, back from multicast loopback: drop
    p.label("accept")
    p.op(_RET, _ACCEPT_ALL)
    return p.assemble()


def attach_filter(sock: socket.socket, program: list[tuple[int, int, int, int]]) -> None:
    """Attach a cBPF program to a socket (OSError if the kernel refuses it)."""
    insns = (_SockFilter * len(program))(*(_SockFilter(c, jt, jf, k) for c, jt, jf, k in program))
    fprog = _SockFprog(len(program), ctypes.cast(insns, ctypes.POINTER(_SockFilter)))
    sock.setsockopt(socket.SOL_SOCKET, SO_ATTACH_FILTER, bytes(fprog))


