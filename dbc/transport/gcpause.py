"""Python's cyclic garbage collector kept out of a control loop's cycles.

Both programs' bus loops use it, so it lives beside the buses they share. A canarm process
tracks tens of thousands of objects (python-can, cantools, pymunk, numpy, numba), so a full
collection takes tens of milliseconds, inside some control cycle. A control cycle makes no
reference cycles (tests/test_gc_pause.py), so while a loop runs under ``CollectorPause``
everything that exists is frozen (``gc.freeze``, no collection first), automatic collection
is off, and the loop calls ``due``/``collect`` at the one point of its cycle where a pause
costs nothing: once per ``every_s``, the young generations, and every ``FULL_EVERY``-th time
everything not frozen, so memory stays bounded. On exit the collector is as it was; a pause
inside another leaves the collector to the outer one. ``CANARM_GC_PAUSE=0`` leaves the
collector alone (spawned emulators inherit it). What it gives: docs/performance.md.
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
