"""dbc.transport's BenchUdpBus (python-can interface ``canarm_udp``): python-can's
udp_multicast bus whose own frames the kernel drops, on its own group only.

Real sockets on a random interface-local (ff11::) group and port: nothing leaves the
machine; every test sends a handful of datagrams and waits at most a fraction of a second.
"""

from __future__ import annotations

import copy
import socket
import sys
import time
from collections.abc import Iterator

import can
import pytest
from can.interfaces.udp_multicast.utils import pack_message
from hypothesis import given
from hypothesis import strategies as st

from dbc.transport.datagram import ClassicPacker, attach_filter, echo_filter_program
from dbc.transport.message import BenchMessage, echoes_own_frames
from dbc.transport.udp import (
    BenchUdpBus,
    lockstep_spin_s,
    no_spin_in_this_process_tree,
    spin_fits,
)
from host.drives.spawn import fresh_local_bus

linux_only = pytest.mark.skipif(
    not sys.platform.startswith("linux"), reason="SO_ATTACH_FILTER is Linux's"
)

FRAMES = [  # every msgpack width of arbitration_id: fixint, uint8, uint16, uint32
    (0x00C, False, False),
    (0x0C8, False, False),
    (0x7FF, False, True),
    (0x18CA07E1, True, False),
]


@pytest.fixture
def group_port() -> Iterator[tuple[str, int]]:
    local = fresh_local_bus()
    yield local.group, local.port


def _drain(bus: can.BusABC) -> list[can.Message]:
    got = []
    deadline = time.monotonic() + 0.3
    while time.monotonic() < deadline:
        msg = bus.recv(0.05)
        if msg is None:
            if got:
                break
            continue
        got.append(msg)
    return got


def _send_all(bus: can.BusABC) -> None:
    for ident, ext, rtr in FRAMES:
        bus.send(
            can.Message(
                arbitration_id=ident,
                data=b"" if rtr else b"\x01\x02\x03\x04\x05\x06\x07\x08",
                is_extended_id=ext,
                is_remote_frame=rtr,
                dlc=8,
            )
        )


@linux_only
def test_own_frames_are_dropped_and_everyone_elses_arrive(group_port: tuple[str, int]) -> None:
    group, port = group_port
    a = BenchUdpBus(channel=group, port=port, fd=False)
    b = BenchUdpBus(channel=group, port=port, fd=False)
    plain = can.Bus(interface="udp_multicast", channel=group, port=port, fd=False)
    try:
        assert a.kernel_echo_filter and b.kernel_echo_filter
        assert a.sender_tag != b.sender_tag
        _send_all(a)
        at_b, at_plain = _drain(b), _drain(plain)
        assert _drain(a) == []  # its own four frames never reached it
        for got in (at_b, at_plain):
            assert [(m.arbitration_id, m.is_extended_id, m.is_remote_frame) for m in got] == FRAMES
            assert {m.channel for m in got} == {a.sender_tag}  # python-can shows the tag
        assert bytes(at_b[0].data) == b"\x01\x02\x03\x04\x05\x06\x07\x08"
        # A sender without a filter (another tool, another host) is heard by everyone,
        # itself included (python-can's own behaviour).
        plain.send(can.Message(arbitration_id=0x02E, data=b"\x00" * 8, is_extended_id=False))
        assert [m.arbitration_id for m in _drain(a)] == [0x02E]
        assert [m.arbitration_id for m in _drain(b)] == [0x02E]
        assert [m.arbitration_id for m in _drain(plain)] == [0x02E]
    finally:
        for bus in (a, b, plain):
            bus.shutdown()


@linux_only
def test_a_filter_that_does_not_recognise_the_layout_lets_everything_in(
    group_port: tuple[str, int],
) -> None:
    """Fail open: checked here by aiming the same program at the wrong offset."""
    group, port = group_port
    a = BenchUdpBus(channel=group, port=port, fd=False)
    try:
        sock = a._multicast._socket
        attach_filter(sock, echo_filter_program(a.sender_tag.encode(), base=0))
        _send_all(a)
        assert len(_drain(a)) == len(FRAMES)  # its own frames come back again
    finally:
        a.shutdown()


