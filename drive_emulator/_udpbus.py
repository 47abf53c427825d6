"""canarm's python-can buses' shared pieces: the udp_multicast bus without echoes, a cheap
``can.Message``, and whether a bus echoes.

The host and the emulator each carry this file (``host/_udpbus.py``,
``drive_emulator/_udpbus.py``, byte for byte the same: a test checks it), as they do the
socketcan helper: the two never import each other, and ``dbc`` stays free of python-can.

The udp_multicast bus without the echoes: the kernel drops a process's own frames.
Multicast loopback delivers every datagram to every socket on the machine that joined the
group, the sender's own included, so on python-can's ``udp_multicast`` interface every frame
a process sends comes back to it. Before this, canarm recognised its echoes in Python
(``dbc.echo.EchoFilter``) after receiving and unpacking each one: half of all receptions of
a lockstep cycle, at ~10-15 us each.

``BenchUdpBus`` is python-can's ``UdpMulticastBus`` with two additions:

* Every datagram it sends carries a random 8-character sender tag in the ``channel`` field
  of python-can's message format (msgpack map: timestamp, arbitration_id, is_extended_id,
  is_remote_frame, is_error_frame, channel, ...). The field is otherwise the sender's channel
  name, which receivers do not rely on; python-can's own tools (``can.logger``) show the tag
  as the frame's channel, so a log tells the senders apart.
* A classic BPF socket filter (``SO_ATTACH_FILTER``, Linux) on its socket drops datagrams
  whose channel field is its own tag: the process is never woken for its own frames. Frames
  of every other sender, another host's included, still arrive, so a second host on the bus
  is still noticed.

The filter checks the whole layout up to the tag (map header, key names' lengths, the value
types) and lets anything it does not recognise through, so a datagram from a different
python-can version, or from another tool, is never dropped by mistake; only an exact own
echo is. ``kernel_echo_filter`` says whether the filter is in place (False off Linux or if
the kernel refused it); users of the bus keep their own echo recognition while it is False.
``CANARM_UDP_ECHO_FILTER=0`` in the environment leaves the filter out (spawned emulators
inherit it), for comparing against python-can's plain behaviour.

In lockstep both ends also wait actively for a moment before sleeping (``spin_s``, set by
``use_lockstep_spin``): see ``lockstep_spin_s``.

``BenchMessage`` is a ``can.Message`` that is cheap to make and to deep-copy: python-can's
``virtual`` bus deep-copies every frame it sends, once per receiver, and
``can.Message.__deepcopy__`` goes through the full constructor and ``copy.deepcopy`` of the
payload (~4 us, half of all the virtual bus costs per frame). A ``BenchMessage`` is a
``can.Message`` in every respect (same slots, same behaviour everywhere python-can or a log
writer looks at it); only its deep copy sets the slots directly, copying the one mutable
field (``data``), and ``make`` builds one the same way without the constructor's argument
handling. Both ends of the bench send these.
"""

from __future__ import annotations

import ctypes
import os
import secrets
import select
import socket
import struct
import sys
import time
from typing import Any

import can
import msgpack
from can.interfaces.udp_multicast import UdpMulticastBus
from can.interfaces.udp_multicast.utils import pack_message, unpack_message
from can.interfaces.virtual import VirtualBus

__all__ = [
    "LOCKSTEP_SPIN_S",
    "BenchMessage",
    "BenchUdpBus",
    "echo_filter_program",
    "echoes_own_frames",
    "lockstep_spin_s",
    "no_spin_in_this_process_tree",
    "ClassicPacker",
    "spin_fits",
    "use_lockstep_spin",
]


class BenchMessage(can.Message):
    __slots__ = ()

    @classmethod
    def make(
        cls,
        arbitration_id: int,
        data: bytes | bytearray,
        is_extended_id: bool,
        is_remote_frame: bool,
        dlc: int,
        channel: str | int | None = None,
        timestamp: float = 0.0,
        is_rx: bool = False,
    ) -> BenchMessage:
        """What ``can.Message(..., check=False)`` with these fields builds (a frame to send
        unless ``is_rx``)."""
        m = object.__new__(cls)
        m.timestamp = timestamp
        m.arbitration_id = arbitration_id
        m.is_extended_id = is_extended_id
        m.is_remote_frame = is_remote_frame
        m.is_error_frame = False
        m.channel = channel
        m.dlc = dlc
        m.data = bytearray(data)
        m.is_fd = False
        m.is_rx = is_rx
        m.bitrate_switch = False
        m.error_state_indicator = False
        return m

    def __deepcopy__(self, memo: dict[int, Any] | None) -> BenchMessage:
        m = object.__new__(BenchMessage)
        m.timestamp = self.timestamp
        m.arbitration_id = self.arbitration_id
        m.is_extended_id = self.is_extended_id
        m.is_remote_frame = self.is_remote_frame
        m.is_error_frame = self.is_error_frame
        m.channel = self.channel  # str, int or None: immutable
        m.dlc = self.dlc
        m.data = bytearray(self.data)
        m.is_fd = self.is_fd
        m.is_rx = self.is_rx
        m.bitrate_switch = self.bitrate_switch
        m.error_state_indicator = self.error_state_indicator
        return m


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
_SO_TIMESTAMPNS = 35

