"""How a lockstep step waits for a slow or silent emulator: when it gives up, what it says.

In lockstep simulated time stands still while the emulator is busy, so only its death (the
process the run started has exited; an attached one is silent for ``peer_timeout_s``, its
keep-alives included) or a batch run's own limit ends the wait; meanwhile a long wait is
reported now and then (``keepalive.notice_due``). The client (``client.py``) calls these
between a step's attempts.
"""

from __future__ import annotations

from collections.abc import Callable

from host.drives.keepalive import notice_due
from host.drives.protocol import DriveProtocol
from host.errors import BusError

__all__ = ["check_peer", "wait_notice"]


def check_peer(
    protocol: DriveProtocol,
    step_index: int,
    now: float,
    peer_alive: Callable[[], bool] | None,
    peer_timeout_s: float,
    max_step_wait_s: float | None,
) -> None:
    """BusError if the emulator this step waits for is gone (or, where a limit is set,
    has not answered within it)."""
    if max_step_wait_s is not None and now - protocol.step_began > max_step_wait_s:
        raise BusError(
            f"step {step_index}: no answer within {max_step_wait_s:g} s (the limit of a batch run)"
        )
    if peer_alive is not None:
        if not peer_alive():
            raise BusError(f"step {step_index}: the emulator stopped answering")
        return
    silent = protocol.peer_silent_s(now)
    if silent > peer_timeout_s:
        raise BusError(
            f"step {step_index}: nothing from the emulator for {silent:.1f} s, its "
            f"keep-alives included (--peer-timeout {peer_timeout_s:g} s)"
        )


def wait_notice(
    protocol: DriveProtocol,
    step_index: int,
    now: float,
    notices: int,
    peer_stopped: Callable[[], bool] | None,
) -> str | None:
    """The line reporting a long wait if one is due (``notice_due``, ``notices`` having been
    made), else None."""
    waited = now - protocol.step_began
    if waited < notice_due(notices):
        return None
    stopped = peer_stopped is not None and peer_stopped()
    why = " (its process is stopped: SIGSTOP or a debugger)" if stopped else ""
    return (
        f"waiting for the emulator: {waited:.0f} s at step {step_index}{why}; simulated "
        "time stands still meanwhile; Ctrl-C to stop"
    )
