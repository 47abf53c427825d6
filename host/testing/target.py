"""Where the plugin's tests find their drives: ``--canarm-target``.

``emulator`` (the default) starts an emulator per play (per ``canarm_drives`` call) on a
private udp bus; ``socketcan:CHANNEL`` starts the emulator on that SocketCAN channel;
``attach:INTERFACE:CHANNEL`` starts nothing and uses whatever drives are on that bus, real
ones included, which is why it needs ``--canarm-real-drives`` as well. Tests sharing one
physical or vcan bus (pytest-xdist workers) take turns on it through a lock file.
"""

from __future__ import annotations

import contextlib
import os
import re
import socket
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["TARGET_FORMS", "Target", "parse_target"]

TARGET_FORMS = "emulator, socketcan:CHANNEL or attach:INTERFACE:CHANNEL"

_HELD: dict[Path, list[Any]] = {}
"""The shared buses this process holds: the lock file and how many blocks hold it."""


@dataclass(frozen=True, slots=True)
class Target:
    """``kind`` is ``emulator``, ``socketcan`` or ``attach``."""

    kind: str = "emulator"
    interface: str | None = None
    channel: str | None = None

    @property
    def text(self) -> str:
        """The target as ``--canarm-target`` spells it."""
        if self.kind == "emulator":
            return "emulator"
        if self.kind == "socketcan":
            return f"socketcan:{self.channel}"
        return f"attach:{self.interface}:{self.channel}"

    @property
    def real_drives(self) -> bool:
        """Whether the drives may be real ones (nothing is started for them)."""
        return self.kind == "attach"

    @property
    def shared(self) -> bool:
        """Whether the bus is shared by every test (not a private one per emulator)."""
        return self.kind != "emulator"

    def unavailable(self) -> str | None:
        """Why this target cannot be used on this machine (a skip reason), else None."""
        if self.interface not in ("socketcan", "canarm_socketcan"):
            return None
        if not _has_af_can():
            return f"--canarm-target {self.text}: no AF_CAN in this kernel (CONFIG_CAN is not set)"
        if not Path(f"/sys/class/net/{self.channel}").exists():
            return (
                f"--canarm-target {self.text}: {self.channel} is not up "
                "(for a vcan: scripts/setup-vcan.sh, or ip link add ... type vcan)"
            )
        return None

    @contextlib.contextmanager
    def turn(self) -> Iterator[None]:
        """Hold this target's bus for the block: at once on a private bus, else after every
        other process holding the same bus on this machine (an flock on a file in the temp
        dir). Re-entrant within a process: a test's drives and its plays share the turn."""
        if not self.shared:
            yield
            return
        name = re.sub(r"[^A-Za-z0-9_.-]", "_", f"{self.interface}-{self.channel}")
        path = Path(tempfile.gettempdir()) / f"canarm-pytest-{name}.lock"
        if path in _HELD:
            _HELD[path][1] += 1
        else:
            import fcntl  # here: the plugin loads on every platform, fcntl is POSIX's

            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)  # shared by every user's tests
            with contextlib.suppress(OSError):  # past the umask, where the file is ours
                os.fchmod(fd, 0o666)
            fh = os.fdopen(fd, "a+b")
            try:
                fcntl.flock(fh, fcntl.LOCK_EX)
            except BaseException:
                fh.close()
                raise
            _HELD[path] = [fh, 1]
        try:
            yield
        finally:
            held = _HELD[path]
            held[1] -= 1
            if held[1] == 0:
                del _HELD[path]
                held[0].close()  # (closing the file releases the lock)


def parse_target(text: str) -> Target:
    """The target ``text`` names; ValueError with the forms it may take."""
    kind, _, rest = text.strip().partition(":")
    if kind == "emulator" and not rest:
        return Target()
    if kind == "socketcan" and rest and ":" not in rest:
        return Target("socketcan", "socketcan", rest)
    if kind == "attach":
        interface, sep, channel = rest.partition(":")
        if interface and sep and channel:  # a udp group's own colons stay in the channel
            return Target("attach", interface, channel)
    raise ValueError(f"--canarm-target {text!r}: expected {TARGET_FORMS}")


def _has_af_can() -> bool:
    if not hasattr(socket, "AF_CAN"):
        return False
    try:
        socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()
    except OSError:
        return False
    return True
