"""The arming check of a run on real drives: does the arm move as the host's model says?

A host whose joint mapping (host.toml's ``gear_ratio``, ``direction``, ``zero_offset_rad``)
or arm model is wrong still reads plausible joint angles and commands plausible torques
while the real arm goes elsewhere. So the host arms the drives with its model's gravity
torque for the pose measured before arming (``DriveProtocol.bring_up_frames``, sent again
every control period) and, from the moment the arm request is sent (the heartbeats that
confirm closed loop come later), judges every encoder frame against the motion its model
predicts under that torque (none, when model and mapping are right): a joint
``TOLERANCE_RAD`` from the predicted angle or ``VELOCITY_TOLERANCE_RAD_S`` from the predicted
rate trips it. A reversed direction leaves gravity twice the hold to act with, a wrong gear
ratio scales the torque the joint gets and the motion the host reads.

On a trip every axis goes IDLE at once, where a drive's holding brake engages; the run ends
with one line naming the likely mismatch. Not a position hold: the drives' own gains (ODrive's
defaults) are far too soft for a loaded arm, and gains the host sets from its model for the
motor side (Set_Pos_Gain/Set_Vel_Gains) rest on the very mapping (the gear ratio) the trip
says is wrong, and can use no more torque than the motor has. Measured against the emulator's
geared arm (docs/host-config.md), IDLE stopped the arm sooner than such a hold.

It cannot see an error that does not change the torque gravity is left with: a zero offset
at a pose where gravity's slope is zero (the arm horizontal) changes the hold torque only to
second order. That is commissioning's to find (docs/host-config.md).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from dbc import AxisState, EncoderEstimates
from host.arm.model import ArmParams
from host.drives import axes as _axes
from host.drives.client import ArmClient

__all__ = [
    "HOLD_S",
    "TOLERANCE_RAD",
    "VELOCITY_TOLERANCE_RAD_S",
    "ArmingCheck",
    "arming_check",
    "likely_mismatch",
]

HOLD_S = 0.2
"""How long the gravity hold is watched (from the arm request) before the run's first command."""
TOLERANCE_RAD = 0.002
"""How far the measured joint angle may leave the model's prediction during the hold."""
VELOCITY_TOLERANCE_RAD_S = 0.3
"""How far the measured joint rate may leave the model's prediction during the hold."""
BRING_UP_TIMEOUT_S = 2.0
"""The drives must confirm closed loop (heartbeats) within this, s."""
ASK_HEARTBEATS_S = 0.005
"""Until they confirm, heartbeats are asked for this often, s."""
STOP_WATCH_S = 0.5
"""After a trip, the motors are watched until still, at most this long, s."""
STILL_RAD_S = 0.05
"""A motor is still below this speed (motor side, rad/s) for ``STILL_FRAMES`` of its frames."""
STILL_FRAMES = 5


@dataclass(frozen=True, slots=True)
class ArmingCheck:
    """What the arming hold showed (angles and torques on the host's joint side; times from
    the arm request)."""

    passed: bool
    reason: str
    """One line: the mismatch and its figures ("" when passed)."""
    likely: str
    """direction, gear ratio, ... or drive fault ("" when passed)."""
    joint: int
    """The joint (1-based) furthest from the prediction."""
    hold_nm: tuple[float, float]
    q_start_rad: tuple[float, float]
    q_end_rad: tuple[float, float]
    max_deviation_rad: tuple[float, float]
    """max |measured - predicted| angle per joint over the hold."""
    max_velocity_deviation_rad_s: tuple[float, float]
    predicted_accel_rad_s2: tuple[float, float]
    measured_accel_rad_s2: tuple[float, float]
    elapsed_s: float
    """To the end of the hold, or to the trip (IDLE sent)."""
    confirmed_s: float | None
    """When the heartbeats showed every axis in closed loop (None: not before the trip)."""
    still_s: float | None
    """After a trip, when every motor's encoder showed it still (None: passed, or not seen)."""
    tripped_on: str
    """angle, velocity, not finite, drive fault ("" when passed)."""
    encoder_frames: int
    """Encoder frames judged."""

    def summary(self) -> dict[str, Any]:
        """For metrics.json's ``arming``."""
        return {
            "passed": self.passed,
            "likely_mismatch": self.likely or None,
            "reason": self.reason or None,
            "joint": self.joint,
            "tripped_on": self.tripped_on or None,
            "hold_nm": list(self.hold_nm),
            "q_start_rad": list(self.q_start_rad),
            "q_end_rad": list(self.q_end_rad),
            "max_deviation_rad": list(self.max_deviation_rad),
            "max_velocity_deviation_rad_s": list(self.max_velocity_deviation_rad_s),
            "predicted_accel_rad_s2": list(self.predicted_accel_rad_s2),
            "measured_accel_rad_s2": list(self.measured_accel_rad_s2),
            "elapsed_s": self.elapsed_s,
            "confirmed_s": self.confirmed_s,
            "still_s": self.still_s,
            "encoder_frames": self.encoder_frames,
            "tolerance_rad": TOLERANCE_RAD,
            "velocity_tolerance_rad_s": VELOCITY_TOLERANCE_RAD_S,
        }


