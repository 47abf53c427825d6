"""The emulator's brain, sans-IO: frames in, frames out, time only as a step length.

:class:`EmulatorCore` owns the firmware of every axis, the pymunk arm and the scenario's
disturbances, and answers the lockstep protocol. Nothing here reads a clock, opens a socket
or sleeps (the I/O runner, ``runner.py``, does), so a test can drive a whole run frame by
frame. It is one state machine (frames, steps, simulated time); the per-drive pieces are in
``slots.py``, how a drive takes each CANSimple frame (and which drive a node ID names) in
``cansimple.py``, the real-time cyclic messages in ``cyclic.py``, the counters and disarm
records in ``records.py``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path

import numpy as np

from dbc import (
    BROADCAST_NODE_ID,
    Codec,
    EncoderEstimates,
    Frame,
    RemoteRequest,
    SimAxisInit,
    SimHostAlive,
    SimReset,
    SimResetAck,
    SimResetStatus,
    SimStatus,
    SimStep,
    SimStepDone,
    SimStepFlag,
    ids,
)
from dbc.errors import CodecError
from firmware_model import Axis, AxisState, SensorInputs

from .arm import ArmState, PymunkArm
from .cansimple import CanSimpleFrames
from .cyclic import CyclicSchedule
from .faults import BusOffSchedule, DriveFaultPlan, FaultSpec, FeedbackDelay, new_counts
from .kernel import COMPILED_ENV, bind_substeps
from .records import DisarmEvent, EmulatorStats, TimeMode
from .scenario import Scenario
from .slots import COMMANDS, AxisSlot, build_slots, limits_by_drive, telemetry_frame, truth_frame

__all__ = ["COMPILED_ENV", "DisarmEvent", "EmulatorCore", "EmulatorStats", "TimeMode"]

AXIS_STATE_IDLE = int(AxisState.IDLE)
_MAX_INITIAL = 1e3
"""A Sim_Reset state beyond this (rad, rad/s) is refused: no arm is there."""


class EmulatorCore:
    """Frames in, frames out, for the drives of one scenario on one arm.

    Lockstep protocol (simulation frames on extended IDs, see ``dbc/canarm.dbc``):

    ``Sim_AxisN_Init`` stages an initial joint state, ``Sim_Reset`` applies it (time back to
    0) and answers with the new state's frames and ``Sim_Reset_Ack``. ``Sim_Step(k, dt, n)``
    advances by ``dt`` if ``k`` is the next step and ``n`` commands came since the last, and
    answers with each addressed axis's encoder estimates and truth, the heartbeats due and
    ``Sim_Step_Done(k, OK, frames)``; a repeated ``k`` republishes them, too few commands
    give ``MISSING_COMMANDS``, another ``k`` ``OUT_OF_SEQUENCE`` (docs/lockstep-protocol.md).

    Compiled substeps (``compiled``, ``CANARM_EMULATOR_COMPILED``): drive_emulator/kernel.py;
    ``EmulatorCore.compiled`` says which loop it runs. :meth:`EmulatorCore._run` stays the
    reference and takes every period the kernel does not run.
    """

    def __init__(
        self,
        scenario: Scenario,
        codec: Codec,
        mode: str,
        seed: int | None = None,
        *,
        compiled: bool = True,
        config_dir: Path | None = None,
    ):
        if mode not in (TimeMode.LOCKSTEP, TimeMode.REALTIME):
            raise ValueError(f"unknown time mode {mode!r}")
        self.scenario = scenario
        self.codec = codec
        self.mode = mode
        self.seed = scenario.seed if seed is None else seed
        self.stats = EmulatorStats()
        hb = self._hb_period_us = max(1, round(scenario.heartbeat_period_s * 1e6))
        enc = self._enc_period_us = max(1, round(scenario.encoder_period_s * 1e6))
        self._slot_list, can = build_slots(scenario, config_dir, hb, enc)  # saved configs
        self.cansimple = CanSimpleFrames(codec, self._slot_list, config_dir, can, self._prime)
        """The drives' CANSimple commands and answers, and the frames they ignored."""
        self._slots = self.cansimple.by_node  # the addressed drives by node ID now
        self._cyclic = CyclicSchedule(self._slot_list, hb, enc)
        self._arm = PymunkArm(scenario.arm, scenario.solver_iterations)
        self._substep_hz = scenario.substep_hz
        self._pending_init: dict[int, tuple[float, float]] = {}
        self._handlers: dict[type, Callable[[object], list[Frame]]] = {  # simulation frames
            SimStep: self._on_sim_step,  # type: ignore[dict-item]
            SimReset: self._on_sim_reset,  # type: ignore[dict-item]
            SimAxisInit: self._on_sim_axis_init,  # type: ignore[dict-item]
            SimHostAlive: lambda _msg: [],  # liveness only: counted as a host frame
        }
        self._joint_torques = [0.0, 0.0]
        self.host_frames = 0
        """Frames a host sent us (commands, requests, simulation control): liveness."""
        self.on_feedback: Callable[[int, float, float, float, float], None] | None = None
        """Called with (time_us, q1, q2, dq1, dq2) of the true state at every feedback."""
        self.truth_sink: Callable[[int, Frame], None] | None = None
        """Where the truth frames of a step whose Sim_Step asks to keep them off the bus
        (``SimStepFlag.TRUTH_OFF_BUS``) go, with the simulated time they hold: the truth
        record (host/run/truth.py). Without one they are sent as usual. They reach it at
        ``flush_truth`` (or the next ``handle``), not during the step."""
        self._pending_truth: tuple[int, ArmState] | None = None
        self.disarms: list[DisarmEvent] = []
        """Every time an axis left closed loop, in order (for the emulator's log)."""
        self.fault_counts = new_counts()
        self._drive_faults: DriveFaultPlan | None = None
        self._bus_off: BusOffSchedule | None = None
        self._feedback_delay: FeedbackDelay | None = None
        self.set_faults(scenario.faults)
        self._reset_world(scenario.initial, self.seed)
        self._substeps = bind_substeps(self._slot_list, self._arm, scenario) if compiled else None
        self.compiled = self._substeps is not None
        """The compiled substep kernel runs the periods it can (see the module docstring)."""

    def set_faults(self, spec: FaultSpec) -> None:
        """Inject the simulated-time faults of ``spec``: bus-off windows, drive faults and
        (lockstep) the feedback delay; frame faults are the I/O runner's."""
        counts, seed = self.fault_counts, self.seed
        nodes = tuple(s.spec.node_id for s in self._slot_list)  # as they powered on
        self.faults = spec
        self._bus_off = BusOffSchedule(spec, seed, counts) if spec.bus_off_any else None
        self._drive_faults = (
            DriveFaultPlan(spec, nodes, seed, counts) if spec.drive_faults else None
        )
        lockstep = self.mode == TimeMode.LOCKSTEP
        self._feedback_delay = (
            FeedbackDelay(spec.delay_s, spec.jitter_s, seed, counts)
            if spec.delayed and lockstep
            else None
        )
        plan = self._drive_faults
        for i, slot in enumerate(self._slot_list):
            slot.faults = plan.axes[i] if plan is not None else None

    # --- world state --------------------------------------------------------------------

    def _reset_world(self, state: ArmState, seed: int) -> None:
        self._rng = np.random.default_rng(seed)
        self._arm.spec = self.scenario.arm  # a payload change injected earlier is undone
        self._arm.set_state(state)
        self.time_us = 0
        self._next_hb_us = 0
        self._next_enc_us = 0
        self._cyclic.reset(0)
        self._last_step = 0
        self._cached: list[Frame] = []
        self._commands_since_step = 0
        joints = (state.q1_rad, state.q2_rad)
        for fault in (self._bus_off, self._feedback_delay, self._drive_faults):
            if fault is not None:
                fault.reset()
        if self._drive_faults is not None:
            for i, slot in enumerate(self._slot_list):
                slot.faults = self._drive_faults.axes[i]
        for slot in self._slot_list:
            slot.reset()
            self._arm.set_brake(slot.joint_index, slot.spec.brake_torque_nm)  # idle: held
            self._prime(slot, joints)

    def _prime(self, slot: AxisSlot, joints: tuple[float, float] | None = None) -> None:
        """A zero-length tick primes the absolute encoder's estimator at the joint's position
        (after a world reset, or a drive's reboot)."""
        s = self._arm.state()
        joints = (s.q1_rad, s.q2_rad) if joints is None else joints
        slot.axis.step(SensorInputs(slot.spec.motor_angle_rad(joints[slot.joint_index])), 0.0)

    @property
    def arm_state(self) -> ArmState:
        return self._arm.state()

    @property
    def node_ids(self) -> tuple[int, ...]:
        """The drives' node IDs now (Address may change them; 0x3F: unaddressed)."""
        return self.cansimple.node_ids()

    def axis(self, node_id: int) -> Axis:
        return self._slots[node_id].axis

    @property
    def last_step(self) -> int:
        """The last lockstep step run (0 before the first)."""
        return self._last_step

    # --- frames in ----------------------------------------------------------------------

    def handle(self, frame: Frame) -> list[Frame]:
        """Process one received frame; return the frames to send in reply (maybe none)."""
        if self._pending_truth is not None:
            self.flush_truth()
        self.stats.frames_in += 1
        try:
            msg = self.codec.decode(frame)
        except CodecError:
            self.stats.malformed_frames += 1
            return []
        if msg is None:
            self.stats.foreign_frames += 1
            return []
        handler = self._handlers.get(type(msg))
        node_id = getattr(msg, "node_id", None)
        if handler is not None:
            if node_id is not None and node_id not in self._slots:
                return []  # not our host's
            self.host_frames += 1
            try:
                return self._count_out(handler(msg))
            except CodecError:
                # Feedback that no frame can carry (e.g. a state beyond float32): counted,
                # never raised out of the frame handler.
                self.stats.encode_failures += 1
                return []
        slots = self.cansimple.reached(node_id, msg)
        if not slots:  # another node's traffic, a frame only a host receives, a broadcast
            return self.cansimple.unheard(node_id, msg)
        request = isinstance(msg, RemoteRequest)
        # A broadcast is not one of the n_commands the host counts (lockstep-protocol.md).
        counted = not request and node_id != BROADCAST_NODE_ID
        if self._bus_off is not None and self._bus_off.active(self.time_us):
            # The drive does not hear it; the bench did (host liveness, the step's count).
            self.fault_counts["bus_off_frames"] += 1
            if request or type(msg) in COMMANDS:
                self.host_frames += 1
                self._commands_since_step += counted
            return []
        try:
            taken, replies = self.cansimple.take(slots, msg)
        except CodecError:  # an answer no frame can carry: counted, as above
            self.stats.encode_failures += 1
            taken, replies = True, []
        if taken:
            self.host_frames += 1
            self._commands_since_step += counted
            self._note_disarms()
        return self._count_out(replies)

    def drive_limits(self) -> dict[str, dict[str, int]]:
        """Per drive (:func:`.slots.drive_keys`), how often its drive limited torque."""
        return limits_by_drive(self._slot_list)

    def announce(self) -> list[Frame]:
        """Frames to send at power-on: one heartbeat per addressed axis."""
        beat = ids.CMD_HEARTBEAT
        return self._count_out(
            [
                f
                for s in self._slot_list
                if s.addressed and (f := telemetry_frame(self.codec, s, beat))
            ]
        )

    def disarm_all(self) -> None:
        """Put every axis in IDLE (torque off), as on a host loss or at exit."""
        for slot in self._slot_list:
            slot.axis.request_state(AXIS_STATE_IDLE)
        self._note_disarms()

    def _note_disarms(self) -> None:
        """Record every axis that left closed loop since the last look."""
        for slot in self._slot_list:
            armed = slot.axis.armed
            if armed != slot.armed:
                slot.armed = armed
                if not armed:
                    self.disarms.append(slot.disarm_event(self.time_us))

    def _count_out(self, frames: list[Frame]) -> list[Frame]:
        self.stats.frames_out += len(frames)
        return frames

    # --- simulation frames ----------------------------------------------------------------

    def _on_sim_axis_init(self, msg: SimAxisInit) -> list[Frame]:
        slot = self._slots.get(msg.node_id)
        if slot is not None:  # by joint: the drive may take another node ID before the reset
            init = (msg.joint_position_rad, msg.joint_velocity_rad_s)
            self._pending_init[slot.joint_index] = init
        return []

    def _on_sim_reset(self, msg: SimReset) -> list[Frame]:
        q = [self.scenario.initial.q1_rad, self.scenario.initial.q2_rad]
        dq = [self.scenario.initial.dq1_rad_s, self.scenario.initial.dq2_rad_s]
        for idx, (pos, vel) in self._pending_init.items():
            q[idx], dq[idx] = pos, vel
        self._pending_init.clear()
        if not all(abs(v) <= _MAX_INITIAL for v in (*q, *dq)):  # False for NaN too
            ack = SimResetAck(msg.token, SimResetStatus.REFUSED, len(self._slots))
            return [self.codec.encode(ack)]
        self._reset_world(ArmState(q[0], q[1], dq[0], dq[1]), msg.seed or self.seed)
        frames = self._on_wire(self._feedback_frames())
        frames.append(
            self.codec.encode(SimResetAck(msg.token, SimResetStatus.OK, len(self._slots)))
        )
        return frames

    def _on_sim_step(self, msg: SimStep) -> list[Frame]:
        k = msg.step_index
        if self.mode != TimeMode.LOCKSTEP:
            return [self._done(k, SimStatus.NOT_LOCKSTEP, 0)]
        if k == self._last_step and self._cached:
            self.stats.step_retries += 1
            return list(self._cached)
        if k != self._last_step + 1:
            self.stats.out_of_sequence += 1
            return [self._done(k, SimStatus.OUT_OF_SEQUENCE, 0)]
        received, self._commands_since_step = self._commands_since_step, 0
        if received < msg.n_commands:
            self.stats.missing_command_replies += 1
            return [self._done(k, SimStatus.MISSING_COMMANDS, 0)]
        self._run(msg.dt_us)
        self._last_step = k  # stepped: a retry republishes this answer, never steps again
        self.stats.steps += 1
        off_bus = self.truth_sink is not None and bool(msg.flags & SimStepFlag.TRUTH_OFF_BUS)
        try:
            frames = self._feedback_frames(truth_off_bus=off_bus)
            frames.extend(self._due_heartbeats())
        except CodecError:  # a state no frame can carry: the answer is its Done alone
            self.stats.encode_failures += 1
            frames = []
            self._pending_truth = None
        frames = self._on_wire(frames)
        frames.append(self._done(k, SimStatus.OK, len(frames)))
        self._cached = frames
        return frames

    def _done(self, k: int, status: int, n_frames: int) -> Frame:
        return self.codec.encode(SimStepDone(k, status, n_frames))

    # --- time ------------------------------------------------------------------------------

    def advance(self, dt_us: int) -> list[Frame]:
        """Real-time mode: let ``dt_us`` pass; return the cyclic frames that fell due."""
        frames: list[Frame] = []
        end = self.time_us + dt_us
        cyclic, codec = self._cyclic, self.codec
        while self.time_us < end:
            chunk = min(end, self._next_enc_us, cyclic.next_due_us(self.time_us)) - self.time_us
            if chunk > 0:
                self._run(chunk)
            encoders, others = cyclic.take_due(self.time_us)
            if self.time_us >= self._next_enc_us:  # the truth, and the encoders due
                frames.extend(self._feedback_frames(encoders=encoders))
                self._next_enc_us += self._enc_period_us
            elif encoders:
                frames.extend(self._feedback_frames(encoders=encoders, truth=False))
            frames.extend(cyclic.frames(codec, others))  # heartbeats, Get_* due
        return self._count_out(self._on_wire(frames))

    def _on_wire(self, frames: list[Frame]) -> list[Frame]:
        """The frames that leave the drive: none of the CANSimple ones while bus-off (the
        simulation's own, extended ones always)."""
        if self._bus_off is None or not self._bus_off.active(self.time_us):
            return frames
        kept = [f for f in frames if f.is_extended]
        self.fault_counts["bus_off_frames"] += len(frames) - len(kept)
        return kept

    def _feedback_frames(
        self, truth_off_bus: bool = False, encoders: set[int] | None = None, truth: bool = True
    ) -> list[Frame]:
        """Encoder estimates and truth frames of the present state, addressed drives' only;
        with ``truth_off_bus`` the truth is kept for ``flush_truth`` instead. Real time:
        ``encoders``, ids of the slots whose estimates are due; ``truth`` False: none."""
        state = self._arm.state()
        if truth and self.on_feedback is not None:
            self.on_feedback(
                self.time_us, state.q1_rad, state.q2_rad, state.dq1_rad_s, state.dq2_rad_s
            )
        estimates = []
        encode = self.codec.encode
        for slot in self._slot_list:
            pos, vel = slot.axis.estimates()
            estimates.append(encode(EncoderEstimates(slot.node_id, pos, vel)))
        if self._feedback_delay is not None:
            estimates = self._feedback_delay.select(self.time_us, estimates)
        frames = []
        for slot, encoder in zip(self._slot_list, estimates, strict=True):
            if not slot.addressed:
                continue
            if encoders is not None and id(slot) not in encoders:
                pass  # real time: this drive's estimates are not due
            elif slot.faults is None or not slot.faults.silent:
                frames.append(encoder)
            else:
                self.fault_counts["feedback_dropout"] += 1
            if truth and not truth_off_bus:
                frames.append(truth_frame(self.codec, slot, state))
        if truth and truth_off_bus:  # recorded once: a republished answer has none
            self._pending_truth = (self.time_us, state)
        return frames

    def flush_truth(self) -> None:
        """Hand the last step's truth frames, kept off the bus, to ``truth_sink``: encoded
        here, after the runner sent the step's answer (off its critical path); ``handle``
        calls it first too, so none is lost or reordered if no one else does."""
        pending, self._pending_truth = self._pending_truth, None
        sink = self.truth_sink
        if pending is None or sink is None:
            return
        time_us, state = pending
        try:
            truth = [truth_frame(self.codec, s, state) for s in self._slot_list if s.addressed]
        except CodecError:  # a state beyond float32: counted, as in the step
            self.stats.encode_failures += 1
            return
        for frame in truth:
            sink(time_us, frame)

    def _due_heartbeats(self) -> list[Frame]:
        frames: list[Frame] = []
        if self.time_us >= self._next_hb_us:
            for slot in self._slot_list:
                beat = telemetry_frame(self.codec, slot, ids.CMD_HEARTBEAT)
                if beat is not None and slot.addressed:
                    frames.append(beat)
            while self._next_hb_us <= self.time_us:
                self._next_hb_us += self._hb_period_us
        return frames

    def _run(self, dt_us: int) -> None:
        """Advance physics and firmware by ``dt_us`` microseconds at the fixed substep."""
        if self._drive_faults is not None:
            payload = self._drive_faults.at(self.time_us)
            if payload is not None:  # new bodies, the same state
                self._arm.spec = dataclasses.replace(self._arm.spec, payload_kg=payload)
                self._arm.set_state(self._arm.state())
        dt = dt_us * 1e-6
        n = max(1, math.ceil(dt * self._substep_hz - 1e-9))
        h = dt / n
        t0 = self.time_us * 1e-6
        arm = self._arm
        rng = self._rng
        disturbances = self.scenario.disturbances
        slots = self._slot_list
        tau = self._joint_torques
        start = 0
        drawn: list[list[float]] | None = None  # the period's noise, if the kernel drew it
        joints: list[float] | None = None
        if self._substeps is not None:  # the compiled substeps first, as far as they go
            start, drawn, joints = self._substeps.run(n, h, t0, rng)
        if joints is None:
            s = self._arm.state()
            joints = [s.q1_rad, s.q2_rad]
        for i in range(start, n):
            tau[0] = tau[1] = 0.0
            for k, slot in enumerate(slots):
                spec = slot.spec
                j = slot.joint_index
                noise = 0.0
                if spec.encoder_noise_counts_rms > 0.0:
                    noise = (
                        float(rng.normal(0.0, spec.encoder_noise_counts_rms))
                        if drawn is None
                        else drawn[i][k]
                    )
                axis = slot.axis
                faults = slot.faults
                if faults is None:
                    torque = axis.tick(spec.motor_angle_rad(joints[j]), noise, h)
                else:
                    angle, noise = faults.sensor(spec.motor_angle_rad(joints[j]), noise)
                    torque = faults.torque(axis.tick(angle, noise, h))
                tau[j] += spec.joint_torque_nm(torque)
                if spec.brake_torque_nm:
                    arm.set_brake(j, 0.0 if axis.armed else spec.brake_torque_nm)
            force: tuple[float, float] | None = None
            if disturbances:
                t = t0 + i * h
                fx = fy = 0.0
                for d in disturbances:
                    v = d.value(t)
                    if d.kind == "joint_torque":
                        tau[d.joint - 1] += v
                    elif d.axis == "x":
                        fx += v
                    else:
                        fy += v
                if fx or fy:
                    force = (fx, fy)
            joints[0], joints[1], _, _ = arm.advance(tau[0], tau[1], h, force)
        self.time_us += dt_us
        for slot in slots:
            slot.count_limit()
        self._note_disarms()
