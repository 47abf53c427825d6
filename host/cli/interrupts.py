"""The interrupt shield of ``canarm play``: SIGINT and SIGTERM handled by the run's phase, so
that an interrupt never leaves drives armed or a run's results half written."""

from __future__ import annotations

import contextlib
import signal
from typing import Any

import click

from host.drives.unsplit import interrupt

__all__ = ["InterruptShield"]


class InterruptShield:
    """SIGINT and SIGTERM while ``canarm play`` runs, in three phases.

    * Running (start-up and the control loop): the first interrupt raises
      KeyboardInterrupt, which ends the loop (the record is kept, marked partial) or the
      start-up, and moves to closing at once, so that no second one can escape the loop's
      own handling.
    * Closing (the drives made safe, the emulator and the bus closed; ``closing()``, which
      ``run_session`` calls as the loop ends): every interrupt is deferred and said to be.
      This part is bounded by its own timeouts, and abandoning it could leave armed drives.
    * Writing the results (``writing()``): deferred too; the third abandons the writing.
    """

    ABANDON_AT = 3

    def __init__(self) -> None:
        self.phase = "running"
        self.while_writing = 0
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> InterruptShield:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()

    def closing(self) -> None:
        if self.phase == "running":
            self.phase = "closing"

    def writing(self) -> None:
        self.phase = "writing"

    def _handle(self, signum: int, frame: object) -> None:
        if self.phase == "running":
            self.phase = "closing"
            _say("canarm: interrupted; closing the run safely")
            interrupt()  # now, or as the frame being sent or received is counted and logged
            return
        if self.phase == "closing":
            _say("canarm: still closing the run safely (drives to IDLE, the emulator stopped)")
            return
        self.while_writing += 1
        left = self.ABANDON_AT - self.while_writing
        if left <= 0:
            raise KeyboardInterrupt
        _say(f"canarm: writing the run's results; interrupt {left} more time(s) to abandon them")


def _say(line: str) -> None:
    """One line to stderr from a signal handler: never an error of its own (a closed
    stream, or a write the handler interrupted)."""
    with contextlib.suppress(OSError, RuntimeError, ValueError):
        click.echo(line, err=True)
