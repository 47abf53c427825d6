"""The emulator's compiled substeps: one numba call runs a control period's physics+firmware.

:func:`run_substeps` performs the float64 operations of every axis's
:meth:`firmware_model.Axis.tick` and of ``PymunkArm.advance`` one for one, in their order,
calling Chipmunk itself (the functions pymunk's cffi binding exposes, by address), so it is
bitwise equal to the Python loop of ``EmulatorCore._run``, which stays the reference and the
fallback (tests/test_fast_substeps.py runs both and compares every state with ``==``).

Longer than the house's module size because it is one kernel: the tick and the arm step
inlined into one compiled loop, together with the state layout it reads and writes, the
Chipmunk call shims and :class:`Substeps`, which fills that layout; apart, the layout and
the code that indexes it could drift. Only a compiled ``EmulatorCore`` imports it.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import math
import platform
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import numpy.typing as npt
from llvmlite import ir
from numba import njit, types
from numba.extending import intrinsic as _numba_intrinsic
from pymunk._chipmunk import ffi, lib

from firmware_model import Axis, ControlMode, InputMode
from firmware_model.axis import (
    LIMITED_BY_CURRENT_LIMIT,
    LIMITED_BY_TORQUE_LIMIT,
    LIMITED_BY_VEL_LIMITER,
)

if TYPE_CHECKING:
    from .arm import PymunkArm, _Fast
    from .scenario import Disturbance, DriveSpec

__all__ = ["Substeps", "run_substeps", "warm_up"]

FloatArray = npt.NDArray[np.float64]

# --- calling C by address from compiled code ------------------------------------------------
# A pointer argument is passed as a 64-bit integer: on x86-64 (and AArch64) that is the same
# register and the same bits. The callee's address is a runtime argument, never a constant in
# the compiled code, so numba can cache the kernel on disk.


def intrinsic(fn: Callable[..., Any]) -> Any:
    """numba's ``intrinsic`` (typed Any: its stubs spell the compile-time signature)."""
    return _numba_intrinsic(fn)


@intrinsic
def _call_d_p(typingctx: Any, fn: Any, p: Any) -> Any:
    """``double fn(void *p)``."""
    sig = types.float64(types.int64, types.int64)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        fnty = ir.FunctionType(ir.DoubleType(), [ir.IntType(64)])
        return builder.call(builder.inttoptr(args[0], fnty.as_pointer()), [args[1]])

    return sig, codegen


@intrinsic
def _call_v_pd(typingctx: Any, fn: Any, p: Any, x: Any) -> Any:
    """``void fn(void *p, double x)``."""
    sig = types.void(types.int64, types.int64, types.float64)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        fnty = ir.FunctionType(ir.VoidType(), [ir.IntType(64), ir.DoubleType()])
        builder.call(builder.inttoptr(args[0], fnty.as_pointer()), [args[1], args[2]])
        return context.get_dummy_value()

    return sig, codegen


@intrinsic
def _call_d_d(typingctx: Any, fn: Any, x: Any) -> Any:
    """``double fn(double x)``."""
    sig = types.float64(types.int64, types.float64)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        fnty = ir.FunctionType(ir.DoubleType(), [ir.DoubleType()])
        return builder.call(builder.inttoptr(args[0], fnty.as_pointer()), [args[1]])

    return sig, codegen


@intrinsic
def _call_vec_pdd(typingctx: Any, fn: Any, p: Any, x: Any, y: Any) -> Any:
    """``cpVect fn(void *p, cpVect v)``, cpVect being ``struct {double x, y;}``: by value, in
    two SSE registers each way on x86-64 (SysV), which LLVM's ``{double, double}`` return
    and two double arguments are (what clang emits for it)."""
    sig = types.UniTuple(types.float64, 2)(types.int64, types.int64, types.float64, types.float64)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        dbl = ir.DoubleType()
        fnty = ir.FunctionType(ir.LiteralStructType([dbl, dbl]), [ir.IntType(64), dbl, dbl])
        res = builder.call(builder.inttoptr(args[0], fnty.as_pointer()), list(args[1:]))
        values = [builder.extract_value(res, 0), builder.extract_value(res, 1)]
        return context.make_tuple(builder, signature.return_type, values)

    return sig, codegen


