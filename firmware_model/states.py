"""The axis state machine, as one table.

The model emulates two states a host drives: ``IDLE`` (PWM off, torque exactly zero) and
``CLOSED_LOOP_CONTROL``. Every ``(current state, requested state)`` pair maps to one
:class:`Transition`; :func:`transition` answers for any requested integer, so a garbage
``Set_Axis_State`` value is a refusal, never an exception.
"""

from __future__ import annotations

from enum import Enum

from .enums import AxisState

__all__ = ["Transition", "EMULATED_STATES", "TRANSITIONS", "transition"]


class Transition(Enum):
    """What a state request does.

    How each outcome behaves (carried out by :class:`firmware_model.axis.Axis`):

    ``STAY``
        Nothing changes. ``UNDEFINED`` (0) is ODrive's "no request pending" marker, and a request
        for the state the axis is already in restarts nothing.
    ``TO_IDLE``
        Always succeeds: disarm (torque zero), state ``IDLE``, ``procedure_result = SUCCESS``.
    ``TO_CLOSED_LOOP``
        Arm, if nothing forbids it. With an active error (or no encoder estimate yet, which raises
        ``MISSING_ESTIMATE``) the axis stays ``IDLE`` with ``procedure_result = DISARMED`` and
        ``disarm_reason`` = the blocking errors. On success ``procedure_result = BUSY`` (firmware
        0.6.11 and later report a running closed loop as BUSY; ros_odrive PR #37), the watchdog is
        fed (ODrive ``axis.cpp``: ``watchdog_feed()`` before ``run_closed_loop_control_loop()``),
        the velocity integrator is zeroed and, in position control, the position setpoint is set
        to the estimate "to avoid any transient on startup" (``start_closed_loop_control()``).
    ``STARTUP``
        ODrive runs the enabled ``startup_*`` steps, then idles. Our drive is pre-calibrated, so
        the only step that exists is ``startup_closed_loop``: ``TO_CLOSED_LOOP`` if it is set,
        else ``TO_IDLE``.
    ``REFUSE``
        A state the model does not emulate (every calibration, homing, lock-in spin, sensorless,
        anticogging) or not an ``AxisState`` value at all. ODrive answers such a request by
        dropping to idle (``axis.cpp``: ``invalid_state_label`` -> ``current_state_ = IDLE``); 0.6
        reports it as ``procedure_result = INVALID_STATE`` (0.6 has no INVALID_STATE error bit).
        So: disarm if armed, state ``IDLE``, ``procedure_result = INVALID_STATE``, no error bit,
        and the request counts as a rejected command.
    """

    STAY = "stay"
    TO_IDLE = "to_idle"
    TO_CLOSED_LOOP = "to_closed_loop"
    STARTUP = "startup"
    REFUSE = "refuse"


EMULATED_STATES: frozenset[AxisState] = frozenset({AxisState.IDLE, AxisState.CLOSED_LOOP_CONTROL})
"""The only states an emulated axis is ever in."""

_I = AxisState.IDLE
_C = AxisState.CLOSED_LOOP_CONTROL
_S = Transition.STAY
_R = Transition.REFUSE

TRANSITIONS: dict[tuple[AxisState, AxisState], Transition] = {
    # from IDLE
    (_I, AxisState.UNDEFINED): _S,
    (_I, AxisState.IDLE): Transition.TO_IDLE,
    (_I, AxisState.STARTUP_SEQUENCE): Transition.STARTUP,
    (_I, AxisState.FULL_CALIBRATION_SEQUENCE): _R,
    (_I, AxisState.MOTOR_CALIBRATION): _R,
    (_I, AxisState.SENSORLESS_CONTROL): _R,
    (_I, AxisState.ENCODER_INDEX_SEARCH): _R,
    (_I, AxisState.ENCODER_OFFSET_CALIBRATION): _R,
    (_I, AxisState.CLOSED_LOOP_CONTROL): Transition.TO_CLOSED_LOOP,
    (_I, AxisState.LOCKIN_SPIN): _R,
    (_I, AxisState.ENCODER_DIR_FIND): _R,
    (_I, AxisState.HOMING): _R,
    (_I, AxisState.ENCODER_HALL_POLARITY_CALIBRATION): _R,
    (_I, AxisState.ENCODER_HALL_PHASE_CALIBRATION): _R,
    (_I, AxisState.ANTICOGGING_CALIBRATION): _R,
    # from CLOSED_LOOP_CONTROL
    (_C, AxisState.UNDEFINED): _S,
    (_C, AxisState.IDLE): Transition.TO_IDLE,
    (_C, AxisState.STARTUP_SEQUENCE): Transition.STARTUP,
    (_C, AxisState.FULL_CALIBRATION_SEQUENCE): _R,
    (_C, AxisState.MOTOR_CALIBRATION): _R,
    (_C, AxisState.SENSORLESS_CONTROL): _R,
    (_C, AxisState.ENCODER_INDEX_SEARCH): _R,
    (_C, AxisState.ENCODER_OFFSET_CALIBRATION): _R,
    (_C, AxisState.CLOSED_LOOP_CONTROL): _S,
    (_C, AxisState.LOCKIN_SPIN): _R,
    (_C, AxisState.ENCODER_DIR_FIND): _R,
    (_C, AxisState.HOMING): _R,
    (_C, AxisState.ENCODER_HALL_POLARITY_CALIBRATION): _R,
    (_C, AxisState.ENCODER_HALL_PHASE_CALIBRATION): _R,
    (_C, AxisState.ANTICOGGING_CALIBRATION): _R,
}

_BY_VALUE: dict[tuple[int, int], Transition] = {
    (int(cur), int(req)): outcome for (cur, req), outcome in TRANSITIONS.items()
}


def transition(current: int, requested: int) -> Transition:
    """The outcome of requesting ``requested`` while in ``current``; unknown pairs refuse."""
    return _BY_VALUE.get((current, requested), Transition.REFUSE)
