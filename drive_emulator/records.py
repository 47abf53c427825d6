"""What the emulator core counts and records: its frame and step counters and every disarm.

The I/O runner and ``canarm-drive --summary`` read them; nothing here acts on a run.
"""

from __future__ import annotations

from dataclasses import dataclass

from firmware_model import AxisError

__all__ = ["DisarmEvent", "EmulatorStats", "TimeMode"]


class TimeMode:
    """The emulator's clock: the host's Sim_Step frames (lockstep) or the wall clock."""

    LOCKSTEP = "lockstep"
    REALTIME = "realtime"


@dataclass(slots=True)
class EmulatorStats:
    """Counts of the frames the core handled and sent and of its lockstep answers."""

    frames_in: int = 0
    frames_out: int = 0
    foreign_frames: int = 0
    malformed_frames: int = 0
    steps: int = 0
    step_retries: int = 0
    missing_command_replies: int = 0
    out_of_sequence: int = 0
    encode_failures: int = 0


@dataclass(frozen=True, slots=True)
class DisarmEvent:
    """An axis left closed-loop control: when (simulated time) and with which errors."""

    node_id: int
    time_us: int
    errors: int
    refused_commands: int = 0
    """Commands the axis refused since it last accepted one: a watchdog that expired after
    them was starved by refusals, not by a silent host."""

    @property
    def reason(self) -> str:
        """The error names, or ``requested`` for a disarm without an error (IDLE asked for);
        a watchdog expiry after refused commands says so."""
        if not self.errors:
            return "requested"
        names = [e.name or hex(e.value) for e in AxisError if e.value and self.errors & e.value]
        text = "|".join(names) or hex(self.errors)
        if self.refused_commands and self.errors & AxisError.WATCHDOG_TIMER_EXPIRED:
            text += f" after {self.refused_commands} refused command(s)"
        return text
