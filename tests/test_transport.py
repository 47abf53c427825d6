"""dbc.transport as python-can sees it: the bench bus opened by interface name
(``canarm_udp``, an entry point of group ``can.interface``), one group per bus, no group
that could leave the machine, and ``import dbc`` free of python-can.

Real sockets on random interface-local (ff11::) groups; a few datagrams each, waits of a
fraction of a second.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
from importlib import metadata

import can
import pytest

from dbc.transport.settings import BusSettingsError, open_bus
from dbc.transport.udp import BenchUdpBus, UnsafeGroupError
from host.drives.spawn import fresh_local_bus

linux_only = pytest.mark.skipif(
    not sys.platform.startswith("linux"), reason="IPV6_MULTICAST_ALL is Linux's"
)


def _frame(i: int) -> can.Message:
    return can.Message(arbitration_id=0x20 + i, data=bytes([i]) * 8, is_extended_id=False)


def test_the_bench_buses_are_python_can_plugins() -> None:
    points = {e.name: e.value for e in metadata.entry_points(group="can.interface")}
    assert points["canarm_udp"] == "dbc.transport.udp:BenchUdpBus"
    assert points["canarm_socketcan"] == "dbc.transport.socketcan:BenchSocketcanBus"
    assert "canarm_udp" in can.interfaces.VALID_INTERFACES


def test_two_canarm_udp_buses_exchange_frames() -> None:
    local = fresh_local_bus()
    with (
        can.Bus(interface="canarm_udp", channel=local.group, port=local.port) as a,
        can.Bus(interface="canarm_udp", channel=local.group, port=str(local.port)) as b,
    ):
        assert isinstance(a, BenchUdpBus) and isinstance(b, BenchUdpBus)
        for i in range(5):
            a.send(_frame(i))
        got = [b.recv(1.0) for _ in range(5)]
        assert [(m.arbitration_id, bytes(m.data)) for m in got if m is not None] == [
            (0x20 + i, bytes([i]) * 8) for i in range(5)
        ]
        b.send(_frame(9))
        back = a.recv(1.0)
        assert back is not None and back.arbitration_id == 0x29
        assert a.recv(0.1) is None  # its own frames never came back to it


@linux_only
def test_a_bus_on_another_group_with_the_same_port_hears_nothing() -> None:
    """Linux would hand the other group's datagrams to every socket on the port: the bus
    turns that off, so a bench on another group is never heard (nor estopped)."""
    local = fresh_local_bus()
    other = local.group.rsplit(":", 1)[0] + ":" + format(
        (int(local.group.rsplit(":", 1)[1], 16) % 0xFFFE) + 1, "x"
    )
    assert other != local.group
    with (
        can.Bus(interface="canarm_udp", channel=local.group, port=local.port) as tx,
        can.Bus(interface="canarm_udp", channel=local.group, port=local.port) as same,
        can.Bus(interface="canarm_udp", channel=other, port=local.port) as elsewhere,
    ):
        for i in range(10):
            tx.send(_frame(i))
        assert len([m for m in (same.recv(1.0) for _ in range(10)) if m is not None]) == 10
        assert elsewhere.recv(0.3) is None


@pytest.mark.parametrize(
    ("channel", "why"),
    [
        ("ff0e::1", "is not interface-local"),
        ("ff02::1", "is not interface-local"),
        ("10.0.0.1", "is not a multicast group"),
        ("vcan0", "is not an IP address"),
    ],
)
def test_a_group_that_could_leave_the_machine_is_refused(channel: str, why: str) -> None:
    with pytest.raises(UnsafeGroupError, match=why):
        can.Bus(interface="canarm_udp", channel=channel, port=43113)
    with pytest.raises(BusSettingsError, match=why):
        open_bus("udp_multicast", channel, port=43113)


def test_an_ipv4_group_gets_hop_limit_zero() -> None:
    bus = BenchUdpBus(channel="239.74.163.77", port=fresh_local_bus().port)
    try:
        sock = bus._multicast._socket  # type: ignore[attr-defined]
        import socket

        assert sock.getsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL) == 0
    finally:
        bus.shutdown()


def test_importing_dbc_does_not_load_the_transport() -> None:
    """The codec's users get no sockets or plugins (that the codec's own modules never
    import python-can is an import-linter contract, .importlinter)."""
    code = "import sys, dbc; print('dbc.transport' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["False"]


def test_the_emulator_names_its_group_and_port() -> None:
    local = fresh_local_bus()
    out = subprocess.run(
        [sys.executable, "-m", "drive_emulator", "--channel", local.group, "--port",
         str(local.port), "--idle-timeout", "0.2"],
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    banner = out.stderr.splitlines()[0] if out.stderr else out.stdout.splitlines()[0]
    assert f"on canarm_udp group {local.group} port {local.port}" in banner, out


@pytest.mark.crossprocess
def test_python_cans_logger_hears_the_bench_bus() -> None:
    """``python -m can.logger -i canarm_udp`` (python-can's own tool, in its own process)
    opens the bench bus and prints every frame a bench bus sends."""
    local = fresh_local_bus()
    logger = subprocess.Popen(
        [sys.executable, "-u", "-m", "can.logger", "-i", "canarm_udp", "-c", local.group,
         "--bus-kwargs", f"port={local.port}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    guard = threading.Timer(60.0, logger.kill)  # a logger that never prints ends the test
    guard.start()
    try:
        assert logger.stdout is not None
        first = logger.stdout.readline()  # printed once its bus is open
        assert f"canarm_udp group {local.group} port {local.port}" in first, first
        logger.stdout.readline()  # its start time
        with can.Bus(interface="canarm_udp", channel=local.group, port=local.port) as tx:
            for i in range(5):
                tx.send(_frame(i))
        heard = [logger.stdout.readline().split() for _ in range(5)]
    finally:
        guard.cancel()
        logger.send_signal(signal.SIGINT)
        logger.wait(timeout=30)
    assert [(int(w[w.index("ID:") + 1], 16), w[w.index("DL:") + 2]) for w in heard] == [
        (0x20 + i, f"{i:02x}") for i in range(5)
    ]
