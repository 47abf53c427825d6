"""The arming check of a run on real drives: does the arm move as the host's model says?

A host whose joint mapping (host.toml's ``gear_ratio``, ``direction``, ``zero_offset_rad``)
or arm model is wrong still reads plausible joint angles and commands plausible torques
while the real arm goes elsewhere. So after arming, for ``HOLD_S``, the host holds the arm
with its model's gravity torque for the pose measured before arming (the bring-up burst's
torque, ``DriveProtocol.bring_up_frames``, sent again every cycle) and compares the measured
joint motion with the motion its model predicts under that torque (none, when model and
mapping are right). A reversed direction leaves gravity twice the hold to act with, a wrong
gear ratio scales the torque the joint gets and the motion the host reads: the measured
motion leaves the prediction by ``TOLERANCE_RAD`` within tens of milliseconds. Then the
drives go into their own position control at their motors' current angles (a hold that
needs none of the host's mapping) until the motors stop, and the run ends with one line
naming the likely mismatch and the figures.

It cannot see an error that does not change the torque gravity is left with: a zero offset
at a pose where gravity's slope is zero (the arm horizontal) changes the hold torque only to
second order. That is commissioning's to find (docs/host-config.md).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from host.arm.model import ArmParams
from host.drives.client import ArmClient

__all__ = ["HOLD_S", "TOLERANCE_RAD", "ArmingCheck", "arming_check", "likely_mismatch"]

HOLD_S = 0.2
"""How long the gravity hold is watched before the run's first command, s."""
TOLERANCE_RAD = 0.003
"""How far the measured joint angle may leave the model's prediction during the hold: three
times the sag a right mapping shows at arming (docs/host-config.md), a thirtieth of the 0.1
rad the real arm may move at most before it is held."""
SETTLE_S = 0.5
"""After a trip, the drives' position hold lasts until the motors are still, at most this."""
STILL_RAD_S = 0.05
"""A motor is still below this speed (motor side, rad/s) for ``STILL_CYCLES`` cycles."""
STILL_CYCLES = 20


@dataclass(frozen=True, slots=True)
class ArmingCheck:
    """What the arming hold showed (angles and torques on the host's joint side)."""

    passed: bool
    reason: str
    """One line: the mismatch and its figures ("" when passed)."""
    likely: str
    """direction, gear ratio, zero offset or arm model, or drive fault ("" when passed)."""
    joint: int
    """The joint (1-based) furthest from the prediction."""
    hold_nm: tuple[float, float]
    q_start_rad: tuple[float, float]
    q_end_rad: tuple[float, float]
    max_deviation_rad: tuple[float, float]
    """max |measured - predicted| angle per joint over the hold."""
    predicted_accel_rad_s2: tuple[float, float]
    measured_accel_rad_s2: tuple[float, float]
    elapsed_s: float
    """From the bring-up's closed-loop request to the end of the hold (or the trip)."""

    def summary(self) -> dict[str, Any]:
        """For metrics.json's ``arming``."""
        return {
            "passed": self.passed,
            "likely_mismatch": self.likely or None,
            "reason": self.reason or None,
            "joint": self.joint,
            "hold_nm": list(self.hold_nm),
            "q_start_rad": list(self.q_start_rad),
            "q_end_rad": list(self.q_end_rad),
            "max_deviation_rad": list(self.max_deviation_rad),
            "predicted_accel_rad_s2": list(self.predicted_accel_rad_s2),
            "measured_accel_rad_s2": list(self.measured_accel_rad_s2),
            "elapsed_s": self.elapsed_s,
            "tolerance_rad": TOLERANCE_RAD,
        }


def _pair(x: Any) -> tuple[float, float]:
    return float(x[0]), float(x[1])


