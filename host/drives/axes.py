"""What the host knows of each axis and of its own traffic, and what it concludes from it.

The sans-IO protocol (``protocol.py``) fills these records from received frames; the client
(``client.py``) and the run loop read them, through the checks here (armed, silent,
emergency-stopped), which read the records only.
"""

from __future__ import annotations

from collections.abc import Collection, Sequence
from dataclasses import dataclass

from dbc import AxisError, AxisState, Heartbeat
from host.config import JointConfig
from host.errors import DriveFault

__all__ = [
    "AxisView",
    "ClientStats",
    "all_in_state",
    "check_armed",
    "describe_errors",
    "estopped_nodes",
    "not_closed_loop",
    "refuse_estopped",
    "stale_feedback",
]


@dataclass(slots=True)
class ClientStats:
    frames_sent: int = 0
    frames_received: int = 0
    echoes_dropped: int = 0
    foreign_host_frames: int = 0
    malformed_frames: int = 0
    send_errors: int = 0
    step_retries: int = 0
    stale_frames: int = 0
    """Feedback frames of an earlier step's answer (a retry answered late), not used."""
    longest_step_wait_s: float = 0.0
    """Lockstep: the longest a step waited for its answer, retries included (a paused or
    starved peer; simulated time stood still meanwhile)."""
    long_waits: int = 0
    """Lockstep: steps that waited over ``LONG_WAIT_S`` for their answer."""


class AxisView:
    """What the host knows of one axis, from the frames it heard."""

    __slots__ = (
        "joint",
        "heartbeat",
        "heartbeat_time",
        "heartbeats",
        "motor_pos_rad",
        "motor_vel_rad_s",
        "encoder_frames",
        "encoder_time",
        "truth_pos_rad",
        "truth_vel_rad_s",
        "hold_pos_rad",
    )

    def __init__(self, joint: JointConfig) -> None:
        self.joint = joint
        self.heartbeat: Heartbeat | None = None
        self.heartbeat_time = 0.0
        self.heartbeats = 0
        self.motor_pos_rad = float("nan")
        self.motor_vel_rad_s = float("nan")
        self.encoder_frames = 0
        self.encoder_time = 0.0
        self.truth_pos_rad = float("nan")
        self.truth_vel_rad_s = float("nan")
        self.hold_pos_rad = float("nan")
        """The motor angle a position hold keeps the axis at (NaN: none asked for)."""

    @property
    def node_id(self) -> int:
        return self.joint.node_id

    def describe_state(self) -> str:
        hb = self.heartbeat
        if hb is None:
            return f"node {self.node_id}: no heartbeat"
        try:
            state = AxisState(hb.axis_state).name
        except ValueError:
            state = str(hb.axis_state)
        return f"node {self.node_id}: state {state}, errors {describe_errors(hb.axis_error)}"


def describe_errors(bits: int) -> str:
    if bits == 0:
        return "none"
    names = [e.name or hex(e.value) for e in AxisError if e.value and bits & e.value]
    known = 0
    for e in AxisError:
        known |= e.value
    if bits & ~known:
        names.append(hex(bits & ~known))
    return "|".join(names)


def all_in_state(axes: Sequence[AxisView], state: AxisState) -> bool:
    """Whether every axis's last heartbeat shows ``state``."""
    return all(a.heartbeat is not None and a.heartbeat.axis_state == state for a in axes)


def not_closed_loop(axes: Sequence[AxisView]) -> DriveFault:
    detail = "; ".join(a.describe_state() for a in axes)
    return DriveFault(f"drives did not enter closed-loop control: {detail}")


def check_armed(axes: Sequence[AxisView], ignore: Collection[int] = ()) -> str | None:
    """A description of the first axis (not in ``ignore``) that left closed loop or reports
    an error."""
    for axis in axes:
        if axis.node_id in ignore:
            continue
        hb = axis.heartbeat
        if hb is not None and (hb.axis_state != AxisState.CLOSED_LOOP_CONTROL or hb.axis_error):
            return axis.describe_state()
    return None


def stale_feedback(axes: Sequence[AxisView], now: float, timeout_s: float) -> str | None:
    """The first axis silent (no encoder frame, no heartbeat) for longer than ``timeout_s``
    at ``now`` (monotonic); None while all are alive."""
    for axis in axes:
        newest = max(axis.encoder_time, axis.heartbeat_time)
        if now - newest > timeout_s:
            return f"no feedback from node {axis.node_id} for {now - newest:.2f} s"
    return None


def estopped_nodes(axes: Sequence[AxisView]) -> list[int]:
    """Nodes whose last heartbeat shows a latched Estop. One heartbeat is not believed
    alone (a corrupted one must not refuse a run): ask for fresh ones, then ``refuse_estopped``."""
    return [
        a.node_id
        for a in axes
        if a.heartbeat is not None and a.heartbeat.axis_error & AxisError.ESTOP_REQUESTED
    ]


def refuse_estopped(axes: Sequence[AxisView]) -> None:
    """DriveFault if an axis's last heartbeat shows a latched Estop."""
    stopped = estopped_nodes(axes)
    if stopped:
        nodes = ", ".join(map(str, stopped))
        raise DriveFault(
            f"node(s) {nodes} emergency-stopped (ESTOP_REQUESTED latched): a run does not "
            f"clear an Estop; clear it on purpose first (canarm clear-errors)"
        )