def test_the_program_matches_python_cans_layout() -> None:
    """The offsets the filter reads, checked against python-can's packer in user space."""
    tag = b"0123abcd"
    for ident, ext, rtr in FRAMES:
        msg = can.Message(arbitration_id=ident, is_extended_id=ext, is_remote_frame=rtr)
        msg.channel = tag.decode()
        data = pack_message(msg)
        extra = {0: 0, 0xCC: 1, 0xCD: 2, 0xCE: 4}[data[35] if data[35] >= 0x80 else 0]
        assert data[36 + extra + 58 : 36 + extra + 66] == tag
        assert data[36 + extra + 57] == 0xA8
        assert len(data) >= 36 + 70  # the filter's length check never cuts one of ours
    program = echo_filter_program(tag)
    assert all(0 <= jt < 256 and 0 <= jf < 256 for _, jt, jf, _ in program)
    assert program[-1] == (0x06, 0, 0, 0xFFFFFFFF) and (0x06, 0, 0, 0) in program
    with pytest.raises(ValueError):
        echo_filter_program(b"short")


@linux_only
def test_the_filter_can_be_left_out(
    group_port: tuple[str, int], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("CANARM_UDP_ECHO_FILTER", "0")
    group, port = group_port
    a = BenchUdpBus(channel=group, port=port, fd=False)
    try:
        assert not a.kernel_echo_filter and echoes_own_frames(a)
        _send_all(a)
        assert len(_drain(a)) == len(FRAMES)
    finally:
        a.shutdown()


@linux_only
def test_who_needs_to_recognise_echoes(group_port: tuple[str, int]) -> None:
    group, port = group_port
    a = BenchUdpBus(channel=group, port=port, fd=False)
    v = can.Bus(interface="virtual", channel=f"echo-{port}")
    v_own = can.Bus(interface="virtual", channel=f"echo-{port}", receive_own_messages=True)
    try:
        assert not echoes_own_frames(a)
        assert not echoes_own_frames(v) and echoes_own_frames(v_own)

        class Wrapper(can.BusABC):
            canarm_echoes = False

            def __init__(self) -> None:
                super().__init__(channel=None)

            def send(self, msg: can.Message, timeout: float | None = None) -> None:
                pass

            def _recv_internal(self, timeout: float | None) -> tuple[None, bool]:
                return None, False

        assert not echoes_own_frames(Wrapper())
        assert echoes_own_frames(object())  # unknown: assume it might
    finally:
        for bus in (a, v, v_own):
            bus.shutdown()


@linux_only
def test_the_active_wait_still_delivers_and_still_times_out(
    group_port: tuple[str, int],
) -> None:
    group, port = group_port
    a = BenchUdpBus(channel=group, port=port, fd=False)
    b = BenchUdpBus(channel=group, port=port, fd=False)
    b.spin_s = 0.0005
    try:
        for i in range(20):  # frames flowing: b polls before it sleeps, none is lost
            a.send(BenchMessage.make(i, b"\x00" * 8, False, False, 8))
            got = b.recv(0.5)
            assert got is not None and got.arbitration_id == i
        t0 = time.monotonic()
        assert b.recv(0.05) is None  # nothing more: the timeout still holds
        assert time.monotonic() - t0 >= 0.05
        assert b.recv(0.0) is None
    finally:
        a.shutdown()
        b.shutdown()


def test_lockstep_spin_setting(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CANARM_UDP_SPIN_US", "120")
    assert lockstep_spin_s() == pytest.approx(120e-6)
    monkeypatch.setenv("CANARM_UDP_SPIN_US", "0")
    assert lockstep_spin_s() == 0.0
    monkeypatch.delenv("CANARM_UDP_SPIN_US")
    monkeypatch.setattr("os.sched_getaffinity", lambda pid: {0})
    assert lockstep_spin_s() == 0.0  # one core: the peer would wait for the spinner
    assert spin_fits(1, cores=2) and not spin_fits(2, cores=2) and spin_fits(2, cores=4)
    # A pool worker's initializer turns it off for its process tree, unless the user set it.
    monkeypatch.setattr("os.sched_getaffinity", lambda pid: {0, 1})
    assert lockstep_spin_s() > 0.0
    no_spin_in_this_process_tree()
    assert lockstep_spin_s() == 0.0
    monkeypatch.setenv("CANARM_UDP_SPIN_US", "80")
    no_spin_in_this_process_tree()
    assert lockstep_spin_s() == pytest.approx(80e-6)


def test_bench_message_is_a_can_message_that_copies_cheaply() -> None:
    fields = [s for s in can.Message.__slots__ if s != "__weakref__"]
    ref = can.Message(
        timestamp=12.5,
        arbitration_id=0x2C,
        data=b"\x01\x02\x03\x04\x05\x06\x07\x08",
        is_extended_id=False,
        is_remote_frame=False,
        dlc=8,
        channel="can0",
        is_rx=False,
    )
    ours = BenchMessage.make(
        0x2C, b"\x01\x02\x03\x04\x05\x06\x07\x08", False, False, 8, "can0", 12.5
    )
    assert isinstance(ours, can.Message)
    assert {f: getattr(ours, f) for f in fields} == {f: getattr(ref, f) for f in fields}
    dup = copy.deepcopy(ours)
    assert type(dup) is BenchMessage
    assert {f: getattr(dup, f) for f in fields} == {
        f: getattr(copy.deepcopy(ref), f) for f in fields
    }
    dup.data[0] = 0xFF
    assert ours.data[0] == 0x01  # the payload is a copy
    # Through python-can's virtual bus, which deep-copies per receiver.
    tx = can.Bus(interface="virtual", channel="bench-message")
    rx = can.Bus(interface="virtual", channel="bench-message")
    try:
        tx.send(ours)
        got = rx.recv(1.0)
        assert (
            got is not None
            and got is not ours
            and got.equals(ours, timestamp_delta=None, check_channel=False, check_direction=False)
        )
    finally:
        tx.shutdown()
        rx.shutdown()


def test_sockets_are_interface_local() -> None:
    """The groups the tests use are ff11:: (never leave the machine)."""
    group = fresh_local_bus().group
    assert socket.inet_pton(socket.AF_INET6, group)[:2] == b"\xff\x11"


@linux_only
def test_the_direct_receive_path_gives_python_cans_messages(group_port: tuple[str, int]) -> None:
    """Every frame python-can's own path accepts comes out the same (fields and payload),
    and what it refuses is refused the same way (CanOperationError), via its own checks."""
    group, port = group_port
    sender = can.Bus(interface="udp_multicast", channel=group, port=port, fd=True)
    ours = BenchUdpBus(channel=group, port=port, fd=False)
    theirs = can.Bus(interface="udp_multicast", channel=group, port=port, fd=False)
    fields = [s for s in can.Message.__slots__ if s not in ("__weakref__", "timestamp")]
    sent = [
        can.Message(arbitration_id=0x00C, data=b"\x01" * 8, is_extended_id=False),
        can.Message(arbitration_id=0x7FF, data=b"", is_extended_id=False),
        can.Message(arbitration_id=0x001, is_extended_id=False, is_remote_frame=True, dlc=8),
        can.Message(arbitration_id=0x18CA07E1, data=b"\x02" * 8, is_extended_id=True),
        can.Message(arbitration_id=0x1FFFFFFF, data=b"\x03", is_extended_id=True),
        can.Message(arbitration_id=0x123, data=b"\x04" * 12, is_fd=True),  # dropped by both
    ]
    try:
        assert ours._sock is not None  # the direct path is the one under test
        for msg in sent:
            sender.send(msg)
        mine, yours = _drain(ours), _drain(theirs)
        assert len(mine) == len(yours) == 5
        for a, b in zip(mine, yours, strict=True):
            assert {f: getattr(a, f) for f in fields} == {f: getattr(b, f) for f in fields}
            assert a.timestamp == pytest.approx(b.timestamp, abs=0.05)
        # A frame python-can itself refuses (DLC above 8 on a classic frame): both raise.
        bad = can.Message(arbitration_id=0x10, data=b"\x00" * 8, is_extended_id=False)
        bad.dlc = 9
        sender.send(bad)
        for bus in (ours, theirs):
            with pytest.raises(can.CanOperationError):
                bus.recv(0.3)
    finally:
        for bus in (sender, ours, theirs):
            bus.shutdown()


@linux_only
def test_python_cans_own_receive_path_waits_the_same_way(group_port: tuple[str, int]) -> None:
    """Where the socket is not read directly, python-can's receive carries the same active
    wait: frames arrive, the timeout holds."""
    group, port = group_port
    a = BenchUdpBus(channel=group, port=port, fd=False)
    b = BenchUdpBus(channel=group, port=port, fd=False)
    b._sock = None  # as on a platform without python-can's Linux socket
    b.spin_s = 0.0005
    try:
        for i in range(20):
            a.send(BenchMessage.make(i, b"\x00" * 8, False, False, 8))
            got = b.recv(0.5)
            assert got is not None and got.arbitration_id == i
        t0 = time.monotonic()
        assert b.recv(0.05) is None
        assert time.monotonic() - t0 >= 0.05
    finally:
        a.shutdown()
        b.shutdown()


# --- the datagram packer: python-can's bytes, exactly ---------------------------------------


@given(
    ident=st.one_of(
        st.sampled_from([0, 0x7F, 0x80, 0xFF, 0x100, 0x7FF, 0xFFFF, 0x10000, 0x1FFFFFFF]),
        st.integers(0, 0x1FFFFFFF),
    ),
    data=st.binary(max_size=8),
    as_bytearray=st.booleans(),
    ext=st.booleans(),
    rtr=st.booleans(),
    dlc=st.integers(0, 15),
    timestamp=st.floats(allow_nan=True, allow_infinity=True),
    tag=st.text(alphabet="0123456789abcdef", min_size=1, max_size=31),
)
def test_the_packer_gives_python_cans_bytes(
    ident: int,
    data: bytes,
    as_bytearray: bool,
    ext: bool,
    rtr: bool,
    dlc: int,
    timestamp: float,
    tag: str,
) -> None:
    payload = bytearray(data) if as_bytearray else data
    msg = can.Message(
        timestamp=timestamp,
        arbitration_id=ident,
        is_extended_id=ext,
        is_remote_frame=rtr,
        dlc=dlc,
        data=payload,
        channel=tag,
        check=False,
    )
    msg.data = payload  # as given (can.Message makes a bytearray of it)
    assert ClassicPacker(tag).pack(msg) == pack_message(msg)


def test_the_packer_leaves_unusual_frames_to_python_can() -> None:
    packer = ClassicPacker("abcdefgh")
    plain = dict(arbitration_id=0x0C, data=b"\x01\x02", check=False)
    assert packer.pack(can.Message(**plain)) is not None
    for unusual in (
        can.Message(is_fd=True, **plain),
        can.Message(is_error_frame=True, **plain),
        can.Message(bitrate_switch=True, **plain),
        can.Message(error_state_indicator=True, **plain),
        can.Message(timestamp=5, **plain),  # an int timestamp: msgpack packs an int
        can.Message(is_extended_id=1, **plain),  # an int flag: msgpack packs an int
    ):
        assert packer.pack(unusual) is None
    big = can.Message(**plain)
    big.arbitration_id = 1 << 32
    assert packer.pack(big) is None
