"""The paper's experiments as runs: the matrix of controller x preset x disturbance case x
amplitude x model error (Table 3), the closed-curve laps and the AT2FSMC ablations, and the
emulator world of each cell (``base = "default"``, or the user's scenario, plus the
disturbance). A user's trajectory replaces the matrix's circle (a CSV: its runs last as
long as the file, measured on its last 2 s); the closed curves stay the figure-eight.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from host.controllers import CONTROLLERS, SETPOINT_BUILTINS, resolve_controller
from host.errors import CanarmError
from host.studies.inputs import PAPER, StudyInputs
from host.studies.runner import WINDOW_S

__all__ = [
    "ABLATIONS",
    "AMPLITUDES",
    "CASES",
    "CLOSED_CURVE_LAPS",
    "CLOSED_CURVE_PERIOD_S",
    "CLOSED_CURVE_TRAJECTORY",
    "RESULT_COLUMNS",
    "HEADLINE",
    "RunSpec",
    "cell_rows",
    "matrix",
    "row_label",
    "scenario_toml",
    "tracking_run",
]

AMPLITUDES = {"a1": 0.363, "a2": 2.285, "a3": 1.702}
CASES = (1, 2)

ABLATIONS: tuple[tuple[str, tuple[tuple[str, str], ...]], ...] = (
    ("type-1 sets (blur 0)", (("blur", "0"),)),
    ("no low-pass filter Q", (("filter", "none"),)),
    ("Q on the total torque", (("filter", "torque"),)),
    ("fixed boundary layer", (("adaptive_psi", "false"),)),
    ("no adaptation", (("adapt", "false"),)),
    ("adaptation rate 0.4", (("eta", "0.4"),)),
    ("adaptation rate 4", (("eta", "4"),)),
    ("KM type reducer", (("reducer", "km"),)),
    ("Nie-Tan type reducer", (("reducer", "nie-tan"),)),
)
"""AT2FSMC variants run on the headline cell (spec §10's ablations and η sweep)."""

HEADLINE = (2, "a2", 0.1)
"""The headline cell (case, amplitude, model error): the one ``--quick`` runs."""

CLOSED_CURVE_TRAJECTORY = "figure8"
CLOSED_CURVE_PERIOD_S = 8.0
CLOSED_CURVE_LAPS = 3

RESULT_COLUMNS = (
    "controller",
    "preset",
    "case",
    "amplitude",
    "amplitude_value",
    "model_error",
    "status",
    "rms_cartesian_error_m",
    "max_cartesian_error_m",
    "rms_cartesian_error_full_m",
    "max_cartesian_error_full_m",
    "rms_joint_error_rad",
    "max_joint_error_rad",
    "torque_tv_rate_nm_s",
    "hf_torque_power_fraction",
    "rms_torque_nm",
    "peak_torque_nm",
    "in_boundary_layer_fraction",
    "step_time_us_median",
    "cycles",
    "wall_time_s",
    "stop_reason",
    "run_id",
)


@dataclass(frozen=True, slots=True)
class RunSpec:
    controller: str
    preset: str
    case: int
    amplitude: str
    model_error: float
    trajectory: str = "circle"
    duration_s: float = 10.0
    kind: str = "matrix"
    overrides: tuple[tuple[str, str], ...] = ()
    window_s: tuple[float, float] = WINDOW_S
    """The windowed metrics' span, s."""
    inputs: StudyInputs = PAPER
    """The world, arm and trajectory file the run is on (the paper's by default)."""

    @property
    def run_id(self) -> str:
        me = f"{self.model_error:g}".replace(".", "p")
        # A file controller's PATH.py:NAME as a file name (a built-in's name is one already)
        name = re.sub(r"[^A-Za-z0-9._=-]+", "_", self.controller)
        rid = f"{self.kind}-{name}-{self.preset}-case{self.case}-{self.amplitude}-me{me}"
        if self.overrides:
            rid += "-" + "-".join(f"{k}={v}" for k, v in self.overrides).replace(",", "_")
        return rid


def _entries(names: Sequence[str] | None) -> list[tuple[str, str]]:
    """(controller, preset) of each run of a cell: the built-ins (the torque ones, or those
    in ``names``) in registry order, then the others ``names`` gives (an installed plugin's,
    ``PATH.py:NAME``, ``MODULE:NAME``), in their order."""
    if names is not None:
        chosen = [n for n in CONTROLLERS if n in names]
    else:  # the paper's comparison: the torque controllers
        chosen = [n for n in CONTROLLERS if n not in SETPOINT_BUILTINS]
    chosen += [n for n in dict.fromkeys(names or ()) if n not in CONTROLLERS]
    out: list[tuple[str, str]] = []
    for name in chosen:
        entry = resolve_controller(name)
        presets = [p for p in ("paper", "tuned") if p in entry.presets] or [entry.default_preset]
        out.extend((name, p) for p in presets)
    return out


def tracking_run(inputs: StudyInputs) -> tuple[str, float, tuple[float, float]]:
    """The trajectory, duration (s) and window (s) of the matrix's tracking runs: the
    circle, 10 s, 8-10 s; a built-in the user names, the same; a user's CSV file, as long
    as the file, measured on its last 2 s (all of it if it is shorter)."""
    trajectory = inputs.trajectory or "circle"
    ends = inputs.trajectory_duration_s()
    if ends is None:
        return trajectory, 10.0, WINDOW_S
    return trajectory, ends, (max(0.0, ends - 2.0), ends)


def matrix(
    quick: bool = False, controllers: Sequence[str] | None = None, inputs: StudyInputs = PAPER
) -> list[RunSpec]:
    """Every controller x preset x case x amplitude x model error (0, 0.1), and the
    closed-curve runs; ``quick``: the headline cell (case 2, a2, error 0.1), tuned presets.
    ``inputs``: the user's world, arm and trajectory (:func:`tracking_run`) every run is on."""
    specs: list[RunSpec] = []
    entries = _entries(controllers)
    trajectory, duration, window = tracking_run(inputs)

    def cell(name: str, preset: str, case: int, amp: str, me: float, **kw: Any) -> RunSpec:
        return RunSpec(
            name, preset, case, amp, me, trajectory, duration, window_s=window, inputs=inputs, **kw
        )

    if quick:
        by_name: dict[str, str] = {}
        for name, preset in entries:
            by_name[name] = preset  # the last one: tuned where there is one
        entries = list(by_name.items())
        specs = [cell(n, p, 2, "a2", 0.1) for n, p in entries]
        specs.append(
            RunSpec(
                "at2fsmc" if "at2fsmc" in by_name else entries[0][0],
                by_name.get("at2fsmc", entries[0][1]),
                2,
                "a2",
                0.1,
                CLOSED_CURVE_TRAJECTORY,
                CLOSED_CURVE_PERIOD_S * 2,
                "closed",
                inputs=inputs,
            )
        )
        return specs
    for name, preset in entries:
        for case in CASES:
            for amp in AMPLITUDES:
                for me in (0.0, 0.1):
                    specs.append(cell(name, preset, case, amp, me))
        specs.append(
            RunSpec(
                name,
                preset,
                2,
                "a2",
                0.1,
                CLOSED_CURVE_TRAJECTORY,
                CLOSED_CURVE_PERIOD_S * CLOSED_CURVE_LAPS,
                "closed",
                inputs=inputs,
            )
        )
    at2 = [p for n, p in entries if n == "at2fsmc"]
    if at2:
        specs += [
            cell("at2fsmc", at2[-1], 2, "a2", 0.1, kind="ablation", overrides=o)
            for _, o in ABLATIONS
        ]
    return specs


def scenario_toml(case: int, amplitude: float, base: str = "default") -> str:
    """The emulator world for one cell: the base scenario (a built-in's name or a file's
    path, as the emulator reads ``base``) with the paper's disturbance replacing its own
    ``[[disturbance]]`` array (case 0: the base scenario's own disturbances, unchanged)."""
    stem = Path(base).stem
    lines = [f"base = {json.dumps(base)}"]  # a JSON string is a TOML one
    if case == 0:
        lines += [f'name = "{stem}"', f'description = "{stem}, its own disturbances"']
    else:
        lines += [
            f'name = "{stem}-case{case}-a{amplitude:g}"',
            f'description = "{stem} drives, disturbance case {case}, amplitude {amplitude:g}"',
        ]
    if case == 0:
        pass
    elif case == 1:
        for joint in (1, 2):
            lines += [
                "[[disturbance]]",
                'kind = "joint_torque"',
                f"joint = {joint}",
                f"amplitude = {amplitude!r}",
                "frequency_hz = 0.5",
            ]
    elif case == 2:
        for axis, f in (("x", 0.5), ("y", 1.0)):
            lines += [
                "[[disturbance]]",
                'kind = "tip_force"',
                f'axis = "{axis}"',
                f"amplitude = {amplitude!r}",
                f"frequency_hz = {f}",
            ]
    else:
        raise CanarmError(f"unknown disturbance case {case}")
    return "\n".join(lines) + "\n"


def cell_rows(
    rows: Sequence[dict[str, Any]], case: int, amp: str, me: float
) -> list[dict[str, Any]]:
    """The matrix rows of one cell (case, amplitude name, model error)."""
    return [
        r
        for r in rows
        if r.get("kind", "matrix") == "matrix"
        and r["case"] == case
        and r["amplitude"] == amp
        and abs(float(r["model_error"]) - me) < 1e-9
    ]


def row_label(row: Mapping[str, Any]) -> str:
    """A row's controller and preset, as the report names them."""
    return f"{row['controller']} ({row['preset']})"