@intrinsic
def _call_v_pdddd(typingctx: Any, fn: Any, p: Any, a: Any, b: Any, c: Any, d: Any) -> Any:
    """``void fn(void *p, cpVect u, cpVect v)`` (cpVect by value: see _call_vec_pdd)."""
    f64 = types.float64
    sig = types.void(types.int64, types.int64, f64, f64, f64, f64)

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        dbl = ir.DoubleType()
        fnty = ir.FunctionType(ir.VoidType(), [ir.IntType(64), dbl, dbl, dbl, dbl])
        builder.call(builder.inttoptr(args[0], fnty.as_pointer()), list(args[1:]))
        return context.get_dummy_value()

    return sig, codegen


_STRUCTS_BY_VALUE = platform.machine().lower() in ("x86_64", "amd64")
"""Tip forces call Chipmunk functions that take and return cpVect by value, whose register
use _call_vec_pdd / _call_v_pdddd spell out for x86-64 only; elsewhere they stay Python's."""


def _address(name: str) -> int:
    return int(ffi.cast("uintptr_t", ffi.addressof(lib, name)))


def _libm_sin() -> int:
    """The address of libm's ``sin``: the function CPython's ``math.sin`` calls."""
    name = ctypes.util.find_library("m")
    if name is None:  # pragma: no cover - no libm to find: look in the process itself
        sin = ctypes.CDLL(None).sin
    else:
        sin = ctypes.CDLL(name).sin
    address = ctypes.cast(sin, ctypes.c_void_p).value
    if not address:  # pragma: no cover
        raise ImportError("libm's sin has no address")
    return address


# ptr: the functions, then the current space's handles (see Substeps._ptr)
_P_GET_W, _P_SET_T, _P_STEP, _P_GET_A, _P_SIN, _P_L2W, _P_FORCE = range(7)
_P_SPACE, _P_B1, _P_B2 = range(7, 10)

# ax: one row per axis, Axis._fast_export's order (the first 26 are written back; 12..25 are
# the trajectory, firmware_model.trajectory.TRAJECTORY_FIELDS)
(
    _POS,
    _VEL,
    _POS_SP,
    _VEL_SP,
    _TQ_SP,
    _INTEG,
    _IQ_SP,
    _IQ,
    _WD,
    _ALPHA,
    _ALPHA_DT,
    _HITS,
    _TJ_PEND,
    _TJ_DONE,
    _TJ_T,
    _TJ_XI,
    _TJ_XF,
    _TJ_VI,
    _TJ_AR,
    _TJ_VR,
    _TJ_DR,
    _TJ_TA,
    _TJ_TV,
    _TJ_TD,
    _TJ_TF,
    _TJ_YA,
    _IN_POS,
    _IN_VEL,
    _IN_TQ,
    _VLIM,
    _ILIM,
    _CMODE,
    _IMODE,
    _ARMED,
    _POFF,
) = range(35)
_N_STATE = 26
_N_AX = 35

# cst: one row per axis, the transmission then Axis._fast_constants' order, then the alpha
# of the current substep length (Substeps keeps it current)
(
    _DG,
    _OFF,
    _JOINT,
    _CPR,
    _RPC,
    _KP,
    _KI,
    _PGAIN,
    _VGAIN,
    _VIGAIN,
    _VTOL,
    _PMIN,
    _PMAX,
    _TMVL,
    _VRAMP,
    _TRAMP,
    _FKP,
    _FKI,
    _WDEN,
    _WDLIM,
    _TLIM,
    _KT,
    _IMARGIN,
    _IDEAL,
    _BW,
    _INERTIA,
    _TVMAX,
    _TAMAX,
    _TDMAX,
    _VILIM,
    _ALPHA_H,
) = range(31)
_N_CST = 31

