"""Which runs a fault campaign makes: every fault type at its levels, in lockstep and (the
timing and bus faults) in real time, each on ``default`` (or the user's scenario) plus a
``[faults]`` table, and the supervision and bounds its runs are judged by. A user's
trajectory replaces the circle; the runs keep the campaign's durations and onsets.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

from host.studies.inputs import PAPER, StudyInputs

__all__ = [
    "CONTROLLER",
    "FOLLOWING_ERROR_RAD",
    "INITIAL_ERROR_RAD",
    "STATUSES",
    "SURVIVE_ERROR_M",
    "TRAJECTORY",
    "CampaignRun",
    "campaign",
    "scenario_text",
    "survive_error_m",
    "trajectory_of",
]

SURVIVE_ERROR_M = 0.01
"""A run survives a fault if the true end effector stays within 10 mm of the reference
(0.5 % of the arm's 2 m reach; the fault-free ctpd run stays within ~1.2 mm)."""
FOLLOWING_ERROR_RAD = 0.1
"""The campaign host's following-error limit (measured joint angle against the reference),
as a drive's following-error window: 0.1 rad, ~100 times the fault-free run's error."""
CONTROLLER = ("ctpd", "default")
"""The campaign's controller and preset unless ``canarm faults --controller`` names another."""
TRAJECTORY = "circle"

STATUSES = ("survived", "safe-stopped", "degraded", "crashed")

INITIAL_ERROR_RAD = (0.0, 0.0)


@dataclass(frozen=True, slots=True)
class CampaignRun:
    """One run: a fault at one level (``faults`` in ``--fault`` syntax; empty: baseline),
    with ``controller`` (any name host.controllers.resolve_controller takes) and its
    ``preset``."""

    fault: str
    level: str
    faults: str
    mode: str = "lockstep"
    duration_s: float = 4.0
    onset_s: float = 0.0
    controller: str = CONTROLLER[0]
    preset: str = CONTROLLER[1]
    inputs: StudyInputs = PAPER
    """The world, arm and trajectory the run is on (the paper's by default)."""

    @property
    def run_id(self) -> str:
        level = re.sub(r"[^A-Za-z0-9.]+", "", self.level.replace("/", "per").replace("±", "pm"))
        return f"{self.mode}-{self.fault}-{level}"


def campaign(quick: bool = False) -> list[CampaignRun]:
    """The runs: every fault type at its levels, in lockstep and (the timing and bus faults)
    in real time; ``quick``: one or two levels each, short, lockstep only."""
    d = 1.0 if quick else 4.0
    t0 = 0.3 if quick else 1.0
    rt = 1.0 if quick else 3.0

    def run(fault: str, level: str, text: str, onset: float = 0.0, mode: str = "lockstep"):
        return CampaignRun(fault, level, text, mode, rt if mode == "realtime" else d, onset)

    if quick:
        return [
            run("none", "baseline", ""),
            run("drop", "0.05", "drop=0.05"),
            run("delay", "5 ms", "delay_s=0.005"),
            run("bus_off", "20 ms", f"bus_off={t0}:0.02", t0),
            run("bus_off", "300 ms", f"bus_off={t0}:0.3", t0),
            run("babble", "2 kHz", f"babble_hz=2000,babble_start_s={t0},babble_duration_s=0.5", t0),
            run("stuck_encoder", "node 1", f"stuck_encoder={t0}@1", t0),
            run("encoder_dropout", "node 0", f"encoder_dropout={t0}@0", t0),
            run("feedback_dropout", "node 0", f"feedback_dropout={t0}@0", t0),
            run("torque_limit", "100 N·m node 0", f"torque_limit={t0}:100@0", t0),
            run("payload", "1 kg", f"payload={t0}:1", t0),
        ]  # lockstep only: what a real-time run tracks depends on the machine's load
    runs = [run("none", "baseline", "")]
    for name, levels in (
        ("drop", ("0.01", "0.05")),
        ("drop_in", ("0.05",)),
        ("duplicate", ("0.05",)),
        ("reorder", ("0.05",)),
        ("corrupt", ("0.001", "0.01")),
        ("short_dlc", ("0.05",)),
    ):
        runs += [run(name, lv, f"{name}={lv}") for lv in levels]
    runs += [
        run("delay", "2 ms", "delay_s=0.002"),
        run("delay", "10 ms", "delay_s=0.01"),
        run("delay", "5 ± 4 ms", "delay_s=0.005,jitter_s=0.004"),
        run("bus_off", "20 ms", f"bus_off={t0}:0.02", t0),
        run("bus_off", "300 ms", f"bus_off={t0}:0.3", t0),
        run("bus_off", "2/s of 10 ms", "bus_off=2/s:0.01"),
        run("babble", "1 kHz on 0x000", f"babble_hz=1000,babble_start_s={t0}", t0),
        run("babble", "5 kHz on 0x000", f"babble_hz=5000,babble_start_s={t0}", t0),
        run(
            "babble",
            "1 kHz on node 0's heartbeat",
            f"babble_hz=1000,babble_id=0x001,babble_start_s={t0}",
            t0,
        ),
        run("encoder_noise", "10 counts", "encoder_noise_counts=10"),
        run("encoder_noise", "100 counts", "encoder_noise_counts=100"),
        run("stuck_encoder", "node 0", f"stuck_encoder={t0}@0", t0),
        run("stuck_encoder", "node 1", f"stuck_encoder={t0}@1", t0),
        run("encoder_dropout", "node 0", f"encoder_dropout={t0}@0", t0),
        run("feedback_dropout", "20 ms node 0", f"feedback_dropout={t0}:0.02@0", t0),
        run("feedback_dropout", "node 1", f"feedback_dropout={t0}@1", t0),
        run("torque_limit", "200 N·m node 0", f"torque_limit={t0}:200@0", t0),
        run("torque_limit", "100 N·m node 0", f"torque_limit={t0}:100@0", t0),
        run("torque_limit", "20 N·m node 1", f"torque_limit={t0}:20@1", t0),
        run("payload", "1 kg", f"payload={t0}:1", t0),
        run("payload", "5 kg", f"payload={t0}:5", t0),
        run("none", "baseline", "", mode="realtime"),
        run("drop", "0.05", "drop=0.05", mode="realtime"),
        run("delay", "2 ± 1 ms", "delay_s=0.002,jitter_s=0.001", mode="realtime"),
        run("delay", "20 ms", "delay_s=0.02", mode="realtime"),
        run("bus_off", "20 ms", f"bus_off={t0}:0.02", t0, mode="realtime"),
        run("bus_off", "300 ms", f"bus_off={t0}:0.3", t0, mode="realtime"),
        run("babble", "2 kHz on 0x000", f"babble_hz=2000,babble_start_s={t0}", t0, "realtime"),
        run("feedback_dropout", "node 0", f"feedback_dropout={t0}@0", t0, mode="realtime"),
    ]
    return runs


def trajectory_of(spec: CampaignRun) -> str:
    """The run's trajectory: the user's, else the campaign's circle."""
    return spec.inputs.trajectory or TRAJECTORY


def survive_error_m(spec: CampaignRun) -> float:
    """The run's survival bound: :data:`SURVIVE_ERROR_M` scaled by the arm's reach."""
    return SURVIVE_ERROR_M * spec.inputs.reach_scale


def scenario_text(spec: CampaignRun, base: str | None = None) -> str:
    """The run's world: the base scenario (default: the run's inputs') plus its faults as a
    ``[faults]`` table, merged key by key over the base's own."""
    base = spec.inputs.scenario if base is None else base
    lines = [f"base = {json.dumps(base)}", f'name = "{Path(base).stem}+{spec.run_id}"']
    if spec.faults:
        lines.append("[faults]")
        for item in spec.faults.split(","):
            key, _, value = item.partition("=")
            lines.append(f'{key} = "{value}"')
    return "\n".join(lines) + "\n"
