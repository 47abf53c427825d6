"""CANSimple for the host's axes, sans-IO: frames in with the time they arrived, frames out.

:class:`DriveProtocol` holds what the host knows of its axes (heartbeats, estimates, truth),
the lockstep step in progress (its Sim_Step, the feedback held until the step's own
Sim_Step_Done, the retries) and the count of drive commands each Sim_Step carries, and
builds every frame the host sends. It never touches a bus, a clock or a sleep: the client
(``client.py``) hands it each received ``Frame`` with its monotonic arrival time, sends the
frames it returns and waits until the deadlines it gives, so a test can drive it frame by
frame.

Simulation frames (lockstep stepping, reset) are built only by the ``*_step``, ``*_attempt``
and ``reset_*`` methods, which the runner uses only when the bus is a simulation.
"""

from __future__ import annotations

import math
import secrets
from collections.abc import Iterable, Sequence

import numpy as np

from dbc import (
    HOST_MESSAGES,
    Codec,
    CodecError,
    EncoderEstimates,
    Frame,
    Heartbeat,
    Message,
    RemoteRequest,
    SetInputPos,
    SetInputTorque,
    SimAxisInit,
    SimAxisTruth,
    SimEmulatorAlive,
    SimHostAlive,
    SimReset,
    SimResetAck,
    SimResetStatus,
    SimStatus,
    SimStep,
    SimStepDone,
    SimStepFlag,
)
from dbc.ids import CMD_GET_ENCODER_ESTIMATES, CMD_HEARTBEAT
from host.config import JointConfig
from host.drives.axes import AxisView, ClientStats
from host.drives.setpoints import (
    bring_up_messages,
    clip_joint_torques,
    command_messages,
    position_hold_messages,
    setpoint_messages,
)
from host.errors import DriveFault

__all__ = ["DriveProtocol", "TorqueNotEncoded"]

_FEEDBACK = (EncoderEstimates, SimAxisTruth, Heartbeat)
_REFUSALS = frozenset({SimStatus.OUT_OF_SEQUENCE, SimStatus.NOT_LOCKSTEP})
_NO_FRAMES: tuple[Frame, ...] = ()
_NO_TRUTHS: frozenset[tuple[int, int]] = frozenset()

_RETRY_S = 0.02
"""The shortest wait for a step's feedback before asking again: a retry that was not needed
only makes the emulator republish the step, so erring short is cheap."""
_RETRY_STEP_TIMES = 4.0
"""...but at least this many of the recent steps' answer times (a slow machine's steps)."""
_QUICK_RETRIES = 3
_RETRY_MAX_S = 1.0
"""After the first few retries each waits twice as long as the one before, up to this: a
paused peer is not flooded, and is asked again within a second of its return."""
_STEP_TIME_WEIGHT = 0.05
"""The weight of the newest step in the moving average of answer times."""


class TorqueNotEncoded(CodecError):
    """A joint's torque that no frame can carry. ``encoded`` holds the frames of the joints
    before it, which are still to be sent (each command goes out as soon as it is encoded)."""

    def __init__(self, message: str, encoded: list[Frame]) -> None:
        super().__init__(message)
        self.encoded = encoded


