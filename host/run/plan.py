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
from pathlib import Path

import numpy as np

from host.arm.trajectories import ReferenceSamples, Trajectory, load_trajectory
from host.config import HostConfig
from host.controllers import make_controller, resolve_controller
from host.controllers.base import Controller
from host.controllers.guard import controller_name
from host.controllers.overrides import load_preset_file, parse_assignments
from host.errors import ConfigError
from host.run.loop import RunSettings

__all__ = ["RunPlan", "gains_as_set", "plan_play", "plan_run"]


@dataclass(frozen=True, slots=True)
class RunPlan:
    controller: Controller
    preset: str | None
    """The preset it was built from (None: a controller object, which brings its own)."""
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
    default; a path ending in ``.toml`` is a preset file (``load_preset_file``: its preset
    and gains, ``overrides`` over them); ``interpolation`` None is a CSV file's own (see
    ``load_trajectory``). Raises ConfigError / TrajectoryError naming what is wrong."""
    model = host.arm.scaled(1.0 - model_error) if model_error else host.arm
    if preset is not None and preset.endswith(".toml"):  # a preset file (canarm tune's)
        file = load_preset_file(Path(preset))
        if file.controller != controller:
            raise ConfigError(
                f"--preset {preset} is a preset of {file.controller}: "
                f"add --controller {file.controller}"
            )
        preset, overrides = file.preset, {**file.overrides, **(overrides or {})}
    chosen = preset or resolve_controller(controller).default_preset
    ctrl = make_controller(controller, chosen, model, dict(overrides or {}))
    traj = load_trajectory(trajectory, host.arm, elbow=elbow, interpolation=interpolation)
    ref = traj.sample(np.arange(settings.cycles) / settings.rate_hz)
    return RunPlan(ctrl, chosen, traj, ref, controller)


def gains_as_set(gains: Mapping[str, object]) -> dict[str, str]:
    """``{"kd_per_s": 40, "kv_per_s": (20, 10)}`` as ``--set`` would give them
    (``kd_per_s=40``, ``kv_per_s=20,10``): parsed against the config's fields the same way."""

    def text(value: object) -> str:
        if isinstance(value, bool | np.bool_):
            return "true" if value else "false"
        if isinstance(value, float):
            return repr(float(value))  # round-trips exactly (np.float64's repr would not parse)
        if isinstance(value, list | tuple | np.ndarray):
            return ",".join(text(v) for v in value)
        return str(value)

    return parse_assignments([f"{k}={text(v)}" for k, v in gains.items()])


def plan_play(
    host: HostConfig,
    settings: RunSettings,
    controller: str | object,
    preset: str | None = None,
    gains: Mapping[str, object] | None = None,
    trajectory: str = "circle",
    model_error: float = 0.0,
) -> RunPlan:
    """:func:`plan_run` for the Python callers (the API, the pytest plugin): ``controller`` a
    name, with ``gains`` as values (:func:`gains_as_set`), or an object with ``reset()`` and
    ``step(ref, meas, dt)``, used as it is (its ``name``, else its class name, recorded)."""
    if isinstance(controller, str):
        return plan_run(
            host, settings, controller, preset, gains_as_set(gains or {}), trajectory, model_error
        )
    if preset is not None or gains or model_error:
        raise ConfigError(
            "preset, gains and model_error build a controller by name: a controller object "
            "brings its own"
        )
    missing = [m for m in ("reset", "step") if not callable(getattr(controller, m, None))]
    if missing:
        raise ConfigError(
            f"{type(controller).__name__} has no {' or '.join(m + '()' for m in missing)}: "
            "a controller needs reset() and step(ref, meas, dt)"
        )
    traj = load_trajectory(trajectory, host.arm)
    ref = traj.sample(np.arange(settings.cycles) / settings.rate_hz)
    return RunPlan(controller, None, traj, ref, controller_name(controller))  # type: ignore[arg-type]