# Payload offsets in python-can's msgpack layout (udp_multicast/utils.py pack_message): a
# fixmap of 11 entries; "timestamp" (fixstr 9) -> float64; "arbitration_id" (fixstr 14) ->
# an unsigned int in 1, 2, 3 or 5 bytes; then, X bytes later (X = the int's extra bytes),
# "is_extended_id" (fixstr 14) -> bool, "is_remote_frame" (15) -> bool, "is_error_frame" (14)
# -> bool, "channel" (7) -> the tag as fixstr 8.
_MAP11, _STR9, _FLOAT64, _STR14, _STR15, _STR7, _STR8 = 0x8B, 0xA9, 0xCB, 0xAE, 0xAF, 0xA7, 0xA8
_ID_AT = 35
_TAG_LEN = 8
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
    if len(tag) != _TAG_LEN:
        raise ValueError(f"the tag must be {_TAG_LEN} bytes")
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


_yield = getattr(os, "sched_yield", lambda: None)
"""Each poll of the active wait yields the core first: where the peer shares it (another
job holds the other one), the peer runs instead of waiting for the spin to end. (Backing
off for a second after a poll that came >100 us late was tried too: it fired on the quiet
machine as well, and halved the lockstep RTF, 3.24 against 1.84.)"""

_ACTIVE_S = 0.002
"""Wait actively only while frames are flowing: one was received within this long."""

LOCKSTEP_SPIN_S = 500e-6
"""How long a lockstep party waits actively for the next frame before it sleeps (see
``lockstep_spin_s``). A lockstep cycle's waits are one side's compute time, ~0.05-0.3 ms."""


def lockstep_spin_s() -> float:
    """The active wait for one end of a lockstep exchange over this bus.

    Host and emulator take turns: each waits while the other computes. Sleeping in
    ``select`` and being woken by the other's ``sendto`` costs a scheduler round trip per
    frame on both sides (on this project's 2-core VM more than the work of a frame), so a
    party that has just received a frame keeps polling the socket without blocking for up
    to ``LOCKSTEP_SPIN_S`` before it sleeps. That only pays where the peer has a core of its
    own meanwhile: 0 on a machine (or CPU affinity) of fewer than 2 cores, and tools that
    run several lockstep runs at once turn it off for them (``spin_fits``).
    ``CANARM_UDP_SPIN_US`` overrides it (0 turns it off).
    """
    raw = os.environ.get(SPIN_ENV)
    if raw is not None:
        try:
            return max(0.0, float(raw)) * 1e-6
        except ValueError:
            pass
    return LOCKSTEP_SPIN_S if spin_fits(1) else 0.0


SPIN_ENV = "CANARM_UDP_SPIN_US"


def usable_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def spin_fits(parallel_runs: int, cores: int | None = None) -> bool:
    """Whether ``parallel_runs`` lockstep runs at once (a host and an emulator each) leave
    every spinning party a core: only then does the active wait pay. Beyond that it takes
    the CPU another run needs (measured here: 2 sweep workers on 2 cores, 0.45x the
    throughput of 1)."""
    return 2 * parallel_runs <= (usable_cores() if cores is None else cores)


def no_spin_in_this_process_tree() -> None:
    """Turn the active wait off for this process and the emulators it starts (a pool
    worker's initializer), unless the user chose ``CANARM_UDP_SPIN_US`` themselves."""
    os.environ.setdefault(SPIN_ENV, "0")


def use_lockstep_spin(bus: object) -> None:
    """Give a ``BenchUdpBus`` its lockstep active wait; other buses are left alone."""
    if isinstance(bus, BenchUdpBus):
        bus.spin_s = lockstep_spin_s()


