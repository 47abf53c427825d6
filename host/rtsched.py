"""Real-time scheduling for a real-time run: SCHED_FIFO, as benches on real drives use.

On a shared machine an ordinary (CFS) process waits behind every other runnable one: a 1 kHz
loop then misses deadlines by milliseconds and, past the drives' watchdog timeout, trips them.
Under SCHED_FIFO the control loop runs as soon as its sleep ends. Children inherit the policy,
so an emulator canarm starts runs at the same priority. The loops sleep between cycles, and
Linux throttles real-time tasks to 95 % of each second by default, so a run cannot lock up
the machine.
"""

from __future__ import annotations

import os

from .errors import ConfigError

__all__ = ["use_fifo"]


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