# scal: per call
_S_H, _S_T0, _S_VISC1, _S_VISC2, _S_Q1, _S_Q2, _S_L2 = range(7)
_S_LIMITED = 7  # then one per axis: the last tick's Axis.torque_limit_cause (out)

# dist: one row per disturbance, in the scenario's order: 2*pi*f, phase, amplitude, offset,
# where it acts (_D_ON: 0.0 / 1.0 a joint-torque on joint 1 / 2, 2.0 / 3.0 a tip force in x / y)
_D_W, _D_PH, _D_AMP, _D_OFF, _D_ON = range(5)

_TORQUE = float(ControlMode.TORQUE_CONTROL)
_VELOCITY = float(ControlMode.VELOCITY_CONTROL)
_POSITION = float(ControlMode.POSITION_CONTROL)
_PASSTHROUGH = float(InputMode.PASSTHROUGH)
_VEL_RAMP = float(InputMode.VEL_RAMP)
_POS_FILTER = float(InputMode.POS_FILTER)
_TORQUE_RAMP = float(InputMode.TORQUE_RAMP)
_TRAP_TRAJ = float(InputMode.TRAP_TRAJ)
_DECAY = 0.99  # firmware_model.axis._INTEGRATOR_DECAY_WHEN_LIMITED
_BY_VEL = float(LIMITED_BY_VEL_LIMITER)
_BY_TORQUE = float(LIMITED_BY_TORQUE_LIMIT)
_BY_CURRENT = float(LIMITED_BY_CURRENT_LIMIT)


@njit(cache=True)
def _plan(
    s: FloatArray, xf: float, xi: float, vi: float, vmax: float, amax: float, dmax: float
) -> None:  # pragma: no cover - compiled (its Python twin is TrapezoidalTrajectory.plan)
    """``TrapezoidalTrajectory.plan`` into the trajectory columns of ``s``, op for op."""
    dx = xf - xi
    stop = vi * vi / (2.0 * dmax)
    sgn = math.copysign(1.0, dx - math.copysign(stop, vi))
    ar = sgn * amax
    dr = -sgn * dmax
    vr = sgn * vmax
    if sgn * vi > sgn * vr:
        ar = -sgn * amax
    ta = (vr - vi) / ar
    td = -vr / dr
    dx_min = 0.5 * ta * (vr + vi) + 0.5 * td * vr
    if sgn * dx < sgn * dx_min:
        den = dr - ar
        sq = (dr * vi * vi + 2.0 * ar * dr * dx) / den if den != 0.0 else 0.0
        vr = sgn * math.sqrt(sq if sq > 0.0 else 0.0)
        ta = (vr - vi) / ar
        if not ta > 0.0:
            ta = 0.0
        td = -vr / dr
        if not td > 0.0:
            td = 0.0
        tv = 0.0
    else:
        tv = (dx - dx_min) / vr
    s[_TJ_XI] = xi
    s[_TJ_XF] = xf
    s[_TJ_VI] = vi
    s[_TJ_AR] = ar
    s[_TJ_VR] = vr
    s[_TJ_DR] = dr
    s[_TJ_TA] = ta
    s[_TJ_TV] = tv
    s[_TJ_TD] = td
    s[_TJ_TF] = ta + tv + td
    s[_TJ_YA] = xi + vi * ta + 0.5 * ar * ta * ta
    s[_TJ_T] = 0.0
    s[_TJ_PEND] = 0.0
    s[_TJ_DONE] = 0.0