class BenchUdpBus(UdpMulticastBus):
    """python-can's udp_multicast bus whose own frames the kernel drops (see the module)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.sender_tag = secrets.token_hex(_TAG_LEN // 2)
        self._packer = ClassicPacker(self.sender_tag)
        self.kernel_echo_filter = False
        self.spin_s = 0.0
        """Before sleeping for a frame, poll without blocking this long, while frames flow."""
        self._last_rx = -1e9
        sock = getattr(self._multicast, "_socket", None)
        mc = self._multicast
        self._sock: socket.socket | None = None
        """The socket, where its datagrams can be read directly (see ``_take``)."""
        if isinstance(sock, socket.socket) and getattr(mc, "timestamp_nanosecond", False):
            self._sock = sock
            self._max_buffer = int(mc.max_buffer)
            self._ancillary_size = int(mc.received_ancillary_buffer_size)
            self._stamp_struct = str(mc.received_timestamp_struct)
        wanted = os.environ.get("CANARM_UDP_ECHO_FILTER", "1") != "0"
        if wanted and sys.platform.startswith("linux") and isinstance(sock, socket.socket):
            try:
                attach_filter(sock, echo_filter_program(self.sender_tag.encode("ascii")))
            except OSError:
                pass
            else:
                self.kernel_echo_filter = True

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        # Straight off the socket where it is python-can's Linux one as we know it, else
        # through python-can's own receive; the active wait is the same either way.
        direct = self._sock is not None
        take = self._take if direct else self._take_plain
        msg = take()  # one already waiting: taken at once
        if msg is None and timeout != 0.0:
            clock = time.perf_counter
            now = clock()
            if self._spin_now(now):
                end = now + (self.spin_s if timeout is None else min(self.spin_s, timeout))
                while msg is None and clock() < end:
                    _yield()  # a peer waiting for this core (a loaded machine) runs now
                    msg = take()
            if msg is None:
                left = None if timeout is None else timeout - (clock() - now)
                if left is None or left > 0.0:
                    msg = self._wait(left) if direct else self._wait_plain(left)
        if msg is not None:
            self._last_rx = time.perf_counter()
        return msg, False

    def _wait(self, timeout: float | None) -> can.Message | None:
        """Sleep in ``select`` until a message arrives or ``timeout`` has passed."""
        assert self._sock is not None
        end = None if timeout is None else time.perf_counter() + timeout
        while True:
            left = None if end is None else end - time.perf_counter()
            if left is not None and left <= 0.0:
                return None
            try:
                ready, _, _ = select.select([self._sock], [], [], left)
            except OSError as exc:
                raise can.CanOperationError(f"failed to wait for the socket: {exc}") from exc
            if not ready:
                return None
            msg = self._take()  # None only for a datagram python-can would drop too
            if msg is not None:
                return msg

    def _take_plain(self) -> can.Message | None:
        return super()._recv_internal(0.0)[0]

    def _wait_plain(self, timeout: float | None) -> can.Message | None:
        return super()._recv_internal(timeout)[0]

    def _spin_now(self, now: float) -> bool:
        """Wait actively now? Only while frames are flowing."""
        return self.spin_s > 0.0 and now - self._last_rx <= _ACTIVE_S

    def _take(self) -> can.Message | None:
        """The next datagram as a message, without waiting (None: none, or one dropped).

        python-can's receive path without its ``select`` per datagram and its keyword-driven
        ``Message`` construction: the same message for every classic frame it would accept
        (tests/test_udp_bus.py compares them); anything else (an FD or error frame, a field
        out of range) goes through python-can's own unpacking and checks.
        """
        assert self._sock is not None
        try:
            data, ancillary, _, _ = self._sock.recvmsg(
                self._max_buffer, self._ancillary_size, socket.MSG_DONTWAIT
            )
        except (BlockingIOError, InterruptedError):
            return None
        except OSError as exc:
            raise can.CanOperationError(f"failed to receive via socket: {exc}") from exc
        if len(ancillary) == 1 and ancillary[0][:2] == (socket.SOL_SOCKET, _SO_TIMESTAMPNS):
            seconds, nanoseconds = struct.unpack(self._stamp_struct, ancillary[0][2])
            stamp = seconds + nanoseconds * 1.0e-9
        else:
            raise can.CanOperationError("no receive timestamp with the datagram")
        try:
            d = msgpack.unpackb(data, raw=False)
            ident, payload, dlc = d["arbitration_id"], d["data"], d["dlc"]
            ext, rtr = d["is_extended_id"], d["is_remote_frame"]
            # What python-can's Message(check=True) accepts of a classic frame.
            if (
                len(d) == 11
                and d["is_fd"] is False
                and d["is_error_frame"] is False
                and d["bitrate_switch"] is False
                and d["error_state_indicator"] is False
                and (ext is True or ext is False)
                and (rtr is True or rtr is False)
                and type(ident) is int
                and 0 <= ident < (0x20000000 if ext else 0x800)
                and type(payload) is bytes
                and type(dlc) is int
                and 0 <= dlc <= 8
                and (not payload if rtr else len(payload) == dlc)
            ):
                return BenchMessage.make(ident, payload, ext, rtr, dlc, d["channel"], stamp, True)
            msg = unpack_message(data, replace={"timestamp": stamp}, check=True)
        except Exception as exception:  # as python-can reports what it cannot unpack
            raise can.CanOperationError("could not unpack received message") from exception
        return None if msg.is_fd else msg

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if msg.is_fd:
            super().send(msg, timeout)  # python-can's own refusal
            return
        data = self._packer.pack(msg)
        if data is None:  # not a plain classic frame: python-can packs it
            channel = msg.channel
            msg.channel = self.sender_tag
            try:
                data = pack_message(msg)
            finally:
                msg.channel = channel
        self._multicast.send(data, timeout)


def echoes_own_frames(bus: Any) -> bool:
    """Whether this bus may hand a sender its own frames back (True unless known not to).

    False for canarm's udp_multicast bus with its kernel echo filter in place
    (``BenchUdpBus``) and for python-can's ``virtual`` bus without
    ``receive_own_messages``; a wrapper bus can say so with a ``canarm_echoes`` attribute.
    Where it is False a sender need not record what it sends.
    """
    declared = getattr(bus, "canarm_echoes", None)
    if declared is not None:
        return bool(declared)
    if getattr(bus, "kernel_echo_filter", False):
        return False
    if isinstance(bus, VirtualBus):
        return bool(bus.receive_own_messages)
    return True
