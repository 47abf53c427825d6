"""Start the drive emulator as a separate program on a bus of its own, and stop it cleanly.

The host knows the emulator only as a command line (``python -m drive_emulator``) and a bus:
it never imports it. Each run gets a fresh interface-local multicast group and a port of
its own, because runs that share a port hear each other (docs/buses.md).
"""

from __future__ import annotations

import os
import random
import select
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType

__all__ = ["LocalBusSettings", "fresh_local_bus", "EmulatorProcess", "emulator_pids"]


@dataclass(frozen=True, slots=True)
class LocalBusSettings:
    group: str
    port: int

    def cli_args(self) -> list[str]:
        return ["--interface", "udp_multicast", "--channel", self.group, "--port", str(self.port)]


def fresh_local_bus() -> LocalBusSettings:
    """A random ff11:: (interface-local) group and port; never reaches another machine."""
    rnd = random.SystemRandom()
    group = f"ff11::c4a2:{rnd.randrange(0x1000, 0xFFFF):x}:{rnd.randrange(1, 0xFFFF):x}"
    return LocalBusSettings(group=group, port=rnd.randrange(20000, 61000))


def emulator_pids(channel: str) -> list[int]:
    """Processes still running the drive emulator on ``channel`` (a udp group, vcan0, ...),
    from /proc (Linux; elsewhere none are found): the check that a run left none behind."""
    pids = []
    proc = Path("/proc")
    entries = proc.iterdir() if proc.is_dir() else iter(())
    for entry in entries:
        if entry.name.isdigit():
            try:
                cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            except OSError:
                continue
            if "drive_emulator" in cmd and channel in cmd:
                pids.append(int(entry.name))
    return pids


def _wait_exactly(proc: subprocess.Popen[bytes], timeout: float) -> bool:
    """Wait up to ``timeout`` for ``proc`` to exit, returning the moment it does: a pidfd
    where the kernel has them (``Popen.wait(timeout)`` polls with sleeps of up to 50 ms)."""
    try:
        fd = os.pidfd_open(proc.pid)
    except (AttributeError, OSError):  # no pidfd (not Linux >= 5.3): Popen's own polling
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            return False
        return True
    try:
        poller = select.poll()  # (select.select refuses descriptors from 1024 on)
        poller.register(fd, select.POLLIN)
        ready = poller.poll(max(0.0, timeout) * 1000.0)
    finally:
        os.close(fd)
    if not ready:
        return False
    proc.wait()
    return True


class EmulatorProcess:
    """``with EmulatorProcess(args, log_path) as emu:`` runs the emulator for the block."""

    def __init__(self, args: list[str], log_path: Path) -> None:
        self.args = [
            sys.executable,
            "-m",
            "drive_emulator",
            *args,
            "--once",
            "--parent-pid",
            str(os.getpid()),
        ]
        self.log_path = log_path
        self.proc: subprocess.Popen[bytes] | None = None
        self.returncode: int | None = None

    def __enter__(self) -> EmulatorProcess:
        log = open(self.log_path, "wb")
        try:
            self.proc = subprocess.Popen(
                self.args,
                stdin=subprocess.DEVNULL,
                stdout=log,
                stderr=subprocess.STDOUT,
                # A terminal's Ctrl-C reaches only the host, which then stops us in order.
                start_new_session=True,
            )
        finally:
            log.close()
        return self

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    def stopped(self) -> bool:
        """Whether the process is stopped (SIGSTOP, a debugger's trap), from /proc (Linux;
        False where it cannot tell)."""
        proc = self.proc
        if proc is None:
            return False
        try:
            stat = Path(f"/proc/{proc.pid}/stat").read_text()
        except OSError:
            return False
        return stat.rpartition(")")[2].split()[:1] in (["T"], ["t"])

    def log_tail(self, lines: int = 3) -> str:
        try:
            text = self.log_path.read_text(encoding="utf-8", errors="replace").strip().splitlines()
        except OSError:
            return ""
        return " | ".join(text[-lines:])

    def stop(self, timeout: float = 5.0) -> int | None:
        proc = self.proc
        if proc is None:
            return None
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            if not _wait_exactly(proc, timeout):
                proc.kill()
                proc.wait()
        self.returncode = proc.returncode
        return self.returncode

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()
