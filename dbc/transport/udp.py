"""``canarm_udp``: python-can's udp_multicast bus as the bench uses it.

Registered as a python-can interface plugin, so ``can.Bus(interface="canarm_udp",
channel=GROUP, port=PORT)``, ``python -m can.viewer -i canarm_udp`` and ``can.logger`` open
the bench bus. Over python-can's ``UdpMulticastBus`` it adds:

* only groups that stay on this machine: IPv6 interface-local (``ff11::/16``; the kernel
  never puts it on a wire), IPv4 only with hop limit 0;
* only its own group: Linux hands a socket every group joined on the machine for its port
  unless ``IP(V6)_MULTICAST_ALL`` is off, so two benches on one port but different groups
  would hear each other;
* no own echoes: each bus tags what it sends (``datagram``) and a kernel filter drops its
  own tag (``kernel_echo_filter``; ``CANARM_UDP_ECHO_FILTER=0`` leaves it out);
* in lockstep, a short active wait before sleeping (``lockstep_spin_s``), and a receive
  path that reads the socket directly.
"""

from __future__ import annotations

import ipaddress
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

from dbc.transport.datagram import TAG_LEN, ClassicPacker, attach_filter, echo_filter_program
from dbc.transport.message import BenchMessage

__all__ = [
    "DEFAULT_UDP_GROUP",
    "DEFAULT_UDP_PORT",
    "LOCKSTEP_SPIN_S",
    "SPIN_ENV",
    "BenchUdpBus",
    "UnsafeGroupError",
    "check_udp_group",
    "lockstep_spin_s",
    "no_spin_in_this_process_tree",
    "spin_fits",
    "use_lockstep_spin",
]

DEFAULT_UDP_GROUP = "ff11::c4a2:1"
DEFAULT_UDP_PORT = 43113
_SO_TIMESTAMPNS = 35
_IP_MULTICAST_ALL = 49
_IPV6_MULTICAST_ALL = 29


class UnsafeGroupError(ValueError):
    """A udp_multicast channel that is not a multicast group kept on this machine."""


def check_udp_group(channel: object) -> int:
    """The IP version of ``channel`` if it is a group that stays on this machine."""
    try:
        group = ipaddress.ip_address(str(channel))
    except ValueError as exc:
        raise UnsafeGroupError(f"udp_multicast channel {channel!r} is not an IP address") from exc
    if not group.is_multicast:
        raise UnsafeGroupError(f"udp_multicast channel {group} is not a multicast group")
    if group.version == 6 and group.packed[1] & 0x0F != 1:
        raise UnsafeGroupError(
            f"udp_multicast group {group} is not interface-local (ff11::/16): "
            "it could leave this machine"
        )
    return group.version


_yield = getattr(os, "sched_yield", lambda: None)
"""Each poll of the active wait yields the core first: where the peer shares it (another
job holds the other one), the peer runs instead of waiting for the spin to end."""

_ACTIVE_S = 0.002
"""Wait actively only while frames are flowing: one was received within this long."""

LOCKSTEP_SPIN_S = 500e-6
"""How long a lockstep party waits actively for the next frame before it sleeps (see
``lockstep_spin_s``): about the longest one side computes in a lockstep cycle."""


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


def _own_group_only(sock: socket.socket, version: int) -> None:
    """Receive only the groups this socket joined, not every group of its port."""
    if version == 6:
        level, option = socket.IPPROTO_IPV6, _IPV6_MULTICAST_ALL
    else:
        level, option = socket.IPPROTO_IP, _IP_MULTICAST_ALL
    try:
        sock.setsockopt(level, option, 0)
    except OSError:
        pass  # not Linux: other kernels deliver only joined groups anyway


class BenchUdpBus(UdpMulticastBus):
    """python-can's udp_multicast bus whose own frames the kernel drops (see the module)."""

    def __init__(
        self,
        channel: str = DEFAULT_UDP_GROUP,
        port: int | str = DEFAULT_UDP_PORT,
        **kwargs: Any,
    ) -> None:
        version = check_udp_group(channel)
        if version == 4:
            kwargs["hop_limit"] = 0
        kwargs.setdefault("fd", False)
        super().__init__(channel=str(channel), port=int(port), **kwargs)
        self.group = str(channel)
        self.port = int(port)
        self.channel_info = f"canarm_udp group {self.group} port {self.port}"
        self.sender_tag = secrets.token_hex(TAG_LEN // 2)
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
        if isinstance(sock, socket.socket):
            _own_group_only(sock, version)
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


