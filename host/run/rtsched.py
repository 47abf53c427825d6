"""Real-time scheduling for a run: SCHED_FIFO, and a low CPU wake-up latency, as benches on
real drives use.

On a shared machine an ordinary (CFS) process waits behind every other runnable one, so a
1 kHz loop misses deadlines and, past the drives' watchdog timeout, trips them; under
SCHED_FIFO it runs as soon as its sleep ends. Children inherit the policy (an emulator canarm
starts runs at the same priority); the loops sleep between cycles and Linux throttles
real-time tasks to 95 % of each second, so a run cannot lock up the machine.

An idle CPU sleeps in a C-state (in a VM the vCPU halts) and whatever wakes it pays to come
back. ``CpuWakeupLatency`` holds a PM QoS request on ``/dev/cpu_dma_latency`` (as cyclictest
does) for the run's duration: 0 us, or ``CANARM_CPU_WAKEUP_LATENCY_US``; ``off`` there makes
none. Idle CPUs then poll instead of sleeping; the request ends when the file is closed, by
exit or crash alike. Opening it needs root (or write access); without, the run goes on and
says so. Its effect: docs/performance.md.
"""

from __future__ import annotations

import os
import struct

from dbc.transport.udp import no_spin_in_this_process_tree
from host.errors import ConfigError

__all__ = [
    "CPU_LATENCY_DEVICE",
    "CPU_LATENCY_ENV",
    "CpuWakeupLatency",
    "throughput_worker",
    "use_fifo",
]

CPU_LATENCY_DEVICE = "/dev/cpu_dma_latency"
CPU_LATENCY_ENV = "CANARM_CPU_WAKEUP_LATENCY_US"


def throughput_worker() -> None:
    """For a pool worker whose runs share the cores with other workers' runs (a sweep's, a
    comparison's, a campaign's lockstep stage; one worker per core by default): neither the
    active wait for frames (dbc/transport/udp.py) nor the CPU wake-up latency request, in
    this process and the emulators it starts, unless the user chose either in the
    environment. Both trade CPU for latency, and there the other workers need the CPU
    (docs/performance.md, ``scripts/bench_sweep.py``)."""
    no_spin_in_this_process_tree()
    os.environ.setdefault(CPU_LATENCY_ENV, "off")


def use_fifo(priority: int) -> None:
    """Run this process (and the processes it starts) under SCHED_FIFO at ``priority``."""
    if not hasattr(os, "sched_setscheduler"):
        raise ConfigError("--rt-priority: this platform has no POSIX real-time scheduling")
    low, high = os.sched_get_priority_min(os.SCHED_FIFO), os.sched_get_priority_max(os.SCHED_FIFO)
    if not low <= priority <= high:
        raise ConfigError(f"--rt-priority {priority}: SCHED_FIFO priorities are {low}..{high}")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except PermissionError:
        raise ConfigError(
            "--rt-priority needs the right to real-time scheduling: run as root, give python "
            "CAP_SYS_NICE, or raise the rtprio limit (ulimit -r)"
        ) from None


class CpuWakeupLatency:
    """``with CpuWakeupLatency():`` hold a PM QoS CPU latency request (see the module's text).

    ``status`` says what happened, for the run's metrics: the request held, or why none was
    made. Never raises for a machine that cannot take it."""

    def __init__(self, target_us: int | None = None, device: str = CPU_LATENCY_DEVICE) -> None:
        self.device = device
        self.status = ""
        self._fd: int | None = None
        if target_us is None:
            raw = os.environ.get(CPU_LATENCY_ENV, "0").strip().lower()
            if raw == "off":
                self.target_us: int | None = None
                self.status = f"not requested ({CPU_LATENCY_ENV}=off)"
                return
            try:
                target_us = int(raw)
            except ValueError:
                raise ConfigError(
                    f"{CPU_LATENCY_ENV}={raw!r}: expected microseconds (an integer >= 0) or off"
                ) from None
        if not 0 <= target_us <= 2**31 - 1:
            raise ConfigError(f"{CPU_LATENCY_ENV}: {target_us} us is out of range (0..2^31-1)")
        self.target_us = target_us

    @property
    def held(self) -> bool:
        return self._fd is not None

    def __enter__(self) -> CpuWakeupLatency:
        if self.target_us is None:
            return self
        try:
            fd = os.open(self.device, os.O_WRONLY | os.O_CLOEXEC)
        except FileNotFoundError:
            self.status = f"not available (no {self.device})"
            return self
        except OSError as exc:
            self.status = f"not available ({self.device}: {exc.strerror or exc})"
            return self
        try:
            os.write(fd, struct.pack("=i", self.target_us))
        except OSError as exc:
            os.close(fd)
            self.status = f"refused ({self.device}: {exc.strerror or exc})"
            return self
        self._fd = fd
        self.status = f"{self.target_us} us requested ({self.device})"
        return self

    def __exit__(self, *exc: object) -> None:
        if self._fd is not None:
            os.close(self._fd)  # the request ends with the file
            self._fd = None
