"""The host's CAN client: brings ODrive-style axes up, commands torque, collects feedback.

It speaks only the frames of ``dbc/canarm.dbc``, so the same client drives the emulator or
real ODrives. It takes an already-open ``can.BusABC`` (the CLI opens it) and never assumes
an interface. ``ArmClient`` is the shell around the sans-IO protocol (``protocol.py``,
``presence.py``): it owns the bus and the monotonic clock, hands every received frame to
the protocol, sends the frames the protocol returns, and does the waiting.

Rules it follows, from real setups:

* A drive is present when its heartbeat is heard, never because ``send()`` succeeded.
* Bring-up is a real ODrive's: ``Set_Controller_Mode(TORQUE, PASSTHROUGH)`` while idle (or
  POSITION/VELOCITY for such a controller: ``protocol.interface``), then
  ``Set_Axis_State(CLOSED_LOOP_CONTROL)``, confirmed by a heartbeat. Commands feed watchdogs.
* Some interfaces (udp_multicast) deliver a sender's own frames back to it. Received frames
  equal to one we sent recently are recognised as our echo and dropped; a host-side frame
  we did not send means another host is on the bus, and is counted.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Collection, Sequence

import can
import numpy as np

from dbc import AxisState, Codec, EchoFilter, Frame, Message, SimResetAck, SimStepDone
from dbc.transport.message import echoes_own_frames, frame_from_message, message_from_frame
from host.config import JointConfig
from host.drives import axes as _axes
from host.drives.axes import AxisView, ClientStats
from host.drives.keepalive import HOST_ALIVE_ID, KEEPALIVE_PERIOD_S, KeepAlive
from host.drives.presence import PresenceWait
from host.drives.protocol import DriveProtocol, TorqueNotEncoded
from host.drives.stepwait import check_peer, wait_notice
from host.drives.unsplit import UNSPLIT
from host.errors import BusError, DriveNotFound

__all__ = ["ArmClient", "AxisView", "ClientStats"]

_LOG_QUEUE_MAX = 64
"""Frames queued for the log at most (a client that never waits still logs as it goes)."""

PEER_TIMEOUT_S = 1.5
"""An attached lockstep emulator silent this long (its 0.1 s keep-alives included) is gone."""
LONG_WAIT_S = 1.0
"""A lockstep step answered later than this is a long wait: counted, and noticed."""


def _never() -> bool:
    return False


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
        self.protocol = proto = DriveProtocol(joints, codec)
        self.codec = proto.codec
        self.axes = proto.axes
        self.stats = proto.stats
        self.other_nodes = proto.other_nodes
        """Nodes not ours whose heartbeats were heard, with when each was first heard
        (monotonic): what ``wait_present`` reports when ours stay silent."""
        self._receive = proto.receive
        self._log = log
        self._log_queue: list[can.Message] = []
        """Frames sent and received, in order, not yet handed to ``log`` (written while the
        client waits: the log's formatting is never between a frame and the loop's answer)."""
        self._channel_name = channel_name
        # Only a bus that hands our frames back needs them recorded (udp_multicast without
        # canarm's kernel echo filter does).
        self._echo = EchoFilter() if echoes_own_frames(bus) else None
        self.peer_alive: Callable[[], bool] | None = None
        """Whether the emulator this client's run started is still running (None: no such
        process, e.g. attached drives). A lockstep step waits for its answer as long as it
        is (simulated time stands still meanwhile: a paused or starved emulator is slow,
        not dead), and a dead one ends the run at the step's first retry."""
        self.peer_stopped: Callable[[], bool] | None = None
        """Whether that process is stopped (SIGSTOP, a debugger), for the waiting notices."""
        self.peer_timeout_s = PEER_TIMEOUT_S
        """Lockstep without such a process (an attached emulator): how long the emulator
        may be silent, its keep-alives (Sim_Emulator_Alive) included, before it is gone."""
        self.notice: Callable[[str], None] | None = None
        """Where a long lockstep wait is reported (one line now and then); None: nowhere."""
        self._keepalive: KeepAlive | None = None
        self._send_lock: threading.Lock | None = None
        """Held around every send while the keep-alive thread sends too: not every
        python-can interface is safe to send on from two threads."""
        self.armed_at = 0.0  # when the last bring-up asked for closed loop (monotonic)
        self.max_step_wait_s: float | None = None
        """Give a lockstep step up after this long even while the emulator lives (None:
        never); batch studies set it, so that a wedged emulator cannot hold a worker for ever."""

    @property
    def send_lock(self) -> threading.Lock | None:
        """Held around sends while another thread of ours sends on the bus (None: none does)."""
        return self._send_lock

    @property
    def last_done(self) -> SimStepDone | None:
        return self.protocol.last_done

    @property
    def last_reset_ack(self) -> SimResetAck | None:
        return self.protocol.last_reset_ack

    # --- raw frame I/O ------------------------------------------------------------------

    def send(self, msg: Message) -> None:
        self._send_frames([self.protocol.frame_for(msg)])

    def _send_frame(self, frame: Frame) -> None:
        cmsg = message_from_frame(frame)
        cmsg.channel = self._channel_name
        cmsg.timestamp = time.time()
        lock = self._send_lock
        with UNSPLIT:  # sent, counted and logged together
            try:
                if lock is None:
                    self.bus.send(cmsg)
                else:
                    with lock:
                        self.bus.send(cmsg)
            except can.CanError as exc:
                self.stats.send_errors += 1
                raise BusError(f"sending a frame failed: {exc}") from exc
            self.stats.frames_sent += 1
            if self._echo is not None:
                self._echo.sent(frame.arbitration_id, frame.data, frame.is_remote)
            if self._log is not None:
                self._to_log(cmsg)

    def _send_frames(self, frames: Sequence[Frame]) -> None:
        send = self._send_frame
        for frame in frames:
            try:
                send(frame)
            except BusError:
                self.protocol.not_sent(frames[frames.index(frame) :])
                raise

    def _to_log(self, cmsg: can.Message) -> None:
        self._log_queue.append(cmsg)
        if len(self._log_queue) >= _LOG_QUEUE_MAX:
            self.flush_log()

    def flush_log(self) -> None:
        """Hand every frame sent or received so far to ``log``, in order."""
        self._take_keepalives()
        queue, log = self._log_queue, self._log
        if queue and log is not None:
            with UNSPLIT:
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
        with UNSPLIT:  # counted and logged together
            keepalive, own = self._keepalive, False
            if keepalive is not None:
                self._take_keepalives()  # logged in the order sent and received
                own = HOST_ALIVE_ID == cmsg.arbitration_id and cmsg.data[:4] == keepalive.sender
            echo = self._echo
            if not own and echo is not None:
                own = echo.is_echo(cmsg.arbitration_id, bytes(cmsg.data), cmsg.is_remote_frame)
            if own:
                self.stats.echoes_dropped += 1  # our own frame (or keep-alive), back from the bus
                return None
            self.stats.frames_received += 1
            if self._log is not None:
                if self._channel_name is not None:
                    cmsg.channel = self._channel_name
                self._to_log(cmsg)
        return self._receive(frame_from_message(cmsg), time.monotonic())

    def _pump_until(self, done: Callable[[], bool], timeout: float) -> bool:
        return self._pump_until_time(done, time.monotonic() + timeout)

    def _pump_until_time(self, done: Callable[[], bool], deadline: float) -> bool:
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
        ours (asked once, after a second of silence, for every other node ID)."""
        wait = PresenceWait(self.protocol, time.monotonic(), timeout, process_alive is not None)
        while True:
            missing = wait.missing()
            if not missing:
                return
            now = time.monotonic()
            self._send_frames(wait.ask_others(now))
            wait.check(now, missing)
            if process_alive is not None and not process_alive():
                raise DriveNotFound("the drive emulator exited before its drives answered")
            self._send_frames(self.protocol.heartbeat_requests(a.node_id for a in missing))
            self._pump_until(wait.all_present, 0.1)

    def _request_heartbeats(self, timeout: float) -> None:
        before = self.protocol.heartbeat_counts()
        self.ask_heartbeats()
        self._pump_until(lambda: self.protocol.heartbeats_since(before), timeout)

    def refuse_if_estopped(self) -> None:
        """Raise ``DriveFault`` if an axis's last heartbeat shows a latched Estop.

        An emergency stop stays until someone clears it on purpose (``canarm clear-errors``):
        a run never clears it for them, neither by its bring-up's Clear_Errors nor by a
        simulation reset (which restarts an emulated drive's firmware). Call it with fresh
        heartbeats (after ``wait_present``) and before any reset or bring-up."""
        if _axes.estopped_nodes(self.axes):  # asked again first: one heartbeat is not enough
            self.refresh_heartbeats(0.3)
            _axes.refuse_estopped(self.axes)

    def bring_up(
        self,
        timeout: float = 2.0,
        hold_joint_nm: Sequence[float] | np.ndarray | None = None,
        resend_s: float | None = None,
    ) -> None:
        """The protocol's mode (torque by default), passthrough, closed loop
        (``arm_request``): confirmed by every axis's heartbeat. With ``resend_s`` (real
        time) the heartbeats are asked for that often and ``hold_joint_nm`` sent again each
        time (Set_Input_Torque: in position or velocity control the drive's feed-forward,
        its setpoint left as the bring-up set it) until they confirm."""
        self.arm_request(hold_joint_nm)
        hold = None if resend_s is None or hold_joint_nm is None else np.asarray(hold_joint_nm)
        while True:
            self._request_heartbeats(0.1 if hold is None else min(0.1, resend_s or 0.1))
            if _axes.all_in_state(self.axes, AxisState.CLOSED_LOOP_CONTROL):
                return
            if time.monotonic() > self.armed_at + timeout:
                raise _axes.not_closed_loop(self.axes)
            if hold is not None:
                self.send_torques(hold)

    def arm_request(self, hold_joint_nm: Sequence[float] | np.ndarray | None = None) -> None:
        """Ask for closed loop (``armed_at``: now), first torque ``hold_joint_nm`` (joint side,
        default 0: ``DriveProtocol.bring_up_frames``); a latched Estop refuses."""
        self.refuse_if_estopped()
        self._send_frames(self.protocol.bring_up_frames(hold_joint_nm))
        self.armed_at = time.monotonic()

    def ask_heartbeats(self) -> None:
        """Ask every axis for a heartbeat (RTR), without waiting for the answers."""
        self._send_frames(self.protocol.heartbeat_requests())

    def stale_feedback(self, timeout_s: float) -> str | None:
        """A description of the first axis silent (no encoder frame, no heartbeat) for longer
        than ``timeout_s``, judged on the monotonic clock; None while all are alive."""
        return _axes.stale_feedback(self.axes, time.monotonic(), timeout_s)

    def check_armed(self, ignore: Collection[int] = ()) -> str | None:
        """A description of the first axis (not in ``ignore``) that left closed loop or
        reports an error."""
        return _axes.check_armed(self.axes, ignore)

    @property
    def node_ids(self) -> list[int]:
        return [a.node_id for a in self.axes]

    def axis_states(self) -> dict[int, tuple[int, int] | None]:
        """Per node, (axis_state, axis_error) of its newest heartbeat (None: none heard)."""
        return {
            a.node_id: None
            if a.heartbeat is None
            else (a.heartbeat.axis_state, a.heartbeat.axis_error)
            for a in self.axes
        }

    def command(self, do: str, node: int | None = None) -> None:
        """Send a command by name ("estop", "idle", "clear_errors") to ``node`` or every axis."""
        self._send_frames(self.protocol.command_frames(do, node))

    def sample_heartbeats(self, timeout: float) -> None:
        """Ask every axis for a heartbeat (RTR); wait up to ``timeout`` for the answers."""
        self._request_heartbeats(timeout)

    def idle_all(self, confirm_timeout: float = 0.3) -> bool:
        """Put every axis in IDLE; True if every heartbeat confirmed it."""
        self._send_frames(self.protocol.idle_frames())
        self._request_heartbeats(confirm_timeout)
        return _axes.all_in_state(self.axes, AxisState.IDLE)

    def clear_errors_all(self) -> None:
        self._send_frames(self.protocol.clear_errors_frames())

    def refresh_heartbeats(self, timeout: float) -> None:
        """Ask every axis for a fresh heartbeat (RTR) and wait up to ``timeout`` for them.

        Frames already queued (a cyclic heartbeat sent before our last command took effect)
        are drained first, so what is shown afterwards is the drives' state now."""
        self._pump_until(_never, 0.05)
        self._request_heartbeats(timeout)

    def estop_all(self) -> None:
        self._send_frames(self.protocol.estop_frames())

    # --- the control cycle --------------------------------------------------------------

    def clip_torques(self, tau_joint_nm: np.ndarray) -> np.ndarray:
        """Joint torques clipped to each joint's ``torque_limit_nm`` (never commanded beyond);
        a non-finite torque is passed on, for the run to stop on."""
        return self.protocol.clip_torques(tau_joint_nm)

    def send_torques(self, tau_joint_nm: np.ndarray) -> None:
        try:
            frames = self.protocol.torque_frames(tau_joint_nm)
        except TorqueNotEncoded as exc:  # the joints before it still get theirs
            self._send_frames(exc.encoded)
            raise
        self._send_frames(frames)

    def send_setpoint(
        self,
        q_rad: np.ndarray | None,
        dq_rad_s: np.ndarray,
        tau_ff_nm: np.ndarray,
        limited_out: np.ndarray,
    ) -> np.ndarray:
        """Send a position or velocity controller's joint-side setpoints (the protocol's
        ``interface``; ``DriveProtocol.setpoint_frames``); the joint feed-forwards sent."""
        try:
            frames, tau = self.protocol.setpoint_frames(q_rad, dq_rad_s, tau_ff_nm, limited_out)
        except TorqueNotEncoded as exc:
            self._send_frames(exc.encoded)
            raise
        self._send_frames(frames)
        return tau

    def measured(self, q_out: np.ndarray, dq_out: np.ndarray) -> None:
        """Joint angles and rates from the latest encoder estimates."""
        self.protocol.measured(q_out, dq_out)

    def wait_measured(self, timeout: float) -> np.ndarray:
        """Fresh joint angles from the encoders (asked for by RTR), for a real arm's start."""
        proto = self.protocol
        before = proto.encoder_counts()
        self._send_frames(proto.encoder_requests())
        if not self._pump_until(lambda: proto.encoders_since(before), timeout):
            raise DriveNotFound(f"no encoder estimates within {timeout:g} s")
        q, dq = np.zeros(2), np.zeros(2)
        self.measured(q, dq)
        return q

    def truth(self, q_out: np.ndarray, dq_out: np.ndarray, fresh_only: bool = False) -> None:
        """The arm's true joint state from the simulation's truth frames; with
        ``fresh_only``, NaN for an axis whose truth frame was not part of the last step's
        answer (kept off the bus: the truth record has it)."""
        self.protocol.truth(q_out, dq_out, fresh_only)

    # --- simulation control -------------------------------------------------------------

    def sim_reset(
        self, q0: Sequence[float], dq0: Sequence[float], seed: int = 0, timeout: float = 2.0
    ) -> None:
        """Teleport the simulated arm to (q0, dq0) and restart simulated time at 0."""
        proto = self.protocol
        token = int(time.monotonic_ns() & 0xFFFFFFFF)
        for _ in range(3):
            self._send_frames(proto.reset_frames(q0, dq0, token, seed))
            if self._pump_until(proto.reset_acked, timeout / 3):
                proto.end_reset()
                # The feedback frames precede the ack; give stragglers a moment on lossy buses.
                self._pump_until(proto.all_encoders_heard, 0.2)
                return
        raise BusError(f"no Sim_Reset_Ack within {timeout:g} s: is the bus a simulation?")

    def sim_step(self, step_index: int, dt_us: int, truth_on_bus: bool = True) -> None:
        """Advance simulated time one control period and collect that step's feedback.

        ``Sim_Step`` carries the number of drive commands sent since the previous
        ``Sim_Step``; the emulator steps only if it received that many since its previous
        reply, else it answers MISSING_COMMANDS and the latest torques are sent again
        (setpoints are idempotent) and counted afresh.
        A lost ``Sim_Step`` or lost feedback is asked for again with the same step index,
        which the emulator answers by republishing that step, after a wait that adapts to
        the recent steps' answer times and backs off while no answer comes. The step waits
        as long as the emulator lives (``peer_alive``; attached: ``peer_timeout_s`` of
        silence), since in lockstep slowness is never a fault; BusError once it is gone.

        A step's answer is complete when ``Sim_Step_Done`` and the ``n_frames`` frames it
        counts have arrived, a truth frame from every axis among them unless
        ``truth_on_bus`` is off: then the step asks the emulator to write its truth frames to
        its truth record instead (``SimStepFlag.TRUTH_OFF_BUS``). The drives' own frames
        that the step did not carry (a drive that fell silent: bus-off, a dead encoder link)
        are not asked for again: they are missing feedback, which the control loop handles.
        """
        proto = self.protocol
        frame = proto.begin_step(step_index, dt_us, time.monotonic(), truth_on_bus)
        notices = 0
        while True:
            self._send_frame(frame)
            # Wait for the step's own feedback, not merely a count: a duplicated frame must
            # not stand in for a lost one, and a reordered one may still be on its way.
            try:
                self._pump_until_time(proto.step_answered, self._retry_deadline(time.monotonic()))
            finally:
                proto.stop_awaiting()
            now = time.monotonic()
            resend = proto.end_attempt(now)
            if resend is None:
                if notices:
                    self._notify(
                        f"the emulator answered step {step_index} after "
                        f"{now - proto.step_began:.1f} s; the run goes on"
                    )
                if now - proto.step_began > LONG_WAIT_S:
                    self.stats.long_waits += 1
                return
            self._send_frames(resend)
            limit, alive, timeout_s = self.max_step_wait_s, self.peer_alive, self.peer_timeout_s
            check_peer(proto, step_index, now, alive, timeout_s, limit)  # BusError: it is gone
            notices = self._maybe_notice(step_index, now, notices)
            frame = proto.next_attempt(now)

    def _retry_deadline(self, now: float) -> float:
        """When to ask again: the protocol's backed-off wait, but an attached emulator's
        silence is looked at four times per ``peer_timeout_s`` at least, so that a dead one
        is noticed within a quarter of it after the timeout."""
        deadline = self.protocol.retry_deadline(now)
        if self.peer_alive is None:
            deadline = min(deadline, now + 0.25 * self.peer_timeout_s)
        return deadline

    def _maybe_notice(self, step_index: int, now: float, notices: int) -> int:
        """Report a long wait now and then (``stepwait.wait_notice``); the notices made."""
        line = wait_notice(self.protocol, step_index, now, notices, self.peer_stopped)
        if line is None:
            return notices
        self._notify(line)
        return notices + 1

    def _notify(self, line: str) -> None:
        if self.notice is not None:
            self.notice(line)

    # --- the keep-alive of an attached lockstep host ------------------------------------

    def start_keepalive(self, period_s: float = KEEPALIVE_PERIOD_S) -> None:
        """Send this host's Sim_Host_Alive every ``period_s`` from a thread of its own until
        ``stop_keepalive``: a standalone emulator then knows the host is there while its
        main thread is busy or paused (a breakpoint), and only its silence is a lost host."""
        if self._keepalive is None:
            self._send_lock = threading.Lock()
            self._keepalive = KeepAlive(self, period_s)

    def stop_keepalive(self) -> None:
        keepalive = self._keepalive
        if keepalive is not None:
            keepalive.stop()
            self._take_keepalives()
            self.stats.send_errors += keepalive.send_errors
            self._keepalive = None
            self._send_lock = None
            self.flush_log()  # the last ones too: the session's own flush may have run

    def _take_keepalives(self) -> None:
        """Count the keep-alives the thread sent and hand them to the log, in this thread."""
        keepalive = self._keepalive
        if keepalive is None:
            return
        with UNSPLIT:
            for cmsg in keepalive.take_sent():
                self.stats.frames_sent += 1
                if self._log is not None:
                    self._to_log(cmsg)
