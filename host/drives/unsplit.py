"""Steps an interrupt never splits: a frame sent, counted and logged happens whole or not at all.

Ctrl-C and SIGTERM end a run by raising KeyboardInterrupt from the signal handler, which Python
runs between any two bytecodes of the main thread. Inside ``with UNSPLIT:`` the handler calls
:func:`interrupt`, which only notes the interrupt; the section raises it as it ends. So a
run's ``frames_sent``/``frames_received`` always equal the frames in its bus.log. Other
threads' sections are not held (the handler runs in the main thread only).
"""

from __future__ import annotations

import threading

__all__ = ["UNSPLIT", "interrupt"]


class _Held(threading.local):
    depth = 0
    pending = False


_HELD = _Held()


class _Unsplit:
    """The re-entrant section; cheap enough for every frame (two attribute updates)."""

    __slots__ = ()

    def __enter__(self) -> None:
        _HELD.depth += 1

    def __exit__(self, *exc: object) -> None:
        held = _HELD
        held.depth -= 1
        if held.pending and held.depth == 0:
            held.pending = False
            raise KeyboardInterrupt


UNSPLIT = _Unsplit()


def interrupt() -> None:
    """Raise KeyboardInterrupt now, or as the current unsplit section ends (a signal handler's
    way to interrupt)."""
    held = _HELD
    if held.depth > 0:
        held.pending = True
        return
    raise KeyboardInterrupt
