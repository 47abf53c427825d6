"""canarm as a library: play a trajectory with a controller on a CAN bus the caller opened
(a python-can ``BusABC``, handed in as canopen's ``Network(bus)`` takes one) and get the run's
metrics and trace back (docs/api.md).

The drives are found on the bus by their heartbeats, as ``canarm play --attach`` finds them,
and the run is ``canarm play``'s: the same plan, session, loop and result files. The bus is
the caller's: canarm never shuts it down.
"""

from __future__ import annotations

import json
import logging
import math
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import can
import numpy as np

from host.arm.trajectories import file_duration_s
from host.config import HostConfig, check_joint_limits, load_host_config
from host.controllers.base import Controller
from host.drives.client import PEER_TIMEOUT_S
from host.errors import ConfigError
from host.run.loop import RunSettings
from host.run.output import read_trace
from host.run.plan import plan_play
from host.run.results import write_run_results
from host.run.session import BusChoice, run_session

__all__ = ["Result", "play"]

_LOG = logging.getLogger("host.api")


@dataclass(frozen=True, slots=True)
class Result:
    """One run's outcome. A run that ended early is no exception: ``metrics["partial"]``
    and ``metrics["stop_reason"]`` say so."""

    metrics: dict[str, Any]
    """What ``metrics.json`` holds, as read back (JSON's values: NaN is None)."""
    trace: dict[str, np.ndarray]
    """``trace.csv``'s columns by name (``t``, ``q1_ref``, ..., ``tau2``), one row a cycle."""
    out_dir: Path | None
    """``out``, holding trace.csv, metrics.json, bus.log (and tracking.png with ``figure``);
    None when no ``out`` was given: the files were written to a temporary directory, read
    back and removed."""


def play(
    bus: can.BusABC,
    controller: str | Controller | Any = "ctpd",
    trajectory: str = "circle",
    *,
    duration_s: float | None = None,
    mode: str = "lockstep",
    rate_hz: float = 1000.0,
    preset: str | None = None,
    gains: Mapping[str, object] | None = None,
    host_config: str | Path | HostConfig | None = None,
    model_error: float = 0.0,
    initial_error: tuple[float, float] = (0.0, 0.0),
    hardware: bool = False,
    out: str | Path | None = None,
    figure: bool = False,
) -> Result:
    """Play ``trajectory`` (a built-in name or a CSV file) on the drives of ``bus``.

    ``controller``: a name as ``--controller`` takes (built-in, plugin, ``PATH.py:NAME``,
    ``MODULE:NAME``) with ``preset`` and ``gains`` (``{"kd_per_s": 40}``), or an object with
    ``reset()`` and ``step(ref, meas, dt)``. ``duration_s`` None is a CSV file's own, else
    10 s. ``hardware``: real drives (real time, no simulation frames, an approach from where
    the arm is). Raises a CanarmError subclass, one line, when the run cannot start: bad
    input, no drives answering, another host on the bus."""
    if not isinstance(bus, can.BusABC):
        raise ConfigError(f"bus must be an open python-can bus (can.BusABC), not {bus!r}")
    if mode not in ("lockstep", "realtime"):
        raise ConfigError(f"mode must be 'lockstep' or 'realtime', not {mode!r}")
    if hardware and mode != "realtime":
        raise ConfigError("real drives run in real time: use mode='realtime' with hardware")
    if len(initial_error) != 2:
        raise ConfigError(f"initial_error is one offset a joint (2), not {initial_error!r}")
    if hardware and any(initial_error):
        raise ConfigError("initial_error is for simulated drives: real ones start where they are")
    if duration_s is None:
        duration_s = file_duration_s(trajectory) or 10.0
    _check_range("duration_s", duration_s, 0.01, 3600.0)
    _check_range("rate_hz", rate_hz, 100.0, 2000.0)
    _check_range("model_error", model_error, 0.0, 0.9)
    config = (
        host_config
        if isinstance(host_config, HostConfig)
        else load_host_config(Path(host_config) if host_config is not None else None)
    )
    settings = RunSettings(
        rate_hz=rate_hz, duration_s=duration_s, mode=mode, peer_timeout_s=PEER_TIMEOUT_S
    )
    plan = plan_play(config, settings, controller, preset, gains, trajectory, model_error)
    ctrl, name, chosen, traj, ref = (
        plan.controller, plan.name, plan.preset, plan.trajectory, plan.ref
    )  # fmt: skip
    check_joint_limits(config, ref.t, ref.q + np.asarray(initial_error))
    choice = BusChoice(attach=True, bus=bus, hardware=hardware)
    with tempfile.TemporaryDirectory(prefix="canarm-api-") as tmp:
        where = Path(tmp) if out is None else _out_dir(Path(out))
        result = run_session(
            ctrl, ref, settings, config, choice, where, initial_error,
            log_bus=out is not None, notice=_LOG.warning,
        )  # fmt: skip
        write_run_results(
            result,
            where,
            config.arm,
            controller=name,
            preset=chosen,
            trajectory=traj.name,
            scenario="attached",
            mode=mode,
            model_error=model_error,
            truth_source="encoder" if hardware else "simulation",
            figure=figure and out is not None,
            mcap=out is not None,
        )
        metrics = json.loads((where / "metrics.json").read_text(encoding="utf-8"))
        trace = read_trace(where / "trace.csv")
    return Result(metrics, trace, None if out is None else Path(out))


def _check_range(name: str, value: float, low: float, high: float) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and low <= value <= high):
        raise ConfigError(f"{name} must be a number in {low:g}..{high:g}, not {value!r}")


def _out_dir(path: Path) -> Path:
    if path.exists() and not path.is_dir():
        raise ConfigError(f"out: {path} is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ConfigError(f"out: cannot create {path}: {exc.strerror or exc}") from None
    return path
