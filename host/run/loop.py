"""The fixed-period control loop, in lockstep or real time, recording every cycle.

Per cycle k (t_k = k / rate): read the joint state from the latest encoder frames, ask the
controller for joint torques against the reference at t_k, record, send the torques, and
then either step the simulation one period (lockstep) or wait for the next deadline
(real time). The whole reference is sampled once before the loop. A controller that commands
the drives' position or velocity loops (``command``, host/controllers/base.py) returns a
``DriveSetpoint`` instead, sent as Set_Input_Pos/Set_Input_Vel (host/drives/setpoints.py);
its record's torque is the feed-forward sent, and the drives must have been brought up in
its mode (``DriveProtocol.interface``).

A run stops early (and is marked partial) when a drive leaves closed loop or reports an
error, when the controller misbehaves (its step raises, or returns anything but a (2,)
array of finite torques; in real time, it overruns the control period on more than
``RunSettings.hold_cycles`` consecutive cycles: the run would then be over the feedback hold
behind its schedule), on a bus failure, or on Ctrl-C; what was recorded up to then is kept.
Steps longer than the period are counted in ``RunRecord.controller_overruns`` in either mode.

Missing feedback (docs/faults.md): a cycle in which an axis's encoder estimate did not
arrive (no new frame since the previous cycle) runs on that axis's last estimate
extrapolated with its last velocity, q = q_last + dq_last * (cycles held * period), and is
counted in ``RunRecord.held``. After more than ``feedback_hold_s`` of consecutive held
cycles on any axis the run stops (a safe stop: the session then puts every axis in IDLE).
The same rule in both modes: in lockstep a step whose answer carries no estimate for an
axis is held; in real time a cycle that finds no new one. An estimate that cannot be true
(``max_feedback_speed_rad_s``: a corrupted payload) is held the same way. With
``max_following_error_rad`` the run also stops when a measured joint angle is further
than that from the reference (a drive's following-error window).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from dbc import CodecError
from dbc.transport.gcpause import CollectorPause
from host.arm.trajectories import ReferenceSamples
from host.controllers.base import (
    COMMAND_INTERFACES,
    Controller,
    DriveSetpoint,
    JointState,
    Reference,
    command_interface,
)
from host.controllers.guard import (
    controller_name,
    not_finite,
    overran,
    raised,
    setpoint_problem,
    unknown_interface,
    wrong_output,
    wrong_setpoint,
)
from host.drives.client import ArmClient
from host.errors import CanarmError
from host.run.hold import FeedbackHold
from host.run.record import RunRecord
from host.run.script import Script, ScriptRun, script_summary

__all__ = ["CycleObserver", "RunSettings", "RunRecord", "run_loop"]

SAMPLE_WAIT_S = 1.0
"""Lockstep: how long a scripted sample waits for the heartbeats it asked for (the emulator
answers between steps at once; a lost answer leaves that node unseen for the cycle)."""


@dataclass(frozen=True, slots=True)
class RunSettings:
    rate_hz: float = 1000.0
    duration_s: float = 10.0
    mode: str = "lockstep"
    feedback_timeout_s: float | None = None
    """Real time: stop when the drives are silent this long (wall time). Default: 3
    heartbeat periods (0.3 s). A lockstep step has no such bound: it waits while the
    emulator lives (``peer_timeout_s``)."""
    peer_timeout_s: float = 1.5  # host.drives.client.PEER_TIMEOUT_S
    """Lockstep, attached emulator: stop when it is silent this long, its keep-alives
    included (an emulator the host started is watched as a process instead)."""
    max_step_wait_s: float | None = None
    """Lockstep: give a step up after this long even while the emulator lives (None: wait
    as long as it does; batch studies set a limit so that a wedged emulator ends its run)."""
    feedback_hold_s: float = 0.1
    """Run on extrapolated estimates for at most this long of missing encoder feedback, then
    stop (docs/faults.md: one heartbeat period, the drives' own watchdog timeout; at most
    ~5.5 mrad of extrapolation error at the circle's 1.1 rad/s^2)."""
    max_following_error_rad: float | None = None
    """Stop when |q_ref - q_measured| of a joint exceeds this (None: no limit)."""
    max_feedback_speed_rad_s: float = 100.0
    """An estimate implying a joint speed beyond this (5x the default drives' 20 rad/s
    velocity limit, which faults them) is not believed: held like a missing one."""
    script: Script | None = None
    """Commands to send and expectations to judge at stated times (host/run/script.py); its
    faults are the emulator's to inject (the caller passes ``Script.faults`` on)."""

    @property
    def hold_cycles(self) -> int:
        """The most consecutive cycles an axis may run on held feedback."""
        return max(1, math.ceil(self.feedback_hold_s * self.rate_hz - 1e-9))

    @property
    def feedback_timeout(self) -> float:
        if self.feedback_timeout_s is not None:
            return self.feedback_timeout_s
        return 1.0 if self.mode == "lockstep" else 0.3

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def period_us(self) -> int:
        return round(1e6 / self.rate_hz)

    @property
    def cycles(self) -> int:
        return int(round(self.duration_s * self.rate_hz))


CycleObserver = Callable[[RunRecord, int, ArmClient], None]
"""What ``run_loop`` calls after each recorded cycle: (the record, the cycle's row, the client)."""


def run_loop(
    client: ArmClient,
    controller: Controller,
    ref: ReferenceSamples,
    settings: RunSettings,
    sim: bool = True,
    progress: Callable[[int], None] | None = None,
    record_diagnostics: bool = False,
    truth_on_bus: bool = True,
    observe: CycleObserver | None = None,
) -> RunRecord:
    """Run the control loop over the whole reference; never raises for run-time failures.

    Failures that end a run (drive fault, bus failure, non-finite output, Ctrl-C) are
    reported through ``partial`` and ``stop_reason`` of the returned record.

    With ``truth_on_bus`` off (lockstep), the steps ask the emulator to keep their truth
    frames off the bus; the record's true state is NaN wherever none came over the bus,
    for the caller to fill from the emulator's truth record (``host.run.truth``).

    ``observe(rec, k, client)`` is called once row ``k`` of the record is complete (the
    live view); it must return at once and never raise.
    """
    n = len(ref.t)
    rec = RunRecord.empty(n)
    name = controller_name(controller)
    rec.gains = _gains(controller)
    try:
        controller.reset()
    except Exception as exc:  # a controller's bug ends its run, never the host
        rec.stop("controller", raised(name, exc, 0, 0.0, "reset()"))
        return rec.trimmed()
    interface = rec.command_interface = command_interface(controller)
    if interface not in COMMAND_INTERFACES:
        rec.stop("controller", unknown_interface(name, interface))
        return rec.trimmed()
    if interface != client.protocol.interface:
        rec.stop(
            "controller",
            f"controller {name!r} commands {interface} but the drives were brought up for "
            f"{client.protocol.interface} control",
        )
        return rec.trimmed()
    setpoint = interface != "torque"
    overruns = 0  # consecutive
    diag = getattr(controller, "diagnostics", None) if record_diagnostics else None
    every = dict(getattr(controller, "diagnostics_every", {})) if diag is not None else {}
    layer = hasattr(controller, "in_boundary_layer") and record_diagnostics
    dt = settings.period_s
    dt_us = settings.period_us
    lockstep = settings.mode == "lockstep"
    client.peer_timeout_s = settings.peer_timeout_s
    client.max_step_wait_s = settings.max_step_wait_s
    q_meas = np.zeros(2)
    dq_meas = np.zeros(2)
    q_true = np.zeros(2)
    dq_true = np.zeros(2)
    perf = time.perf_counter
    wall = time.time
    last_start = None
    jitter: list[float] = []
    hold = FeedbackHold(client, settings)
    following = settings.max_following_error_rad
    script = ScriptRun(settings.script, client.node_ids, dt) if settings.script else None
    pause = CollectorPause()
    pause.start()
    start = time.monotonic()
    next_deadline = start
    try:
        for k in range(n):
            if not lockstep:
                next_deadline = start + k * dt
                _sleep_until(client, next_deadline)
                now = time.monotonic()
                late = now - next_deadline
                if late > dt:
                    rec.deadline_misses += 1
                if last_start is not None:
                    jitter.append((now - last_start - dt) * 1e6)
                last_start = now
                rec.wall_t[k] = wall()
                while client.poll(0.0) is not None:
                    pass
                silent = client.stale_feedback(settings.feedback_timeout)
                if silent is not None:
                    rec.stop("feedback", f"{silent} at t = {ref.t[k]:.3f} s")
                    break
                if script is not None and script.watching(ref.t[k]):
                    script.observe(ref.t[k], client.axis_states())
            if lockstep:
                rec.wall_t[k] = wall()
            client.measured(q_meas, dq_meas)
            lost = hold.update(q_meas, dq_meas, rec.held[k])
            if lost is not None:
                rec.stop("feedback", f"{lost} at t = {ref.t[k]:.3f} s: safe stop")
                break
            if following is not None:
                err = np.abs(ref.q[k] - q_meas)
                if err.max() > following:
                    j = int(np.argmax(err))
                    rec.stop(
                        "following-error",
                        f"following error of joint {j + 1} {err[j]:.6g} rad, over its limit of "
                        f"{following:g} rad, at t = {ref.t[k]:.3f} s",
                    )
                    break
            if sim:
                client.truth(q_true, dq_true, fresh_only=not truth_on_bus)
            else:
                q_true[:], dq_true[:] = q_meas, dq_meas
            if script is not None:
                for action in script.due(ref.t[k]):
                    client.command(action.do, action.node)
            reference = Reference(ref.q[k], ref.dq[k], ref.ddq[k])
            t0 = perf()
            try:
                raw = controller.step(reference, JointState(q_meas, dq_meas), dt)
            except Exception as exc:  # a controller's bug ends its run, safely, never the host
                rec.stop("controller", raised(name, exc, k + 1, ref.t[k]))
                break
            step_us = rec.step_time_us[k] = (perf() - t0) * 1e6  # the controller's step alone
            if step_us > dt_us:
                rec.controller_overruns += 1
                overruns += 1
                if overruns > settings.hold_cycles and not lockstep:
                    why = overran(name, overruns, dt, step_us, k + 1, ref.t[k])
                    rec.stop("controller", why)
                    break
            else:
                overruns = 0
            if setpoint:
                problem = setpoint_problem(raw, interface)
                if problem is not None:
                    rec.stop("controller", wrong_setpoint(name, problem, k + 1, ref.t[k]))
                    break
                assert isinstance(raw, DriveSetpoint)
                try:  # sent first: the feed-forward recorded is the one sent, clipped
                    tau = client.send_setpoint(
                        raw.q_rad, raw.dq_rad_s, raw.tau_ff_nm, rec.tau_ff_limited
                    )
                except CodecError as exc:  # e.g. a velocity feed-forward beyond its int16
                    why = f"controller setpoint cannot be sent at t = {ref.t[k]:.3f} s: {exc}"
                    rec.stop("controller", why)
                    break
                _record(rec, k, ref, q_true, dq_true, q_meas, dq_meas, tau)
                if diag is not None:
                    _diagnostics(rec, diag(), k, n, every)
                rec.cycles = k + 1
            else:
                try:
                    fit = raw.shape == (2,) and raw.dtype.kind in "fiu"  # type: ignore[union-attr]
                except AttributeError:
                    fit = False
                if not fit:
                    rec.stop("controller", wrong_output(name, raw, k + 1, ref.t[k]))
                    break
                tau = client.clip_torques(raw)  # type: ignore[arg-type]
                _record(rec, k, ref, q_true, dq_true, q_meas, dq_meas, tau)
                if diag is not None:
                    _diagnostics(rec, diag(), k, n, every)
                if layer:
                    if "in_boundary_layer" not in rec.diagnostics:
                        rec.diagnostics["in_boundary_layer"] = np.zeros((n, 2))
                    rec.diagnostics["in_boundary_layer"][k] = controller.in_boundary_layer  # type: ignore[attr-defined]
                rec.cycles = k + 1
                if not (math.isfinite(float(tau[0])) and math.isfinite(float(tau[1]))):
                    rec.stop("controller", not_finite(name, tau, k + 1, ref.t[k]))
                    break
                try:
                    client.send_torques(tau)
                except CodecError as exc:  # e.g. 1e40 N·m from a corrupted estimate: no frame
                    why = f"controller output cannot be sent at t = {ref.t[k]:.3f} s: {exc}"
                    rec.stop("controller", why)
                    break
            if lockstep:
                client.sim_step(k + 1, dt_us, truth_on_bus=truth_on_bus)
            if script is not None and script.watching(ref.t[k] + dt):
                # The drives' state at the end of this cycle: in lockstep the answers come
                # before the next step (exact to the cycle), in real time by the next cycle.
                client.sample_heartbeats(SAMPLE_WAIT_S if lockstep else 0.0)
                if lockstep:
                    script.observe(ref.t[k] + dt, client.axis_states())
            fault = client.check_armed(ignore=script.disarmed if script is not None else ())
            if fault is not None:
                rec.stop("drive-fault", f"drive fault at t = {ref.t[k]:.3f} s: {fault}")
                break
            if observe is not None:
                observe(rec, k, client)
            if progress is not None:
                progress(k + 1)
            # The collector's turn (dbc.transport.gcpause): between steps in lockstep; in real time
            # only with over half a period to spare before the next deadline.
            now = time.monotonic()
            if pause.due(now) and (lockstep or start + (k + 1) * dt - now > 0.5 * dt):
                pause.collect()
    except CanarmError as exc:
        rec.stop("bus", str(exc))
    except KeyboardInterrupt:
        rec.stop("interrupted", "interrupted")
    finally:
        pause.stop()
    if script is not None:
        end = float(rec.t[rec.cycles - 1]) + dt if rec.cycles else 0.0
        rec.script = script_summary(settings.script, script, script.finish(end))  # type: ignore[arg-type]
    rec.implausible_estimates = hold.implausible
    rec.wall_time_s = time.monotonic() - start
    rec.period_jitter_us = jitter
    return rec.trimmed()


def _record(
    rec: RunRecord,
    k: int,
    ref: ReferenceSamples,
    q_true: np.ndarray,
    dq_true: np.ndarray,
    q_meas: np.ndarray,
    dq_meas: np.ndarray,
    tau: np.ndarray,
) -> None:
    """Row ``k`` of the record: the reference, the true and measured state, the torque."""
    rec.t[k] = ref.t[k]
    rec.q_ref[k] = ref.q[k]
    rec.dq_ref[k] = ref.dq[k]
    rec.q[k] = q_true
    rec.dq[k] = dq_true
    rec.q_meas[k] = q_meas
    rec.dq_meas[k] = dq_meas
    rec.tau[k] = tau


def _diagnostics(
    rec: RunRecord, values: dict[str, Any], k: int, n: int, every: dict[str, int]
) -> None:
    """Row ``k`` of the controller's own signals (arrays of ``n`` rows made as they come; a
    signal given every m-th cycle only, ``every[part before its "/"] = m``, n / m rows)."""
    for key, value in values.items():
        m = every.get(key.partition("/")[0], 1) if "/" in key else 1
        if k % m:
            continue  # not a cycle it belongs to
        if key not in rec.diagnostics:
            rec.diagnostics[key] = np.full((-(-n // m), *np.shape(value)), np.nan)
            if m > 1:
                rec.diagnostics_every[key] = m
        rec.diagnostics[key][k // m] = value


def _gains(controller: Controller) -> dict[str, Any]:
    """The fields of the controller's ``config`` dataclass (none if it has no such thing)."""
    config = getattr(controller, "config", None)
    if config is None or not dataclasses.is_dataclass(config) or isinstance(config, type):
        return {}
    return {f.name: getattr(config, f.name) for f in dataclasses.fields(config)}


def _sleep_until(client: ArmClient, deadline: float) -> None:
    """Wait for a deadline, handling frames meanwhile; the only place the host sleeps."""
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return
        if left > 0.0004:
            client.poll(left - 0.0002)
        # the last fraction of a millisecond: spin, for a precise start
