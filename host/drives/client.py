"""The host's CAN client: brings ODrive-style axes up, commands torque, collects feedback.

It speaks only the frames of ``dbc/canarm.dbc``, so the same client drives the emulator or
real ODrives. It takes an already-open ``can.BusABC`` (the CLI opens it) and never assumes
an interface.

Rules it follows, from real setups:

* A drive is present when its heartbeat is heard, never because ``send()`` succeeded. The
  client asks for heartbeats with RTR frames (as CANSimple allows) and also takes the
  cyclic ones.
* Bring-up is exactly a real ODrive's: ``Set_Controller_Mode(TORQUE, PASSTHROUGH)`` while
  idle, then ``Set_Axis_State(CLOSED_LOOP_CONTROL)``, confirmed by a heartbeat. The cyclic
  torque commands feed the drives' watchdogs.
* Some interfaces (udp_multicast) deliver a sender's own frames back to it. Received frames
  equal to one we sent recently are recognised as our echo and dropped; a host-side frame
  we did not send means another host is on the bus, and is counted.

Simulation frames (lockstep stepping, reset, true state) are used only through the
``sim_*`` methods, which the runner calls only when the bus is a simulation.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import can
import numpy as np

from dbc import (
    HOST_MESSAGES,
    AxisError,
    AxisState,
    ClearErrors,
    Codec,
    CodecError,
    ControlMode,
    EchoFilter,
    EncoderEstimates,
    Estop,
    Frame,
    Heartbeat,
    InputMode,
    Message,
    RemoteRequest,
    SetAxisState,
    SetControllerMode,
    SetInputTorque,
    SimAxisInit,
    SimAxisTruth,
    SimReset,
    SimResetAck,
    SimResetStatus,
    SimStatus,
    SimStep,
    SimStepDone,
    SimStepFlag,
)
from dbc.ids import CMD_GET_ENCODER_ESTIMATES, CMD_HEARTBEAT
from dbc.transport.message import BenchMessage, echoes_own_frames
from host.config import JointConfig
from host.errors import BusError, DriveFault, DriveNotFound

__all__ = ["ArmClient", "AxisView", "ClientStats"]

_FEEDBACK = (EncoderEstimates, SimAxisTruth, Heartbeat)

_REFUSALS = frozenset({SimStatus.OUT_OF_SEQUENCE, SimStatus.NOT_LOCKSTEP})
_LOG_QUEUE_MAX = 64
"""Frames queued for the log at most (a client that never waits still logs as it goes)."""
_RETRY_S = 0.02
"""Wait this long for a step's feedback before asking again. A step takes ~0.4 ms; a retry
that was not needed only makes the emulator republish the step, so erring short is cheap."""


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


class ArmClient:
    def __init__(
        self,
        bus: can.BusABC,
        joints: Sequence[JointConfig],
        codec: Codec | None = None,
        log: Callable[[can.Message], None] | None = None,
        channel_name: str | None = None,
    ) -> None:
        self.bus = bus
        self.codec = codec or Codec()
        self.axes = [AxisView(j) for j in joints]
        self._by_node = {a.node_id: a for a in self.axes}
        self._log = log
        self._log_queue: list[can.Message] = []
        """Frames sent and received, in order, not yet handed to ``log``: written while the
        client waits for the next frame (``poll``) or at ``flush_log``, so the log's line
        formatting is never between a frame's arrival and the control loop's answer."""
        self._channel_name = channel_name
        # Only a bus that hands our frames back needs them recorded (udp_multicast without
        # canarm's kernel echo filter does).
        self._echo = EchoFilter() if echoes_own_frames(bus) else None
        self.stats = ClientStats()
        self.last_done: SimStepDone | None = None
        self.last_reset_ack: SimResetAck | None = None
        self._fresh: set[tuple[int, int]] = set()
        """(kind, node) of the feedback frames heard since the last Sim_Step (kind 0: encoder
        estimates, 1: truth, 2: heartbeat), each step's answer holding one of each at most."""
        self._awaiting: int | None = None
        """The step whose answer ``sim_step`` waits for: until its Sim_Step_Done arrives,
        feedback is held in ``_segment`` and applied only if that Done is the step's own."""
        self._segment: list[object] = []
        self._commands_this_step = 0
        self._last_commands: list[SetInputTorque] = []
        self.peer_alive: Callable[[], bool] | None = None
        """Whether the emulator this client's run started is still running (None: no such
        process, e.g. attached drives): a lockstep step that goes unanswered checks it
        before asking again, so a dead emulator ends the run at its first retry instead of
        at the step's timeout."""
        self.other_nodes: dict[int, float] = {}
        """Nodes not ours whose heartbeats were heard, with when each was first heard
        (monotonic): what ``wait_present`` reports when ours stay silent."""

    # --- raw frame I/O ------------------------------------------------------------------

    def send(self, msg: Message) -> None:
        frame = self.codec.encode(msg)
        cmsg = BenchMessage.make(
            frame.arbitration_id,
            frame.data,
            frame.is_extended,
            frame.is_remote,
            frame.dlc if frame.dlc is not None else len(frame.data),
            self._channel_name,
            time.time(),
        )
        try:
            self.bus.send(cmsg)
        except can.CanError as exc:
            self.stats.send_errors += 1
            raise BusError(f"sending a frame failed: {exc}") from exc
        self.stats.frames_sent += 1
        if not frame.is_extended and not frame.is_remote:
            self._commands_this_step += 1  # a command to a drive: the emulator counts these too
        if self._echo is not None:
            self._echo.sent(frame.arbitration_id, frame.data, frame.is_remote)
        if self._log is not None:
            self._to_log(cmsg)

    def _to_log(self, cmsg: can.Message) -> None:
        self._log_queue.append(cmsg)
        if len(self._log_queue) >= _LOG_QUEUE_MAX:
            self.flush_log()

    def flush_log(self) -> None:
        """Hand every frame sent or received so far to ``log``, in order."""
        queue, log = self._log_queue, self._log
        if queue and log is not None:
            self._log_queue = []
            for cmsg in queue:
                log(cmsg)

    def poll(self, timeout: float) -> object | None:
        """Receive and handle at most one frame; return its decoded message (or None).

        A frame already waiting is taken at once; before waiting for one, the frames not
        yet logged are written (the wait is idle time)."""
        try:
            cmsg = self.bus.recv(0.0)
            if cmsg is None and timeout > 0.0:
                if self._log_queue:
                    self.flush_log()
                cmsg = self.bus.recv(timeout)
        except can.CanError as exc:
            raise BusError(f"receiving from the bus failed: {exc}") from exc
        if cmsg is None:
            return None
        echo = self._echo
        if echo is not None and echo.is_echo(
            cmsg.arbitration_id, bytes(cmsg.data), cmsg.is_remote_frame
        ):
            self.stats.echoes_dropped += 1
            return None
        self.stats.frames_received += 1
        if self._log is not None:
            if self._channel_name is not None:
                cmsg.channel = self._channel_name
            self._to_log(cmsg)
        frame = Frame(
            arbitration_id=cmsg.arbitration_id,
            data=bytes(cmsg.data),
            is_extended=cmsg.is_extended_id,
            is_remote=cmsg.is_remote_frame,
            dlc=cmsg.dlc,
        )
        try:
            msg = self.codec.decode(frame)
        except CodecError:
            self.stats.malformed_frames += 1
            return None
        if msg is None:
            return None
        self._dispatch(msg)
        return msg

    def _dispatch(self, msg: object) -> None:
        if self._awaiting is not None:
            if isinstance(msg, _FEEDBACK):
                # Part of a step's answer: which step's is known when its Done arrives (a
                # retry of the previous step can still be answered after we moved on).
                self._segment.append(msg)
                return
            if isinstance(msg, SimStepDone):
                segment, self._segment = self._segment, []
                if msg.step_index == self._awaiting:
                    self._awaiting = None  # what follows the Done (reordered frames) is ours
                    for part in segment:
                        self._apply(part)
                else:
                    self.stats.stale_frames += len(segment)
        self._apply(msg)

    def _apply(self, msg: object) -> None:
        if isinstance(msg, EncoderEstimates):
            axis = self._by_node.get(msg.node_id)
            if axis is not None:
                axis.motor_pos_rad = msg.position_rad
                axis.motor_vel_rad_s = msg.velocity_rad_s
                axis.encoder_frames += 1
                axis.encoder_time = time.monotonic()
                self._fresh.add((0, msg.node_id))
        elif isinstance(msg, SimAxisTruth):
            axis = self._by_node.get(msg.node_id)
            if axis is not None:
                axis.truth_pos_rad = msg.joint_position_rad
                axis.truth_vel_rad_s = msg.joint_velocity_rad_s
                self._fresh.add((1, msg.node_id))
        elif isinstance(msg, Heartbeat):
            axis = self._by_node.get(msg.node_id)
            if axis is not None:
                axis.heartbeat = msg
                axis.heartbeat_time = time.monotonic()
                axis.heartbeats += 1
                self._fresh.add((2, msg.node_id))
            else:
                self.other_nodes.setdefault(msg.node_id, time.monotonic())
        elif isinstance(msg, SimStepDone):
            self.last_done = msg
        elif isinstance(msg, SimResetAck):
            self.last_reset_ack = msg
        elif isinstance(msg, HOST_MESSAGES):
            self.stats.foreign_host_frames += 1

    def _pump_until(self, done: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not done():
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            self.poll(min(left, 0.05))
        return True

    # --- presence and bring-up ----------------------------------------------------------

    def wait_present(self, timeout: float, process_alive: Callable[[], bool] | None = None) -> None:
        """Wait until every axis has sent a heartbeat, asking for them with RTR frames.

        ``process_alive`` (the emulator this run started, on a bus of its own) also ends the
        wait early: when the process is gone, and when it answers for other nodes but not
        ours (asked once, after a second of silence, for every other node ID): it answers
        for all of its nodes at once, so ours are not among them."""
        for axis in self.axes:
            axis.heartbeat = None
        self.other_nodes.clear()
        start = time.monotonic()
        deadline = start + timeout
        asked_others = False
        while True:
            missing = [a for a in self.axes if a.heartbeat is None]
            if not missing:
                return
            now = time.monotonic()
            if process_alive is not None and not asked_others and now - start > 1.0:
                # Our own emulator, silent for our nodes for a second: which does it have?
                # (Its own private bus: asking every other node ID once disturbs nobody.)
                asked_others = True
                for node in range(64):
                    if node not in self._by_node:
                        self.send(RemoteRequest(node, CMD_HEARTBEAT))
            others = self.other_nodes
            wrong_nodes = (
                process_alive is not None and bool(others) and now - min(others.values()) > 1.0
            )
            if now > deadline or wrong_nodes:
                nodes = ", ".join(str(a.node_id) for a in missing)
                waited = f"within {timeout:g} s" if now > deadline else "from the emulator"
                answering = sorted({*others, *(a.node_id for a in self.axes if a.heartbeat)})
                heard = (
                    f"; the drives answering are node(s) {', '.join(map(str, answering))}: "
                    "check the host config's node_id values against them"
                    if others
                    else ""
                )
                raise DriveNotFound(f"no heartbeat from node(s) {nodes} {waited}{heard}")
            if process_alive is not None and not process_alive():
                raise DriveNotFound("the drive emulator exited before its drives answered")
            for axis in missing:
                self.send(RemoteRequest(axis.node_id, CMD_HEARTBEAT))
            self._pump_until(lambda: all(a.heartbeat is not None for a in self.axes), 0.1)

    def _request_heartbeats(self, timeout: float) -> None:
        before = {a.node_id: a.heartbeats for a in self.axes}
        for axis in self.axes:
            self.send(RemoteRequest(axis.node_id, CMD_HEARTBEAT))
        self._pump_until(lambda: all(a.heartbeats > before[a.node_id] for a in self.axes), timeout)

    def refuse_if_estopped(self) -> None:
        """Raise ``DriveFault`` if an axis's last heartbeat shows a latched Estop.

        An emergency stop stays until someone clears it on purpose (``canarm clear-errors``):
        a run never clears it for them, neither by its bring-up's Clear_Errors nor by a
        simulation reset (which restarts an emulated drive's firmware). Call it with fresh
        heartbeats (after ``wait_present``) and before any reset or bring-up."""

        def stopped_now() -> list[int]:
            return [
                a.node_id
                for a in self.axes
                if a.heartbeat is not None and a.heartbeat.axis_error & AxisError.ESTOP_REQUESTED
            ]

        stopped = stopped_now()
        if stopped:  # asked again first: one corrupted heartbeat must not refuse a run
            self.refresh_heartbeats(0.3)
            stopped = stopped_now()
        if stopped:
            nodes = ", ".join(map(str, stopped))
            raise DriveFault(
                f"node(s) {nodes} emergency-stopped (ESTOP_REQUESTED latched): a run does not "
                f"clear an Estop; clear it on purpose first (canarm clear-errors)"
            )

    def bring_up(self, timeout: float = 2.0) -> None:
        """Torque mode, passthrough, closed loop: confirmed by every axis's heartbeat.

        Errors a drive latched earlier (a watchdog that expired when the last host went
        away, a limit violation) are cleared first, except a latched Estop: that refuses
        (``refuse_if_estopped``)."""
        self.refuse_if_estopped()
        for axis in self.axes:
            hb = axis.heartbeat
            if hb is not None and hb.axis_error:
                self.send(ClearErrors(axis.node_id, 0))
            self.send(SetControllerMode(axis.node_id, ControlMode.TORQUE, InputMode.PASSTHROUGH))
            self.send(SetInputTorque(axis.node_id, 0.0))
            self.send(SetAxisState(axis.node_id, AxisState.CLOSED_LOOP_CONTROL))
        deadline = time.monotonic() + timeout
        while True:
            self._request_heartbeats(0.1)
            states = [a.heartbeat for a in self.axes]
            if all(h is not None and h.axis_state == AxisState.CLOSED_LOOP_CONTROL for h in states):
                return
            if time.monotonic() > deadline:
                detail = "; ".join(a.describe_state() for a in self.axes)
                raise DriveFault(f"drives did not enter closed-loop control: {detail}")

    def stale_feedback(self, timeout_s: float) -> str | None:
        """A description of the first axis silent (no encoder frame, no heartbeat) for longer
        than ``timeout_s``, judged on the monotonic clock; None while all are alive."""
        now = time.monotonic()
        for axis in self.axes:
            newest = max(axis.encoder_time, axis.heartbeat_time)
            if now - newest > timeout_s:
                return f"no feedback from node {axis.node_id} for {now - newest:.2f} s"
        return None

    def check_armed(self) -> str | None:
        """A description of the first axis that left closed loop or reports an error."""
        for axis in self.axes:
            hb = axis.heartbeat
            if hb is not None and (hb.axis_state != AxisState.CLOSED_LOOP_CONTROL or hb.axis_error):
                return axis.describe_state()
        return None

    def idle_all(self, confirm_timeout: float = 0.3) -> bool:
        """Put every axis in IDLE; True if every heartbeat confirmed it."""
        for axis in self.axes:
            self.send(SetAxisState(axis.node_id, AxisState.IDLE))
        self._request_heartbeats(confirm_timeout)
        return all(
            a.heartbeat is not None and a.heartbeat.axis_state == AxisState.IDLE for a in self.axes
        )

    def clear_errors_all(self) -> None:
        for axis in self.axes:
            self.send(ClearErrors(axis.node_id, 0))

    def refresh_heartbeats(self, timeout: float) -> None:
        """Ask every axis for a fresh heartbeat (RTR) and wait up to ``timeout`` for them.

        Frames already queued (a cyclic heartbeat sent before our last command took effect)
        are drained first, so what is shown afterwards is the drives' state now."""
        self._pump_until(lambda: False, 0.05)
        self._request_heartbeats(timeout)

    def estop_all(self) -> None:
        for axis in self.axes:
            self.send(Estop(axis.node_id))

    # --- the control cycle --------------------------------------------------------------

    def clip_torques(self, tau_joint_nm: np.ndarray) -> np.ndarray:
        """Joint torques clipped to each joint's ``torque_limit_nm`` (the host config's promise:
        never commanded beyond), as a new array. A non-finite torque is passed on, for the
        run to stop on, never turned into a limit."""
        out = np.array(tau_joint_nm, dtype=np.float64)
        for i, axis in enumerate(self.axes):
            limit = axis.joint.torque_limit_nm
            if out[i] > limit:
                out[i] = limit
            elif out[i] < -limit:
                out[i] = -limit
        return out

    def send_torques(self, tau_joint_nm: np.ndarray) -> None:
        msgs = [
            SetInputTorque(axis.node_id, axis.joint.motor_torque_nm(float(tau)))
            for axis, tau in zip(self.axes, self.clip_torques(tau_joint_nm), strict=True)
        ]
        for msg in msgs:
            self.send(msg)
        self._last_commands = msgs

    def measured(self, q_out: np.ndarray, dq_out: np.ndarray) -> None:
        """Joint angles and rates from the latest encoder estimates."""
        for i, axis in enumerate(self.axes):
            q_out[i] = axis.joint.joint_angle_rad(axis.motor_pos_rad)
            dq_out[i] = axis.joint.joint_velocity_rad_s(axis.motor_vel_rad_s)

    def wait_measured(self, timeout: float) -> np.ndarray:
        """Fresh joint angles from the encoders (asked for by RTR), for a real arm's start."""
        before = [a.encoder_frames for a in self.axes]
        for axis in self.axes:
            self.send(RemoteRequest(axis.node_id, CMD_GET_ENCODER_ESTIMATES))
        fresh = lambda: all(a.encoder_frames > b for a, b in zip(self.axes, before, strict=True))  # noqa: E731
        if not self._pump_until(fresh, timeout):
            raise DriveNotFound(f"no encoder estimates within {timeout:g} s")
        q, dq = np.zeros(2), np.zeros(2)
        self.measured(q, dq)
        return q

    def truth(self, q_out: np.ndarray, dq_out: np.ndarray, fresh_only: bool = False) -> None:
        """The arm's true joint state from the simulation's truth frames; with
        ``fresh_only``, NaN for an axis whose truth frame was not part of the last step's
        answer (kept off the bus: the truth record has it)."""
        fresh = self._fresh
        for i, axis in enumerate(self.axes):
            if fresh_only and (1, axis.node_id) not in fresh:
                q_out[i] = dq_out[i] = float("nan")
                continue
            q_out[i] = axis.truth_pos_rad
            dq_out[i] = axis.truth_vel_rad_s

    # --- simulation control -------------------------------------------------------------

    def sim_reset(
        self, q0: Sequence[float], dq0: Sequence[float], seed: int = 0, timeout: float = 2.0
    ) -> None:
        """Teleport the simulated arm to (q0, dq0) and restart simulated time at 0."""
        token = int(time.monotonic_ns() & 0xFFFFFFFF)
        for _ in range(3):
            for axis, q, dq in zip(self.axes, q0, dq0, strict=True):
                self.send(SimAxisInit(axis.node_id, float(q), float(dq)))
            self.send(SimReset(token, seed))
            self.last_reset_ack = None
            got = self._pump_until(
                lambda: self.last_reset_ack is not None and self.last_reset_ack.token == token,
                timeout / 3,
            )
            if got:
                ack = self.last_reset_ack
                assert ack is not None
                if ack.status != SimResetStatus.OK:
                    raise DriveFault("the emulator refused the simulation reset")
                # The feedback frames precede the ack; give stragglers a moment on lossy buses.
                self._pump_until(lambda: all(a.encoder_frames > 0 for a in self.axes), 0.2)
                self._commands_this_step = 0
                return
        raise BusError(f"no Sim_Reset_Ack within {timeout:g} s: is the bus a simulation?")

    def sim_step(
        self, step_index: int, dt_us: int, timeout: float = 2.0, truth_on_bus: bool = True
    ) -> None:
        """Advance simulated time one control period and collect that step's feedback.

        ``Sim_Step`` carries the number of drive commands sent since the previous
        ``Sim_Step``; the emulator steps only if it received that many since its previous
        reply, else it answers MISSING_COMMANDS and the latest torques are sent again
        (setpoints are idempotent) and counted afresh.
        A lost ``Sim_Step`` or lost feedback is asked for again with the same step index,
        which the emulator answers by republishing that step. ``timeout`` bounds the total.

        A step's answer is complete when ``Sim_Step_Done`` and the ``n_frames`` frames it
        counts have arrived, a truth frame from every axis among them unless
        ``truth_on_bus`` is off: then the step asks the emulator to write its truth frames to
        its truth record instead (``SimStepFlag.TRUTH_OFF_BUS``). The drives' own frames
        that the step did not carry (a drive that fell silent: bus-off, a dead encoder link)
        are not asked for again: they are missing feedback, which the control loop handles.
        """
        deadline = time.monotonic() + timeout
        attempt = 0
        n_commands = self._commands_this_step
        truths = {(1, a.node_id) for a in self.axes} if truth_on_bus else set()
        flags = SimStepFlag.NONE if truth_on_bus else SimStepFlag.TRUTH_OFF_BUS

        def complete(done: SimStepDone) -> bool:
            fresh = self._fresh
            return len(fresh) >= done.n_frames and truths <= fresh

        def answered() -> bool:
            done = self.last_done
            if done is None or done.step_index != step_index:
                return False
            return done.status != SimStatus.OK or complete(done)

        while True:
            self._commands_this_step = 0
            self._fresh.clear()
            self._segment.clear()
            self.last_done = None
            self._awaiting = step_index
            republish = SimStepFlag.REPUBLISH if attempt else SimStepFlag.NONE
            self.send(SimStep(step_index, dt_us, min(n_commands, 255), int(flags | republish)))
            # Wait for the step's own feedback, not merely a count: a duplicated frame must
            # not stand in for a lost one, and a reordered one may still be on its way.
            try:
                self._pump_until(answered, min(_RETRY_S, max(0.0, deadline - time.monotonic())))
            finally:
                self._awaiting = None
            done = self.last_done
            if done is not None and done.step_index != step_index:
                done = None
            if done is not None and done.status == SimStatus.OK:
                if complete(done):
                    return
            elif done is not None and done.status == SimStatus.MISSING_COMMANDS:
                # The emulator's count restarts with its reply: it needs the resent ones.
                self._commands_this_step = 0
                self._resend_commands()
                n_commands = self._commands_this_step
            elif done is not None and done.status in _REFUSALS:
                raise DriveFault(
                    f"the emulator refused step {step_index}: {SimStatus(done.status).name}"
                )
            # Anything else (an unknown status: a corrupted frame) is asked for again.
            alive = self.peer_alive
            if alive is not None and not alive():
                raise BusError(f"step {step_index}: the emulator stopped answering")
            attempt += 1
            self.stats.step_retries += 1
            if time.monotonic() > deadline:
                raise BusError(f"step {step_index}: no complete feedback within {timeout:g} s")

    def _resend_commands(self) -> None:
        """The emulator missed commands: send the latest ones again (setpoints are idempotent)."""
        for msg in self._last_commands:
            self.send(msg)
