"""``canarm_drives``: emulated drives on a bus of their own, for tests of a host that is not
canarm's (the user's own host software). Each call starts one standalone emulator
(host/testing/emulator.py) and returns how to reach it; all of them are stopped, and checked
gone, when the test ends.

A standalone emulator knows its host only by the host's frames: in lockstep a host must send
some frame (a command, a request, a simulation frame or ``Sim_Host_Alive``) at least every
``host_timeout_s`` of wall time once it has started, or the emulator disarms its axes and
waits for a host that resets it (docs/lockstep-protocol.md#liveness).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from host.config import load_host_config
from host.drives.spawn import fresh_local_bus
from host.errors import CanarmError
from host.testing.emulator import EmulatorGone, StandaloneEmulator
from host.testing.target import Target

__all__ = ["MODES", "Drives", "DrivesFactory"]

MODES = ("lockstep", "realtime")


@dataclass(frozen=True, slots=True)
class Drives:
    """One set of drives: ``can.Bus(**drives.bus_kwargs)`` opens their bus."""

    bus_kwargs: dict[str, Any]
    """python-can's ``Bus`` arguments: ``{"interface": "canarm_udp", "channel": GROUP,
    "port": PORT}`` on a private bench bus, ``{"interface": "socketcan", "channel": ...}``."""
    node_ids: tuple[int, ...]
    """The axes' CANSimple node ids, in the arm's joint order."""
    mode: str
    """``lockstep`` (time advances on Sim_Step frames) or ``realtime``."""
    host_timeout_s: float
    """A started host silent this long (wall time) loses the drives: they disarm."""
    log_path: Path | None
    """The emulator's log (None: nothing was started, an ``attach:`` target)."""

    def bus(self) -> Any:
        """A new python-can bus on the drives' bus (the caller shuts it down)."""
        import can

        return can.Bus(**self.bus_kwargs)


@dataclass(slots=True, repr=False)
class DrivesFactory:
    """What ``canarm_drives`` is: call it for drives. ``defaults`` (a
    ``@pytest.mark.canarm_drives(...)``'s keywords) fill the arguments a call leaves out."""

    target: Target
    log_dir: Path
    defaults: dict[str, Any] = field(default_factory=dict)
    started: list[StandaloneEmulator] = field(default_factory=list)
    _held: list[Any] = field(default_factory=list)
    _count: itertools.count[int] = field(default_factory=itertools.count)

    def __repr__(self) -> str:  # short: pytest shows it in a failed test's traceback
        return f"<canarm_drives: target {self.target.text}, {len(self.started)} started>"

    def __call__(
        self,
        mode: str | None = None,
        scenario: str | None = None,
        faults: str | None = None,
        seed: int | None = None,
        node_ids: Sequence[int] | None = None,
        host_timeout_s: float | None = None,
    ) -> Drives:
        """Start drives: ``mode`` lockstep or realtime, an emulator ``scenario`` (name or
        TOML), seeded ``faults`` (``--fault``'s NAME=VALUE,...), ``seed`` (0: the
        scenario's), ``node_ids`` (default: the default host config's, 0 and 1),
        ``host_timeout_s`` (``--host-timeout``, default 1 s)."""
        d = self.defaults
        mode = mode or d.get("mode", "lockstep")
        scenario = scenario or d.get("scenario", "ideal")
        faults = faults if faults is not None else d.get("faults")
        seed = seed if seed is not None else d.get("seed", 0)
        nodes = tuple(
            node_ids or d.get("node_ids") or (j.node_id for j in load_host_config(None).joints)
        )
        timeout = host_timeout_s or d.get("host_timeout_s", 1.0)
        if mode not in MODES:
            raise CanarmError(f"canarm_drives: mode {mode!r} is not one of {', '.join(MODES)}")
        target = self.target
        if target.kind == "attach":
            if faults:
                raise CanarmError(
                    f"--canarm-target {target.text} starts no emulator: no faults to inject"
                )
            kwargs: dict[str, Any] = {"interface": target.interface, "channel": target.channel}
            return Drives(kwargs, nodes, mode, timeout, None)
        if target.kind == "socketcan":
            turn = target.turn()  # this bus is ours until the test ends
            turn.__enter__()
            self._held.append(turn)
            channel = str(target.channel)
            kwargs = {"interface": "socketcan", "channel": channel}
            args = ["--interface", "socketcan", "--channel", channel]
        else:
            local = fresh_local_bus()
            channel = local.group
            kwargs = {"interface": "canarm_udp", "channel": local.group, "port": local.port}
            args = [*local.cli_args(), "--no-bus-check"]  # private: nobody else is there
        args += ["--mode", mode, "--scenario", scenario, "--nodes", ",".join(map(str, nodes))]
        args += ["--host-timeout", repr(float(timeout))]
        args += ["--seed", str(seed)] if seed else []
        args += ["--fault", faults] if faults else []
        log = self.log_dir / f"emulator-{next(self._count) + 1}.log"
        emulator = StandaloneEmulator(args, log, channel, private=target.kind == "emulator")
        self.started.append(emulator)
        emulator.start()
        return Drives(kwargs, nodes, mode, timeout, log)

    def close(self) -> None:
        """Stop every emulator started; EmulatorGone if one is still running after, or had
        exited with an error before."""
        try:
            codes = [emulator.stop() for emulator in self.started]
            for emulator, code in zip(self.started, codes, strict=True):
                emulator.check_gone()
                if code:
                    raise EmulatorGone(
                        f"the drive emulator exited with code {code}: {emulator.log_tail()}"
                    )
        finally:
            while self._held:
                self._held.pop().__exit__(None, None, None)