def _pair(x: Any) -> tuple[float, float]:
    return float(x[0]), float(x[1])


class _Prediction:
    """The host's model under the hold torque, from rest at q_start at the arm request."""

    def __init__(self, arm: ArmParams, q0: np.ndarray, tau: np.ndarray, dt: float) -> None:
        self.arm, self.tau, self.dt = arm, tau, dt
        self.q, self.dq, self.t = q0.copy(), np.zeros(2), 0.0

    def at(self, t: float) -> None:
        while self.t < t:
            h = min(self.dt, t - self.t)
            self.dq += self.arm.forward_dynamics(self.q, self.dq, self.tau) * h
            self.q += self.dq * h
            self.t += h


def arming_check(
    client: ArmClient,
    arm: ArmParams,
    q_start: np.ndarray,
    hold_nm: np.ndarray,
    rate_hz: float,
    hold_s: float = HOLD_S,
    tolerance_rad: float = TOLERANCE_RAD,
    velocity_tolerance_rad_s: float = VELOCITY_TOLERANCE_RAD_S,
) -> ArmingCheck:
    """Arm the drives with ``hold_nm`` (sent every control period), the arm at rest at
    ``q_start``, and watch every encoder frame for ``hold_s`` from the request; on a trip set
    every axis IDLE at once. Raises CanarmError on a bus failure, DriveFault when the drives
    do not confirm closed loop."""
    dt = 1.0 / rate_hz
    tau = client.clip_torques(hold_nm)
    q0 = np.asarray(q_start, dtype=np.float64)
    pred = _Prediction(arm, q0, tau, dt)
    nodes = set(client.node_ids)
    q, dq = np.zeros(2), np.zeros(2)
    worst, worst_v = np.zeros(2), np.zeros(2)
    times: list[float] = []
    angles: list[np.ndarray] = []
    client.arm_request(tau)
    t0 = client.armed_at
    next_send, next_ask = t0 + dt, t0
    confirmed: float | None = None
    trip, fault = "", None
    while True:
        now = time.monotonic()
        if confirmed is None and now >= next_ask:
            client.ask_heartbeats()
            next_ask = now + ASK_HEARTBEATS_S
        if now >= next_send:
            client.send_torques(tau)
            next_send = max(next_send + dt, now)
        wake = next_send if confirmed is not None else min(next_send, next_ask)
        msg = client.poll(max(0.0, wake - time.monotonic()))
        t = time.monotonic() - t0
        if isinstance(msg, EncoderEstimates) and msg.node_id in nodes:
            pred.at(t)
            client.measured(q, dq)
            times.append(t)
            angles.append(q.copy())
            dev, vdev = np.abs(q - pred.q), np.abs(dq - pred.dq)
            worst, worst_v = np.maximum(worst, dev), np.maximum(worst_v, vdev)
            if not (np.isfinite(q).all() and np.isfinite(dq).all()):
                trip = "not finite"
            elif (dev > tolerance_rad).any():
                trip = "angle"
            elif (vdev > velocity_tolerance_rad_s).any():
                trip = "velocity"
            if trip:
                break
        if confirmed is None:
            if _axes.all_in_state(client.axes, AxisState.CLOSED_LOOP_CONTROL):
                confirmed = t
            elif t > BRING_UP_TIMEOUT_S:
                client.command("idle")
                raise _axes.not_closed_loop(client.axes)
        else:
            fault = client.check_armed()
        fault = fault or client.stale_feedback(0.3)
        if fault is not None:
            trip = "drive fault"
            break
        if confirmed is not None and t >= hold_s:
            break
    dq_trip = dq.copy()
    still = _stop(client) if trip else None
    joint = int(np.argmax(worst / tolerance_rad))
    a_meas = _fit_accel(np.array(times), np.array(angles), q0) if times else np.zeros(2)
    a_pred = 2.0 * (pred.q - q0) / (t * t)

    def result(passed: bool, reason: str = "", likely: str = "") -> ArmingCheck:
        return ArmingCheck(
            passed, reason, likely, joint + 1, _pair(tau), _pair(q0), _pair(q), _pair(worst),
            _pair(worst_v), _pair(a_pred), _pair(a_meas), t, confirmed, still, trip, len(times),
        )  # fmt: skip

    if not trip:
        return result(True)
    if fault is not None:
        likely, why = "drive fault", f"a drive stopped during the arming hold: {fault}"
    else:
        likely, why = likely_mismatch(arm, q0, tau, dq_trip)
        stop = f"stopped {still * 1000:.0f} ms" if still is not None else "not seen still"
        why = (
            f"arming check: joint {joint + 1} moved {q[joint] - q0[joint]:+.4f} rad "
            f"({dq_trip[joint]:+.3f} rad/s) in {t * 1000:.0f} ms from the arm request under "
            f"the gravity hold ({tau[joint]:.1f} N.m), the model predicts "
            f"{pred.q[joint] - q0[joint]:+.4f} rad: likely {why}; IDLE at once, the motors "
            f"{stop} after the arm request"
        )
    return result(False, why, likely)


