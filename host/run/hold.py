"""Missing feedback in the control loop (host/run/loop.py, docs/faults.md): which axes run
on held, extrapolated estimates, for how long, and when that ends the run.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING

import numpy as np

from host.drives.client import ArmClient

if TYPE_CHECKING:
    from host.run.loop import RunSettings

__all__ = ["FeedbackHold"]


class FeedbackHold:
    """Missing feedback: which axes run on held (extrapolated) estimates, and for how long.

    Lockstep counts cycles: a step whose answer had no new estimate for an axis is a held
    cycle, exactly, in every run. Real time measures the estimate's age on the monotonic
    clock instead (a host that wakes late and catches up runs several cycles on the frames
    it just drained, which are fresh): an axis is held while no new estimate came and the
    newest is older than two control periods (the drive's cyclic frames are not in phase
    with the host's cycle), and the run stops once it is older than the hold.

    An estimate that cannot be believed (not finite, a speed beyond
    ``max_feedback_speed_rad_s``, or a position that far from the last believed one in the
    time between them: a corrupted payload) counts as no estimate: held, and counted.
    """

    def __init__(self, client: ArmClient, settings: RunSettings) -> None:
        self._axes = client.axes
        self._limit = settings.hold_cycles
        self._dt = settings.period_s
        self._lockstep = settings.mode == "lockstep"
        self._hold_s = settings.feedback_hold_s
        self._v_max = settings.max_feedback_speed_rad_s
        # The reset's estimates count as fresh for the first cycle.
        self._seen = [a.encoder_frames - (1 if a.encoder_frames else 0) for a in client.axes]
        self._held = [0] * len(client.axes)
        self._q = [math.nan] * len(client.axes)
        self._dq = [0.0] * len(client.axes)
        self._t = [0.0] * len(client.axes)
        self.implausible = 0

    def _believable(self, i: int, q: float, dq: float, span_s: float) -> bool:
        v_max = self._v_max
        if not abs(dq) <= v_max:  # False for NaN
            return False
        last = self._q[i]
        return last != last or abs(q - last) <= v_max * span_s  # nothing believed yet: any

    def update(self, q: np.ndarray, dq: np.ndarray, held_out: np.ndarray) -> str | None:
        """Replace ``q``/``dq`` of each axis without a new believable estimate by the last
        believed one extrapolated; record the hold (in cycles) in ``held_out``; say why to
        stop once an axis has been held too long."""
        now = time.monotonic()
        for i, axis in enumerate(self._axes):
            frames = axis.encoder_frames
            fresh = frames != self._seen[i]
            self._seen[i] = frames
            if fresh:
                span = (self._held[i] + 1) * self._dt if self._lockstep else now - self._t[i]
                if self._believable(i, float(q[i]), float(dq[i]), max(span, self._dt)):
                    self._q[i], self._dq[i], self._t[i] = float(q[i]), float(dq[i]), now
                    self._held[i] = 0
                    continue
                self.implausible += 1
            if self._lockstep:
                self._held[i] += 1
                age = self._held[i] * self._dt
                too_long = self._held[i] > self._limit
            else:
                age = now - self._t[i]
                if age <= 2.0 * self._dt:  # a frame may fall just after a cycle
                    q[i], dq[i] = self._q[i], self._dq[i]
                    continue
                too_long = age > self._hold_s
            held_out[i] = max(1, round(age / self._dt))
            if too_long:
                return (
                    f"no feedback from node {axis.node_id} for {age:.3f} s "
                    f"(held at most {self._hold_s:g} s)"
                )
            q[i] = self._q[i] + self._dq[i] * age
            dq[i] = self._dq[i]
        return None
