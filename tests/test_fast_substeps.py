"""The compiled substeps (drive_emulator.fast_substeps) against the Python loop, bit for bit.

Every test runs one scenario through two cores, the compiled one and the reference
(``compiled=False``), feeds both the same frames and compares, after every step, everything
the step can change: the arm's bodies and solver impulses, every attribute of every axis
(estimator included), the noise generator's state, the disarm log and the frames out.
Floats are compared by their bits (``float.hex``: -0.0 is not 0.0 here, NaN equals NaN).
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

from dbc import (
    AxisState,
    ClearErrors,
    Codec,
    ControlMode,
    Estop,
    InputMode,
    SetAxisState,
    SetControllerMode,
    SetInputPos,
    SetInputTorque,
    SetInputVel,
    SetLimits,
    SimAxisInit,
    SimReset,
    SimStep,
)
from drive_emulator import EmulatorCore, load_scenario
from drive_emulator.core import COMPILED_ENV
from drive_emulator.faults import parse_faults
from drive_emulator.scenario import Scenario

CODEC = Codec()
STEPS = 3000

Script = Callable[[int, EmulatorCore], Iterator[Any]]


def _bits(v: Any) -> Any:
    if isinstance(v, float):
        return v.hex()
    if isinstance(v, tuple | list):
        return tuple(_bits(x) for x in v)
    if isinstance(v, dict):
        return tuple((k, _bits(x)) for k, x in sorted(v.items()))
    return v


def _snapshot(core: EmulatorCore) -> Any:
    arm = core._arm
    bodies = [
        (
            b.angle,
            b.angular_velocity,
            tuple(b.position),
            tuple(b.velocity),
            tuple(b.force),
            b.torque,
        )
        for b in (arm._b1, arm._b2)
    ]
    solver = [(c.impulse, getattr(c, "max_force", None)) for c in arm._space.constraints]
    axes = []
    for node in core.node_ids:
        axis = core.axis(node)
        state = {k: v for k, v in vars(axis).items() if k not in ("_cfg", "_pll", "_traj", "_cal")}
        pll = axis._pll
        state["pll"] = (pll.pos_counts, pll.vel_counts, pll.initialized)
        for name in ("_traj", "_cal"):  # slotted objects: every slot
            obj = getattr(axis, name)
            state[name] = tuple(getattr(obj, slot) for slot in type(obj).__slots__)
        state["estimates"] = axis.estimates()
        axes.append(state)
    return _bits(
        (
            core.time_us,
            dataclasses.astuple(core.arm_state),
            bodies,
            solver,
            [arm.brake_nm(j) for j in (0, 1)],
            axes,
            core._rng.bit_generator.state,
            [dataclasses.astuple(e) for e in core.disarms],
        )
    )


def _arm_msgs(
    node: int, control: int = ControlMode.TORQUE, inp: int = InputMode.PASSTHROUGH
) -> Iterator[Any]:
    yield ClearErrors(node)
    yield SetControllerMode(node, control, inp)
    yield SetAxisState(node, AxisState.CLOSED_LOOP_CONTROL)


def _workout(k: int, core: EmulatorCore) -> Iterator[Any]:
    """Torque control held near a moving target, with every transition the kernel leaves to
    Python: saturation at the torque and current limits, zero torque, sign changes each
    step, a disarm and re-arm, a watchdog expiry, an Estop, velocity and position limit
    faults, the other control and input modes, and periods of another length."""
    if k == 2260:  # a new world (new Chipmunk bodies) with joint 2 near its envelope's edge
        yield SimAxisInit(1, 3.0, 1.0)
        yield SimReset(5, 0)
    s = core.arm_state
    q, dq = (s.q1_rad, s.q2_rad), (s.dq1_rad_s, s.dq2_rad_s)
    for node in core.node_ids:
        cfg = core.axis(node).config
        limit = min(cfg.effective_torque_limit_nm, 300.0)  # the ideal drives have 1e5 N.m
        j = core.scenario.drive_for_node(node).joint - 1  # type: ignore[union-attr]
        if k % 250 == 1:  # (re-)arm every 250 ms: recovers from any fault below
            yield from _arm_msgs(node)
        if k == 700 and node == 0:
            yield SetAxisState(node, AxisState.IDLE)  # a disarm ...
            continue
        if 700 <= k < 720 and node == 0:
            continue
        if k == 720 and node == 0:
            yield from _arm_msgs(node)  # ... and a re-arm
        if 900 <= k < 1050 and node == 1:
            continue  # the host goes quiet for node 1: its watchdog expires mid-period
        if k == 1200 and node == 0:
            yield Estop(node)
            continue
        if k == 1300:
            yield from _arm_msgs(node, ControlMode.VELOCITY, InputMode.VEL_RAMP)
        if 1300 <= k < 1450:
            yield SetInputVel(node, 0.8 * math.sin(k / 40.0), 2.0)
            continue
        if k == 1450:
            yield from _arm_msgs(node, ControlMode.POSITION, InputMode.POS_FILTER)
        if 1450 <= k < 1600:
            yield SetInputPos(node, 0.3 * math.sin(k / 60.0), 0.0, 0.5)
            continue
        if k == 1600:
            yield from _arm_msgs(node, ControlMode.TORQUE, InputMode.TORQUE_RAMP)
        if 1600 <= k < 1700:
            yield SetInputTorque(node, 0.01 * (-1) ** (k // 10))
            continue
        if k == 1700:
            yield from _arm_msgs(node, ControlMode.POSITION, InputMode.PASSTHROUGH)
        if 1700 <= k < 1800:
            yield SetInputPos(node, 0.2, 0.0, 0.0)
            if 1750 <= k < 1770:  # a feed-forward beyond the limit: the integrator decays
                yield SetInputTorque(node, 2.0 * limit)
            continue
        if k == 1800:
            yield from _arm_msgs(node)
            yield SetLimits(node, 0.3, cfg.current_limit_a)  # a velocity limit it will exceed
        if k == 1900:
            yield SetLimits(node, cfg.vel_limit_rad_s, min(0.2 * cfg.current_limit_a, 10.0))
            yield from _arm_msgs(node)
        if k == 1950:
            yield SetLimits(node, cfg.vel_limit_rad_s, cfg.current_limit_a)
        if k == 2010:  # a current limit below the current flowing: a current violation
            yield SetLimits(node, cfg.vel_limit_rad_s, 1.0)
        if k == 2100:
            yield SetLimits(node, cfg.vel_limit_rad_s, cfg.current_limit_a)
        if k == 2260:  # re-armed after the reset
            yield from _arm_msgs(node)
        if 2260 <= k < 2400 and node == 1:
            yield SetInputTorque(node, 0.0)  # coasts out of the joint's envelope
            continue
        if 300 <= k < 330:
            torque = (2.0 if node == 0 else -2.0) * limit  # saturation (not ideal's), both signs
        elif 600 <= k < 610 or 2400 <= k < 2420:
            torque = 0.0
        elif 610 <= k < 650:
            torque = 0.5 * limit * (-1) ** k  # sign change every step
        elif 1990 <= k < 2010:
            torque = 0.9 * limit
        else:
            target = 0.6 * math.sin(k / 300.0 + j)
            gravity = (150.0, 30.0)[j] * math.cos(q[0] + (q[1] if j else 0.0))
            torque = gravity + 200.0 * (target - q[j]) - 30.0 * dq[j]
        yield SetInputTorque(node, min(max(torque, -3.0 * limit), 3.0 * limit))


def _dt_us(k: int) -> int:
    """1 ms periods, with stretches of 1.3 ms and 0.5 ms ones (another substep length)."""
    if 1000 <= k < 1100:
        return 1300
    if 2200 <= k < 2250:
        return 500
    return 1000


def _run_pair(world: Scenario, script: Script = _workout, steps: int = STEPS) -> EmulatorCore:
    """Run both cores, comparing at every step; the compiled one, with ``current_limit_hits``
    (the most seen over the run: a Sim_Reset zeroes it) in ``fast.hits_seen``."""
    fast = EmulatorCore(world, CODEC, "lockstep")
    ref = EmulatorCore(world, CODEC, "lockstep", compiled=False)
    assert not ref.compiled
    assert _snapshot(fast) == _snapshot(ref)
    index = 0  # the lockstep step index: 1 again after a Sim_Reset
    for k in range(1, steps + 1):
        out = []
        msgs = {id(core): list(script(k, core)) for core in (fast, ref)}
        if any(isinstance(m, SimReset) for m in msgs[id(fast)]):
            index = 0
        index += 1
        for core in (fast, ref):
            frames = []
            for msg in msgs[id(core)]:
                frames.extend(core.handle(CODEC.encode(msg)))
            frames.extend(core.handle(CODEC.encode(SimStep(index, _dt_us(k), 0))))
            out.append([(f.arbitration_id, f.data) for f in frames])
        assert out[0] == out[1], f"step {k}: frames differ"
        assert _snapshot(fast) == _snapshot(ref), f"step {k}: state differs"
        hits = max(fast.axis(n).status.current_limit_hits for n in fast.node_ids)
        fast.hits_seen = max(hits, getattr(fast, "hits_seen", 0))  # type: ignore[attr-defined]
        dones = sum(fast.axis(n).status.trajectory_done for n in fast.node_ids)
        fast.dones_seen = getattr(fast, "dones_seen", 0) + dones  # type: ignore[attr-defined]
    return fast


def _kernel_share(core: EmulatorCore) -> float:
    assert core._substeps is not None
    total = sum(
        math.ceil(_dt_us(k) * 1e-6 * core.scenario.substep_hz - 1e-9) for k in range(1, STEPS + 1)
    )
    return core._substeps.substeps_done / total


@pytest.mark.parametrize("name", ["default", "case1", "case2", "ideal"])
def test_the_kernel_is_bit_identical_to_the_python_loop(name: str) -> None:
    core = _run_pair(load_scenario(name))
    assert core.compiled
    # it ran most substeps, and the workout's transitions sent some to Python
    share = _kernel_share(core)
    assert 0.8 < share < 1.0, share
    reasons = {e.reason for e in core.disarms}
    assert {"requested", "WATCHDOG_TIMER_EXPIRED", "ESTOP_REQUESTED"} <= reasons, reasons
    assert "POSITION_LIMIT_VIOLATION" in reasons and "VELOCITY_LIMIT_VIOLATION" in reasons
    if not core.axis(0).config.current_bandwidth_rad_s == math.inf:
        assert "CURRENT_LIMIT_VIOLATION" in reasons, reasons  # ideal: the current jumps
    assert core.hits_seen > 100  # type: ignore[attr-defined]


def _with_noise(world: Scenario, rms: tuple[float, ...]) -> Scenario:
    drives = tuple(
        dataclasses.replace(d, encoder_noise_counts_rms=r)
        for d, r in zip(world.drives, rms, strict=True)
    )
    return dataclasses.replace(world, drives=drives)


@pytest.mark.parametrize("rms", [(2.0, 0.7), (0.0, 3.0)])
def test_encoder_noise_draws_the_same_numbers(rms: tuple[float, float]) -> None:
    core = _run_pair(_with_noise(load_scenario("case1"), rms), steps=1500)
    assert core._substeps is not None and core._substeps.substeps_done > 10000


def test_one_array_draw_is_the_scalar_draws_in_order() -> None:
    """What the kernel's noise relies on: numpy's Generator draws ``normal(0, scale, (n, k))``
    as the ``n * k`` scalar draws, row by row, each with its column's scale."""
    scales = np.array([2.0, 0.7, 5.0])
    a, b = np.random.default_rng(7), np.random.default_rng(7)
    block = a.normal(0.0, scales, size=(8, 3))
    scalar = [[float(b.normal(0.0, s)) for s in scales] for _ in range(8)]
    assert block.tolist() == scalar
    assert a.bit_generator.state == b.bit_generator.state


