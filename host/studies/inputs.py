"""A study's own world, trajectory and arm, when they are the user's and not the paper's:
the base scenario every run's world is written on, the trajectory that replaces the study's
own, and the host config (the arm the controllers' models, the inverse kinematics and the
metrics use). Checked once, before anything runs, so a bad file is one line; then carried
by every run of ``compare`` and ``faults`` (picklable, to their worker processes).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from host.arm.trajectories import BUILTIN_TRAJECTORIES, file_duration_s, load_trajectory
from host.arm.trajectories.registry import reach_scale
from host.config import HostConfig, load_host_config
from host.errors import CanarmError
from host.studies.identity import builtin_scenarios_dir, file_identity

__all__ = ["PAPER", "StudyInputs", "load_inputs", "scenario_base", "trajectory_spec"]

DEFAULT_SCENARIO = "default"


@dataclass(frozen=True, slots=True)
class StudyInputs:
    """What a study runs on. ``scenario``: a built-in scenario's name or a file's absolute
    path; ``trajectory``: None (the study's own), a built-in's name or a CSV's absolute
    path; ``interpolation``: a CSV's (None: the file's own); ``host_config``: the host
    config file's absolute path (None: the defaults), ``host`` what it says."""

    scenario: str = DEFAULT_SCENARIO
    trajectory: str | None = None
    interpolation: str | None = None
    host_config: str | None = None
    host: HostConfig = field(default_factory=HostConfig)

    @property
    def is_paper(self) -> bool:
        """Nothing of the user's: the paper's world, trajectories and arm."""
        return self == PAPER

    @property
    def reach_scale(self) -> float:
        """The host's arm's reach over the paper's 2 m: lengths judged in metres (the
        built-in paths, the bounds a run is judged by) scale with it."""
        return reach_scale(self.host.arm)

    def trajectory_duration_s(self) -> float | None:
        """The user's CSV trajectory's duration (None: a built-in, or none given)."""
        if self.trajectory is None or self.trajectory in BUILTIN_TRAJECTORIES:
            return None
        return file_duration_s(self.trajectory)

    def identity(self, trajectory: str) -> dict[str, Any]:
        """What a run on these inputs and ``trajectory`` reads, for its record: the names
        and paths, the host config as loaded and by its file's contents, and a CSV
        trajectory's contents (the scenario's are the run's world, recorded with it)."""
        csv = trajectory not in BUILTIN_TRAJECTORIES
        return {
            "scenario": self.scenario,
            "trajectory": trajectory,
            "interpolation": self.interpolation,
            "host_config": self.host_config,
            "host_config_file": file_identity(self.host_config),
            "trajectory_file": file_identity(trajectory) if csv else None,
            "host": asdict(self.host),
        }


PAPER = StudyInputs()
"""The paper's own: the ``default`` world, the study's trajectories, the default host."""


def scenario_base(value: str) -> str:
    """A ``--scenario`` as a run's world starts from it: a built-in's name unchanged, a
    file as its absolute path (the run's scenario file lives elsewhere). CanarmError if it
    is neither."""
    builtin = builtin_scenarios_dir()
    if "/" not in value and builtin is not None and (builtin / f"{value}.toml").is_file():
        return value
    path = Path(value)
    if not path.is_file():
        known = sorted(p.stem for p in builtin.glob("*.toml")) if builtin else []
        raise CanarmError(
            f"scenario {value!r} is neither a built-in ({', '.join(known)}) nor a readable file"
        )
    return str(path.resolve())


def trajectory_spec(value: str) -> str:
    """A ``--trajectory`` as the runs load it: a file's path (a ``.csv``, an existing file,
    a path with a folder) made absolute; anything else unchanged (a built-in's name, or a
    name ``load_trajectory`` then refuses as no built-in)."""
    path = Path(value)
    looks_like_file = path.suffix.lower() == ".csv" or "/" in value or "\\" in value
    if value in BUILTIN_TRAJECTORIES or not (looks_like_file or path.is_file()):
        return value
    return str(path.resolve())


def load_inputs(
    scenario: str | None = None,
    trajectory: str | None = None,
    interpolation: str | None = None,
    host_config: Path | None = None,
) -> StudyInputs:
    """The study's inputs from its options, checked: the host config loads, the scenario is
    a built-in or a file, the trajectory loads on the host's arm (a CSV's duration within
    0.01-3600 s). Nothing given: :data:`PAPER`. CanarmError (one line) otherwise."""
    host = load_host_config(host_config)
    inputs = StudyInputs(
        scenario=scenario_base(scenario) if scenario is not None else DEFAULT_SCENARIO,
        trajectory=trajectory_spec(trajectory) if trajectory is not None else None,
        interpolation=interpolation,
        host_config=str(host_config.resolve()) if host_config is not None else None,
        host=host,
    )
    if inputs.trajectory is not None:
        load_trajectory(inputs.trajectory, host.arm, interpolation=interpolation)
        ends = inputs.trajectory_duration_s()
        if ends is not None and not (math.isfinite(ends) and 0.01 <= ends <= 3600.0):
            raise CanarmError(f"{trajectory} ends at t = {ends:g} s: outside 0.01-3600 s")
    return inputs
