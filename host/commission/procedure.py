"""The commissioning's motions: one joint at a time, in small, slow, bounded sweeps of its
motor under the drive's own position control, the torques read while it turns.

Both axes are armed in position control where they stand (joint 2 first), with gains sized
from the host model's largest reflected inertia at the nominal gear; a hold that sags beyond
``hold_bound_motor_rad`` is disarmed and retried with gains nine times larger, one that runs
away or keeps moving with gains nine times smaller (a gear three times off). Then joint 2,
then joint 1, is swept down, up and down again around where it stood at a constant slow
speed, the torques read all the way: Coulomb and viscous friction add ``+F`` one way and
``-F`` the other, a constant the fit takes out (at rest stiction would hide gravity within a
band). The first sweep spans ``first_span_motor_rad`` at the motor (tiny at the joint for any
gear >= 1); each next ``range_rad`` at the joint through the smallest gear the torques so far
allow, until it stops growing. Any axis error, a torque above its bound, a target not reached
or a motion beyond its bound ends it: every axis IDLE, one line (``CommissionAborted``).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from host.commission.fit import Hypothesis, Samples, fit_mapping, gear_bounds
from host.commission.link import DriveLink, LoopGains
from host.config import HostConfig
from host.errors import CanarmError

_T = TypeVar("_T")

__all__ = ["CommissionAborted", "CommissionSettings", "Measured", "measure"]


class CommissionAborted(CanarmError):
    """The commissioning stopped on something unexpected; the drives are IDLE."""


@dataclass(frozen=True, slots=True)
class CommissionSettings:
    range_rad: float = 0.3
    """How far a joint may move each way from where it stood (rad, at the joint)."""
    first_span_motor_rad: float = 0.05
    """The first sweep's half-span at the motor (rad)."""
    pass_s: float = 3.0
    """How long one pass of a sweep takes (its speed: half its span per this)."""
    read_s: float = 0.01
    """How often the torques are read during a pass."""
    period_s: float = 0.005
    settle_timeout_s: float = 8.0
    hold_bound_motor_rad: float = 0.05
    """How far a held motor may stray from its target before the axis is disarmed."""
    bandwidth_rad_s: float = 150.0
    """The velocity loop's bandwidth at the nominal gear while arming at most (stiff: little
    sag; the model's gravity sets it lower where that suffices)."""
    sweep_bandwidth_rad_s: float = 15.0
    """...and while sweeping (soft: the velocity estimate's noise moves the torque less)."""
    max_stages: int = 4
    still_rad_s: float = 0.02
    """A hold whose motor speed averages more than this (rad/s) after 1 s is oscillating."""


@dataclass(frozen=True, slots=True)
class Measured:
    samples: Samples
    hypotheses: list[Hypothesis]
    start_motor_rad: tuple[float, float]
    span_motor_rad: tuple[float, float]
    """Each joint's largest excursion from its start at the motor (commanded)."""
    truth_span_rad: tuple[float, float]
    """The emulator's truth: each joint's largest excursion (NaN: no truth, real drives)."""
    gain_factor: tuple[float, float]
    """The inertia each axis's gains were finally sized for, over the nominal gear's."""
    time_s: float