def test_a_single_drive_arm() -> None:
    world = load_scenario("case1")
    core = _run_pair(dataclasses.replace(world, drives=world.drives[:1]), steps=1200)
    assert core.compiled and core._substeps is not None and core._substeps.substeps_done > 8000


def test_drive_faults_stay_on_the_python_loop() -> None:
    world = dataclasses.replace(
        load_scenario("default"),
        faults=parse_faults({"stuck_encoder": "0.4@0", "encoder_noise_counts": 1.5}),
    )
    core = _run_pair(world, steps=800)
    assert core._substeps is not None and core._substeps.substeps_done == 0


def test_arming_at_start_up() -> None:
    world = load_scenario("default")
    drives = tuple(
        dataclasses.replace(d, firmware=dataclasses.replace(d.firmware, startup_closed_loop=True))
        for d in world.drives
    )
    core = _run_pair(dataclasses.replace(world, drives=drives), steps=600)
    assert core._substeps is not None and core._substeps.substeps_done > 0


def test_the_switch_and_the_silent_fallback(monkeypatch: pytest.MonkeyPatch) -> None:
    world = load_scenario("default")
    assert EmulatorCore(world, CODEC, "lockstep").compiled
    assert not EmulatorCore(world, CODEC, "lockstep", compiled=False).compiled
    monkeypatch.setenv(COMPILED_ENV, "0")
    assert not EmulatorCore(world, CODEC, "lockstep").compiled
    monkeypatch.setenv(COMPILED_ENV, "1")
    assert EmulatorCore(world, CODEC, "lockstep").compiled
    monkeypatch.setitem(sys.modules, "drive_emulator.fast_substeps", None)  # numba missing
    core = EmulatorCore(world, CODEC, "lockstep")
    assert not core.compiled
    core._run(1000)
    assert core.time_us == 1000