_TIE = 0.01
"""Hypotheses whose fit is within this of the best one's are as likely (the measured
direction is a few degrees uncertain: 0.01 of the cosine is 8 degrees at the top)."""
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
    """(kind, explanation) for a measured motion ``a_meas`` (an acceleration, or the rate
    reached from rest: only its direction counts) under the gravity hold.

    With joint j's true ``direction * gear`` r times the configured, the joint gets r times
    the torque commanded and the host reads r times its motion: under the hold tau = g(q0)
    it reads a = R M(q0)^-1 (R tau - g(q0)), R = diag(1, .., r, .., 1). An arm model off by
    a factor leaves a = M^-1 (tau - g) along M^-1 g. The hypotheses whose predicted
    acceleration points the way the measured one does (within ``_TIE``; the magnitude
    depends on the drives' own torque limits, unknown to the host) are named: one kind and
    joint when they agree, else every kind and joint among them ("direction or gear ratio")."""
    m_inv = np.linalg.inv(arm.mass_matrix(q0))
    g = arm.gravity(q0)
    norm = float(np.linalg.norm(a_meas))
    if not norm > 0:
        return "unknown", "no motion measured"
    scored: list[tuple[float, str, int | None, str]] = []
    for kind, j, r in _hypotheses():
        rr = np.ones(2)
        rr[j] = r
        v = rr * (m_inv @ (rr * hold_nm - g))
        size = float(np.linalg.norm(v))
        if size > 0:
            what = f"joint {j + 1}" + (f": r = {r:+.3g}" if kind != "direction" else "")
            scored.append((float(a_meas @ v) / (norm * size), kind, j, what))
    v = m_inv @ g
    for sign, heavier in ((-1.0, "heavier"), (1.0, "lighter")):
        fit = sign * float(a_meas @ v) / (norm * float(np.linalg.norm(v)))
        scored.append((fit, "arm model", None, f"the arm {heavier} than modelled"))
    scored.sort(key=lambda x: -x[0])
    top = scored[0][0]
    near = [x for x in scored if x[0] >= top - _TIE]
    kinds = sorted({x[1] for x in near}, key=lambda k: [x[1] for x in near].index(k))
    joints = sorted({x[2] + 1 for x in near if x[2] is not None})
    if len(kinds) == 1:
        kind = kinds[0]
    elif "arm model" not in kinds:
        kind = "direction or gear ratio"
    else:
        kind = " or ".join(kinds)
    where = f"joint {' or '.join(map(str, joints))}" if joints else "the arm"
    ranked = ", ".join(f"{x[1]} ({x[3]}) {x[0]:.3f}" for x in scored[:3])
    return kind, f"{kind}, {where} (fit of the motion: {ranked})"


def _stop(client: ArmClient) -> float | None:
    """Stop the arm (IDLE: the brakes engage) and watch the motors until every one is still;
    when they were (from the arm request), None if not within ``STOP_WATCH_S``."""
    client.command("idle")
    return _watch_still(client, STOP_WATCH_S)


def _watch_still(client: ArmClient, timeout_s: float) -> float | None:
    still = {a.node_id: 0 for a in client.axes}
    start = time.monotonic()
    while (left := start + timeout_s - time.monotonic()) > 0:
        msg = client.poll(left)
        if isinstance(msg, EncoderEstimates) and msg.node_id in still:
            fast = abs(msg.velocity_rad_s) >= STILL_RAD_S
            still[msg.node_id] = 0 if fast else still[msg.node_id] + 1
            if min(still.values()) >= STILL_FRAMES:
                return time.monotonic() - client.armed_at
    return None


def _fit_accel(t: np.ndarray, q: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """The acceleration of a parabola fitted to the samples since the motion began (the
    torque's onset lags the arm request: a free start time and rate)."""
    moving = np.nonzero(np.abs(q - q0).max(axis=1) > 0)[0]
    first = max(0, int(moving[0]) - 1) if len(moving) else 0
    if len(t) - first < 3:
        return 2.0 * (q[-1] - q0) / (t[-1] ** 2)
    coeffs = np.polyfit(t[first:], q[first:], 2)
    return 2.0 * coeffs[0]