@njit(cache=True)
def run_substeps(
    n: int,
    ax: FloatArray,
    cst: FloatArray,
    noise: FloatArray,
    dist: FloatArray,
    ptr: npt.NDArray[np.int64],
    scal: FloatArray,
) -> int:  # pragma: no cover - compiled (its Python twin is Axis.tick + _run's loop)
    """Run substeps ``0..n-1`` of a period; return how many ran (the first one not run).

    Reads the joint angles from Chipmunk first. Stops before a substep in which any axis's
    tick would raise an error; ``ax`` and ``scal`` then hold the state after the substeps
    that ran (``scal``'s q1, q2 too).

    Exactness: the kernel performs the tick's and ``PymunkArm.advance``'s float64 operations
    one for one, in their order (numba neither reassociates nor contracts to FMA without
    ``fastmath``, which is not enabled). ``expm1`` (the current loop's alpha) is computed in
    Python with ``math.expm1``; the joint-torque disturbances' ``sin`` is libm's own ``sin``,
    the function ``math.sin`` calls, called by address.

    Inside, the kernel stops *before* any substep in which a tick would take an exceptional
    branch: any error raised (encoder not finite, ``dt * kp >= 1``, watchdog expiry, velocity,
    position or current limit), and writes back the state of the substeps it did; the Python
    path then does that substep and the rest of the period. A tick's changes are kept in
    scratch until every axis's tick of the substep has passed, so a stop discards nothing the
    Python path would not redo identically. All control and input modes the tick knows are
    run (any other value is run as the tick runs it: setpoints hold).
    """
    ns = ax.shape[0]
    h = scal[_S_H]
    t0 = scal[_S_T0]
    visc1 = scal[_S_VISC1]
    visc2 = scal[_S_VISC2]
    space = ptr[_P_SPACE]
    b1 = ptr[_P_B1]
    b2 = ptr[_P_B2]
    new = np.empty((ns, _N_STATE))
    out = np.empty(ns)
    limited_out = np.empty(ns)
    dt = h
    if n == 0:
        return 0  # (warm_up's call: no handles to read)
    a1 = _call_d_p(ptr[_P_GET_A], b1)  # the joints, as PymunkArm.state reads them
    scal[_S_Q1] = a1
    scal[_S_Q2] = _call_d_p(ptr[_P_GET_A], b2) - a1
    for i in range(n):
        q = (scal[_S_Q1], scal[_S_Q2])
        for r in range(ns):
            c = cst[r]
            a = ax[r]
            # 1. encoder + estimator (Axis.tick, PllEstimator.update)
            x = (c[_DG] * q[int(c[_JOINT])] + c[_OFF]) * c[_CPR] + noise[i, r]
            if not x - x == 0.0:
                return i  # encoder failure
            if not dt * c[_KP] < 1.0:
                return i  # unstable gain
            count = np.floor(x) + 0.0  # Python's int count, as a float (never -0.0)
            vel = a[_VEL]
            pos = a[_POS] + dt * vel
            delta = count - pos
            pos = pos + dt * c[_KP] * delta
            vel += dt * c[_KI] * delta
            if abs(vel) < 0.5 * dt * c[_KI]:
                vel = 0.0
            s = new[r]
            s[_POS] = pos
            s[_VEL] = vel
            for k in range(_POS_SP, _N_STATE):
                s[k] = a[k]
            limited_out[r] = 0.0
            out[r] = 0.0
            if a[_ARMED] == 0.0:
                continue

            # 2. supervision
            if c[_WDEN] != 0.0:
                elapsed = a[_WD] + dt
                s[_WD] = elapsed
                if elapsed >= c[_WDLIM]:
                    return i

            # 3. controller
            pos_est = pos * c[_RPC]
            if a[_POFF] != 0.0:
                pos_est += a[_POFF]
            vel_est = vel * c[_RPC]
            control_mode = a[_CMODE]
            input_mode = a[_IMODE]
            pos_sp = a[_POS_SP]
            vel_sp = a[_VEL_SP]
            torque_sp = a[_TQ_SP]
            if input_mode == _PASSTHROUGH:
                pos_sp = a[_IN_POS]
                vel_sp = a[_IN_VEL]
                torque_sp = a[_IN_TQ]
            elif input_mode == _TORQUE_RAMP:
                if dt > 0.0:
                    max_step = dt * c[_TRAMP]
                    step = a[_IN_TQ] - torque_sp
                    if step > max_step:
                        step = max_step
                    elif step < -max_step:
                        step = -max_step
                    torque_sp += step
            elif input_mode == _VEL_RAMP:
                torque_sp = 0.0
                if dt > 0.0:
                    max_step = dt * c[_VRAMP]
                    step = a[_IN_VEL] - vel_sp
                    if step > max_step:
                        step = max_step
                    elif step < -max_step:
                        step = -max_step
                    vel_sp += step
                    if c[_INERTIA] != 0.0:
                        torque_sp = step / dt * c[_INERTIA]
            elif input_mode == _POS_FILTER:
                accel = c[_FKP] * (a[_IN_POS] - pos_sp) + c[_FKI] * (a[_IN_VEL] - vel_sp)
                torque_sp = accel * c[_INERTIA] if c[_INERTIA] != 0.0 else 0.0
                vel_sp += dt * accel
                pos_sp += dt * vel_sp
            elif input_mode == _TRAP_TRAJ:  # TrapezoidalTrajectory.step / .evaluate
                if s[_TJ_PEND] != 0.0:
                    _plan(s, a[_IN_POS], pos_sp, vel_sp, c[_TVMAX], c[_TAMAX], c[_TDMAX])
                if s[_TJ_DONE] == 0.0:
                    t = s[_TJ_T]
                    if t > s[_TJ_TF]:
                        s[_TJ_DONE] = 1.0
                        pos_sp = s[_TJ_XF]
                        vel_sp = 0.0
                        accel = 0.0
                    else:
                        s[_TJ_T] = t + dt
                        ta = s[_TJ_TA]
                        if t < ta:
                            ar = s[_TJ_AR]
                            pos_sp = s[_TJ_XI] + s[_TJ_VI] * t + 0.5 * ar * t * t
                            vel_sp = s[_TJ_VI] + ar * t
                            accel = ar
                        elif t < ta + s[_TJ_TV]:
                            pos_sp = s[_TJ_YA] + s[_TJ_VR] * (t - ta)
                            vel_sp = s[_TJ_VR]
                            accel = 0.0
                        elif t < s[_TJ_TF]:
                            rest = t - s[_TJ_TF]
                            dr = s[_TJ_DR]
                            pos_sp = s[_TJ_XF] + 0.5 * dr * rest * rest
                            vel_sp = dr * rest
                            accel = dr
                        else:
                            pos_sp = s[_TJ_XF]
                            vel_sp = 0.0
                            accel = 0.0
                    torque_sp = accel * c[_INERTIA] if c[_INERTIA] != 0.0 else 0.0
            s[_POS_SP] = pos_sp
            s[_VEL_SP] = vel_sp
            s[_TQ_SP] = torque_sp

            vel_limit = a[_VLIM]
            vel_des = vel_sp
            if control_mode == _POSITION:
                vel_des += c[_PGAIN] * (pos_sp - pos_est)
            if vel_des > vel_limit:
                vel_des = vel_limit
            elif vel_des < -vel_limit:
                vel_des = -vel_limit

            if abs(vel_est) > c[_VTOL] * vel_limit:
                return i
            if not c[_PMIN] <= pos_est <= c[_PMAX]:
                return i

            torque = torque_sp
            v_err = 0.0
            cause = 0.0
            if control_mode >= _VELOCITY:
                v_err = vel_des - vel_est
                if c[_VGAIN] != 0.0:
                    torque += c[_VGAIN] * v_err
                torque += a[_INTEG]
            elif c[_TMVL] != 0.0 and vel_limit < math.inf:
                hi = (vel_limit - vel_est) * c[_VGAIN]
                lo = (-vel_limit - vel_est) * c[_VGAIN]
                if torque > hi:
                    torque = hi
                    cause = _BY_VEL
                elif torque < lo:
                    torque = lo
                    cause = _BY_VEL

            limited = False
            torque_limit = c[_TLIM]
            if torque > torque_limit:
                torque = torque_limit
                limited = True
                cause = _BY_TORQUE
            elif torque < -torque_limit:
                torque = -torque_limit
                limited = True
                cause = _BY_TORQUE

            current_limit = a[_ILIM]
            iq_sp = torque / c[_KT]
            current_limited = False
            if iq_sp > current_limit:
                iq_sp = current_limit
                current_limited = True
            elif iq_sp < -current_limit:
                iq_sp = -current_limit
                current_limited = True
            elif iq_sp != iq_sp:
                iq_sp = 0.0
                current_limited = True
            if current_limited:
                s[_HITS] = a[_HITS] + 1.0
                limited = True
                cause = _BY_CURRENT

            if control_mode < _VELOCITY:
                s[_INTEG] = 0.0
            else:
                if limited:
                    integrator = a[_INTEG] * _DECAY
                else:
                    integrator = a[_INTEG] + c[_VIGAIN] * dt * v_err
                    if integrator - integrator != 0.0:
                        integrator = 0.0
                integrator_limit = c[_VILIM]
                if integrator > integrator_limit:
                    integrator = integrator_limit
                elif integrator < -integrator_limit:
                    integrator = -integrator_limit
                s[_INTEG] = integrator

            s[_IQ_SP] = iq_sp
            if c[_IDEAL] != 0.0:
                iq = iq_sp
            else:
                alpha = a[_ALPHA]
                if dt != a[_ALPHA_DT]:
                    alpha = c[_ALPHA_H]
                    s[_ALPHA] = alpha
                    s[_ALPHA_DT] = dt
                iq_old = a[_IQ]
                iq = iq_old + alpha * (iq_sp - iq_old)
            s[_IQ] = iq
            if abs(iq) > current_limit + c[_IMARGIN]:
                return i
            limited_out[r] = cause
            out[r] = c[_KT] * iq

        # every tick passed: commit them, then the arm (_run's torques, PymunkArm.advance)
        tau0 = 0.0
        tau1 = 0.0
        for r in range(ns):
            a = ax[r]
            s = new[r]
            for k in range(_N_STATE):
                a[k] = s[k]
            scal[_S_LIMITED + r] = limited_out[r]
            jt = cst[r, _DG] * out[r]
            if cst[r, _JOINT] == 0.0:
                tau0 += jt
            else:
                tau1 += jt
        fx = 0.0
        fy = 0.0
        if dist.shape[0]:
            t = t0 + i * h
            for k in range(dist.shape[0]):
                d = dist[k]
                v = d[_D_OFF] + d[_D_AMP] * _call_d_d(ptr[_P_SIN], d[_D_W] * t + d[_D_PH])
                on = d[_D_ON]
                if on == 0.0:
                    tau0 += v
                elif on == 1.0:
                    tau1 += v
                elif on == 2.0:
                    fx += v
                else:
                    fy += v
        w1 = _call_d_p(ptr[_P_GET_W], b1)
        t2 = tau1 - visc2 * (_call_d_p(ptr[_P_GET_W], b2) - w1)
        _call_v_pd(ptr[_P_SET_T], b1, tau0 - visc1 * w1 - t2)
        _call_v_pd(ptr[_P_SET_T], b2, t2)
        if fx != 0.0 or fy != 0.0:  # PymunkArm.step's tip force (Python: `if fx or fy`)
            tip = _call_vec_pdd(ptr[_P_L2W], b2, scal[_S_L2], 0.0)
            _call_v_pdddd(ptr[_P_FORCE], b2, fx, fy, tip[0], tip[1])
        _call_v_pd(ptr[_P_STEP], space, h)
        a1 = _call_d_p(ptr[_P_GET_A], b1)
        scal[_S_Q1] = a1
        scal[_S_Q2] = _call_d_p(ptr[_P_GET_A], b2) - a1
    return n


