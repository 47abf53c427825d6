"""What a run records, one row per control cycle (``RunRecord``): the reference, the true and
measured state, the torque sent, the held feedback, the controller's diagnostics, and why
a run stopped early. ``host.run.loop.run_loop`` fills it; the results, the run log and the
studies read it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["RunRecord"]


@dataclass(slots=True)
class RunRecord:
    """Everything recorded, one row per control cycle (rows beyond ``cycles`` unused)."""

    t: np.ndarray
    wall_t: np.ndarray
    """(N,) the wall clock (``time.time()``, s) at each cycle's start: the bus log's clock."""
    q_ref: np.ndarray
    dq_ref: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    q_meas: np.ndarray
    dq_meas: np.ndarray
    tau: np.ndarray
    held: np.ndarray
    """(N, 2) consecutive cycles each axis had run on held feedback at each cycle (0: fresh)."""
    cycles: int = 0
    partial: bool = False
    stop_reason: str = ""
    stop_kind: str = ""
    """Why a partial run stopped: feedback, drive-fault, following-error, controller, bus,
    interrupted, implausible (the arming check on real drives) ("" for a complete run)."""
    implausible_estimates: int = 0
    """Encoder estimates not believed (see ``RunSettings.max_feedback_speed_rad_s``)."""
    controller_overruns: int = 0
    """Cycles whose controller step took longer than the control period (wall time)."""
    wall_time_s: float = 0.0
    deadline_misses: int = 0
    period_jitter_us: list[float] = field(default_factory=list)
    step_time_us: np.ndarray = field(default_factory=lambda: np.zeros(0))
    diagnostics: dict[str, np.ndarray] = field(default_factory=dict)
    """Per-cycle internal signals of the controller (its ``diagnostics()``), if recorded;
    a key in ``diagnostics_every`` has one row per m cycles (cycles 0, m, 2m, ...)."""
    diagnostics_every: dict[str, int] = field(default_factory=dict)
    """Diagnostics the controller gives every m-th cycle only, by key (its
    ``diagnostics_every``, by the part of the key before its "/"): stored m times denser."""
    emulator: dict[str, Any] | None = None
    """The emulator's own summary (its counts, faults injected, disarms), when the session
    started it and it wrote one."""
    cpu_wakeup_latency: str = ""
    """The session's PM QoS CPU latency request: held, or why not (rtsched.py)."""
    script: dict[str, Any] | None = None
    """The script's actions as sent and its verdicts (``script_summary``), if it had one."""
    arming: dict[str, Any] | None = None
    """Real drives: the arming check's figures (``host.run.plausibility``)."""
    drive_parameters: dict[str, Any] | None = None
    """Attached drives: what the bring-up check read, set and verified by SDO
    (``host.drives.params``)."""
    command_interface: str = "torque"
    """What the controller commanded: "torque" (``tau`` is the joint torque sent), or
    "position"/"velocity" (setpoints for the drives' own loops; ``tau`` is the joint torque
    feed-forward sent with them, after clipping)."""
    tau_ff_limited: np.ndarray = field(default_factory=lambda: np.zeros(2, dtype=np.int64))
    gains: dict[str, Any] = field(default_factory=dict)
    """The controller's gains as it ran (its ``config`` dataclass's fields), for the run log."""
    """Position/velocity control: per joint, the cycles whose torque feed-forward the host
    clipped (to the joint's ``torque_limit_nm``)."""

    def stop(self, kind: str, reason: str) -> None:
        self.partial = True
        self.stop_kind = kind
        self.stop_reason = reason

    @classmethod
    def empty(cls, n: int) -> RunRecord:
        z = lambda: np.full((n, 2), np.nan)  # noqa: E731
        return cls(
            t=np.zeros(n),
            wall_t=np.full(n, np.nan),
            q_ref=z(),
            dq_ref=z(),
            q=z(),
            dq=z(),
            q_meas=z(),
            dq_meas=z(),
            tau=z(),
            held=np.zeros((n, 2), dtype=np.int32),
            step_time_us=np.zeros(n),
        )

    def trimmed(self) -> RunRecord:
        n = self.cycles
        return RunRecord(
            t=self.t[:n],
            wall_t=self.wall_t[:n],
            q_ref=self.q_ref[:n],
            dq_ref=self.dq_ref[:n],
            q=self.q[:n],
            dq=self.dq[:n],
            q_meas=self.q_meas[:n],
            dq_meas=self.dq_meas[:n],
            tau=self.tau[:n],
            held=self.held[:n],
            cycles=n,
            partial=self.partial,
            stop_reason=self.stop_reason,
            stop_kind=self.stop_kind,
            implausible_estimates=self.implausible_estimates,
            controller_overruns=self.controller_overruns,
            wall_time_s=self.wall_time_s,
            deadline_misses=self.deadline_misses,
            period_jitter_us=self.period_jitter_us,
            step_time_us=self.step_time_us[:n],
            diagnostics={
                k: v[: -(-n // self.diagnostics_every.get(k, 1))]
                for k, v in self.diagnostics.items()
            },
            diagnostics_every=self.diagnostics_every,
            emulator=self.emulator,
            cpu_wakeup_latency=self.cpu_wakeup_latency,
            script=self.script,
            arming=self.arming,
            drive_parameters=self.drive_parameters,
            command_interface=self.command_interface,
            tau_ff_limited=self.tau_ff_limited,
            gains=self.gains,
        )
