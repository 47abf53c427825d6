"""Python's cyclic garbage collector kept out of a control loop's cycles.

The host and the emulator each carry this file (``host/_gcpause.py``,
``drive_emulator/_gcpause.py``, byte for byte the same: a test checks it), as they do
``_udpbus.py``: the two never import each other.

CPython's collector runs whenever the count of container objects grows by 700 (generation
0), every 10th of those also over generation 1, and now and then over everything. In a
canarm process everything is a lot (python-can, cantools' database, pymunk, numpy and, with
the compiled emulator, numba: ~65,000 tracked objects), so a full collection takes 20-100 ms
and a generation-1 one 1-2.5 ms, each inside some control cycle. Measured with
``gc.callbacks`` in a 10 s udp lockstep run with the compiled emulator: the host's loop
made no collection, the emulator's loop (~3 s of wall time) 282 + 26 + 2 of them, 139 ms
in all, the two full ones 22 and 59 ms; in a 10 s real-time run, the emulator's made 99 + 9
(up to 1.7 ms each). Whole-run throughput hardly changes (A/B: within the machine's noise);
what goes is the stalls.

A control cycle makes no reference cycles (tests/test_gc_pause.py checks that the garbage
left to the collector does not grow with the number of cycles): every object it makes is
freed by reference counting. So while a loop runs under ``CollectorPause``:

* everything that exists when the loop starts is frozen (``gc.freeze``: moved where no
  collection looks). No collection comes first: over all of it, one would take 60-115 ms,
  longer than a drive's 100 ms watchdog allows a host that has just armed it;
* automatic collection is off;
* the loop calls ``due`` at the one point of its cycle where a pause costs nothing (a
  lockstep host between steps, a real-time loop with time to spare before its next
  deadline) and, when ``due`` says so (once per ``every_s`` of the loop's own clock),
  ``collect``: the young generations, which hold only what the loop made since the last
  one and kept alive (measured: 0.02-0.4 ms), and every ``FULL_EVERY``-th time everything
  not frozen (what the loop kept alive longer: a record still growing costs more each
  time, so not every second). Any cycle a rare path makes (an exception's traceback) is
  still collected, so memory stays bounded in a run of any length.

On exit the collector is as it was. A pause inside another (host and emulator in one
process, either file's copy) leaves the collector to the outer one.
``CANARM_GC_PAUSE=0`` in the environment leaves the collector alone (spawned emulators
inherit it), for comparing against CPython's own schedule.
"""

from __future__ import annotations

import gc
import os
import time

__all__ = ["FULL_EVERY", "CollectorPause"]

FULL_EVERY = 30
"""One collection in this many looks at everything not frozen; the others, the young."""


class CollectorPause:
    """Freeze what exists, collect only when asked: ``start``/``stop`` or ``with``."""

    def __init__(self, every_s: float = 1.0) -> None:
        self.every_s = every_s
        self.collections = 0
        self.collect_s = 0.0
        """Time spent in ``collect``, for reports."""
        self._owner = False
        self._next = 0.0

    def start(self) -> None:
        """Freeze what exists (at once: no collection), turn automatic collection off."""
        self._owner = gc.isenabled() and os.environ.get("CANARM_GC_PAUSE", "1") != "0"
        if self._owner:
            gc.freeze()
            gc.disable()
        self._next = time.monotonic() + self.every_s

    def stop(self) -> None:
        """The collector as it was before ``start``."""
        if self._owner:
            gc.unfreeze()
            gc.enable()
            self._owner = False

    def __enter__(self) -> CollectorPause:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def due(self, now: float) -> bool:
        """Whether a collection is due at ``now`` (``time.monotonic``); False when another
        pause owns the collector."""
        return self._owner and now >= self._next

    def collect(self) -> None:
        """Collect now (what is not frozen: only what the loop made and kept alive) and set
        when the next collection is due."""
        t0 = time.perf_counter()
        self.collections += 1
        gc.collect(2 if self.collections % FULL_EVERY == 0 else 1)
        self.collect_s += time.perf_counter() - t0
        self._next = time.monotonic() + self.every_s