def arming_check(
    client: ArmClient,
    arm: ArmParams,
    q_start: np.ndarray,
    hold_nm: np.ndarray,
    rate_hz: float,
    hold_s: float = HOLD_S,
    tolerance_rad: float = TOLERANCE_RAD,
) -> ArmingCheck:
    """Hold ``hold_nm`` (sent every control period) for ``hold_s`` after the bring-up the
    client just made, the arm at rest at ``q_start`` before it; on a trip put the drives in
    their own position hold until the motors are still. Raises CanarmError on a bus failure."""
    dt = 1.0 / rate_hz
    tau = client.clip_torques(hold_nm)
    q0 = np.asarray(q_start, dtype=np.float64)
    qp, dqp = q0.copy(), np.zeros(2)  # the model's prediction, from rest at q_start
    t_pred = 0.0
    q, dq = np.zeros(2), np.zeros(2)
    worst = np.zeros(2)
    k = 0
    start = time.monotonic()
    while True:
        _wait(client, start + k * dt)
        k += 1
        t = time.monotonic() - client.armed_at
        while t_pred < t:  # the host's model under the torque it commanded
            h = min(dt, t - t_pred)
            dqp += arm.forward_dynamics(qp, dqp, tau) * h
            qp += dqp * h
            t_pred += h
        client.measured(q, dq)
        dev = np.abs(q - qp)
        worst = np.maximum(worst, dev)
        fault = client.check_armed() or client.stale_feedback(0.3)
        tripped = bool((dev > tolerance_rad).any()) or not np.isfinite(q).all()
        if tripped or fault is not None or t >= hold_s:
            break
        client.send_torques(tau)
    joint = int(np.argmax(worst / tolerance_rad))
    a_meas = 2.0 * (q - q0) / (t * t)  # from rest: q = q0 + a t^2 / 2
    a_pred = 2.0 * (qp - q0) / (t * t)
    if not tripped and fault is None:
        return ArmingCheck(
            True, "", "", joint + 1, _pair(tau), _pair(q0), _pair(q),
            _pair(worst), _pair(a_pred), _pair(a_meas), t,
        )  # fmt: skip
    client.flush_log()
    for msg in client.protocol.position_hold():
        client.send(msg)
    _settle(client, dt)
    if fault is not None:
        likely, why = "drive fault", f"a drive stopped during the arming hold: {fault}"
    else:
        likely, why = likely_mismatch(arm, q0, tau, a_meas, joint)
        why = (
            f"arming check: joint {joint + 1} moved {q[joint] - q0[joint]:+.4f} rad in "
            f"{t * 1000:.0f} ms under the gravity hold ({tau[joint]:.1f} N.m), the model "
            f"predicts {qp[joint] - q0[joint]:+.4f} rad (measured {a_meas[joint]:+.3g} "
            f"rad/s^2, predicted {a_pred[joint]:+.3g}): likely {why}; the drives hold "
            "their motors' positions, then IDLE"
        )
    return ArmingCheck(
        False, why, likely, joint + 1, _pair(tau), _pair(q0), _pair(q),
        _pair(worst), _pair(a_pred), _pair(a_meas), t,
    )  # fmt: skip


def likely_mismatch(
    arm: ArmParams, q0: np.ndarray, hold_nm: np.ndarray, a_meas: np.ndarray, joint: int
) -> tuple[str, str]:
    """(kind, explanation) for a joint that left the prediction under the gravity hold.

    The hold ``tau`` = g(q0) leaves a right model at rest. With the joint's true
    ``direction * gear`` r times the configured one, the joint gets r * tau against gravity
    g = tau and the host reads r times the motion: it sees M a = r (r - 1) tau. So the
    torque that the measured acceleration implies, over the hold, gives r's two candidates:
    -1 is a reversed direction, a value over 1 a gear ratio larger than configured (or both);
    between 0 and 1 a smaller gear ratio; what no r explains, the arm model (its masses)."""
    tau = float(hold_nm[joint])
    residual = float((arm.mass_matrix(q0) @ a_meas)[joint])
    if abs(tau) < 1e-6 * (1.0 + abs(residual)):
        return "arm model", f"the arm model (no gravity torque to hold, {residual:+.3g} N.m seen)"
    ratio = residual / tau
    disc = 1.0 + 4.0 * ratio
    if disc < 0:
        return "arm model", (
            f"the arm model: the arm fell {-ratio:.2g}x the hold torque, heavier than modelled"
        )
    lo, hi = (1.0 - math.sqrt(disc)) / 2.0, (1.0 + math.sqrt(disc)) / 2.0
    seen = f"the motion implies {residual:+.1f} N.m, {ratio:+.2f}x the hold"
    if abs(lo + 1.0) <= 0.35:
        return "direction", (
            f"a reversed direction of joint {joint + 1} ({seen}; a reversed motor gives +2x; "
            f"a gear ratio {hi:.1f}x the configured would too)"
        )
    if hi >= 1.35:
        return "gear ratio", (
            f"the gear ratio of joint {joint + 1}: about {hi:.1f}x the configured or more, "
            f"a drive's torque limit holding it back ({seen}; or reversed and {-lo:.1f}x)"
        )
    return "zero offset or arm model", (
        f"the zero offset or the arm model of joint {joint + 1} ({seen}; a gear ratio "
        f"{hi:.2f}x the configured would too)"
    )


def _wait(client: ArmClient, deadline: float) -> None:
    """Handle frames until ``deadline`` (monotonic)."""
    while (left := deadline - time.monotonic()) > 0:
        client.poll(left)


def _settle(client: ArmClient, dt: float) -> None:
    """Keep the position holds (their watchdogs fed) until every motor is still."""
    still = 0
    end = time.monotonic() + SETTLE_S
    k = 0
    while still < STILL_CYCLES and time.monotonic() < end:
        k += 1
        _wait(client, min(end, time.monotonic() + dt))
        for msg in client.protocol.input_pos_again():
            client.send(msg)
        moving = any(not abs(a.motor_vel_rad_s) < STILL_RAD_S for a in client.axes)
        still = 0 if moving else still + 1
