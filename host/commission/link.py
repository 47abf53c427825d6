"""The commissioning's hold on the drives: each axis in the drive's own position control at
the motor, its targets resent every period, time advanced in lockstep or in real time.

Position control at the motor is the one motion that does not depend on the mapping being
found: a target is a motor angle, and the drive's loops hold it with whatever torque it takes.
Every period (``period_s``) each axis gets its ``Set_Input_Pos`` again (that feeds the drive's
watchdog); in lockstep the period is one ``Sim_Step`` (simulated time stands still between),
in real time it is waited out on the monotonic clock. Torques are asked for with RTR
``Get_Torques`` (motor side), answered at once in either time mode.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dbc import (
    CMD_GET_ENCODER_ESTIMATES,
    CMD_GET_TORQUES,
    AxisState,
    ClearErrors,
    ControlMode,
    GetTorques,
    InputMode,
    RemoteRequest,
    SetAxisState,
    SetControllerMode,
    SetInputPos,
    SetPosGain,
    SetVelGains,
    SimReset,
)
from host.drives.client import ArmClient
from host.errors import BusError, DriveFault

__all__ = ["TORQUES_RETRY_S", "DriveLink", "LoopGains"]

TORQUES_RETRY_S = 0.1
"""A Get_Torques request unanswered this long is sent again (a frame lost on a busy bus)."""


@dataclass(frozen=True, slots=True)
class LoopGains:
    """One axis's position-loop gains, motor side (ODrive's, in SI units)."""

    pos_gain_per_s: float
    vel_gain_nm_s_per_rad: float
    vel_integrator_gain_nm_per_rad: float

    def scaled(self, factor: float) -> LoopGains:
        """The same bandwidths for a reflected inertia ``factor`` times as large."""
        return LoopGains(
            self.pos_gain_per_s,
            self.vel_gain_nm_s_per_rad * factor,
            self.vel_integrator_gain_nm_per_rad * factor,
        )


class DriveLink:
    """Position holds on every axis of ``client``, stepped one period at a time."""

    def __init__(self, client: ArmClient, lockstep: bool, period_s: float) -> None:
        self.client = client
        self.lockstep = lockstep
        self.period_s = period_s
        self._period_us = max(1, min(65535, round(period_s * 1e6)))
        self._step = 0
        self.time_s = 0.0
        """Time advanced since the link began (simulated in lockstep, waited in real time)."""
        n = len(client.axes)
        self.targets = np.full(n, math.nan)
        self.velocity_ff = np.zeros(n)
        """Each axis's velocity feed-forward (rad/s, motor side): a ramping target's speed,
        so that the drive follows a ramp without the lag ``speed / pos_gain``."""
        self._armed = [False] * n

    # --- start ---------------------------------------------------------------------------

    def reset_simulation(self, timeout_s: float = 2.0) -> None:
        """Lockstep: a ``Sim_Reset`` alone (the scenario's own initial state; the host does
        not choose where the arm is), step index and command count from 0."""
        client = self.client
        token = int(time.monotonic_ns() & 0xFFFFFFFF)
        for _ in range(3):
            client.send(SimReset(token, 0))
            deadline = time.monotonic() + timeout_s / 3
            while time.monotonic() < deadline:
                client.poll(0.05)
                ack = client.last_reset_ack
                if ack is not None and ack.token == token:
                    client.protocol.end_reset()
                    self._step = 0
                    self.time_s = 0.0
                    self._settle_feedback()
                    return
        raise BusError(f"no Sim_Reset_Ack within {timeout_s:g} s: is the bus a simulation?")

    def _settle_feedback(self) -> None:
        client = self.client
        deadline = time.monotonic() + 1.0
        while not client.protocol.all_encoders_heard() and time.monotonic() < deadline:
            client.poll(0.05)

    def read_encoders(self, timeout_s: float = 1.0) -> np.ndarray:
        """Fresh motor angles (rad), asked for by RTR."""
        proto = self.client.protocol
        before = proto.encoder_counts()
        for frame_msg in (
            RemoteRequest(a.node_id, CMD_GET_ENCODER_ESTIMATES) for a in self.client.axes
        ):
            self.client.send(frame_msg)
        deadline = time.monotonic() + timeout_s
        while not proto.encoders_since(before):
            if time.monotonic() > deadline:
                raise BusError(f"no encoder estimates within {timeout_s:g} s")
            self.client.poll(0.05)
        return self.motor()[0]

    def arm(self, index: int, gains: LoopGains) -> None:
        """Axis ``index`` into position control (passthrough) with ``gains``, armed where it is
        (the drive holds its present motor angle on arming). DriveFault if it does not arm."""
        client = self.client
        axis = client.axes[index]
        node = axis.node_id
        hb = axis.heartbeat
        if hb is not None and hb.axis_error:
            client.send(ClearErrors(node, 0))
        client.send(SetControllerMode(node, ControlMode.POSITION, InputMode.PASSTHROUGH))
        client.send(SetPosGain(node, gains.pos_gain_per_s))
        client.send(
            SetVelGains(node, gains.vel_gain_nm_s_per_rad, gains.vel_integrator_gain_nm_per_rad)
        )
        client.send(SetAxisState(node, AxisState.CLOSED_LOOP_CONTROL))
        self.targets[index] = self.read_encoders()[index]
        client.refresh_heartbeats(0.3)
        hb = axis.heartbeat
        if hb is None or hb.axis_state != AxisState.CLOSED_LOOP_CONTROL or hb.axis_error:
            raise DriveFault(
                f"node {node} did not arm in position control: {axis.describe_state()}"
            )
        self._armed[index] = True

    def set_gains(self, index: int, gains: LoopGains) -> None:
        node = self.client.axes[index].node_id
        self.client.send(SetPosGain(node, gains.pos_gain_per_s))
        self.client.send(
            SetVelGains(node, gains.vel_gain_nm_s_per_rad, gains.vel_integrator_gain_nm_per_rad)
        )

    # --- the period ----------------------------------------------------------------------

    def _feed(self) -> None:
        """Every armed axis's target sent again (a setpoint feeds the drive's watchdog)."""
        client = self.client
        for i, axis in enumerate(client.axes):
            if self._armed[i]:
                target, ff = float(self.targets[i]), float(self.velocity_ff[i])
                client.send(SetInputPos(axis.node_id, target, ff))

    def advance(self) -> None:
        """One period: every armed axis's target sent again, then time moves on."""
        client = self.client
        self._feed()
        if self.lockstep:
            self._step += 1
            client.sim_step(self._step, self._period_us)
        else:
            deadline = time.monotonic() + self.period_s
            while (left := deadline - time.monotonic()) > 0:
                client.poll(min(left, 0.01))
        self.time_s += self.period_s

    def motor(self) -> tuple[np.ndarray, np.ndarray]:
        """The latest motor angles (rad) and rates (rad/s), one per axis."""
        axes = self.client.axes
        return (
            np.array([a.motor_pos_rad for a in axes]),
            np.array([a.motor_vel_rad_s for a in axes]),
        )

    def truth(self) -> np.ndarray:
        """The emulator's true joint angles (NaN where none was heard: real drives)."""
        return np.array([a.truth_pos_rad for a in self.client.axes])

    def torques(self, timeout_s: float = 1.0) -> np.ndarray:
        """Each axis's torque target (N.m, motor side), asked for by RTR ``Get_Torques``
        (again every ``TORQUES_RETRY_S`` for an axis not yet answered)."""
        client = self.client
        nodes = {a.node_id: i for i, a in enumerate(client.axes)}
        out = np.full(len(nodes), math.nan)
        deadline = time.monotonic() + timeout_s
        ask_at = feed_at = -math.inf
        while np.isnan(out).any():
            now = time.monotonic()
            if now > deadline:
                raise BusError(f"no Get_Torques answer within {timeout_s:g} s")
            if not self.lockstep and now >= feed_at:  # real time: the watchdogs wait too
                self._feed()
                feed_at = now + self.period_s
            if now >= ask_at:  # asked again while unanswered: a request can be lost
                for node, i in nodes.items():
                    if math.isnan(out[i]):
                        client.send(RemoteRequest(node, CMD_GET_TORQUES))
                ask_at = now + TORQUES_RETRY_S
            msg = client.poll(0.02)
            if isinstance(msg, GetTorques) and msg.node_id in nodes:
                out[nodes[msg.node_id]] = msg.torque_target_nm
        return out

    def fault(self) -> str | None:
        """The first armed axis that left closed loop or reports an error, else None."""
        ignore = [
            a.node_id for a, armed in zip(self.client.axes, self._armed, strict=True) if not armed
        ]
        return self.client.check_armed(ignore)

    def idle(self) -> None:
        """Every axis to IDLE (its brake, where it has one, holds the joint)."""
        self._armed = [False] * len(self._armed)
        self.client.idle_all()

    def idle_axis(self, index: int) -> None:
        self._armed[index] = False
        self.client.send(SetAxisState(self.client.axes[index].node_id, AxisState.IDLE))

    @property
    def node_ids(self) -> Sequence[int]:
        return self.client.node_ids