def _reconfigured(k: int, core: EmulatorCore) -> Iterator[Any]:
    """The workout, with the gains, the current loop and the torque limit changed at run
    time (as endpoint writes do) while armed: the kernel takes the new constants."""
    if k in (1250, 1500):
        for node in core.node_ids:
            cfg = core.axis(node).config
            core.axis(node).configure(
                vel_gain_nm_s_per_rad=cfg.vel_gain_nm_s_per_rad * 1.5,
                pos_gain_per_s=cfg.pos_gain_per_s * 0.5,
                current_bandwidth_rad_s=3000.0 if k == 1250 else math.inf,
                torque_limit_nm=min(cfg.effective_torque_limit_nm, 400.0) * 0.8,
            )
    yield from _workout(k, core)


@pytest.mark.parametrize("name", ["default", "ideal"])
def test_constants_configured_at_run_time_reach_the_kernel(name: str) -> None:
    core = _run_pair(load_scenario(name), _reconfigured)
    assert all(core.axis(n).config_version == 2 for n in core.node_ids)
    assert _kernel_share(core) > 0.8


def _trajectories(k: int, core: EmulatorCore) -> Iterator[Any]:
    """Position control in TRAP_TRAJ with a feed-forward inertia, a new goal every step and
    mid-move reversals, a re-referenced position frame, VEL_RAMP and POS_FILTER with the
    inertia, and calibrations (run on the Python loop) started, finished and cancelled."""
    if k == 1:
        for node in core.node_ids:
            core.axis(node).configure(
                pos_gain_per_s=30.0,
                vel_gain_nm_s_per_rad=(60.0, 15.0)[node],
                vel_integrator_gain_nm_per_rad=(300.0, 60.0)[node],
                inertia_nm_s2_per_rad=(5.0, 1.0)[node],
                trap_vel_limit_rad_s=1.5,
                trap_accel_limit_rad_s2=8.0,
                trap_decel_limit_rad_s2=6.0,
                motor_calibration_duration_s=0.05,
                encoder_offset_calibration_duration_s=0.0801,
            )
    for node in core.node_ids:
        if k % 250 == 1 or k in (1460, 1760):
            yield from _arm_msgs(node, ControlMode.POSITION, InputMode.TRAP_TRAJ)
        if k == 900 and node == 0:
            core.axis(node).set_absolute_position(1.0)  # (the frame no CAN codec has yet)
        if k == 1300 and node == 0:
            yield SetAxisState(node, AxisState.FULL_CALIBRATION_SEQUENCE)
        if k == 1320 and node == 1:
            yield SetAxisState(node, AxisState.MOTOR_CALIBRATION)
        if k == 1340 and node == 1:
            yield SetAxisState(node, AxisState.IDLE)  # cancelled
        if k == 1400 and node == 1:
            yield SetAxisState(node, AxisState.ENCODER_OFFSET_CALIBRATION)
        if k == 1420 and node == 1:
            yield Estop(node)  # cancelled, latched until the next arming's Clear_Errors
        if 1300 <= k < 1460:
            continue
        if k == 1550:
            yield from _arm_msgs(node, ControlMode.VELOCITY, InputMode.VEL_RAMP)
        if 1550 <= k < 1700:
            yield SetInputVel(node, 0.8 * math.sin(k / 40.0), 0.0)
            continue
        if k == 1700:
            yield from _arm_msgs(node, ControlMode.POSITION, InputMode.POS_FILTER)
        if 1700 <= k < 1760:
            yield SetInputPos(node, 0.3 * math.sin(k / 60.0), 0.0, 0.0)
            continue
        base = 1.0 if (node == 0 and k >= 900) else 0.0
        goal = base + (0.2 if (k // 600) % 2 else -0.2) * (1.0 if node == 0 else -1.0)
        if k % 600 in (2, 120, 121, 122, 123):  # a move, reversed mid-move, then short hops
            yield SetInputPos(node, goal + (0.02 * (k % 600 - 120) if k % 600 > 2 else 0.0), 0, 0)
        else:
            yield ClearErrors(node)  # feeds the watchdog, plans nothing: the move runs out


@pytest.mark.parametrize("name", ["default", "ideal"])
def test_trajectories_inertia_and_calibrations_in_the_kernel(name: str) -> None:
    core = _run_pair(load_scenario(name), _trajectories, steps=2000)
    assert core.compiled
    assert 0.8 < _kernel_share_of(core, 2000) < 1.0
    axis = core.axis(0)
    assert axis.status.input_mode == InputMode.TRAP_TRAJ and axis._pos_offset != 0.0
    assert core.dones_seen > 500  # type: ignore[attr-defined]


def _kernel_share_of(core: EmulatorCore, steps: int) -> float:
    assert core._substeps is not None
    total = sum(
        math.ceil(_dt_us(k) * 1e-6 * core.scenario.substep_hz - 1e-9) for k in range(1, steps + 1)
    )
    return core._substeps.substeps_done / total


INTEGRATOR_LIMITS_NM = (0.5, 0.05)


def _integrator_limited(k: int, core: EmulatorCore) -> Iterator[Any]:
    """The trajectories script with a finite ``vel_integrator_limit_nm`` per axis, set at
    the start and lowered mid-run (as the endpoint write does): the velocity loops' large
    integrator gains drive the integrator into the clamp. Records the largest integrator
    magnitude seen (before each step) in ``core.integrator_seen``."""
    yield from _trajectories(k, core)
    seen = getattr(core, "integrator_seen", [0.0, 0.0])
    for node in core.node_ids:
        seen[node] = max(seen[node], abs(core.axis(node)._integrator))
        if k == 1:
            core.axis(node).configure(vel_integrator_limit_nm=INTEGRATOR_LIMITS_NM[node])
        if k == 1000:
            core.axis(node).configure(vel_integrator_limit_nm=0.5 * INTEGRATOR_LIMITS_NM[node])
    core.integrator_seen = seen  # type: ignore[attr-defined]


@pytest.mark.parametrize("name", ["default", "ideal"])
def test_a_finite_integrator_limit_in_the_kernel(name: str) -> None:
    core = _run_pair(load_scenario(name), _integrator_limited, steps=2000)
    assert core.compiled and _kernel_share_of(core, 2000) > 0.8
    # the clamp was reached, exactly, and never passed (the first limit is the higher one)
    assert core.integrator_seen == list(INTEGRATOR_LIMITS_NM)  # type: ignore[attr-defined]