class DriveProtocol:
    """The host's side of CANSimple and of the lockstep protocol, for a set of joints.

    Every frame returned is counted as sent; a caller that fails to send some gives them
    back through :meth:`not_sent`, so that the next Sim_Step counts only the commands that
    went out.
    """

    def __init__(
        self,
        joints: Sequence[JointConfig],
        codec: Codec | None = None,
        sender_id: int | None = None,
    ) -> None:
        self.codec = codec or Codec()
        self._encode = self.codec.encode
        self._decode = self.codec.decode
        self.axes = [AxisView(j) for j in joints]
        self.interface = "torque"
        """The control interface the axes are brought up in and commanded through: "torque"
        (Set_Input_Torque), "position" (Set_Input_Pos) or "velocity" (Set_Input_Vel)."""
        self._by_node = {a.node_id: a for a in self.axes}
        self.stats = ClientStats()
        self.last_done: SimStepDone | None = None
        self.last_reset_ack: SimResetAck | None = None
        self.other_nodes: dict[int, float] = {}
        """Nodes not ours whose heartbeats were heard, with when each was first heard."""
        self._fresh: set[tuple[int, int]] = set()
        """(kind, node) of the feedback frames heard since the last Sim_Step (kind 0: encoder
        estimates, 1: truth, 2: heartbeat), each step's answer holding one of each at most."""
        self._awaiting: int | None = None
        """The step whose answer is awaited: until its Sim_Step_Done arrives, feedback is
        held in ``_segment`` and applied only if that Done is the step's own."""
        self._segment: list[object] = []
        self._commands = 0
        """Drive commands (standard data frames) sent since the last Sim_Step."""
        self._last_torques: list[Frame] = []
        self._all_truths = frozenset((1, a.node_id) for a in self.axes)
        self._step = 0
        self._dt_us = 0
        self._attempt = 0
        self._n_commands = 0
        self._truths = self._all_truths
        self._flags = SimStepFlag.NONE
        self._reset_token = 0
        self.step_began = 0.0
        """When the step being asked for was first asked for (monotonic)."""
        self.step_time_s = 0.0
        """Moving average of the time from asking to the answer, of the attempts answered (0
        before the first): a step's own work and round trip, never the waits for a lost
        frame, which would otherwise lengthen the retry wait they are measured by."""
        self._asked = 0.0
        self.sender_id = secrets.randbits(32) if sender_id is None else sender_id
        """This host's id in its Sim_Host_Alive keep-alives (its own echoes are not a
        second host)."""
        self.peer_heard = -math.inf
        """When the emulator's last Sim_Emulator_Alive arrived (monotonic)."""

    # --- frames out ---------------------------------------------------------------------

    def frame_for(self, msg: Message) -> Frame:
        """The frame for ``msg``, counted as sent (CodecError if a value does not fit)."""
        frame = self._encode(msg)
        if not frame.is_extended and not frame.is_remote:
            self._commands += 1  # a command to a drive: the emulator counts these too
        return frame

    def _frames(self, msgs: Iterable[Message]) -> list[Frame]:
        return [self.frame_for(m) for m in msgs]

    def not_sent(self, frames: Iterable[Frame]) -> None:
        """Frames returned earlier that did not go out (the bus refused them)."""
        for frame in frames:
            if not frame.is_extended and not frame.is_remote:
                self._commands -= 1

    # --- frames in ----------------------------------------------------------------------

    def receive(self, frame: Frame, now: float) -> object | None:
        """Handle one received frame (``now``: its monotonic arrival time); return its
        decoded message, or None if it is not ours or malformed."""
        try:
            msg = self._decode(frame)
        except CodecError:
            self.stats.malformed_frames += 1
            return None
        if msg is None:
            return None
        if self._awaiting is not None:
            if isinstance(msg, _FEEDBACK):
                # Part of a step's answer: which step's is known when its Done arrives (a
                # retry of the previous step can still be answered after we moved on).
                self._segment.append(msg)
                return msg
            if isinstance(msg, SimStepDone):
                segment, self._segment = self._segment, []
                if msg.step_index == self._awaiting:
                    self._awaiting = None  # what follows the Done (reordered frames) is ours
                    for part in segment:
                        self._apply(part, now)
                else:
                    self.stats.stale_frames += len(segment)
        self._apply(msg, now)
        return msg

    def _apply(self, msg: object, now: float) -> None:
        if isinstance(msg, EncoderEstimates):
            axis = self._by_node.get(msg.node_id)
            if axis is not None:
                axis.motor_pos_rad = msg.position_rad
                axis.motor_vel_rad_s = msg.velocity_rad_s
                axis.encoder_frames += 1
                axis.encoder_time = now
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
                axis.heartbeat_time = now
                axis.heartbeats += 1
                self._fresh.add((2, msg.node_id))
            else:
                self.other_nodes.setdefault(msg.node_id, now)
        elif isinstance(msg, SimStepDone):
            self.last_done = msg
        elif isinstance(msg, SimResetAck):
            self.last_reset_ack = msg
        elif isinstance(msg, SimEmulatorAlive):
            self.peer_heard = now
        elif isinstance(msg, SimHostAlive) and msg.sender_id == self.sender_id:
            pass  # our own keep-alive, back from a bus that echoes
        elif isinstance(msg, HOST_MESSAGES):
            self.stats.foreign_host_frames += 1

    # --- heartbeats, bring-up and making safe -------------------------------------------

    def heartbeat_requests(self, nodes: Iterable[int] | None = None) -> list[Frame]:
        """RTR frames asking these nodes (every axis by default) for a heartbeat."""
        if nodes is None:
            nodes = [a.node_id for a in self.axes]
        return self._frames(RemoteRequest(node, CMD_HEARTBEAT) for node in nodes)

    def heartbeat_counts(self) -> list[int]:
        return [a.heartbeats for a in self.axes]

    def heartbeats_since(self, counts: Sequence[int]) -> bool:
        """Whether every axis sent a heartbeat since ``heartbeat_counts`` gave ``counts``."""
        return all(a.heartbeats > c for a, c in zip(self.axes, counts, strict=True))

    def bring_up_frames(
        self, hold_joint_nm: Sequence[float] | np.ndarray | None = None
    ) -> list[Frame]:
        """Per axis: Clear_Errors if its heartbeat shows errors, ``interface``'s control mode
        in passthrough, a hold, closed loop (``setpoints.bring_up_messages``). Without
        ``hold_joint_nm`` the hold torque is zero; with it (joint torques, clipped to the
        joints' limits: what holds the arm where it is) it is that torque's motor torque,
        sent again right after the closed-loop request, since an ODrive resets its inputs on
        entering closed loop (0.6.10+: to ``axis.config.init_*``): the first torque the
        armed drive applies holds. In position control the hold is Set_Input_Pos at the
        last estimate with that torque as feed-forward; in velocity control Set_Input_Vel 0."""
        hold = None if hold_joint_nm is None else self.clip_torques(np.asarray(hold_joint_nm))
        return self._frames(bring_up_messages(self.axes, self.interface, hold))

    def position_hold(self) -> list[Message]:
        """Per axis, the drive's own position control holding the motor where its last
        estimate put it (``setpoints.position_hold_messages``): a hold that needs none of
        the host's joint mapping. Sending :meth:`input_pos_again` feeds the watchdogs.
        (Messages: the client sends them.)"""
        return position_hold_messages(self.axes)

    def input_pos_again(self) -> list[Message]:
        """The position holds of :meth:`position_hold`, again."""
        return [SetInputPos(a.node_id, a.hold_pos_rad) for a in self.axes]

    def idle_frames(self) -> list[Frame]:
        return self.command_frames("idle")

    def clear_errors_frames(self) -> list[Frame]:
        return self.command_frames("clear_errors")

    def estop_frames(self) -> list[Frame]:
        return self.command_frames("estop")

    def command_frames(self, do: str, node: int | None = None) -> list[Frame]:
        """A command by name ("estop", "idle", "clear_errors") to ``node`` or every axis."""
        nodes = [a.node_id for a in self.axes] if node is None else [node]
        return self._frames(command_messages(do, nodes))

    # --- the control cycle --------------------------------------------------------------

    def clip_torques(self, tau_joint_nm: np.ndarray) -> np.ndarray:
        """Joint torques clipped to each joint's ``torque_limit_nm`` (the host config's promise:
        never commanded beyond), as a new array. A non-finite torque is passed on, for the
        run to stop on, never turned into a limit."""
        return clip_joint_torques(self.axes, tau_joint_nm)

    def torque_frames(self, tau_joint_nm: np.ndarray) -> list[Frame]:
        """The Set_Input_Torque frames for these joint torques (clipped), in axis order;
        TorqueNotEncoded if one cannot be carried."""
        msgs = [
            SetInputTorque(axis.node_id, axis.joint.motor_torque_nm(float(tau)))
            for axis, tau in zip(self.axes, self.clip_torques(tau_joint_nm), strict=True)
        ]
        return self._commands_for(msgs)

    def setpoint_frames(
        self,
        q_rad: np.ndarray | None,
        dq_rad_s: np.ndarray,
        tau_ff_nm: np.ndarray,
        limited_out: np.ndarray,
    ) -> tuple[list[Frame], np.ndarray]:
        """The Set_Input_Pos or Set_Input_Vel frames (``interface``) for these joint-side
        setpoints and the joint feed-forwards they carry, clipped (each clip counted in
        ``limited_out``; ``setpoints.setpoint_messages``); TorqueNotEncoded if one cannot
        be carried."""
        msgs, tau = setpoint_messages(
            self.axes, self.interface, q_rad, dq_rad_s, tau_ff_nm, limited_out
        )
        return self._commands_for(msgs), tau

    def _commands_for(self, msgs: Sequence[Message]) -> list[Frame]:
        """Each cycle's commands encoded, counted and kept for a resend."""
        encode = self._encode
        frames: list[Frame] = []
        for msg in msgs:
            try:
                frames.append(encode(msg))
            except CodecError as exc:
                self._commands += len(frames)
                raise TorqueNotEncoded(str(exc), frames) from exc
        self._commands += len(frames)
        self._last_torques = frames
        return frames

    def measured(self, q_out: np.ndarray, dq_out: np.ndarray) -> None:
        """Joint angles and rates from the latest encoder estimates."""
        for i, axis in enumerate(self.axes):
            q_out[i] = axis.joint.joint_angle_rad(axis.motor_pos_rad)
            dq_out[i] = axis.joint.joint_velocity_rad_s(axis.motor_vel_rad_s)

    def encoder_requests(self) -> list[Frame]:
        return self._frames(RemoteRequest(a.node_id, CMD_GET_ENCODER_ESTIMATES) for a in self.axes)

    def encoder_counts(self) -> list[int]:
        return [a.encoder_frames for a in self.axes]

    def encoders_since(self, counts: Sequence[int]) -> bool:
        return all(a.encoder_frames > c for a, c in zip(self.axes, counts, strict=True))

    def truth(self, q_out: np.ndarray, dq_out: np.ndarray, fresh_only: bool = False) -> None:
        """The arm's true joint state from the simulation's truth frames; with
        ``fresh_only``, NaN for an axis whose truth frame was not part of the last step's
        answer."""
        fresh = self._fresh
        for i, axis in enumerate(self.axes):
            if fresh_only and (1, axis.node_id) not in fresh:
                q_out[i] = dq_out[i] = float("nan")
                continue
            q_out[i] = axis.truth_pos_rad
            dq_out[i] = axis.truth_vel_rad_s

    # --- lockstep: reset and step -------------------------------------------------------

    def reset_frames(
        self, q0: Sequence[float], dq0: Sequence[float], token: int, seed: int
    ) -> list[Frame]:
        """One attempt at a simulation reset to (q0, dq0): the Sim_AxisN_Init frames and the
        Sim_Reset carrying ``token``, which its Sim_Reset_Ack must echo."""
        msgs: list[Message] = [
            SimAxisInit(axis.node_id, float(q), float(dq))
            for axis, q, dq in zip(self.axes, q0, dq0, strict=True)
        ]
        msgs.append(SimReset(token, seed))
        self._reset_token = token
        self.last_reset_ack = None
        return self._frames(msgs)

    def reset_acked(self) -> bool:
        ack = self.last_reset_ack
        return ack is not None and ack.token == self._reset_token

    def end_reset(self) -> None:
        """After the reset's ack: DriveFault if it refused; else steps count commands anew."""
        ack = self.last_reset_ack
        assert ack is not None
        if ack.status != SimResetStatus.OK:
            raise DriveFault("the emulator refused the simulation reset")
        self._commands = 0

    def all_encoders_heard(self) -> bool:
        return all(a.encoder_frames > 0 for a in self.axes)

    def begin_step(
        self, step_index: int, dt_us: int, now: float, truth_on_bus: bool = True
    ) -> Frame:
        """The first Sim_Step asking for step ``step_index``. ``truth_on_bus`` off asks the
        emulator to write the step's truth frames to its truth record instead
        (``SimStepFlag.TRUTH_OFF_BUS``). A step has no deadline: simulated time stands still
        until it is answered, and only the peer's death ends the wait (the shell's call)."""
        self._step = step_index
        self._dt_us = dt_us
        self.step_began = self._asked = now
        self._attempt = 0
        self._n_commands = self._commands
        if truth_on_bus:
            self._truths, self._flags = self._all_truths, SimStepFlag.NONE
        else:
            self._truths, self._flags = _NO_TRUTHS, SimStepFlag.TRUTH_OFF_BUS
        return self._attempt_frame()

    def _attempt_frame(self) -> Frame:
        self._commands = 0
        self._fresh.clear()
        self._segment.clear()
        self.last_done = None
        self._awaiting = self._step
        republish = SimStepFlag.REPUBLISH if self._attempt else SimStepFlag.NONE
        flags = int(self._flags | republish)
        return self._encode(SimStep(self._step, self._dt_us, min(self._n_commands, 255), flags))

    def retry_interval(self) -> float:
        """How long this attempt waits for its answer before the step is asked for again:
        the first attempts a few recent answer times (at least ``_RETRY_S``), then twice as
        long each time, up to ``_RETRY_MAX_S``."""
        base = max(_RETRY_S, _RETRY_STEP_TIMES * self.step_time_s)
        backoff = 2.0 ** max(0, self._attempt - _QUICK_RETRIES + 1)
        return min(_RETRY_MAX_S, base * backoff)

    def retry_deadline(self, now: float) -> float:
        """When to stop waiting for this attempt's answer and ask again."""
        return now + self.retry_interval()

    def peer_silent_s(self, now: float) -> float:
        """How long nothing showed the emulator alive: neither this step's answer nor its
        keep-alive (Sim_Emulator_Alive), counted from when the step was first asked for."""
        return now - max(self.peer_heard, self.step_began)

    def host_alive_frame(self) -> Frame:
        """This host's keep-alive, naming the step it asked for last."""
        return self._encode(SimHostAlive(self.sender_id, self._step))

    def step_answered(self) -> bool:
        """Whether the awaited step's own Sim_Step_Done arrived with everything it counts
        (a step's answer is complete when ``Sim_Step_Done`` and the ``n_frames`` frames it
        counts arrived, a truth frame from every axis among them when truth is on the bus),
        or with a status other than OK."""
        done = self.last_done
        if done is None or done.step_index != self._step:
            return False
        if done.status != SimStatus.OK:
            return True
        fresh = self._fresh
        return len(fresh) >= done.n_frames and self._truths <= fresh

    def stop_awaiting(self) -> None:
        """The wait for this attempt's answer is over: feedback is applied as it comes."""
        self._awaiting = None

    def end_attempt(self, now: float) -> Sequence[Frame] | None:
        """None if the step is complete (``now``: when that was seen); else the frames to
        send before asking again: the latest torques when the emulator missed commands
        (setpoints are idempotent; they are the next Sim_Step's count), none when the answer
        was lost, late or unreadable. DriveFault if the emulator refused the step."""
        done = self.last_done
        if done is None or done.step_index != self._step:
            return _NO_FRAMES
        if done.status == SimStatus.OK:
            fresh = self._fresh
            if len(fresh) >= done.n_frames and self._truths <= fresh:
                took = now - self._asked
                avg = self.step_time_s
                self.step_time_s = took if avg == 0.0 else avg + _STEP_TIME_WEIGHT * (took - avg)
                if self._attempt:
                    self._note_wait(now)
                return None
            return _NO_FRAMES
        if done.status == SimStatus.MISSING_COMMANDS:
            # The emulator's count restarts with its reply: it needs the resent ones.
            frames = self._last_torques
            self._commands = self._n_commands = len(frames)
            return frames
        if done.status in _REFUSALS:
            raise DriveFault(
                f"the emulator refused step {self._step}: {SimStatus(done.status).name}"
            )
        return _NO_FRAMES  # an unknown status (a corrupted frame): asked for again

    def next_attempt(self, now: float) -> Frame:
        """The Sim_Step asking again for the same step (the emulator republishes it); counted
        as a retry."""
        self._attempt += 1
        self.stats.step_retries += 1
        self._asked = now
        self._note_wait(now)
        return self._attempt_frame()

    def _note_wait(self, now: float) -> None:
        waited = now - self.step_began
        if waited > self.stats.longest_step_wait_s:
            self.stats.longest_step_wait_s = waited
