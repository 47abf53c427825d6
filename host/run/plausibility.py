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
    times: list[float] = []
    angles: list[np.ndarray] = []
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
        times.append(t)
        angles.append(q.copy())
        dev = np.abs(q - qp)
        worst = np.maximum(worst, dev)
        fault = client.check_armed() or client.stale_feedback(0.3)
        tripped = bool((dev > tolerance_rad).any()) or not np.isfinite(q).all()
        if tripped or fault is not None or t >= hold_s:
            break
        client.send_torques(tau)
    joint = int(np.argmax(worst / tolerance_rad))
    a_meas = _fit_accel(np.array(times), np.array(angles), q0)
    a_pred = 2.0 * (qp - q0) / (t * t)
    if not tripped and fault is None:
        return ArmingCheck(
            True, "", "", joint + 1, _pair(tau), _pair(q0), _pair(q),
            _pair(worst), _pair(a_pred), _pair(a_meas), t,
        )  # fmt: skip
    client.flush_log()
    for msg in client.protocol.position_hold():
        client.send(msg)
    held = _settle(client, dt)
    if fault is not None:
        likely, why = "drive fault", f"a drive stopped during the arming hold: {fault}"
    else:
        likely, why = likely_mismatch(arm, q0, tau, a_meas)
        why = (
            f"arming check: joint {joint + 1} moved {q[joint] - q0[joint]:+.4f} rad in "
            f"{t * 1000:.0f} ms under the gravity hold ({tau[joint]:.1f} N.m), the model "
            f"predicts {qp[joint] - q0[joint]:+.4f} rad (measured {a_meas[joint]:+.3g} "
            f"rad/s^2, predicted {a_pred[joint]:+.3g}): likely {why}; {held}"
        )
    return ArmingCheck(
        False, why, likely, joint + 1, _pair(tau), _pair(q0), _pair(q),
        _pair(worst), _pair(a_pred), _pair(a_meas), t,
    )  # fmt: skip


_TIE = 0.001
_PRIOR = {"direction": 0, "gear ratio": 1, "arm model": 2, "direction and gear ratio": 3}
_SCALES = (*range(2, 13), *(1.0 / n for n in range(2, 13)))
"""The gear-ratio errors looked at: the drive's gear this many times the configured."""


def _hypotheses(joints: int = 2) -> list[tuple[str, int, float]]:
    """(kind, joint, r): joint's true direction * gear is r times the configured."""
    out = [("direction", j, -1.0) for j in range(joints)]
    out += [("gear ratio", j, s) for j in range(joints) for s in _SCALES]
    out += [("direction and gear ratio", j, -s) for j in range(joints) for s in _SCALES]
    return out


def likely_mismatch(
    arm: ArmParams, q0: np.ndarray, hold_nm: np.ndarray, a_meas: np.ndarray
) -> tuple[str, str]:
    """(kind, explanation) for a measured acceleration ``a_meas`` under the gravity hold.

    With joint j's true ``direction * gear`` r times the configured, the joint gets r times
    the torque commanded and the host reads r times its motion: under the hold tau = g(q0)
    it reads a = R M(q0)^-1 (R tau - g(q0)), R = diag(1, .., r, .., 1). An arm model off by
    a factor leaves a = M^-1 (tau - g) along M^-1 g. The hypothesis whose predicted
    acceleration points the way the measured one does (the magnitude depends on the drives'
    own torque limits, unknown to the host) is named, with the runner-up's score. A joint
    with no gravity to hold shows nothing of its mapping."""
    m_inv = np.linalg.inv(arm.mass_matrix(q0))
    g = arm.gravity(q0)
    norm = float(np.linalg.norm(a_meas))
    scored: list[tuple[float, float, str, str, float]] = []
    for kind, j, r in _hypotheses():
        rr = np.ones(2)
        rr[j] = r
        v = rr * (m_inv @ (rr * hold_nm - g))
        size = float(np.linalg.norm(v))
        if size > 0:
            what = f"joint {j + 1}: r = {r:+.3g}" if kind != "direction" else f"joint {j + 1}"
            cost = abs(math.log(abs(r)))
            scored.append((float(a_meas @ v) / (norm * size), size, kind, what, cost))
    v = m_inv @ g
    for sign, heavier in ((-1.0, "heavier"), (1.0, "lighter")):
        scored.append(
            (sign * float(a_meas @ v) / (norm * float(np.linalg.norm(v))), 0.0, "arm model",
             f"the arm {heavier} than modelled", 0.0)
        )  # fmt: skip
    # Shapes of neighbouring hypotheses differ little: of those fitting within _TIE of the
    # best, the simplest is named (a reversed direction, then the smallest gear error).
    top = max(x[0] for x in scored)
    near = [x for x in scored if x[0] >= top - _TIE]
    near.sort(key=lambda x: (_PRIOR[x[2]], x[4]))
    best = near[0]
    second = max((x for x in scored if x is not best), key=lambda x: x[0])
    return best[2], (
        f"{best[2]} ({best[3]}; fit {best[0]:.3f}, next {second[2]} ({second[3]}) {second[0]:.3f})"
    )


def _wait(client: ArmClient, deadline: float) -> None:
    """Handle frames until ``deadline`` (monotonic)."""
    while (left := deadline - time.monotonic()) > 0:
        client.poll(left)


def _fit_accel(t: np.ndarray, q: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """The acceleration of a parabola fitted to the samples since the motion began (the
    torque's onset lags the closed-loop request: a free start time and rate)."""
    moving = np.nonzero(np.abs(q - q0).max(axis=1) > 0)[0]
    first = max(0, int(moving[0]) - 1) if len(moving) else 0
    if len(t) - first < 3:
        return 2.0 * (q[-1] - q0) / (t[-1] ** 2)
    coeffs = np.polyfit(t[first:], q[first:], 2)
    return 2.0 * coeffs[0]


def _settle(client: ArmClient, dt: float) -> str:
    """Keep the position holds (their watchdogs fed) until every motor is still, or, if the
    motors speed up instead (a position control too soft for the load), give up at once:
    the session then sets IDLE, where a drive's holding brake engages. What happened."""
    speed = lambda: max(abs(a.motor_vel_rad_s) for a in client.axes)  # noqa: E731
    at_trip = speed()
    still = 0
    start = time.monotonic()
    while still < STILL_CYCLES:
        now = time.monotonic()
        if now - start > SETTLE_S:
            return f"the drives' position hold did not settle within {SETTLE_S:g} s; IDLE"
        _wait(client, now + dt)
        for msg in client.protocol.input_pos_again():
            client.send(msg)
        v = speed()
        if not v <= 1.2 * at_trip + STILL_RAD_S:
            ms = (now - start) * 1000
            return f"the drives' position hold did not slow the motors ({ms:.0f} ms); IDLE"
        still = 0 if v >= STILL_RAD_S else still + 1
    return (
        f"the drives held their motors still after {(time.monotonic() - start) * 1000:.0f} ms; IDLE"
    )
