"""One axis's configuration: a frozen value object, SI units in every name.

Validation happens here, at construction (never mid-loop): a config that cannot run raises
:class:`AxisConfigError` (a ``ValueError`` that names the field, so a loader can point at it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .enums import ControlMode, InputMode

__all__ = ["AxisConfig", "AxisConfigError", "ABSURD_TORQUE_FALLBACK_NM"]

_TURN = 2.0 * math.pi

ABSURD_TORQUE_FALLBACK_NM = 1.0e4
"""Absurd-command threshold used when ten times the effective torque limit is not finite."""


class AxisConfigError(ValueError):
    """An AxisConfig field holds a value the firmware cannot run with: ``"<field> <reason>"``."""

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"{field} {reason}")
        self.field = field
        self.reason = reason


@dataclass(frozen=True, slots=True)
class AxisConfig:
    """Everything that is fixed about one axis until the next power-on.

    The defaults are ODrive's own defaults converted to SI (ODrive configures in turns; one turn is
    2*pi rad), except where noted. Sources: ODrive ``controller.hpp`` ``Config_t`` defaults
    (``pos_gain = 20 (turn/s)/turn``, ``vel_gain = 1/6 Nm/(turn/s)``, ``vel_integrator_gain =
    1/3 Nm/turn``, ``vel_limit = 2 turn/s``, ``vel_limit_tolerance = 1.2``, ``vel_ramp_rate =
    1 (turn/s)/s``, ``torque_ramp_rate = 0.01 Nm/s``, ``input_filter_bandwidth = 2 /s``,
    ``control_mode = POSITION_CONTROL``, ``input_mode = PASSTHROUGH``, ``inertia = 0
    Nm/(turn/s^2)``), ``trapTraj.hpp`` (``vel_limit = 2 turn/s``, ``accel_limit = decel_limit =
    0.5 turn/s^2``), ``axis.hpp`` (every ``startup_*`` step off), ``encoder.hpp``
    (``bandwidth = 1000 rad/s``), ``motor.hpp`` (``current_lim = 10 A``, ``current_lim_margin =
    8 A``, ``torque_lim = inf``, ``current_control_bandwidth = 1000 rad/s``), and the manual's
    ``torque_constant = 8.27 / KV``.

    Our own choices, documented here because a real drive has no such default:

    * ``torque_constant_nm_per_a = 8.27 / 100``: a KV 100 motor. Scenarios set the real value.
    * ``encoder_cpr = 65536``: a 16-bit absolute encoder (no index search, no offset calibration:
      the model is a pre-calibrated drive with an absolute encoder).
    * ``watchdog_timeout_s = 0.1`` (ODrive ships 0 with the watchdog disabled; a positive default
      lets ``AxisConfig(enable_watchdog=True)`` mean something).
    * ``bus_voltage_v = 48``: the DC bus is ideal (no sag, no regen rise).
    * ``requires_calibration = False``: the drive is pre-calibrated (ODrive's
      ``motor.config.pre_calibrated`` and an absolute encoder's saved offset), so closed loop is
      allowed at power-on. With True, closed loop needs a motor calibration and an encoder
      offset calibration first (:mod:`firmware_model.calibration`).
    * ``motor_calibration_duration_s = 4.25`` and ``encoder_offset_calibration_duration_s = 9.0``:
      the simulated length of each procedure. ODrive 0.6 publishes no figure; these are the
      public 0.5 firmware's: ``Motor::measure_phase_resistance`` runs 3000 ticks of 1 ms and
      ``measure_phase_inductance`` 1250, and ``Encoder::run_offset_calibration`` holds the lock-in
      for 1 s then scans ``calib_scan_distance = 16*pi`` electrical rad at ``calib_scan_omega =
      4*pi`` rad/s forward and back (4 s each).
    * ``absurd_torque_nm = None`` means "derive it": ten times the configured effective torque
      limit ``min(torque_limit_nm, Kt * current_limit_a)``, or 1e4 N*m if that is not a positive
      finite number. A torque command (or torque feed-forward) whose magnitude exceeds it is
      counted as absurd and clamped to the effective limit on receipt (ODrive clamps every
      torque to its limit; see :class:`firmware_model.axis.Axis`).
    """

    # motor and current loop
    torque_constant_nm_per_a: float = 8.27 / 100.0
    current_limit_a: float = 10.0
    current_limit_margin_a: float = 8.0
    torque_limit_nm: float = math.inf
    current_bandwidth_rad_s: float = 1000.0
    # encoder and estimator
    encoder_cpr: int = 65536
    encoder_pll_bandwidth_rad_s: float = 1000.0
    # controller
    control_mode: int = ControlMode.POSITION_CONTROL
    input_mode: int = InputMode.PASSTHROUGH
    pos_gain_per_s: float = 20.0
    vel_gain_nm_s_per_rad: float = (1.0 / 6.0) / _TURN
    vel_integrator_gain_nm_per_rad: float = (1.0 / 3.0) / _TURN
    vel_integrator_limit_nm: float = math.inf
    """ODrive ``controller.config.vel_integrator_limit`` (Nm, default inf): after each update
    the velocity integrator's torque is clamped to +-this (anti-windup; public 0.5 firmware
    ``controller.cpp``, ODrive PR #626). Infinite: no clamp."""
    vel_limit_rad_s: float = 2.0 * _TURN
    vel_limit_tolerance: float = 1.2
    enable_torque_mode_vel_limit: bool = True
    vel_ramp_rate_rad_s2: float = 1.0 * _TURN
    torque_ramp_rate_nm_s: float = 0.01
    input_filter_bandwidth_rad_s: float = 2.0
    # supervision
    enable_watchdog: bool = False
    watchdog_timeout_s: float = 0.1
    bus_voltage_v: float = 48.0
    absurd_torque_nm: float | None = None
    startup_closed_loop: bool = False
    pos_min_rad: float = -math.inf
    pos_max_rad: float = math.inf
    """Position envelope of the motor shaft (the estimate): leaving it while armed raises
    POSITION_LIMIT_VIOLATION and disarms (a fault, not a clamp). Infinite: no envelope."""
    # trajectory planner (input mode TRAP_TRAJ: ODrive trap_traj.config) and feed-forward
    trap_vel_limit_rad_s: float = 2.0 * _TURN
    trap_accel_limit_rad_s2: float = 0.5 * _TURN
    trap_decel_limit_rad_s2: float = 0.5 * _TURN
    inertia_nm_s2_per_rad: float = 0.0
    """ODrive ``controller.config.inertia`` (there in Nm/(turn/s^2): divide by 2*pi): the
    VEL_RAMP, POS_FILTER and TRAP_TRAJ modes feed ``setpoint acceleration * inertia`` forward
    as torque. 0: no feed-forward (ODrive's default)."""
    # calibration (firmware_model.calibration); read at power-on (Axis.reset)
    requires_calibration: bool = False
    motor_calibration_duration_s: float = 4.25
    encoder_offset_calibration_duration_s: float = 9.0
    startup_motor_calibration: bool = False
    startup_encoder_offset_calibration: bool = False

    def __post_init__(self) -> None:
        def positive_finite(name: str) -> None:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise AxisConfigError(name, f"must be positive and finite, got {value!r}")

        def non_negative(name: str, allow_inf: bool) -> None:
            value = getattr(self, name)
            if math.isnan(value) or value < 0.0 or (math.isinf(value) and not allow_inf):
                raise AxisConfigError(name, f"must be >= 0, got {value!r}")

        if (
            math.isnan(self.pos_min_rad)
            or math.isnan(self.pos_max_rad)
            or not (self.pos_min_rad < self.pos_max_rad)
        ):
            raise AxisConfigError(
                "pos_min_rad",
                f"must be below pos_max_rad, got [{self.pos_min_rad}, {self.pos_max_rad}]",
            )
        positive_finite("torque_constant_nm_per_a")
        positive_finite("current_limit_a")
        positive_finite("bus_voltage_v")
        positive_finite("encoder_pll_bandwidth_rad_s")
        bandwidth = self.current_bandwidth_rad_s
        if not bandwidth > 0.0:  # +inf allowed: an ideal current loop
            raise AxisConfigError(
                "current_bandwidth_rad_s", f"must be > 0 (inf: ideal), got {bandwidth!r}"
            )
        non_negative("current_limit_margin_a", allow_inf=True)
        non_negative("torque_limit_nm", allow_inf=True)
        non_negative("pos_gain_per_s", allow_inf=False)
        non_negative("vel_gain_nm_s_per_rad", allow_inf=False)
        non_negative("vel_integrator_gain_nm_per_rad", allow_inf=False)
        non_negative("vel_integrator_limit_nm", allow_inf=True)
        non_negative("vel_limit_rad_s", allow_inf=True)
        non_negative("vel_limit_tolerance", allow_inf=True)
        non_negative("vel_ramp_rate_rad_s2", allow_inf=True)
        non_negative("torque_ramp_rate_nm_s", allow_inf=True)
        non_negative("input_filter_bandwidth_rad_s", allow_inf=False)
        positive_finite("trap_vel_limit_rad_s")
        positive_finite("trap_accel_limit_rad_s2")
        positive_finite("trap_decel_limit_rad_s2")
        non_negative("inertia_nm_s2_per_rad", allow_inf=False)
        non_negative("motor_calibration_duration_s", allow_inf=False)
        non_negative("encoder_offset_calibration_duration_s", allow_inf=False)
        if isinstance(self.encoder_cpr, bool) or not isinstance(self.encoder_cpr, int):
            raise AxisConfigError("encoder_cpr", f"must be an integer, got {self.encoder_cpr!r}")
        if self.encoder_cpr < 1:
            raise AxisConfigError("encoder_cpr", f"must be >= 1, got {self.encoder_cpr!r}")
        if self.enable_watchdog:
            positive_finite("watchdog_timeout_s")
        if self.absurd_torque_nm is not None and not (
            self.absurd_torque_nm > 0.0 and not math.isnan(self.absurd_torque_nm)
        ):
            raise AxisConfigError(
                "absurd_torque_nm", f"must be > 0 or None, got {self.absurd_torque_nm!r}"
            )
        if self.control_mode not in _SUPPORTED_CONTROL_MODES:
            raise AxisConfigError("control_mode", f"{self.control_mode!r} is not emulated")
        if self.input_mode not in _SUPPORTED_INPUT_MODES:
            raise AxisConfigError("input_mode", f"{self.input_mode!r} is not emulated")

    @property
    def effective_torque_limit_nm(self) -> float:
        """``min(torque_limit_nm, Kt * current_limit_a)``: ODrive's ``max_available_torque``."""
        return min(self.torque_limit_nm, self.torque_constant_nm_per_a * self.current_limit_a)

    @property
    def absurd_torque_threshold_nm(self) -> float:
        """The torque magnitude above which a command is refused (see the module docstring)."""
        if self.absurd_torque_nm is not None:
            return self.absurd_torque_nm
        derived = 10.0 * self.effective_torque_limit_nm
        if math.isfinite(derived) and derived > 0.0:
            return derived
        return ABSURD_TORQUE_FALLBACK_NM


_SUPPORTED_CONTROL_MODES = frozenset(
    {ControlMode.TORQUE_CONTROL, ControlMode.VELOCITY_CONTROL, ControlMode.POSITION_CONTROL}
)
_SUPPORTED_INPUT_MODES = frozenset(
    {
        InputMode.INACTIVE,
        InputMode.PASSTHROUGH,
        InputMode.VEL_RAMP,
        InputMode.POS_FILTER,
        InputMode.TRAP_TRAJ,
        InputMode.TORQUE_RAMP,
    }
)
SUPPORTED_CONTROL_MODES = _SUPPORTED_CONTROL_MODES
SUPPORTED_INPUT_MODES = _SUPPORTED_INPUT_MODES
