"""canarm compare: the matrix, the generated worlds, the row summaries, and a quick run."""

from __future__ import annotations

import csv
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from drive_emulator import parse_scenario
from drive_emulator.scenario import _merge, load_scenario
from host.arm.model import arm_preset
from host.controllers import CONTROLLERS, SETPOINT_BUILTINS
from host.run.loop import RunRecord
from host.studies.compare import AMPLITUDES, RunSpec, matrix, scenario_toml, summarise


def test_full_matrix_covers_every_cell() -> None:
    specs = [s for s in matrix() if s.kind == "matrix"]
    presets = sum(
        len([p for p in ("paper", "tuned") if p in e.presets] or [e.default_preset])
        for name, e in CONTROLLERS.items()
        if name not in SETPOINT_BUILTINS  # the paper's comparison: torque controllers
    )
    assert len(specs) == presets * 2 * 3 * 2
    assert len({s.run_id for s in specs}) == len(specs)
    closed = [s for s in matrix() if s.kind == "closed"]
    assert len(closed) == presets and all(s.trajectory == "figure8" for s in closed)


def test_quick_matrix_is_the_headline_cell() -> None:
    specs = matrix(quick=True)
    assert {(s.case, s.amplitude, s.model_error) for s in specs} == {(2, "a2", 0.1)}
    assert {s.controller for s in specs if s.kind == "matrix"} == set(CONTROLLERS) - set(
        SETPOINT_BUILTINS
    )


@pytest.mark.parametrize("case", [1, 2])
def test_generated_worlds_are_the_papers_cases(case: int) -> None:
    data = tomllib.loads(scenario_toml(case, AMPLITUDES["a3"]))
    base = data.pop("base")
    raw_base = tomllib.loads(
        (
            Path(__file__).resolve().parents[1] / "drive_emulator" / "scenarios" / f"{base}.toml"
        ).read_text()
    )
    world = parse_scenario(_merge(raw_base, data))
    assert world.drives == load_scenario("default").drives
    if case == 1:
        assert sorted((d.kind, d.joint, d.frequency_hz) for d in world.disturbances) == [
            ("joint_torque", 1, 0.5),
            ("joint_torque", 2, 0.5),
        ]
    else:
        assert sorted((d.axis, d.frequency_hz) for d in world.disturbances) == [
            ("x", 0.5),
            ("y", 1.0),
        ]
    assert all(d.amplitude == 1.702 for d in world.disturbances)
    # case 1 at t = 0.5 s: sin(pi/2) = 1, the full amplitude
    assert world.disturbances[0].value(0.5) == pytest.approx(1.702)


def _record(err: float, n: int = 10000, partial: bool = False, reason: str = "") -> RunRecord:
    rec = RunRecord.empty(n)
    rec.t[:] = np.arange(n) * 1e-3
    rec.q_ref[:] = [0.3, 1.2]
    rec.q[:] = [0.3 + err, 1.2]
    rec.tau[:] = np.column_stack([np.sin(np.arange(n)), np.zeros(n)])
    rec.step_time_us[:] = 10.0
    rec.cycles, rec.partial, rec.stop_reason = n, partial, reason
    return rec.trimmed()


def test_summary_status_and_window_metrics() -> None:
    arm = arm_preset("rod")
    spec = RunSpec("smc", "paper", 2, "a2", 0.1)
    row = summarise(spec, _record(0.001), arm, 3.0)
    assert row["status"] == "ok"
    # A constant joint-1 error of 1 mrad moves the tip by |J[:, 0]| * 1e-3.
    lever = np.linalg.norm(arm.jacobian(np.array([0.3, 1.2]))[:, 0])
    assert row["rms_cartesian_error_m"] == pytest.approx(lever * 1e-3, rel=1e-6)
    assert row["step_time_us_median"] == 10.0
    assert summarise(spec, _record(1.0), arm, 3.0)["status"] == "unstable"
    faulted = summarise(spec, _record(0.0, 5000, True, "drive fault at t = 5 s"), arm, 3.0)
    assert faulted["status"] == "drive-fault" and "rms_cartesian_error_m" not in faulted


@pytest.mark.crossprocess
def test_quick_compare_runs_through_the_bench(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from host.cli.main import main

    result = CliRunner().invoke(
        main,
        [
            "compare",
            "--quick",
            "--out",
            str(tmp_path),
            "--controller",
            "smc",
            "--controller",
            "at2fsmc",
        ],
    )
    assert result.exit_code == 0, result.output
    rows = list(csv.DictReader(open(tmp_path / "results.csv")))
    assert {r["controller"] for r in rows} == {"smc", "at2fsmc"}
    for r in rows:
        assert r["status"] in ("ok", "unstable", "drive-fault", "stopped")
        assert math.isfinite(float(r["rms_cartesian_error_full_m"]))
    assert (tmp_path / "report.md").read_text().startswith("# canarm compare")
    assert list(csv.DictReader(open(tmp_path / "closed_curve.csv")))
    for fig in ("fig_membership.png", "fig_surface.png", "fig_torque.png", "fig_closed_curve.png"):
        assert (tmp_path / fig).stat().st_size > 0
