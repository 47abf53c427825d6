"""The physical arm: a pymunk 2-link arm in a vertical plane, stepped at a fixed substep.

Geometry and conventions (the paper's Figure 1): joint 1 sits at the world origin, q1 is
link 1's angle from the horizontal, q2 is link 2's angle relative to link 1, both
counter-clockwise positive; gravity points along -y.

This module knows nothing about drives, CAN or time: it takes joint torques and external
loads for one substep and integrates.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pymunk

try:  # pymunk's own cffi binding of Chipmunk, for the per-substep hot path (see _Fast)
    from pymunk._chipmunk import ffi as _ffi
    from pymunk._chipmunk import lib as _cp
except ImportError:  # pragma: no cover - a pymunk without it takes the public API path
    _cp = _ffi = None

__all__ = ["LinkSpec", "ArmSpec", "ArmState", "PymunkArm"]


@dataclass(frozen=True, slots=True)
class LinkSpec:
    """One rigid link and the joint at its proximal end."""

    mass_kg: float
    length_m: float
    com_m: float
    inertia_com_kgm2: float
    viscous_friction_nm_s_per_rad: float = 0.0
    coulomb_friction_nm: float = 0.0

    def __post_init__(self) -> None:
        if not (self.mass_kg > 0 and self.length_m > 0 and self.inertia_com_kgm2 > 0):
            raise ValueError("link mass, length and inertia must be positive")
        if not 0.0 <= self.com_m <= self.length_m:
            raise ValueError("link centre of mass must lie on the link (0 <= com_m <= length_m)")
        if self.viscous_friction_nm_s_per_rad < 0 or self.coulomb_friction_nm < 0:
            raise ValueError("friction coefficients must be non-negative")


@dataclass(frozen=True, slots=True)
class ArmSpec:
    """The whole arm. Defaults are the paper's Table 2 read as two uniform rods."""

    link1: LinkSpec = LinkSpec(15.0, 1.0, 0.5, 15.0 / 12.0)
    link2: LinkSpec = LinkSpec(6.0, 1.0, 0.5, 6.0 / 12.0)
    payload_kg: float = 0.0
    gravity_m_s2: float = 9.81

    def __post_init__(self) -> None:
        if self.payload_kg < 0:
            raise ValueError("payload_kg must be non-negative")

    def link2_with_payload(self) -> tuple[float, float, float]:
        """(mass, com distance, inertia about the com) of link 2 with the tip payload folded in."""
        l2 = self.link2
        mass = l2.mass_kg + self.payload_kg
        com = (l2.mass_kg * l2.com_m + self.payload_kg * l2.length_m) / mass
        inertia = (
            l2.inertia_com_kgm2
            + l2.mass_kg * (l2.com_m - com) ** 2
            + self.payload_kg * (l2.length_m - com) ** 2
        )
        return mass, com, inertia


@dataclass(frozen=True, slots=True)
class ArmState:
    """Joint-space state of the arm."""

    q1_rad: float
    q2_rad: float
    dq1_rad_s: float
    dq2_rad_s: float


