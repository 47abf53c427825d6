"""Faults in simulated time, the emulator core's: bus-off windows, the lockstep feedback
delay and the drive faults (encoder, feedback, torque limit, payload). They switch at step
granularity on seeded generators of their own, so the same step sees the same faults in
every run.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence

import numpy as np

from dbc import Frame

from .spec import DriveEvent, FaultSpec

__all__ = ["AxisFaults", "BusOffSchedule", "DriveFaultPlan", "FeedbackDelay"]


class FeedbackDelay:
    """Lockstep: the encoder frames published at a step are those of the step ``delay ±
    jitter`` (simulated seconds) earlier, rounded back to a published sample; never older
    than the previous step's (first in, first out), and the oldest one held before the delay
    has elapsed once (at the start of a run: the reset's)."""

    def __init__(self, delay_s: float, jitter_s: float, seed: int, counts: dict[str, int]) -> None:
        self.delay_us = delay_s * 1e6
        self.jitter_us = jitter_s * 1e6
        self._seed = seed
        self._counts = counts
        self.reset()

    def reset(self) -> None:
        self._rng = np.random.default_rng([self._seed, 0xDE1B])
        self._history: deque[tuple[int, list[Frame]]] = deque()

    def select(self, time_us: int, frames: list[Frame]) -> list[Frame]:
        h = self._history
        h.append((time_us, frames))
        lag = self.delay_us
        if self.jitter_us:
            lag += self.jitter_us * (2.0 * float(self._rng.random()) - 1.0)
        target = time_us - max(0.0, lag)
        while len(h) > 1 and h[1][0] <= target:
            h.popleft()
        sample_time, chosen = h[0]
        if sample_time < time_us:
            self._counts["delay"] += 1
        return chosen


# --- bus-off ---------------------------------------------------------------------------------


class BusOffSchedule:
    """Whether the drives' node is bus-off at a simulated time (monotone between resets)."""

    def __init__(self, spec: FaultSpec, seed: int, counts: dict[str, int]) -> None:
        self._fixed = [
            (round(w.start_s * 1e6), round((w.start_s + w.duration_s) * 1e6)) for w in spec.bus_off
        ]
        self._rate_hz = spec.bus_off_rate_hz
        self._rate_len_us = round(spec.bus_off_rate_duration_s * 1e6)
        self._seed = seed
        self._counts = counts
        self.reset()

    def reset(self) -> None:
        self._rng = np.random.default_rng([self._seed, 0xB0FF])
        self._windows = list(self._fixed)
        self._random_end_us = 0
        self._next_random_us = self._draw_gap(0)
        self._entered: set[tuple[int, int]] = set()

    def _draw_gap(self, after_us: int) -> int:
        if not self._rate_hz:
            return -1
        return after_us + round(float(self._rng.exponential(1.0 / self._rate_hz)) * 1e6)

    def active(self, time_us: int) -> bool:
        while 0 <= self._next_random_us <= time_us:  # random windows, generated in order
            start = self._next_random_us
            self._windows.append((start, start + self._rate_len_us))
            self._next_random_us = self._draw_gap(start + self._rate_len_us)
        for window in self._windows:
            if window[0] <= time_us < window[1]:
                if window not in self._entered:
                    self._entered.add(window)
                    self._counts["bus_off_windows"] += 1
                return True
        if len(self._windows) > 64:  # forget the random windows that are over
            self._windows = [w for w in self._windows if w[1] > time_us or w in self._fixed]
        return False


# --- drive faults ------------------------------------------------------------------------------


class AxisFaults:
    """One axis's drive faults during the current step (set by :class:`DriveFaultPlan`)."""

    __slots__ = (
        "node",
        "stuck",
        "_stuck_angle",
        "failed",
        "noise_rms",
        "torque_limit_nm",
        "silent",
        "_rng",
        "_counts",
    )

    def __init__(self, node: int, rng: np.random.Generator, counts: dict[str, int]) -> None:
        self.node = node
        self._rng = rng
        self._counts = counts
        self.reset()

    def reset(self) -> None:
        self.stuck = False
        self._stuck_angle: float | None = None
        self.failed = False
        self.noise_rms = 0.0
        self.torque_limit_nm = math.inf
        self.silent = False

    def sensor(self, angle_rad: float, noise_counts: float) -> tuple[float, float]:
        """What the encoder reads this tick: (shaft angle, noise in counts)."""
        c = self._counts
        if self.failed:
            c["encoder_dropout"] += 1
            return math.nan, noise_counts
        if self.stuck:
            c["stuck_encoder"] += 1
            if self._stuck_angle is None:
                self._stuck_angle = angle_rad
            return self._stuck_angle, 0.0
        if self.noise_rms:
            c["encoder_noise"] += 1
            noise_counts += float(self._rng.normal(0.0, self.noise_rms))
        return angle_rad, noise_counts

    def torque(self, torque_nm: float) -> float:
        """What the power stage delivers of the torque the firmware asks for."""
        limit = self.torque_limit_nm
        if torque_nm > limit:
            self._counts["torque_limit"] += 1
            return limit
        if torque_nm < -limit:
            self._counts["torque_limit"] += 1
            return -limit
        return torque_nm


class DriveFaultPlan:
    """The drive faults of a :class:`FaultSpec` on a set of axes, in simulated time.

    :meth:`at` is called at the start of every step (lockstep) or stretch of time (real
    time) with the current simulated time; faults switch on and off there, at step
    granularity, so the same step sees the same faults in every run.
    """

    def __init__(
        self, spec: FaultSpec, node_ids: Sequence[int], seed: int, counts: dict[str, int]
    ) -> None:
        self.spec = spec
        self._seed = seed
        self._counts = counts
        self._nodes = list(node_ids)
        self.axes: list[AxisFaults] = []
        """Each drive's faults, in ``node_ids``' order (unaddressed drives share node 0x3F)."""
        self.reset()

    def reset(self) -> None:
        rng = np.random.default_rng([self._seed, 0x401E])
        self.axes = [AxisFaults(n, rng, self._counts) for n in self._nodes]
        self._payload_applied = False

    def at(self, time_us: int) -> float | None:
        """Update every axis's faults for the step starting at ``time_us``; return a new
        payload mass (kg) if the payload changes now."""
        s = self.spec
        for node, ax in zip(self._nodes, self.axes, strict=True):
            ax.noise_rms = s.encoder_noise_counts
            ax.stuck = _on(s.stuck_encoder, node, time_us)
            ax.failed = _on(s.encoder_dropout, node, time_us)
            ax.silent = _on(s.feedback_dropout, node, time_us)
            limit = s.torque_limit
            ax.torque_limit_nm = limit.value if _on(limit, node, time_us) and limit else math.inf
        if s.payload is not None and not self._payload_applied and s.payload.active(time_us):
            self._payload_applied = True
            self._counts["payload"] += 1
            return s.payload.value
        return None


def _on(event: DriveEvent | None, node: int, time_us: int) -> bool:
    return event is not None and event.applies_to(node) and event.active(time_us)