class _SlotLike(Protocol):
    """The part of :class:`drive_emulator.slots.AxisSlot` used here."""

    @property
    def spec(self) -> DriveSpec: ...
    @property
    def axis(self) -> Axis: ...
    @property
    def joint_index(self) -> int: ...
    @property
    def faults(self) -> object | None: ...


class Substeps:
    """:func:`run_substeps` bound to one emulator's axes and arm.

    :meth:`Substeps.run` declines the whole period (0 substeps done) unless:

    * the arm has its direct Chipmunk binding and no drive fault plan is active (disturbances
      are computed in the kernel: joint torques, and tip forces through Chipmunk's
      ``cpBodyLocalToWorld`` / ``cpBodyApplyForceAtWorldPoint`` as ``PymunkArm.step`` calls
      them; those pass ``cpVect`` by value, so a tip-force scenario is compiled on x86-64 only);
    * every axis has no start-up arming pending and an initialised estimator;
    * every joint's brake already is what the substep would set (released while armed, the
      spec's torque while not), so the substep's ``set_brake`` is a no-op.

    Encoder noise: the kernel takes the period's draws as an array, drawn by
    :meth:`Substeps.run` before the call in the Python path's order (substep, then axis), from
    the same generator; numpy's ``Generator.normal`` gives the same numbers for one draw of
    shape ``(n, k)`` as for ``n * k`` scalar draws (tested), and the Python path uses the
    already drawn values for any substep the kernel left.

    Keeping Chipmunk's objects alive: the raw cpSpace*/cpBody* addresses come from the arm's
    current ``_Fast`` binding (``PymunkArm.fast_handles``), which holds pymunk's own Python
    objects; :class:`Substeps` holds that binding for as long as it uses its addresses, so no
    raw handle outlives its wrapper.

    Imported only by ``EmulatorCore`` when it is built compiled: ``EmulatorCore(...,
    compiled=False)`` or ``CANARM_EMULATOR_COMPILED=0`` in the environment never imports
    this module. The kernel is compiled once and cached on disk by numba
    (``cache=True``); :func:`warm_up` loads it at construction, not in the first period.
    """

    def __init__(
        self, slots: Sequence[_SlotLike], arm: PymunkArm, disturbances: Sequence[Disturbance]
    ) -> None:
        self._slots = tuple(slots)
        self._arm = arm
        self._axes = tuple(s.axis for s in self._slots)
        ns = len(self._slots)
        self._cst = np.array(
            [
                (
                    s.spec.direction * s.spec.gear_ratio,
                    s.spec.encoder_offset_rad,
                    float(s.joint_index),
                    *s.axis._fast_constants(),
                    0.0,
                )
                for s in self._slots
            ],
            dtype=np.float64,
        )
        assert self._cst.shape == (ns, _N_CST)
        self._bw = tuple(float(v) for v in self._cst[:, _BW])
        self._h = math.nan
        self._versions = [a.config_version for a in self._axes]
        # (slot position, joint, spec's brake torque) of every axis with a brake
        self._brakes = tuple(
            (k, s.joint_index, s.spec.brake_torque_nm)
            for k, s in enumerate(self._slots)
            if s.spec.brake_torque_nm
        )
        self._noisy = tuple(
            (k, s.spec.encoder_noise_counts_rms)
            for k, s in enumerate(self._slots)
            if s.spec.encoder_noise_counts_rms > 0.0
        )
        self._noise_scale = np.array([sigma for _, sigma in self._noisy], dtype=np.float64)
        self._zeros: dict[int, FloatArray] = {}
        self._dist = np.array(
            [
                (2.0 * math.pi * d.frequency_hz, d.phase_rad, d.amplitude, d.offset, _on(d))
                for d in disturbances
            ],
            dtype=np.float64,
        ).reshape(len(disturbances), 5)
        self._ptr = np.zeros(_P_B2 + 1, dtype=np.int64)
        self._ptr[:_P_SPACE] = (
            _address("cpBodyGetAngularVelocity"),
            _address("cpBodySetTorque"),
            _address("cpSpaceStep"),
            _address("cpBodyGetAngle"),
            _libm_sin(),
            _address("cpBodyLocalToWorld"),
            _address("cpBodyApplyForceAtWorldPoint"),
        )
        self._fast: _Fast | None = None
        """The arm binding whose addresses are in ``_ptr``: held, so they stay valid."""
        self._scal = np.zeros(_S_LIMITED + ns, dtype=np.float64)
        self.substeps_done = 0
        """How many substeps the kernel ran (the Python loop ran the rest)."""
        visc1, visc2 = arm.viscous_friction
        self._scal[_S_VISC1] = visc1
        self._scal[_S_VISC2] = visc2

    @classmethod
    def bind(
        cls, slots: Sequence[_SlotLike], arm: PymunkArm, disturbances: Sequence[Disturbance]
    ) -> Substeps | None:
        """The kernel for this emulator, or None where it never applies (a tip-force
        disturbance off x86-64, no direct Chipmunk binding, not one or two axes)."""
        if not _STRUCTS_BY_VALUE and any(d.kind != "joint_torque" for d in disturbances):
            return None
        if not 1 <= len(slots) <= 2 or arm.fast_handles() is None:
            return None
        kernel = cls(slots, arm, disturbances)
        warm_up()
        return kernel

    def run(
        self, n: int, h: float, t0: float, rng: np.random.Generator
    ) -> tuple[int, list[list[float]] | None, list[float] | None]:
        """Run what it can of a period's ``n`` substeps of length ``h`` from ``t0``.

        Returns how many substeps ran (0: none, maybe a period it does not run at all);
        where encoder noise was drawn for the period, the draws (substep, then axis: 0.0 for
        an axis without noise) for the Python path to use in the substeps left, else None;
        and the joint angles ``[q1, q2]`` after the substeps that ran (None where it ran
        none and read none: the Python path reads them from the arm).
        """
        fast = self._arm.fast_handles()
        if fast is None or n < 1:
            return 0, None, None
        rows = []
        for slot in self._slots:
            if slot.faults is not None:
                return 0, None, None
            row = slot.axis._fast_export()
            if row is None:
                return 0, None, None
            rows.append(row)
        arm = self._arm
        for k, j, brake in self._brakes:
            if arm.brake_nm(j) != (0.0 if rows[k][_ARMED] else brake):
                return 0, None, None
        if not 0.0 < h < math.inf:
            return 0, None, None
        for k, axis in enumerate(self._axes):
            if axis.config_version != self._versions[k]:  # configured since: fresh constants
                self._cst[k, _CPR:_ALPHA_H] = axis._fast_constants()
                self._versions[k] = axis.config_version
                self._bw = tuple(float(v) for v in self._cst[:, _BW])
                self._h = math.nan
        if h != self._h:
            self._cst[:, _ALPHA_H] = [-math.expm1(-bw * h) for bw in self._bw]
            self._h = h
        if fast is not self._fast:
            self._ptr[_P_SPACE:] = fast.addresses
            self._fast = fast
        drawn: list[list[float]] | None = None
        if self._noisy:
            noise = np.zeros((n, len(self._slots)))
            noise[:, [k for k, _ in self._noisy]] = rng.normal(
                0.0, self._noise_scale, size=(n, len(self._noisy))
            )
            drawn = noise.tolist()
        else:
            noise = self._zeros.get(n)  # type: ignore[assignment]
            if noise is None:
                noise = self._zeros.setdefault(n, np.zeros((n, len(self._slots))))
        ax = np.array(rows, dtype=np.float64)
        scal = self._scal
        scal[_S_H] = h
        scal[_S_T0] = t0
        scal[_S_L2] = arm.spec.link2.length_m
        done = int(run_substeps(n, ax, self._cst, noise, self._dist, self._ptr, scal))
        out = scal.tolist()
        if done:
            self.substeps_done += done
            for k, (axis, row) in enumerate(zip(self._axes, ax.tolist(), strict=True)):
                axis._fast_import(row, out[_S_LIMITED + k])
        return done, drawn, [out[_S_Q1], out[_S_Q2]]


def _on(d: Disturbance) -> float:
    if d.kind == "joint_torque":
        return float(d.joint - 1)
    return 2.0 if d.axis == "x" else 3.0


def warm_up() -> None:
    """Compile :func:`run_substeps` (or load it from numba's cache) for the argument types
    :class:`Substeps` passes, without running a substep."""
    f = np.zeros((1, _N_CST))
    run_substeps(
        0,
        np.zeros((1, _N_AX)),
        f,
        np.zeros((0, 1)),
        np.zeros((0, 5)),
        np.zeros(_P_B2 + 1, np.int64),
        np.zeros(_S_LIMITED + 1),
    )
