"""Faults injected at the emulator, seeded, so a lockstep run with faults repeats exactly.

What a real bench sees from a flaky bus or a misbehaving drive: :mod:`.spec` parses what is
asked for, :mod:`.frames` acts on the frames the I/O runner sends and receives, and
:mod:`.simulated` acts in the core's simulated time. Every fault is counted (see
:data:`COUNT_NAMES`); the emulator writes the counts to its summary at exit. Each option's
syntax and effect: docs/faults.md.
"""

from .frames import DelayLine, FaultInjector
from .simulated import AxisFaults, BusOffSchedule, DriveFaultPlan, FeedbackDelay
from .spec import COUNT_NAMES, RATE_FAULTS, DriveEvent, FaultSpec, Window, new_counts, parse_faults

__all__ = [
    "COUNT_NAMES",
    "RATE_FAULTS",
    "BusOffSchedule",
    "DelayLine",
    "DriveEvent",
    "FaultInjector",
    "FaultSpec",
    "AxisFaults",
    "DriveFaultPlan",
    "FeedbackDelay",
    "Window",
    "new_counts",
    "parse_faults",
]
