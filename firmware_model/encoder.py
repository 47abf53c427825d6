"""The absolute encoder and ODrive's PLL position/velocity estimator.

Quantisation: the encoder reports ``floor(angle * cpr / (2*pi) + noise_counts)`` counts, an
integer on the continuous multi-turn scale (the model tracks turns like ODrive's
``shadow_count``). The noise, in counts, is drawn by the caller (the emulator owns the seeded
RNG), so this module stays pure and deterministic.
"""

from __future__ import annotations

import math

__all__ = ["quantize_counts", "PllEstimator"]

_TWO_PI = 2.0 * math.pi


def quantize_counts(shaft_angle_rad: float, cpr: int, noise_counts: float = 0.0) -> int:
    """Counts an absolute encoder of ``cpr`` counts per turn reports for a true angle.

    The angle and noise must be finite (``math.floor`` raises otherwise); :class:`Axis`
    checks before calling.
    """
    return math.floor(shaft_angle_rad * (cpr / _TWO_PI) + noise_counts)


class PllEstimator:
    """ODrive's encoder PLL, in counts. Pure: state changes only through :meth:`update`.

    Estimator: a second-order tracking loop (a PLL), exactly the update of ODrive's
    ``Encoder::update()`` (``encoder.cpp``, firmware 0.5.x, the last open-source release), run in
    encoder counts like ODrive::

        kp = 2 * bandwidth           ki = 0.25 * kp**2        (critically damped: (s + bw)**2)
        pos_est += dt * vel_est                                (predict)
        delta    = count - pos_est                             (phase detector)
        pos_est += dt * kp * delta
        vel_est += dt * ki * delta
        if |vel_est| < 0.5 * dt * ki: vel_est = 0              ("align delta-sigma on zero")

    One deliberate difference: ODrive's phase detector compares the count with
    ``floor(pos_est)``; we compare with ``pos_est`` itself. With the floor the loop has a one-count
    dead band (the estimate rests anywhere in ``[n, n + 1)``) and is not linear; without it the
    loop is exactly the linear system above, whose step response is known in closed form and is
    tested. At rest both report the count itself to within one count.

    ODrive also refuses gains with ``dt * kp >= 1`` (``ERROR_UNSTABLE_GAIN``): the forward-Euler
    loop is then unstable. :meth:`PllEstimator.is_stable` exposes that check.
    """

    __slots__ = ("cpr", "bandwidth_rad_s", "kp", "ki", "pos_counts", "vel_counts", "initialized")

    def __init__(self, cpr: int, bandwidth_rad_s: float) -> None:
        self.cpr = cpr
        self.bandwidth_rad_s = bandwidth_rad_s
        self.kp = 2.0 * bandwidth_rad_s
        self.ki = 0.25 * self.kp * self.kp
        self.pos_counts = 0.0
        self.vel_counts = 0.0
        self.initialized = False

    def reset(self) -> None:
        """Forget everything: the next :meth:`update` initialises at its count."""
        self.pos_counts = 0.0
        self.vel_counts = 0.0
        self.initialized = False

    def is_stable(self, dt: float) -> bool:
        """ODrive's check: the discrete loop is only usable while ``dt * kp < 1``."""
        return dt * self.kp < 1.0

    def update(self, count: int, dt: float) -> None:
        """One estimator tick with the encoder's latest count.

        The first update after :meth:`reset` puts the estimate at the count with zero velocity
        (an absolute encoder needs no search). ``dt = 0`` changes nothing after that.
        """
        if not self.initialized:
            self.pos_counts = float(count)
            self.vel_counts = 0.0
            self.initialized = True
            return
        vel = self.vel_counts
        pos = self.pos_counts + dt * vel
        delta = count - pos
        self.pos_counts = pos + dt * self.kp * delta
        vel += dt * self.ki * delta
        if abs(vel) < 0.5 * dt * self.ki:
            vel = 0.0
        self.vel_counts = vel

    @property
    def pos_rad(self) -> float:
        """Position estimate, radians of the motor shaft (multi-turn)."""
        return self.pos_counts * _TWO_PI / self.cpr

    @property
    def vel_rad_s(self) -> float:
        """Velocity estimate, radians per second."""
        return self.vel_counts * _TWO_PI / self.cpr
