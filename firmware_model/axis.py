"""One ODrive-like servo axis: commands in, one firmware tick at a time, torque out.

Sans-IO and clock-free: time enters only as the ``dt`` of :meth:`Axis.step`; commands are
method calls (one per decoded CAN frame) that change state between ticks. Nothing here reads a
clock, sleeps, logs or raises on a bad bus value. Behaviour and command policy: :class:`Axis`.

Longer than the house's module size because :class:`Axis` is one state machine: the tick,
the commands, the status snapshot and the state export that the compiled substeps mirror
(``_fast_*``) all read and write the same fields; apart, the export could drift from the
tick it must match bit for bit.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

from .calibration import CalibrationSequencer, calibration_chain, failure, startup_chain
from .config import SUPPORTED_CONTROL_MODES, SUPPORTED_INPUT_MODES, AxisConfig, AxisConfigError
from .encoder import PllEstimator
from .enums import AxisError, AxisState, ControlMode, InputMode, ProcedureResult
from .states import Transition, transition
from .status import FET_TEMPERATURE_C, AxisOutputs, AxisStatus, SensorInputs
from .trajectory import TrapezoidalTrajectory

__all__ = [
    "Axis",
    "SensorInputs",
    "AxisOutputs",
    "AxisStatus",
    "LIMITED_BY_VEL_LIMITER",
    "LIMITED_BY_TORQUE_LIMIT",
    "LIMITED_BY_CURRENT_LIMIT",
    "FET_TEMPERATURE_C",
]

_TWO_PI = 2.0 * math.pi

# Plain ints for the tick: comparing and or-ing enum members costs far more than ints.
_IDLE = int(AxisState.IDLE)
_CLOSED_LOOP = int(AxisState.CLOSED_LOOP_CONTROL)
_TORQUE = int(ControlMode.TORQUE_CONTROL)
_VELOCITY = int(ControlMode.VELOCITY_CONTROL)
_POSITION = int(ControlMode.POSITION_CONTROL)
_INACTIVE = int(InputMode.INACTIVE)
_PASSTHROUGH = int(InputMode.PASSTHROUGH)
_VEL_RAMP = int(InputMode.VEL_RAMP)
_POS_FILTER = int(InputMode.POS_FILTER)
_TRAP_TRAJ = int(InputMode.TRAP_TRAJ)
_TORQUE_RAMP = int(InputMode.TORQUE_RAMP)
_E_MISSING_ESTIMATE = int(AxisError.MISSING_ESTIMATE)
_E_BAD_CONFIG = int(AxisError.BAD_CONFIG)
_E_CURRENT_LIMIT = int(AxisError.CURRENT_LIMIT_VIOLATION)
_E_VELOCITY_LIMIT = int(AxisError.VELOCITY_LIMIT_VIOLATION)
_E_POSITION_LIMIT = int(AxisError.POSITION_LIMIT_VIOLATION)
_E_WATCHDOG = int(AxisError.WATCHDOG_TIMER_EXPIRED)
_E_ESTOP = int(AxisError.ESTOP_REQUESTED)
_R_SUCCESS = int(ProcedureResult.SUCCESS)
_R_BUSY = int(ProcedureResult.BUSY)
_R_DISARMED = int(ProcedureResult.DISARMED)
_R_CANCELLED = int(ProcedureResult.CANCELLED)
_R_INVALID_STATE = int(ProcedureResult.INVALID_STATE)
_R_NOT_CALIBRATED = int(ProcedureResult.NOT_CALIBRATED)

LIMITED_BY_VEL_LIMITER = 1
"""The torque-mode velocity limiter (``enable_torque_mode_vel_limit``) cut the torque."""
LIMITED_BY_TORQUE_LIMIT = 2
"""The torque was clamped at ``torque_limit_nm``."""
LIMITED_BY_CURRENT_LIMIT = 3
"""The current setpoint was clamped at the current limit."""

_INTEGRATOR_DECAY_WHEN_LIMITED = 0.99
"""ODrive ``controller.cpp``: ``vel_integrator_torque_ *= 0.99f`` per tick while limited."""

_WATCHDOG_REL_TOL = 1e-9

_IDLE_OUTPUTS = AxisOutputs(motor_torque_nm=0.0, armed=False, current_limited=False)


def _finite(x: float) -> bool:
    return math.isfinite(x)


class Axis:
    """One axis of an ODrive-like drive.

    Tick (``Axis.step``), in ODrive's order (``ODrive::control_loop_cb``: checks, then encoder,
    then controller, then the current loop):

    1. The encoder quantises the true shaft angle; the PLL updates the estimates.
    2. While armed: the watchdog counts ``dt``; any error raised disarms to ``IDLE`` at once.
    3. While armed: input mode -> setpoints -> position loop -> velocity loop -> torque, clamped
       to ``torque_limit_nm`` -> ``Iq_setpoint = torque / Kt`` clamped to the current limit
       (flagged and counted) -> first-order current loop -> ``motor torque = Kt * Iq``.
       Iq beyond ``current_limit + current_limit_margin`` raises CURRENT_LIMIT_VIOLATION, and
       ``|vel_estimate| > vel_limit_tolerance * vel_limit`` raises VELOCITY_LIMIT_VIOLATION
       (ODrive's overspeed check).

    Command policy (what a bad value does). Each refused command leaves every setpoint, mode and
    limit exactly as it was, adds one to ``status.rejected_commands`` (and to
    ``refused_since_accepted``, which the next accepted command clears) and does NOT feed the
    watchdog, so a host that sends only garbage is disarmed by the watchdog:

    * ``set_input_torque`` / any ``torque_ff_nm``: NaN or +-inf is refused. Any finite value
      is accepted and feeds the watchdog, as on ODrive (its CAN handler stores the float and
      feeds the watchdog, ``Controller::update`` clamps the torque to its limit): a value
      beyond the effective torque limit counts in ``over_limit_commands`` and is clamped by
      the torque path; one beyond the absurd threshold
      (``AxisConfig.absurd_torque_threshold_nm``) counts in ``absurd_commands`` too and is
      stored clamped to +-the effective limit (which the torque path gives alike in torque
      control, and keeps inf out of the ramp and feed-forward arithmetic).
    * ``set_input_vel`` / ``set_input_pos``: a non-finite position, velocity or feed-forward is
      refused (the whole frame: no field of a refused frame is applied).
    * ``set_limits``: a NaN or negative velocity limit (``+inf`` disables it, as in ODrive), or
      a NaN, infinite or negative current limit, refuses the frame.
    * ``set_absolute_position``: a non-finite position, or one before the encoder's first
      count, is refused.
    * ``set_controller_mode``: a control or input mode the model does not emulate (VOLTAGE
      control, MIX_CHANNELS, MIRROR, TUNING, or no mode at all) keeps the old modes
      and raises BAD_CONFIG: a drive with a configuration it cannot run must not run (ODrive
      fails such a controller at its next update and disarms). BAD_CONFIG therefore disarms an
      armed axis and blocks arming until ``clear_errors``.
    * ``request_state``: see :mod:`firmware_model.states`; a refused request drops to IDLE with
      ``procedure_result = INVALID_STATE``. Calibration requests run in the tick
      (:mod:`firmware_model.calibration`).

    Input modes beyond passthrough (ODrive ``Controller::update``): VEL_RAMP and TORQUE_RAMP
    slew at their rates, POS_FILTER is the critically damped second-order filter, TRAP_TRAJ
    plans a trapezoid to each new ``input_pos`` (:mod:`firmware_model.trajectory`); the first
    three feed ``setpoint acceleration * inertia_nm_s2_per_rad`` forward as torque (exactly
    +0.0 with the default inertia 0).

    No stale commands: a disarm (a fault, Estop, or a request for IDLE) drops the torque and
    velocity inputs, so an axis re-armed after a fault stays quiet until the host commands it
    afresh, instead of firing the torque it was given before the fault. (ODrive keeps
    ``input_torque`` across a disarm; a bench that finds what breaks before hardware does takes
    the safe side.) Inputs given while idle, before arming, are kept: that is how a host arms
    with a setpoint in place.

    Watchdog (``enable_watchdog``): fed by every accepted ``set_input_*`` only, as ODrive
    0.6.9 on feeds it (Set_Input_Pos/Vel/Torque; before 0.6.9 every CAN frame did: an
    emulator that wants that rule calls :meth:`Axis.feed_watchdog` per frame). It counts only
    while armed: entering closed loop feeds it, and it trips on the first tick at which the
    time since the last feed reaches
    ``watchdog_timeout_s`` (i.e. ``ceil(timeout / dt)`` ticks at a constant ``dt``, to within a
    relative 1e-9 that absorbs float summation). ODrive 0.5 evaluates it on every control tick in
    every state, which only differs in that an idle axis with a starved watchdog there shows
    WATCHDOG_TIMER_EXPIRED; here an idle axis shows no error. Recovery: ``clear_errors`` then
    ``request_state(CLOSED_LOOP_CONTROL)``.

    Invalid ``dt`` (NaN, negative, infinite) counts as ``dt = 0``: the tick samples the encoder
    but advances nothing. A non-finite shaft angle or noise value is an encoder failure: the
    estimate is held and MISSING_ESTIMATE is raised.
    """

    def __init__(self, config: AxisConfig | None = None) -> None:
        cfg = config if config is not None else AxisConfig()
        self.config_version = 0
        """Counts :meth:`configure` calls: a cache of the constants (the compiled kernel's)
        is stale once it differs."""
        self._traj = TrapezoidalTrajectory(
            cfg.trap_vel_limit_rad_s, cfg.trap_accel_limit_rad_s2, cfg.trap_decel_limit_rad_s2
        )
        self._cal = CalibrationSequencer(cfg)
        self._load(cfg)
        self._pll = PllEstimator(cfg.encoder_cpr, cfg.encoder_pll_bandwidth_rad_s)
        self.reset()

    def _load(self, cfg: AxisConfig) -> None:
        """Take the tick's constants from ``cfg``."""
        self._cfg = cfg
        self._kt = cfg.torque_constant_nm_per_a
        self._torque_limit = cfg.torque_limit_nm
        self._current_margin = cfg.current_limit_margin_a
        self._current_bw = cfg.current_bandwidth_rad_s
        self._ideal_current_loop = math.isinf(cfg.current_bandwidth_rad_s)
        self._counts_per_rad = cfg.encoder_cpr / _TWO_PI
        self._rad_per_count = _TWO_PI / cfg.encoder_cpr
        self._pos_gain = cfg.pos_gain_per_s
        self._vel_gain = cfg.vel_gain_nm_s_per_rad
        self._vel_int_gain = cfg.vel_integrator_gain_nm_per_rad
        self._vel_int_limit = cfg.vel_integrator_limit_nm
        self._vel_tolerance = cfg.vel_limit_tolerance
        self._pos_min = cfg.pos_min_rad
        self._pos_max = cfg.pos_max_rad
        self._torque_mode_vel_limit = cfg.enable_torque_mode_vel_limit
        self._vel_ramp_rate = cfg.vel_ramp_rate_rad_s2
        self._torque_ramp_rate = cfg.torque_ramp_rate_nm_s
        # ODrive's input filter: ki = 2 * bw, kp = 0.25 * ki**2 (critically damped).
        self._filter_ki = 2.0 * cfg.input_filter_bandwidth_rad_s
        self._filter_kp = 0.25 * self._filter_ki * self._filter_ki
        self._wd_enabled = cfg.enable_watchdog
        self._wd_limit = cfg.watchdog_timeout_s * (1.0 - _WATCHDOG_REL_TOL)
        self._vbus = cfg.bus_voltage_v
        self._absurd_torque = cfg.absurd_torque_threshold_nm
        self._inertia = cfg.inertia_nm_s2_per_rad
        traj = self._traj
        traj.vel_limit = cfg.trap_vel_limit_rad_s
        traj.accel_limit = cfg.trap_accel_limit_rad_s2
        traj.decel_limit = cfg.trap_decel_limit_rad_s2
        self._cal.configure(cfg)

    def configure(self, **changes: Any) -> None:
        """Change configuration values (AxisConfig's field names) at run time, as an
        endpoint write to ODrive's ``config`` does: all or nothing, validated as AxisConfig
        validates (AxisConfigError naming the field), effective from the next tick. The
        velocity and current limits, control and input modes given here replace the run-time
        ones too (as Set_Limits / Set_Controller_Mode would). The encoder's resolution and
        estimator bandwidth change only while the axis is not armed (the estimator restarts).
        The trajectory limits apply from the next planned move; the calibration durations
        from the next step; ``requires_calibration`` and the ``startup_*`` steps at the next
        power-on (:meth:`reset`)."""
        unknown = sorted(set(changes) - {f.name for f in dataclasses.fields(AxisConfig)})
        if unknown:
            raise AxisConfigError(unknown[0], "is no configuration value of the axis")
        new = dataclasses.replace(self._cfg, **changes)
        old = self._cfg
        encoder = (new.encoder_cpr, new.encoder_pll_bandwidth_rad_s)
        if encoder != (old.encoder_cpr, old.encoder_pll_bandwidth_rad_s):
            if self._state == _CLOSED_LOOP:
                field = (
                    "encoder_cpr"
                    if new.encoder_cpr != old.encoder_cpr
                    else "encoder_pll_bandwidth_rad_s"
                )
                raise AxisConfigError(field, "can change only while the axis is not armed")
            self._pll = PllEstimator(new.encoder_cpr, new.encoder_pll_bandwidth_rad_s)
        self._load(new)
        if "vel_limit_rad_s" in changes:
            self._vel_limit = new.vel_limit_rad_s
        if "current_limit_a" in changes:
            self._current_limit = new.current_limit_a
        self._effective_limit = min(self._torque_limit, self._kt * self._current_limit)
        if "control_mode" in changes:
            self._control_mode = int(new.control_mode)
        if "input_mode" in changes:
            self._input_mode = int(new.input_mode)
        if self._current_bw != old.current_bandwidth_rad_s:
            self._alpha_dt = -1.0  # the current loop's factor is recomputed
        self.config_version += 1

    @property
    def config(self) -> AxisConfig:
        return self._cfg

    # --- lifecycle -----------------------------------------------------------------------

    def reset(self) -> None:
        """Back to power-on: IDLE, no errors, estimates, setpoints and counters cleared."""
        cfg = self._cfg
        self._state = _IDLE
        self._errors = 0
        self._disarm_reason = 0
        self._procedure = _R_SUCCESS
        self._control_mode = int(cfg.control_mode)
        self._input_mode = int(cfg.input_mode)
        self._vel_limit = cfg.vel_limit_rad_s
        self._current_limit = cfg.current_limit_a
        self._effective_limit = cfg.effective_torque_limit_nm
        self._limit_cause = 0
        self._input_absurd = False
        self._input_pos = 0.0
        self._input_vel = 0.0
        self._input_torque = 0.0
        self._pos_sp = 0.0
        self._vel_sp = 0.0
        self._torque_sp = 0.0
        self._integrator = 0.0
        self._iq_sp = 0.0
        self._iq = 0.0
        self._wd_elapsed = 0.0
        self._rejected = 0
        self._refused_run = 0
        self._over_limit = 0
        self._absurd = 0
        self._limit_hits = 0
        self._alpha_dt = -1.0
        self._alpha = 0.0
        self._startup_pending = bool(startup_chain(cfg))
        self._pos_offset = 0.0
        self.current_limited = False
        """The last tick's current setpoint was saturated at the current limit."""
        self._pll.reset()
        self._traj.reset()
        self._cal.reset(cfg)

    # --- commands (one per decoded frame) --------------------------------------------------

    def feed_watchdog(self) -> None:
        """Reset the watchdog's count, as any valid frame addressed to the axis does."""
        self._wd_elapsed = 0.0

    def request_state(self, state: int) -> None:
        """``Set_Axis_State``. Never raises; see :mod:`firmware_model.states`."""
        outcome = transition(self._state, state)
        if outcome is Transition.REFUSE:
            self._refuse()
            self._stop(_R_INVALID_STATE)
            return
        self._accept()
        if outcome is Transition.STAY:
            return
        if self._state != _IDLE and self._state != _CLOSED_LOOP:  # a calibration: cancelled
            self._stop(_R_CANCELLED)
            if outcome is Transition.CANCEL:
                return
        if outcome is Transition.TO_CLOSED_LOOP:
            self._arm()
        elif outcome is Transition.TO_IDLE:
            self._stop(_R_SUCCESS)
        else:
            chain = (
                startup_chain(self._cfg)
                if outcome is Transition.STARTUP
                else calibration_chain(int(state))
            )
            self._enter(self._cal.start(chain))

    def set_controller_mode(self, control_mode: int, input_mode: int) -> None:
        """``Set_Controller_Mode``: unemulated modes are refused with BAD_CONFIG."""
        if control_mode not in SUPPORTED_CONTROL_MODES or input_mode not in SUPPORTED_INPUT_MODES:
            self._refuse()
            self._raise(_E_BAD_CONFIG)
            return
        self._accept()
        new_control = int(control_mode)
        new_input = int(input_mode)
        if (
            self._state == _CLOSED_LOOP
            and new_control == _POSITION
            and self._control_mode != _POSITION
        ):
            # Switching into position control while armed: hold where we are, no jump.
            pos = self._position()
            self._pos_sp = pos
            self._input_pos = pos
        if self._state == _CLOSED_LOOP and new_control != self._control_mode:
            self._integrator = 0.0
        self._control_mode = new_control
        self._input_mode = new_input

    def set_input_torque(self, torque_nm: float) -> None:
        """``Set_Input_Torque``."""
        if not _finite(torque_nm):
            self._refuse()
            return
        self._accept(feed=True)
        self._input_torque = self._torque_in(torque_nm)

    def set_input_vel(self, velocity_rad_s: float, torque_ff_nm: float) -> None:
        """``Set_Input_Vel``: velocity setpoint and torque feed-forward."""
        if not (_finite(velocity_rad_s) and _finite(torque_ff_nm)):
            self._refuse()
            return
        self._accept(feed=True)
        self._input_vel = velocity_rad_s
        self._input_torque = self._torque_in(torque_ff_nm)

    def set_input_pos(
        self, position_rad: float, velocity_ff_rad_s: float, torque_ff_nm: float
    ) -> None:
        """``Set_Input_Pos``: position setpoint with velocity and torque feed-forward."""
        if not (_finite(position_rad) and _finite(velocity_ff_rad_s) and _finite(torque_ff_nm)):
            self._refuse()
            return
        self._accept(feed=True)
        self._input_pos = position_rad
        self._input_vel = velocity_ff_rad_s
        self._input_torque = self._torque_in(torque_ff_nm)
        self._traj.pending = True  # TRAP_TRAJ plans a move to it at the next tick

    def set_absolute_position(self, position_rad: float) -> None:
        """``Set_Absolute_Position``: re-reference the position estimate so that the current
        position reads ``position_rad`` (ODrive 0.6.9+: a write to ``axis.pos_estimate``).
        The position setpoint, input and any planned move shift with it, so nothing moves;
        the envelope ``pos_min_rad..pos_max_rad`` applies to the re-referenced position."""
        if not (_finite(position_rad) and self._pll.initialized):
            self._refuse()
            return
        self._accept()
        raw = self._pll.pos_counts * self._rad_per_count
        offset = position_rad - raw
        delta = offset - self._pos_offset
        self._pos_offset = offset
        self._pos_sp += delta
        self._input_pos += delta
        self._traj.shift(delta)

    def set_limits(self, velocity_limit_rad_s: float, current_limit_a: float) -> None:
        """``Set_Limits``: the controller's velocity limit and the motor current limit."""
        if not (
            velocity_limit_rad_s >= 0.0  # False for NaN; +inf allowed (disables the limit)
            and _finite(current_limit_a)
            and current_limit_a >= 0.0
        ):
            self._refuse()
            return
        self._accept()
        self._vel_limit = velocity_limit_rad_s
        # The configured current limit is the hardware's (ODrive's max_allowed_current): a
        # host may lower the limit at run time, never raise it past that.
        self._current_limit = min(current_limit_a, self._cfg.current_limit_a)
        # The torque the axis can give follows (ODrive's max_available_torque): commands
        # beyond it count as over the limit. The absurd threshold stays the configured one.
        self._effective_limit = min(self._torque_limit, self._kt * self._current_limit)

    def estop(self) -> None:
        """``Estop``: raise ESTOP_REQUESTED (latched until ``clear_errors``), disarming."""
        self._raise(_E_ESTOP)

    def clear_errors(self) -> None:
        """``Clear_Errors``: clear the active errors (the estop latch too) and disarm_reason.

        It does not re-arm: recovery is ``clear_errors`` then ``request_state(CLOSED_LOOP)``.
        """
        self._errors = 0
        self._disarm_reason = 0
        self._accept()

    # --- the tick ----------------------------------------------------------------------------

    def step(self, inputs: SensorInputs, dt: float) -> AxisOutputs:
        """One firmware tick of length ``dt`` seconds. Never raises on any input value."""
        torque = self.tick(inputs.shaft_angle_rad, inputs.encoder_noise_counts, dt)
        if not self.armed:
            return _IDLE_OUTPUTS
        return AxisOutputs(torque, True, self.current_limited)

    def tick(self, shaft_angle_rad: float, encoder_noise_counts: float, dt: float) -> float:
        """``step`` without the value objects, the emulator's per-substep hot path.

        Returns the motor torque; right after it, ``armed`` says whether the tick drove the
        motor (any fault raised in it has disarmed the axis) and ``current_limited`` whether
        its current setpoint was saturated.
        """
        self.current_limited = False
        if not (0.0 < dt < math.inf):
            dt = 0.0
        pll = self._pll

        # 1. encoder + estimator
        x = shaft_angle_rad * self._counts_per_rad + encoder_noise_counts
        if x - x == 0.0:  # finite
            if dt * pll.kp < 1.0:
                pll.update(math.floor(x), dt)
            else:  # ODrive's ERROR_UNSTABLE_GAIN: the loop rate is too slow for this bandwidth
                pll.reset()
                pll.update(math.floor(x), 0.0)
                self._raise(_E_BAD_CONFIG)
        else:  # encoder failure: hold the estimate
            self._raise(_E_MISSING_ESTIMATE)

        if self._startup_pending and pll.initialized:
            self._startup_pending = False
            self._enter(self._cal.start(startup_chain(self._cfg)))

        if self._state != _CLOSED_LOOP:
            if self._state != _IDLE and self._cal.advance(self._state, dt):  # a step ended
                self._enter(self._cal.next_state())
            return 0.0

        # 2. supervision
        if self._wd_enabled:
            elapsed = self._wd_elapsed + dt
            self._wd_elapsed = elapsed
            if elapsed >= self._wd_limit:
                self._raise(_E_WATCHDOG)
                return 0.0

        # 3. controller (ODrive Controller::update, in SI units)
        pos_est = pll.pos_counts * self._rad_per_count
        if self._pos_offset != 0.0:
            pos_est += self._pos_offset
        vel_est = pll.vel_counts * self._rad_per_count
        control_mode = self._control_mode
        input_mode = self._input_mode
        if input_mode == _PASSTHROUGH:
            self._pos_sp = self._input_pos
            self._vel_sp = self._input_vel
            self._torque_sp = self._input_torque
        elif input_mode == _TORQUE_RAMP:
            if dt > 0.0:
                max_step = dt * self._torque_ramp_rate
                step = self._input_torque - self._torque_sp
                if step > max_step:
                    step = max_step
                elif step < -max_step:
                    step = -max_step
                self._torque_sp += step
        elif input_mode == _VEL_RAMP:
            torque_sp = 0.0
            if dt > 0.0:
                max_step = dt * self._vel_ramp_rate
                step = self._input_vel - self._vel_sp
                if step > max_step:
                    step = max_step
                elif step < -max_step:
                    step = -max_step
                self._vel_sp += step
                if self._inertia != 0.0:  # ODrive: (step / dt) * inertia
                    torque_sp = step / dt * self._inertia
            self._torque_sp = torque_sp
        elif input_mode == _POS_FILTER:
            accel = self._filter_kp * (self._input_pos - self._pos_sp) + self._filter_ki * (
                self._input_vel - self._vel_sp
            )
            self._torque_sp = accel * self._inertia if self._inertia != 0.0 else 0.0
            self._vel_sp += dt * accel
            self._pos_sp += dt * self._vel_sp
        elif input_mode == _TRAP_TRAJ:
            traj = self._traj
            if traj.pending:
                traj.plan(self._input_pos, self._pos_sp, self._vel_sp)
            if not traj.done:
                self._pos_sp, self._vel_sp, accel = traj.step(dt)
                self._torque_sp = accel * self._inertia if self._inertia != 0.0 else 0.0
        # INACTIVE: setpoints hold

        vel_limit = self._vel_limit
        vel_des = self._vel_sp
        if control_mode == _POSITION:
            vel_des += self._pos_gain * (self._pos_sp - pos_est)
        if vel_des > vel_limit:
            vel_des = vel_limit
        elif vel_des < -vel_limit:
            vel_des = -vel_limit

        if abs(vel_est) > self._vel_tolerance * vel_limit:
            self._raise(_E_VELOCITY_LIMIT)
            return 0.0
        if not self._pos_min <= pos_est <= self._pos_max:
            self._raise(_E_POSITION_LIMIT)
            return 0.0

        torque = self._torque_sp
        v_err = 0.0
        cause = 0
        if control_mode >= _VELOCITY:
            v_err = vel_des - vel_est
            if self._vel_gain != 0.0:
                torque += self._vel_gain * v_err
            torque += self._integrator
        elif self._torque_mode_vel_limit and vel_limit < math.inf:
            hi = (vel_limit - vel_est) * self._vel_gain
            lo = (-vel_limit - vel_est) * self._vel_gain
            if torque > hi:
                torque = hi
                cause = LIMITED_BY_VEL_LIMITER
            elif torque < lo:
                torque = lo
                cause = LIMITED_BY_VEL_LIMITER

        limited = False
        torque_limit = self._torque_limit
        if torque > torque_limit:
            torque = torque_limit
            limited = True
            cause = LIMITED_BY_TORQUE_LIMIT
        elif torque < -torque_limit:
            torque = -torque_limit
            limited = True
            cause = LIMITED_BY_TORQUE_LIMIT

        current_limit = self._current_limit
        iq_sp = torque / self._kt
        current_limited = False
        if iq_sp > current_limit:
            iq_sp = current_limit
            current_limited = True
        elif iq_sp < -current_limit:
            iq_sp = -current_limit
            current_limited = True
        elif iq_sp != iq_sp:  # NaN (0 * inf inside a loop): command nothing
            iq_sp = 0.0
            current_limited = True
        if current_limited:
            self._limit_hits += 1
            limited = True
            cause = LIMITED_BY_CURRENT_LIMIT
        self._limit_cause = cause

        if control_mode < _VELOCITY:
            self._integrator = 0.0
        else:
            if limited:
                integrator = self._integrator * _INTEGRATOR_DECAY_WHEN_LIMITED
            else:
                integrator = self._integrator + self._vel_int_gain * dt * v_err
                if integrator - integrator != 0.0:  # not finite
                    integrator = 0.0
            # ODrive: clamp to +-vel_integrator_limit after every update (inf: no clamp)
            integrator_limit = self._vel_int_limit
            if integrator > integrator_limit:
                integrator = integrator_limit
            elif integrator < -integrator_limit:
                integrator = -integrator_limit
            self._integrator = integrator

        # current loop: first-order lag, exact discretisation
        self._iq_sp = iq_sp
        if self._ideal_current_loop:
            iq = iq_sp
        else:
            if dt != self._alpha_dt:
                self._alpha = -math.expm1(-self._current_bw * dt)
                self._alpha_dt = dt
            iq = self._iq + self._alpha * (iq_sp - self._iq)
        self._iq = iq
        if abs(iq) > current_limit + self._current_margin:
            self._raise(_E_CURRENT_LIMIT)
            return 0.0

        self.current_limited = current_limited
        return self._kt * iq

    # --- status --------------------------------------------------------------------------

    def estimates(self) -> tuple[float, float]:
        """(position, velocity) estimates in rad and rad/s: ``status``'s two, without the
        snapshot (the emulator's per-cycle encoder frames)."""
        return self._position(), self._pll.vel_counts * self._rad_per_count

    def _position(self) -> float:
        """The position estimate (rad), in the frame :meth:`set_absolute_position` set."""
        pos = self._pll.pos_counts * self._rad_per_count
        if self._pos_offset != 0.0:
            pos += self._pos_offset
        return pos

    @property
    def status(self) -> AxisStatus:
        """A frozen snapshot of everything a heartbeat or ``Get_*`` reply reports."""
        armed = self._state == _CLOSED_LOOP
        vel_est = self._pll.vel_counts * self._rad_per_count
        iq = self._iq if armed else 0.0
        torque_estimate = self._kt * iq
        bus_current = torque_estimate * vel_est / self._vbus
        return AxisStatus(
            axis_state=AxisState(self._state),
            active_errors=AxisError(self._errors),
            disarm_reason=AxisError(self._disarm_reason),
            procedure_result=ProcedureResult(self._procedure),
            trajectory_done=self._traj.done,
            pos_estimate_rad=self._position(),
            vel_estimate_rad_s=vel_est,
            iq_setpoint_a=self._iq_sp if armed else 0.0,
            iq_measured_a=iq,
            torque_target_nm=self._kt * self._iq_sp if armed else 0.0,
            torque_estimate_nm=torque_estimate,
            bus_voltage_v=self._vbus,
            bus_current_a=bus_current,
            control_mode=ControlMode(self._control_mode),
            input_mode=InputMode(self._input_mode),
            rejected_commands=self._rejected,
            current_limit_hits=self._limit_hits,
            vel_limit_rad_s=self._vel_limit,
            current_limit_a=self._current_limit,
            over_limit_commands=self._over_limit,
            absurd_commands=self._absurd,
            refused_since_accepted=self._refused_run,
            electrical_power_w=self._vbus * bus_current,
            mechanical_power_w=torque_estimate * vel_est,
        )

    def torque_limit_cause(self) -> int:
        """What limited the torque of the last tick: 0 nothing (or not armed),
        :data:`LIMITED_BY_VEL_LIMITER`, :data:`LIMITED_BY_TORQUE_LIMIT` or
        :data:`LIMITED_BY_CURRENT_LIMIT`.

        Limited means a clamp changed the controller's torque: the tick records the last
        clamp that did (the current clamp acts last, then the torque clamp, then the
        torque-mode velocity limiter), so a demand at or inside a limit, a zero demand
        against a zero limit, and a disarmed axis are not limited. The compiled substeps
        hand the same record back (``_fast_import``). An absurd torque command, clamped to
        the effective limit on receipt, is limited whenever the tick applies it as stored:
        by the limit that made the effective one.
        """
        if self._state != _CLOSED_LOOP:
            return 0
        cause = self._limit_cause
        if cause == 0 and self._input_absurd and self._iq_sp == self._input_torque / self._kt:
            if self._torque_limit <= self._kt * self._current_limit:
                return LIMITED_BY_TORQUE_LIMIT
            return LIMITED_BY_CURRENT_LIMIT
        return cause

    @property
    def armed(self) -> bool:
        """True in CLOSED_LOOP_CONTROL (PWM on)."""
        return self._state == _CLOSED_LOOP

    # --- the emulator's compiled substeps (drive_emulator.fast_substeps) -------------------

    def _fast_export(self) -> tuple[float, ...] | None:
        """The state :meth:`tick` reads and writes, as floats for the compiled substep kernel
        (``drive_emulator.fast_substeps``, which names the columns), or None where that
        kernel does not run this axis's tick (a start-up sequence is pending, the estimator
        has no first count yet, or a calibration runs: branches the kernel leaves to Python).

        Order: PLL position and velocity (counts), position, velocity and torque setpoints,
        integrator, Iq setpoint, Iq, watchdog count, current-loop alpha and the dt it is
        for, current-limit hits, the trajectory (``trajectory.TRAJECTORY_FIELDS``); then what
        the tick only reads: input position, velocity and torque, velocity and current
        limits, control and input mode, armed (1.0/0.0), the position offset.
        """
        pll = self._pll
        if self._startup_pending or not pll.initialized:
            return None
        if self._state != _IDLE and self._state != _CLOSED_LOOP:
            return None
        return (
            pll.pos_counts,
            pll.vel_counts,
            self._pos_sp,
            self._vel_sp,
            self._torque_sp,
            self._integrator,
            self._iq_sp,
            self._iq,
            self._wd_elapsed,
            self._alpha,
            self._alpha_dt,
            float(self._limit_hits),
            *self._traj.export(),
            self._input_pos,
            self._input_vel,
            self._input_torque,
            self._vel_limit,
            self._current_limit,
            float(self._control_mode),
            float(self._input_mode),
            1.0 if self._state == _CLOSED_LOOP else 0.0,
            self._pos_offset,
        )

    def _fast_import(self, row: list[float], limit_cause: float) -> None:
        """Take back the first 26 values of a :meth:`_fast_export` row (the ones the tick
        writes) and the last tick's :meth:`torque_limit_cause` (as a float; its current
        limit is ``current_limited``), after the compiled kernel ran ticks of this axis."""
        pll = self._pll
        (
            pll.pos_counts,
            pll.vel_counts,
            self._pos_sp,
            self._vel_sp,
            self._torque_sp,
            self._integrator,
            self._iq_sp,
            self._iq,
            self._wd_elapsed,
            self._alpha,
            self._alpha_dt,
            hits,
        ) = row[:12]
        self._traj.load(row[12:26])
        self._limit_hits = int(hits)
        self._limit_cause = int(limit_cause)
        self.current_limited = limit_cause == LIMITED_BY_CURRENT_LIMIT

    def _fast_constants(self) -> tuple[float, ...]:
        """What the tick reads that never changes after construction, as floats (order: as
        ``drive_emulator.fast_substeps`` names them)."""
        return (
            self._counts_per_rad,
            self._rad_per_count,
            self._pll.kp,
            self._pll.ki,
            self._pos_gain,
            self._vel_gain,
            self._vel_int_gain,
            self._vel_tolerance,
            self._pos_min,
            self._pos_max,
            1.0 if self._torque_mode_vel_limit else 0.0,
            self._vel_ramp_rate,
            self._torque_ramp_rate,
            self._filter_kp,
            self._filter_ki,
            1.0 if self._wd_enabled else 0.0,
            self._wd_limit,
            self._torque_limit,
            self._kt,
            self._current_margin,
            1.0 if self._ideal_current_loop else 0.0,
            self._current_bw,
            self._inertia,
            self._traj.vel_limit,
            self._traj.accel_limit,
            self._traj.decel_limit,
            self._vel_int_limit,
        )

    # --- internals ---------------------------------------------------------------------------

    def _refuse(self) -> None:
        self._rejected += 1
        self._refused_run += 1

    def _accept(self, feed: bool = False) -> None:
        """An accepted command: it ends a run of refusals; a setpoint (``feed``) also feeds
        the watchdog."""
        if feed:
            self._wd_elapsed = 0.0
        self._refused_run = 0

    def _torque_in(self, torque_nm: float) -> float:
        """A finite torque command as stored: counted if beyond the limit, clamped on
        receipt if beyond the absurd threshold."""
        magnitude = abs(torque_nm)
        self._input_absurd = False
        if magnitude <= self._effective_limit:
            return torque_nm
        self._over_limit += 1
        if magnitude <= self._absurd_torque:
            return torque_nm
        self._absurd += 1
        self._input_absurd = True
        return math.copysign(self._effective_limit, torque_nm)

    def _raise(self, bits: int) -> None:
        """Latch error bits; an armed axis disarms at once with them as the reason, a
        calibration ends (:func:`firmware_model.calibration.failure` says how)."""
        self._errors |= bits
        state = self._state
        if state == _CLOSED_LOOP:
            self._disarm_reason = self._errors
            self._disarm()
            self._procedure = _R_DISARMED
        elif state != _IDLE:
            extra, result = failure(state, bits)
            self._errors |= extra
            self._disarm_reason = self._errors
            self._stop(result)

    def _stop(self, result: int) -> None:
        """To IDLE with ``procedure_result = result``: disarm, or drop a calibration chain."""
        if self._state == _CLOSED_LOOP:
            self._disarm()
        self._cal.cancel()
        self._state = _IDLE
        self._procedure = result

    def _enter(self, state: int) -> None:
        """Enter the next state of a chain (IDLE at its end: SUCCESS), as ODrive's task chain
        does; a calibration step that cannot start ends the chain (see ``states.CALIBRATE``)."""
        if state == _IDLE:
            self._stop(_R_SUCCESS)
            return
        if state == _CLOSED_LOOP:
            if self._state != _CLOSED_LOOP:
                self._state = _IDLE  # the chain's last calibration step is over
            self._arm()
            return
        if self._state == _CLOSED_LOOP:
            self._disarm()
        if state != int(AxisState.MOTOR_CALIBRATION) and not self._pll.initialized:
            self._errors |= _E_MISSING_ESTIMATE
        if self._errors:
            self._disarm_reason = self._errors
            self._stop(_R_DISARMED)
        elif not self._cal.can_run(state):
            self._stop(_R_NOT_CALIBRATED)
        else:
            self._state = state
            self._procedure = _R_BUSY

    def _disarm(self) -> None:
        self._state = _IDLE
        self._iq = 0.0
        self._iq_sp = 0.0
        self._integrator = 0.0
        # Commands given before the disarm die with it: re-armed after a fault, an axis must
        # not fire a torque or speed the host sent before the fault (a stale command). The
        # host commands afresh after arming (position targets restart at the estimate anyway).
        self._input_torque = 0.0
        self._input_vel = 0.0
        self._torque_sp = 0.0
        self._limit_cause = 0
        self._input_absurd = False

    def _arm(self) -> None:
        """Enter CLOSED_LOOP_CONTROL if no error forbids it (ODrive start_closed_loop_control)."""
        if self._state == _CLOSED_LOOP:
            return
        if not self._pll.initialized:
            self._errors |= _E_MISSING_ESTIMATE
        if self._errors:
            self._disarm_reason = self._errors
            self._procedure = _R_DISARMED
            return
        if not self._cal.ready:
            self._procedure = _R_NOT_CALIBRATED
            return
        self._state = _CLOSED_LOOP
        self._procedure = _R_BUSY
        self._wd_elapsed = 0.0
        self._integrator = 0.0
        self._vel_sp = 0.0
        self._torque_sp = 0.0
        self._iq = 0.0
        self._iq_sp = 0.0
        self._limit_cause = 0
        self._traj.pending = True  # ODrive: input_pos_updated() on arming
        pos = self._position()
        if self._control_mode == _POSITION or self._input_mode in (_POS_FILTER, _TRAP_TRAJ):
            self._pos_sp = pos
            if self._control_mode == _POSITION:
                self._input_pos = pos