class _Run:
    def __init__(
        self,
        link: DriveLink,
        host: HostConfig,
        settings: CommissionSettings,
        say: Callable[[str], None],
    ) -> None:
        self.link, self.host, self.cfg, self.say = link, host, settings, say
        arm = host.arm
        self.g = arm.gravity_coefficients_nm
        inertia = np.diag(arm.mass_matrix([0.0, 0.0]))  # the largest (q2 = 0)
        self.inertia = [float(inertia[j]) / jc.gear_ratio**2 for j, jc in enumerate(host.joints)]
        # Arming: stiff enough that the largest gravity torque (the model's, through the
        # nominal gear) sags the motor by under half the hold bound, which the position
        # loop's stiffness J w^2 / 4 (motor side) gives for w below.
        g_max = (self.g[0] + self.g[1], self.g[1])
        self.arm_bandwidth = [
            min(
                settings.bandwidth_rad_s,
                math.sqrt(
                    8.0
                    * g_max[j]
                    / (jc.gear_ratio * self.inertia[j] * settings.hold_bound_motor_rad)
                ),
            )
            for j, jc in enumerate(host.joints)
        ]
        self.gains = [self.gains_for(j, self.arm_bandwidth[j]) for j in range(2)]
        self.factor = [1.0, 1.0]
        self.bound = [
            j.torque_limit_nm / j.gear_ratio if math.isfinite(j.torque_limit_nm) else math.inf
            for j in host.joints
        ]
        self.truth0 = np.full(2, math.nan)
        self.truth_span = np.zeros(2)
        self.start = np.zeros(2)
        self.reach = [settings.hold_bound_motor_rad] * 2
        self.gear_floor = [1.0, 1.0]
        """Per joint, the smallest |direction * gear| the torques so far allow (at least 1):
        a motor's distance from its target is bounded as that joint's, through it."""
        """Each joint's bound (rad, motor side, from its start): grown as each sweep is."""

    def gains_for(self, j: int, bandwidth: float, factor: float = 1.0) -> LoopGains:
        """Velocity-loop bandwidth ``bandwidth`` (rad/s) for the reflected inertia at the
        nominal gear times ``factor``: PI zero at bandwidth/8, position loop at a quarter."""
        jm = self.inertia[j] * factor
        return LoopGains(bandwidth / 4.0, jm * bandwidth, jm * bandwidth**2 / 8.0)

    # --- supervision ---------------------------------------------------------------------

    def stop(self, why: str) -> CommissionAborted:
        try:
            self.link.idle()
        except CanarmError:
            pass
        return CommissionAborted(f"commissioning stopped: {why}; the drives are IDLE")

    def step(self) -> None:
        link = self.link
        link.advance()
        fault = link.fault()
        if fault is not None:
            raise self.stop(fault)
        pos, _ = link.motor()
        truth = link.truth()
        if np.isnan(self.truth0).any():
            self.truth0 = truth
        self.truth_span = np.fmax(self.truth_span, np.abs(truth - self.truth0))
        for j in range(2):
            if not math.isnan(link.targets[j]):
                off = abs(pos[j] - link.targets[j])
                bound = self.cfg.hold_bound_motor_rad * self.gear_floor[j]
                if off > bound:
                    raise self.stop(
                        f"joint {j + 1}'s motor is {off:.3f} rad from its target (bound "
                        f"{bound:.3g} rad)"
                    )
                if abs(pos[j] - self.start[j]) > self.reach[j] + bound:
                    raise self.stop(f"joint {j + 1} moved beyond its range")

    def holding(self, work: Callable[[], _T]) -> _T:
        """``work()``, in real time on a worker thread while this one goes on stepping (the
        drives' setpoints feed their watchdogs: a fit lasts seconds, a watchdog 0.1 s)."""
        if self.link.lockstep:
            return work()  # simulated time waits for the next step
        with ThreadPoolExecutor(1, thread_name_prefix="canarm-fit") as pool:
            done = pool.submit(work)
            while not done.done():
                self.step()
            return done.result()

    # --- arming --------------------------------------------------------------------------

    def arm_axis(self, j: int) -> None:
        """Arm axis ``j`` holding where it is; retry with other gains if it sags or runs."""
        link, cfg = self.link, self.cfg
        tried: set[float] = set()
        factor = 1.0
        for _ in range(5):
            tried.add(factor)
            link.arm(j, self.gains[j].scaled(factor))
            target = link.targets[j]
            why = None
            late: list[tuple[float, float]] = []
            n_hold = round(1.5 / cfg.period_s)
            for n in range(n_hold):
                link.advance()
                pos, vel = link.motor()
                if link.fault() is not None:
                    why = "fault"
                    break
                if abs(pos[j] - target) > cfg.hold_bound_motor_rad:
                    why = "sag" if abs(vel[j]) < cfg.hold_bound_motor_rad / 0.05 else "run"
                    break
                if n > 2 * n_hold // 3:
                    late.append((abs(vel[j]), abs(pos[j] - target)))
            # Still moving through the hold's last third: a limit cycle (gains too stiff);
            # stiction's hunting by a count or two now and then is not.
            if why is None and late:
                speed, err = np.mean(np.array(late), axis=0)
                if speed > cfg.still_rad_s:
                    why = "run"
            if why is None:
                self.factor[j] = factor
                return

            link.idle_axis(j)
            for _ in range(round(0.5 / cfg.period_s)):  # the brake holds; errors show
                link.advance()
            # A sagging hold is too weak (more inertia than assumed), a runaway one too stiff.
            nxt = factor * 9.0 if why == "sag" else factor / 9.0
            self.say(
                f"joint {j + 1}: the hold {'sagged' if why == 'sag' else 'was unstable'} with "
                f"gains for {factor:g}x the nominal inertia; trying {nxt:g}x"
            )
            if nxt in tried:
                break
            factor = nxt
        raise self.stop(f"joint {j + 1}: no position-loop gains held it still")

    # --- sweeps --------------------------------------------------------------------------

    def ramp(self, j: int, target: float, speed: float, rows: Rows | None = None) -> None:
        """Move axis ``j``'s target to ``target`` at ``speed`` (rad/s, motor side); with
        ``rows``, read the torques every ``read_s`` once the motor keeps the speed."""
        link, cfg = self.link, self.cfg
        every = max(1, round(cfg.read_s / cfg.period_s))
        sign = 1.0 if target > link.targets[j] else -1.0
        step = speed * cfg.period_s
        n = 0
        link.velocity_ff[j] = sign * speed
        while abs(target - link.targets[j]) > step:
            link.targets[j] += sign * step
            self.step()
            n += 1
            if n % every:
                continue
            pos, vel = link.motor()
            tau = link.torques()
            if np.any(np.abs(tau) > self.bound):
                k = int(np.argmax(np.abs(tau) > self.bound))
                raise self.stop(
                    f"joint {k + 1}'s hold torque {tau[k]:.2f} N.m is beyond its bound "
                    f"{self.bound[k]:.2f} N.m (motor side)"
                )
            if rows is not None and abs(vel[j] - sign * speed) < 0.2 * speed:
                rows.append((j, pos.copy(), float(tau[j]), sign))
        link.targets[j] = target
        link.velocity_ff[j] = 0.0
        self.settle(j)

    def settle(self, j: int) -> None:
        """Advance until axis ``j`` stands still within a tenth of the hold bound of its
        target (stiction may hold it a little off: the reads are made while moving)."""
        link, cfg = self.link, self.cfg
        for _ in range(round(cfg.settle_timeout_s / cfg.period_s)):
            self.step()
            pos, vel = link.motor()
            near = abs(pos[j] - link.targets[j]) < 0.1 * cfg.hold_bound_motor_rad
            if near and np.all(np.abs(vel) < cfg.still_rad_s):
                return
        raise self.stop(
            f"joint {j + 1} did not settle at its target within {cfg.settle_timeout_s:g} s"
        )

    def sweep(self, j: int, half_span: float, rows: Rows) -> None:
        """Down to ``start - half_span``, up to ``+ half_span`` and down again, reading the
        torques at constant speed both ways, then back to the start."""
        self.link.set_gains(j, self.gains_for(j, self.cfg.sweep_bandwidth_rad_s, self.factor[j]))
        lead = 0.25 * half_span  # the speed settles meanwhile: not read
        self.reach[j] = max(self.reach[j], half_span + lead)
        speed = half_span / self.cfg.pass_s
        lo, hi = self.start[j] - half_span, self.start[j] + half_span
        self.ramp(j, lo - lead, speed)
        self.ramp(j, hi + lead, speed, rows)
        self.ramp(j, lo - lead, speed, rows)
        self.ramp(j, self.start[j], speed)
        # only the reads within [lo, hi]: the speed was steady there
        rows[:] = [r for r in rows if r[0] != j or lo <= r[1][j] <= hi]

    def joint(self, j: int, rows: Rows) -> None:
        cfg = self.cfg
        half = cfg.first_span_motor_rad
        for stage in range(cfg.max_stages):
            self.say(f"joint {j + 1}: sweep {stage + 1}, +-{half:.3f} rad at the motor")
            self.sweep(j, half, rows)
            k_low = self.k_low(j, rows)
            self.gear_floor[j] = max(1.0, k_low)
            grow = cfg.range_rad * k_low / 1.25
            if grow < 1.2 * half:
                return
            half = grow

    def k_low(self, j: int, rows: Rows) -> float:
        """The smallest |direction * gear| the torques measured so far allow (with a 10 %
        margin): joint 1's own torques alone bound it loosely, the full fit tightly."""
        s = _samples(rows)
        low, _ = gear_bounds(j, s, self.g)
        if j == 0 and any(r[0] == 1 for r in rows):
            hyps = self.holding(lambda: fit_mapping(s, self.g))
            if hyps:
                best = hyps[0]
                low = max(low, abs(best.k[0]) - 3 * best.k_sigma[0])
        return 0.9 * low if math.isfinite(low) else 0.0