class PymunkArm:
    """A 2-link arm simulated by pymunk. ``step`` advances exactly one substep.

    Each link is a pymunk body whose origin is its proximal joint, with its centre of gravity at
    ``com_m`` along the link and its moment of inertia about that centre. A payload is a point
    mass at the tip of link 2, folded into link 2's body. Joints are pymunk ``PivotJoint``
    constraints; Coulomb friction is a pymunk ``SimpleMotor`` held at rate 0 whose impulse is
    capped at the friction torque (true stiction: the joint sticks while the applied torque is
    below the cap, the classic Chipmunk friction idiom); a holding brake raises the same cap
    while it is engaged. Viscous friction is a torque -b*dq applied each substep. A motor
    torque on joint 2 acts on link 2 and reacts on link 1.
    """

    def __init__(self, spec: ArmSpec, solver_iterations: int = 30) -> None:
        self.spec = spec
        self._iterations = solver_iterations
        self._visc1 = spec.link1.viscous_friction_nm_s_per_rad
        self._visc2 = spec.link2.viscous_friction_nm_s_per_rad
        self._brake_nm = [0.0, 0.0]
        self.set_state(ArmState(0.0, 0.0, 0.0, 0.0))

    def _build(self) -> None:
        """A fresh space: no warm-start impulses left over, so a reset run repeats exactly."""
        spec = self.spec
        space = pymunk.Space()
        space.gravity = (0.0, -spec.gravity_m_s2)
        space.iterations = self._iterations
        l1 = spec.link1
        m2, c2, i2 = spec.link2_with_payload()
        self._b1 = pymunk.Body(l1.mass_kg, l1.inertia_com_kgm2)
        self._b1.center_of_gravity = (l1.com_m, 0.0)
        self._b2 = pymunk.Body(m2, i2)
        self._b2.center_of_gravity = (c2, 0.0)
        space.add(self._b1, self._b2)
        space.add(
            pymunk.PivotJoint(space.static_body, self._b1, (0.0, 0.0), (0.0, 0.0)),
            pymunk.PivotJoint(self._b1, self._b2, (l1.length_m, 0.0), (0.0, 0.0)),
        )
        # One rate-0 motor per joint holds it with up to (Coulomb friction + brake) torque:
        # true stiction, and a holding brake when the drive engages one.
        self._holds: list[pymunk.SimpleMotor] = []
        for a, b in ((space.static_body, self._b1), (self._b1, self._b2)):
            motor = pymunk.SimpleMotor(a, b, 0.0)
            space.add(motor)
            self._holds.append(motor)
        self._space = space
        self._apply_holds()
        self._fast = _Fast.bind(space, self._b1, self._b2)

    def _apply_holds(self) -> None:
        for motor, link, brake in zip(
            self._holds, (self.spec.link1, self.spec.link2), self._brake_nm, strict=True
        ):
            motor.max_force = link.coulomb_friction_nm + brake

    def brake_nm(self, joint_index: int) -> float:
        """The holding-brake torque engaged on a joint now (0: released)."""
        return self._brake_nm[joint_index]

    @property
    def viscous_friction(self) -> tuple[float, float]:
        """(joint 1, joint 2) viscous friction coefficients, N.m.s/rad, as ``step`` applies."""
        return self._visc1, self._visc2

    def fast_handles(self) -> _Fast | None:
        """The current space's direct Chipmunk binding (None without pymunk's cffi binding).

        A new one after every ``set_state`` (a fresh space): callers that use its raw
        ``addresses`` hold this object for as long as they use them.
        """
        return self._fast

    def set_brake(self, joint_index: int, torque_nm: float) -> None:
        """Engage a holding brake of ``torque_nm`` on a joint (0 releases it)."""
        if self._brake_nm[joint_index] != torque_nm:
            self._brake_nm[joint_index] = torque_nm
            self._apply_holds()

    def set_state(self, state: ArmState) -> None:
        """Teleport the arm to a joint-space state with consistent body velocities."""
        self._build()
        b1, b2 = self._b1, self._b2
        q1, q12 = state.q1_rad, state.q1_rad + state.q2_rad
        w1, w12 = state.dq1_rad_s, state.dq1_rad_s + state.dq2_rad_s
        l1 = self.spec.link1.length_m
        b1.angle = q1
        b1.position = (0.0, 0.0)
        b1.angular_velocity = w1
        # pymunk's body velocity is that of the centre of gravity: v = w x r.
        c1 = b1.center_of_gravity.x
        b1.velocity = (-w1 * c1 * math.sin(q1), w1 * c1 * math.cos(q1))
        elbow = (l1 * math.cos(q1), l1 * math.sin(q1))
        v_elbow = (-w1 * elbow[1], w1 * elbow[0])
        c2 = b2.center_of_gravity.x
        b2.angle = q12
        b2.position = elbow
        b2.angular_velocity = w12
        b2.velocity = (
            v_elbow[0] - w12 * c2 * math.sin(q12),
            v_elbow[1] + w12 * c2 * math.cos(q12),
        )

    def state(self) -> ArmState:
        b1, b2 = self._b1, self._b2
        w1 = b1.angular_velocity
        return ArmState(b1.angle, b2.angle - b1.angle, w1, b2.angular_velocity - w1)

    def tip_position_m(self) -> tuple[float, float]:
        p = self._b2.local_to_world((self.spec.link2.length_m, 0.0))
        return (p.x, p.y)

    def step(
        self,
        tau1_nm: float,
        tau2_nm: float,
        dt: float,
        tip_force_n: tuple[float, float] | None = None,
    ) -> None:
        """Advance one substep with joint torques (ZOH over ``dt``) and an optional tip force."""
        b1, b2 = self._b1, self._b2
        w1 = b1.angular_velocity
        w_rel = b2.angular_velocity - w1
        t1 = tau1_nm - self._visc1 * w1
        t2 = tau2_nm - self._visc2 * w_rel
        b1.torque = t1 - t2
        b2.torque = t2
        if tip_force_n is not None:
            tip = b2.local_to_world((self.spec.link2.length_m, 0.0))
            b2.apply_force_at_world_point(tip_force_n, tip)
        self._space.step(dt)

    def advance(
        self,
        tau1_nm: float,
        tau2_nm: float,
        dt: float,
        tip_force_n: tuple[float, float] | None = None,
    ) -> tuple[float, float, float, float]:
        """``step`` then ``state``, as a plain (q1, q2, dq1, dq2) tuple: the emulator's hot path.

        Bit-identical to ``step`` followed by ``state()`` (tests/test_physics.py checks it);
        without the tip force it calls Chipmunk through pymunk's cffi binding directly,
        skipping pymunk's Python property and bookkeeping wrappers on every substep.
        """
        fast = self._fast
        if fast is None or tip_force_n is not None:
            self.step(tau1_nm, tau2_nm, dt, tip_force_n)
            s = self.state()
            return (s.q1_rad, s.q2_rad, s.dq1_rad_s, s.dq2_rad_s)
        return fast.advance(tau1_nm, tau2_nm, dt, self._visc1, self._visc2)


