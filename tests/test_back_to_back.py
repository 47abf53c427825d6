"""Host and emulator back to back in one process, on python-can's virtual bus."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from bench_helpers import bench, play

from dbc import AxisState
from drive_emulator import load_scenario
from host.arm.model import arm_preset
from host.config import HostConfig, JointConfig
from host.run.metrics import compute_metrics


def _rms_cart_mm(rec) -> float:  # type: ignore[no-untyped-def]
    m = compute_metrics(rec.t, rec.q_ref, rec.q, rec.tau, arm_preset("rod"))
    return m.rms_cartesian_error_m * 1e3


def test_ideal_world_tracks_to_a_fraction_of_a_millimetre(virtual_channel: str) -> None:
    with bench(load_scenario("ideal"), virtual_channel) as b:
        rec = play(b, duration_s=2.0)
        assert not rec.partial, rec.stop_reason
        assert rec.cycles == 2000
        assert _rms_cart_mm(rec) < 0.5
        for axis in b.client.axes:
            assert axis.heartbeat is not None and axis.heartbeat.axis_state == AxisState.IDLE


def test_default_world_tracks_within_two_millimetres(virtual_channel: str) -> None:
    with bench(load_scenario("default"), virtual_channel) as b:
        rec = play(b, duration_s=2.0)
        assert not rec.partial, rec.stop_reason
        assert _rms_cart_mm(rec) < 2.0
        # The encoder is quantised (16 bit) and filtered; the truth is not.
        assert np.max(np.abs(rec.q_meas - rec.q)) > 0.0


def _geared(scenario_name: str) -> tuple:  # type: ignore[type-arg]
    world = load_scenario(scenario_name)
    gears = [(9.0, -1, 1.234), (4.0, 1, -0.5)]
    drives = tuple(
        dataclasses.replace(
            d,
            gear_ratio=g,
            direction=s,
            encoder_offset_rad=o,
            firmware=dataclasses.replace(
                d.firmware,
                torque_limit_nm=1e5 / g,
                current_limit_a=1e5,
                pos_min_rad=-float("inf"),  # the envelope is in motor radians: gear x joint
                pos_max_rad=float("inf"),
            ),
        )
        for d, (g, s, o) in zip(world.drives, gears, strict=True)
    )
    joints = tuple(
        JointConfig(d.node_id, g, s, o) for d, (g, s, o) in zip(drives, gears, strict=True)
    )
    return dataclasses.replace(world, drives=drives), HostConfig(joints=joints)


def test_gear_direction_and_offset_round_trip(virtual_channel: str) -> None:
    """With a geared, reversed, offset transmission and a host config that matches it,
    tracking is as good as direct drive: the unit conversions agree end to end."""
    world, cfg = _geared("ideal")
    with bench(world, virtual_channel, host_config=cfg) as b:
        rec = play(b, duration_s=1.0, host_config=cfg)
    assert not rec.partial, rec.stop_reason
    assert _rms_cart_mm(rec) < 0.5
    assert np.max(np.abs(rec.q_meas - rec.q)) < 1e-3


def test_a_host_config_that_ignores_the_gear_does_not_track(virtual_channel: str) -> None:
    world, _ = _geared("ideal")
    with bench(world, virtual_channel) as b:
        rec = play(b, duration_s=0.3)
    assert rec.partial or _rms_cart_mm(rec) > 10.0


@pytest.mark.parametrize(("host_drop", "emu_drop"), [(7, 0), (0, 11), (13, 17)])
def test_lost_frames_cost_retries_not_a_different_run(
    virtual_channel: str, host_drop: int, emu_drop: int
) -> None:
    """Dropped commands and dropped feedback are recovered by the lockstep protocol, and
    the run is bit-for-bit the run without losses."""
    world = load_scenario("default")
    with bench(world, virtual_channel + "a") as b:
        clean = play(b, duration_s=0.3)
    with bench(
        world, virtual_channel + "b", drop_host_every=host_drop, drop_emulator_every=emu_drop
    ) as b:
        lossy = play(b, duration_s=0.3)
        retries = b.client.stats.step_retries
    assert not lossy.partial, lossy.stop_reason
    assert retries > 0
    np.testing.assert_array_equal(lossy.q, clean.q)
    np.testing.assert_array_equal(lossy.tau, clean.tau)


def test_the_host_never_commands_beyond_its_joint_torque_limit(virtual_channel: str) -> None:
    """HostConfig's torque_limit_nm is a promise kept at the client: a joint limited to 40 N.m
    (below the ~120 N.m RMS that gravity alone asks of joint 1) is commanded at most 40."""
    cfg = HostConfig(joints=(JointConfig(0, torque_limit_nm=40.0), JointConfig(1)))
    with bench(load_scenario("ideal"), virtual_channel, host_config=cfg) as b:
        rec = play(b, duration_s=0.3, host_config=cfg)
    assert np.nanmax(np.abs(rec.tau[:, 0])) == 40.0
    assert np.nanmax(np.abs(rec.tau[:, 1])) > 0.0


def test_an_estop_refuses_the_run_only_when_a_fresh_heartbeat_confirms_it(
    virtual_channel: str,
) -> None:
    from dbc import AxisError
    from host.errors import DriveFault

    with bench(load_scenario("default"), virtual_channel) as b:
        b.client.wait_present(5.0)
        # One heartbeat whose error bits a corrupted frame turned into ESTOP_REQUESTED: the
        # drive, asked again, says otherwise, and the run goes on.
        axis = b.client.axes[0]
        assert axis.heartbeat is not None
        axis.heartbeat = dataclasses.replace(
            axis.heartbeat, axis_error=int(AxisError.ESTOP_REQUESTED)
        )
        b.client.refuse_if_estopped()
        # A real Estop is latched: refused, bring-up included, until cleared on purpose.
        b.client.estop_all()
        b.client.refresh_heartbeats(0.3)
        with pytest.raises(DriveFault, match=r"node\(s\) 0, 1 emergency-stopped"):
            b.client.refuse_if_estopped()
        with pytest.raises(DriveFault, match="emergency-stopped"):
            b.client.bring_up()
        b.client.clear_errors_all()
        b.client.refresh_heartbeats(0.3)
        b.client.bring_up()
        assert all(a.heartbeat.axis_state == AxisState.CLOSED_LOOP_CONTROL for a in b.client.axes)  # type: ignore[union-attr]
        b.client.idle_all()