Rows = list[tuple[int, np.ndarray, float, float]]


def _samples(rows: Rows) -> Samples:
    return Samples(
        moved=np.array([r[0] for r in rows]),
        motor_rad=np.array([r[1] for r in rows]),
        torque_nm=np.array([r[2] for r in rows]),
        sign=np.array([r[3] for r in rows]),
    )


def measure(
    link: DriveLink,
    host: HostConfig,
    settings: CommissionSettings,
    say: Callable[[str], None] = lambda line: None,
) -> Measured:
    """Arm, sweep joint 2 then joint 1, bring both back to where they stood, IDLE; fit."""
    run = _Run(link, host, settings, say)
    run.start = link.read_encoders().copy()
    try:
        for j in (1, 0):
            run.arm_axis(j)
        rows: Rows = []
        for j in (1, 0):
            run.joint(j, rows)
    except CommissionAborted:
        raise
    except CanarmError as exc:  # the bus or a drive failed on the way: still a stop
        raise run.stop(str(exc)) from None
    except BaseException:
        run.stop("interrupted")
        raise
    link.idle()
    samples = _samples(rows)
    span = run.reach
    truth = run.truth_span if not np.isnan(run.truth0).any() else np.full(2, math.nan)
    return Measured(
        samples=samples,
        hypotheses=fit_mapping(samples, run.g),
        start_motor_rad=(float(run.start[0]), float(run.start[1])),
        span_motor_rad=(span[0], span[1]),
        truth_span_rad=(float(truth[0]), float(truth[1])),
        gain_factor=(run.factor[0], run.factor[1]),
        time_s=link.time_s,
    )
