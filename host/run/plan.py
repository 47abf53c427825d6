"""What every way of playing a trajectory starts from: the controller, built from its name,
preset and gain overrides against the host's (possibly mis-scaled) model, and the reference
sampled at the control rate. ``canarm play``, the studies, the bench and the tests all build
their runs here, so one run means the same thing everywhere. A controller's name is anything
:func:`host.controllers.resolve_controller` takes: a built-in's, an installed plugin's,
``PATH.py:NAME`` or ``MODULE:NAME``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from host.arm.trajectories import ReferenceSamples, Trajectory, load_trajectory
from host.config import HostConfig
from host.controllers import make_controller, resolve_controller
from host.controllers.base import Controller
from host.run.loop import RunSettings

__all__ = ["RunPlan", "plan_run"]


@dataclass(frozen=True, slots=True)
class RunPlan:
    controller: Controller
    preset: str
    trajectory: Trajectory
    ref: ReferenceSamples
    """The reference at every control cycle's time, ``k / rate_hz``."""
    name: str = ""
    """The controller's name as given (what the run's results record)."""


def plan_run(
    host: HostConfig,
    settings: RunSettings,
    controller: str,
    preset: str | None = None,
    overrides: Mapping[str, str] | None = None,
    trajectory: str = "circle",
    model_error: float = 0.0,
    elbow: int = 1,
    interpolation: str | None = None,
) -> RunPlan:
    """The controller (its model the host's arm scaled by ``1 - model_error``) and the
    trajectory (on the host's true arm) of one run. ``preset`` None is the controller's
    default; ``interpolation`` None is a CSV file's own (see ``load_trajectory``). Raises
    ConfigError / TrajectoryError naming what is wrong."""
    model = host.arm.scaled(1.0 - model_error) if model_error else host.arm
    chosen = preset or resolve_controller(controller).default_preset
    ctrl = make_controller(controller, chosen, model, dict(overrides or {}))
    traj = load_trajectory(trajectory, host.arm, elbow=elbow, interpolation=interpolation)
    ref = traj.sample(np.arange(settings.cycles) / settings.rate_hz)
    return RunPlan(ctrl, chosen, traj, ref, controller)