class _Fast:
    """Direct Chipmunk calls for one built space (pymunk internals, checked at bind time).

    ``Space.step``'s wrapper only adds bookkeeping for bodies and shapes added or removed
    during a step, post-step callbacks and a validity check of new bodies; the arm does none
    of that between ``_build`` calls, so calling ``cpSpaceStep`` directly is the same step.
    It holds pymunk's own objects, never their raw handles alone, so the handles live and
    die exactly as pymunk arranges (a raw space handle outliving its bodies' wrappers, or
    the reverse, frees them in the wrong order).
    """

    __slots__ = ("_space", "_b1", "_b2", "addresses")

    def __init__(self, space: pymunk.Space, b1: pymunk.Body, b2: pymunk.Body) -> None:
        self._space, self._b1, self._b2 = space, b1, b2
        cast = _ffi.cast
        self.addresses: tuple[int, int, int] = (
            int(cast("uintptr_t", space._space)),
            int(cast("uintptr_t", b1._body)),
            int(cast("uintptr_t", b2._body)),
        )
        """(cpSpace*, link 1's cpBody*, link 2's cpBody*) as integers, for compiled callers
        (``drive_emulator.fast_substeps``); valid exactly as long as this object lives."""

    @classmethod
    def bind(cls, space: pymunk.Space, b1: pymunk.Body, b2: pymunk.Body) -> _Fast | None:
        if _cp is None or _ffi is None or not all(hasattr(o, "_body") for o in (b1, b2)):
            return None
        if not hasattr(space, "_space"):
            return None
        space.step(0.0)  # let pymunk run its one-time checks of the new bodies
        return cls(space, b1, b2)

    def advance(
        self, tau1: float, tau2: float, dt: float, visc1: float, visc2: float
    ) -> tuple[float, float, float, float]:
        cp = _cp
        b1, b2 = self._b1._body, self._b2._body
        w1 = cp.cpBodyGetAngularVelocity(b1)
        t2 = tau2 - visc2 * (cp.cpBodyGetAngularVelocity(b2) - w1)
        cp.cpBodySetTorque(b1, tau1 - visc1 * w1 - t2)
        cp.cpBodySetTorque(b2, t2)
        cp.cpSpaceStep(self._space._space, dt)
        a1 = cp.cpBodyGetAngle(b1)
        w1 = cp.cpBodyGetAngularVelocity(b1)
        return (a1, cp.cpBodyGetAngle(b2) - a1, w1, cp.cpBodyGetAngularVelocity(b2) - w1)
