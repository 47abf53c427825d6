"""Tests against canarm's emulated drives through its pytest plugin (docs/testing.md):
a built-in controller's tracking, a controller object of this file's own, and a host of
one's own (raw python-can) reading the drives' heartbeats and encoder estimates.

    pip install canarm pytest       # the plugin comes with canarm
    pytest test_canarm_plugin.py    # also with pytest-xdist: pytest -n 2
"""

from __future__ import annotations

import struct

import can
import numpy as np

from host.config import HostConfig

HEARTBEAT, ENCODER_ESTIMATES = 0x01, 0x09  # CANSimple command ids: id = node << 5 | cmd
IDLE = 1


class GravityPD:
    """PD with gravity compensation on the host's arm model (kp N·m/rad, kd N·m·s/rad)."""

    name = "gravity-pd"

    def __init__(self) -> None:
        self.model = HostConfig().arm
        self.kp = np.array([2000.0, 500.0])
        self.kd = np.array([300.0, 70.0])
        self.steps = 0

    def reset(self) -> None:
        self.steps = 0

    def step(self, ref, meas, dt):
        self.steps += 1
        gravity = self.model.gravity(meas.q)
        return self.kp * (ref.q - meas.q) + self.kd * (ref.dq - meas.dq) + gravity


def test_computed_torque_tracks_the_circle(canarm_bench):
    result = canarm_bench.play("ctpd", trajectory="circle", duration_s=2.0)
    assert not result.metrics["partial"], result.metrics["stop_reason"]
    assert result.metrics["rms_cartesian_error_m"] < 1e-3  # 1 mm (it gives 0.13 mm)
    assert len(result.trace["t"]) == 2000  # 2 s at 1 kHz
    assert (result.out_dir / "metrics.json").is_file()


def test_own_controller_object(canarm_bench):
    controller = GravityPD()
    result = canarm_bench.play(controller, trajectory="circle", duration_s=1.0)
    assert not result.metrics["partial"], result.metrics["stop_reason"]
    assert result.metrics["controller"] == "gravity-pd"
    assert controller.steps == result.metrics["cycles"]
    error = np.hypot(result.trace["q1"] - result.trace["q1_ref"],
                     result.trace["q2"] - result.trace["q2_ref"])  # fmt: skip
    assert error.max() < 0.01  # rad (it gives 3.2 mrad)
    assert result.metrics["rms_cartesian_error_m"] < 5e-3  # 5 mm (it gives 3.2 mm)


def test_own_host_hears_the_drives(canarm_drives):
    drives = canarm_drives(mode="realtime")
    wanted = {(n, cmd) for n in drives.node_ids for cmd in (HEARTBEAT, ENCODER_ESTIMATES)}
    heard: dict[tuple[int, int], bytes] = {}
    with can.Bus(**drives.bus_kwargs) as bus:
        # Estimates come every 1 ms, heartbeats every 0.1 s: all are in the first thousands.
        for _ in range(10_000):
            msg = bus.recv(2.0)
            if msg is None or wanted <= heard.keys():
                break
            if not msg.is_extended_id and not msg.is_remote_frame:
                heard[(msg.arbitration_id >> 5, msg.arbitration_id & 0x1F)] = bytes(msg.data)
    assert wanted <= heard.keys(), f"heard only {sorted(heard)}"
    for node in drives.node_ids:
        axis_error, axis_state = struct.unpack_from("<IB", heard[(node, HEARTBEAT)])
        assert (axis_error, axis_state) == (0, IDLE)  # no host has armed them
        pos_turns, vel_turns_s = struct.unpack("<ff", heard[(node, ENCODER_ESTIMATES)])
        assert np.isfinite(pos_turns) and abs(vel_turns_s) < 0.01  # at rest
