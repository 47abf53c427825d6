"""``compare``, ``faults`` and ``sweep`` on the user's own world, trajectory and arm: the
paper's matrix and campaign stay the default (the same runs, worlds and keys); a user's
scenario, CSV trajectory and host config reach every run (the emulator's world, the host's
model, inverse kinematics and metrics); a changed file of the user's runs its runs again.
The crossprocess tests run short batches on docs/examples/small_arm/ through the real bench.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

from drive_emulator import load_scenario
from host.cli.faults import faults_command
from host.cli.main import main
from host.studies.campaign import campaign, scenario_text
from host.studies.compare import RunSpec, matrix, run_compare, scenario_toml
from host.studies.inputs import PAPER, StudyInputs, load_inputs
from host.studies.report import write_report
from host.studies.runner import WINDOW_S
from host.studies.sweep import _store, finished_rows, inputs_of, plan, run_sweep
from host.studies.sweep_check import check_runs
from host.studies.sweep_runs import expand
from host.studies.sweep_spec import SweepSpecError, parse_spec

ROOT = Path(__file__).resolve().parents[1]
SMALL = ROOT / "docs" / "examples" / "small_arm"
REACH_CSV = (
    "# a short reach on the small arm\nt,x,y\n0.0,0.45,0.10\n0.75,0.42,0.18\n1.5,0.38,0.22\n"
)


def _csv(folder: Path, text: str = REACH_CSV, name: str = "reach.csv") -> Path:
    path = folder / name
    path.write_text(text, encoding="utf-8")
    return path


def _small(tmp_path: Path, trajectory: Path | None = None) -> StudyInputs:
    return load_inputs(
        str(SMALL / "scenario.toml"),
        str(trajectory or _csv(tmp_path)),
        None,
        SMALL / "host.toml",
    )


# --- the paper's, unchanged --------------------------------------------------------------


def test_the_paper_matrix_and_campaign_are_the_default() -> None:
    assert load_inputs() == PAPER and PAPER.is_paper and PAPER.reach_scale == 1.0
    for quick in (False, True):
        specs = matrix(quick)
        assert specs == matrix(quick, inputs=load_inputs())
        assert all(s.inputs == PAPER and s.window_s == WINDOW_S for s in specs)
        assert {(s.kind, s.trajectory, s.duration_s) for s in specs} == {
            ("matrix", "circle", 10.0),
            ("closed", "figure8", 16.0 if quick else 24.0),
            *(() if quick else (("ablation", "circle", 10.0),)),
        }
    assert RunSpec("ctpd", "tuned", 2, "a2", 0.1) in matrix(True)
    assert scenario_toml(1, 0.363) == (
        'base = "default"\nname = "default-case1-a0.363"\n'
        'description = "default drives, disturbance case 1, amplitude 0.363"\n'
        '[[disturbance]]\nkind = "joint_torque"\njoint = 1\namplitude = 0.363\nfrequency_hz = 0.5\n'
        '[[disturbance]]\nkind = "joint_torque"\njoint = 2\namplitude = 0.363\nfrequency_hz = 0.5\n'
    )
    drop = next(r for r in campaign(True) if r.fault == "drop")
    assert drop.inputs == PAPER
    assert scenario_text(drop) == (
        'base = "default"\nname = "default+lockstep-drop-0.05"\n[faults]\ndrop = "0.05"\n'
    )


def test_sweep_keys_without_a_host_config_are_the_ones_they_were() -> None:
    """Keys computed by the code before ``host_config`` existed: a sweep that does not give
    one keeps its finished runs."""
    spec = parse_spec(
        {
            "fixed": {"duration_s": 1, "case": 1},
            "grid": {"amplitude": ["a1", 2.0], "controller": ["ctpd", "smc"]},
        },
        "spec.toml",
        ROOT,
    )
    runs = expand(spec)
    assert [r.key for r in runs] == [
        "0caa1ced152ce29f",
        "0fea52b2381f06ae",
        "325be55d0c116d27",
        "be5730551baaee8a",
    ]
    assert all("host_config" not in r.params for r in runs)
    assert inputs_of(spec, runs) == {r.key: {} for r in runs}


# --- the user's inputs reach the runs -----------------------------------------------------


def test_a_users_matrix_is_on_their_world_arm_and_trajectory(tmp_path: Path) -> None:
    inputs = _small(tmp_path)
    assert inputs.scenario == str(SMALL / "scenario.toml")
    assert inputs.host.arm.l1_m == 0.4 and inputs.host.joints[1].direction == -1
    assert inputs.reach_scale == pytest.approx(0.35) and not inputs.is_paper
    specs = matrix(True, ["ctpd", "smc"], inputs)
    tracking = [s for s in specs if s.kind == "matrix"]
    assert [s.controller for s in tracking] == ["ctpd", "smc"]
    for s in tracking:  # the file's 1.5 s, measured on all of it (shorter than 2 s)
        assert (s.trajectory, s.duration_s, s.window_s) == (
            str(tmp_path / "reach.csv"),
            1.5,
            (0, 1.5),
        )
    (closed,) = [s for s in specs if s.kind == "closed"]  # the figure-eight stays, scaled
    assert (closed.trajectory, closed.duration_s, closed.window_s) == ("figure8", 16.0, WINDOW_S)
    assert all(s.inputs == inputs for s in specs)
    longer = _csv(tmp_path, "t,q1,q2\n0,0.3,1.2\n5,0.5,1.0\n", "long.csv")
    (five,) = [s for s in matrix(True, ["ctpd"], _small(tmp_path, longer)) if s.kind == "matrix"]
    assert (five.duration_s, five.window_s) == (5.0, (3.0, 5.0))  # its last 2 s

    # The paper's disturbance replaces the user's own; the rest of the world is theirs.
    world = tmp_path / "scenarios" / "case2-a2.toml"
    world.parent.mkdir()
    world.write_text(scenario_toml(2, 2.285, inputs.scenario))
    loaded, small = load_scenario(world), load_scenario(SMALL / "scenario.toml")
    assert loaded.arm == small.arm and loaded.drives == small.drives
    assert sorted((d.kind, d.axis, d.amplitude) for d in loaded.disturbances) == [
        ("tip_force", "x", 2.285),
        ("tip_force", "y", 2.285),
    ]
    run = dataclasses.replace(campaign(True)[1], inputs=inputs)
    text = scenario_text(run)
    assert text.startswith(f'base = "{SMALL / "scenario.toml"}"\nname = "scenario+')
    faulted = tmp_path / "faulted.toml"
    faulted.write_text(text)
    assert load_scenario(faulted).arm == small.arm and load_scenario(faulted).faults.drop == 0.05


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["--scenario", "nowhere"], "scenario 'nowhere' is neither a built-in"),
        (["--host-config", "missing.toml"], "host config missing.toml does not exist"),
        (["--trajectory", "spiral"], "unknown trajectory 'spiral'"),
        (["--trajectory", "far.csv"], "far.csv"),
    ],
)
def test_bad_inputs_are_one_line_before_anything_runs(
    args: list[str], fragment: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    _csv(tmp_path, "t,x,y\n0,3,0\n1,3,1\n", "far.csv")  # out of the arm's reach
    for command in ("compare", "faults"):
        result = CliRunner().invoke(main, [command, "--out", "out", *args])
        assert result.exit_code == 2, result.output
        (line,) = result.output.strip().splitlines()
        assert line.startswith("canarm: error: ") and fragment in line, line
        assert not (tmp_path / "out").exists()


# --- a changed file runs its runs again ---------------------------------------------------


def test_the_record_of_a_run_holds_the_users_files_by_their_contents(tmp_path: Path) -> None:
    host = tmp_path / "host.toml"
    shutil.copy(SMALL / "host.toml", host)
    trajectory = _csv(tmp_path)
    before = load_inputs(None, str(trajectory), None, host)
    recorded = before.identity(before.trajectory or "")
    assert recorded == load_inputs(None, str(trajectory), None, host).identity(str(trajectory))
    host.write_text(host.read_text() + "# the same arm, another comment\n")
    edited = load_inputs(None, str(trajectory), None, host)
    assert edited.host == before.host  # what it says is the same, the file is not
    assert edited.identity(str(trajectory)) != recorded
    trajectory.write_text(REACH_CSV.replace("0.22", "0.23"))
    assert before.identity(str(trajectory))["trajectory_file"] != recorded["trajectory_file"]
    assert PAPER.identity("circle")["trajectory_file"] is None


def fake_compare(spec: RunSpec, out: Path) -> dict[str, Any]:
    """A stand-in for a bench run: a trace and an ok row (counted in ``out/executed``)."""
    (out / "executed").mkdir(exist_ok=True)
    count = len(list((out / "executed").glob(f"{spec.run_id}.*")))
    (out / "executed" / f"{spec.run_id}.{count}").write_text("")
    np.savez_compressed(out / "runs" / f"{spec.run_id}.npz", t=np.arange(3.0))
    return {"run_id": spec.run_id, "controller": spec.controller, "preset": spec.preset,
            "case": spec.case, "amplitude": spec.amplitude, "model_error": spec.model_error,
            "kind": spec.kind, "status": "ok"}  # fmt: skip


def test_compare_runs_again_when_the_host_config_file_changes(tmp_path: Path) -> None:
    host = tmp_path / "host.toml"
    shutil.copy(SMALL / "host.toml", host)
    out = tmp_path / "compare"

    def specs() -> list[RunSpec]:
        inputs = load_inputs(str(SMALL / "scenario.toml"), None, None, host)
        return [RunSpec("ctpd", "tuned", 2, "a2", 0.1, duration_s=1.0, inputs=inputs)]

    def executions() -> int:
        return len(list((out / "executed").glob("*")))

    run_compare(out, workers=1, specs=specs(), run=fake_compare)
    run_compare(out, workers=1, specs=specs(), run=fake_compare)
    assert executions() == 1  # reused
    host.write_text(host.read_text().replace("mass_kg = 3.0", "mass_kg = 3.5"))
    run_compare(out, workers=1, specs=specs(), run=fake_compare)
    assert executions() == 2
    host.write_text(host.read_text() + "# a comment is an edit too\n")
    run_compare(out, workers=1, specs=specs(), run=fake_compare)
    assert executions() == 3


# --- sweep ---------------------------------------------------------------------------------


def _sweep_folder(tmp_path: Path) -> Path:
    folder = tmp_path / "spec"
    folder.mkdir()
    shutil.copy(SMALL / "host.toml", folder / "host.toml")
    shutil.copy(SMALL / "scenario.toml", folder / "world.toml")
    _csv(folder)
    return folder


def test_a_sweep_runs_on_its_host_config_and_a_csv_lasts_as_long_as_the_file(
    tmp_path: Path,
) -> None:
    folder = _sweep_folder(tmp_path)
    fixed = {"trajectory": "reach.csv", "scenario": "world.toml", "host_config": "host.toml"}
    spec = parse_spec({"fixed": fixed, "grid": {"model_error": [0.0, 0.1]}}, "s.toml", folder)
    runs = expand(spec)
    assert [(r.params["duration_s"], r.params["window_s"]) for r in runs] == [(1.5, [0.0, 1.5])] * 2
    given = parse_spec({"fixed": {**fixed, "duration_s": 1.0}}, "s.toml", folder)
    assert expand(given)[0].params["duration_s"] == 1.0
    without = {k: v for k, v in fixed.items() if k != "host_config"}
    other = expand(parse_spec({"fixed": without, "grid": {"model_error": [0.0, 0.1]}}, "s", folder))
    assert {r.key for r in runs}.isdisjoint(r.key for r in other)
    check_runs(spec, runs, world=False)  # the CSV is within the small arm's reach
    _csv(folder, "t,x,y\n0,1.2,0.3\n1,1.2,0.4\n", "far.csv")  # the paper's arm's, not its
    far = parse_spec({"fixed": {**without, "trajectory": "far.csv"}}, "s.toml", folder)
    check_runs(far, expand(far), world=False)
    far = parse_spec({"fixed": {**fixed, "trajectory": "far.csv"}}, "s.toml", folder)
    with pytest.raises(SweepSpecError, match="s.toml: trajectory: .*reach"):
        check_runs(far, expand(far), world=False)
    bad = parse_spec({"fixed": {**fixed, "host_config": "nope.toml"}}, "s.toml", folder)
    with pytest.raises(SweepSpecError, match=r"s\.toml: run 0: host_config: .*nope\.toml"):
        check_runs(bad, expand(bad), world=False)


@pytest.mark.parametrize("edited", ["host.toml", "reach.csv", "world.toml"])
def test_a_sweep_runs_again_when_a_file_of_the_users_changes(tmp_path: Path, edited: str) -> None:
    folder = _sweep_folder(tmp_path)
    fixed = {"trajectory": "reach.csv", "scenario": "world.toml", "host_config": "host.toml"}
    spec = parse_spec({"fixed": fixed, "grid": {"model_error": [0.0, 0.1]}}, "s.toml", folder)
    runs = expand(spec)
    out = tmp_path / "out"
    (out / "runs").mkdir(parents=True)
    inputs = inputs_of(spec, runs)
    assert set(inputs[runs[0].key]) == {"host_config", "trajectory", "scenario"}
    for run in runs:
        _store(out, run, {"status": "ok"}, inputs[run.key])
    assert set(finished_rows(out, runs, inputs_of(spec, runs))) == {r.key for r in runs}
    assert plan(spec, out, check=False)[1] == []
    path = folder / edited
    path.write_text(path.read_text() + "\n# edited\n")
    assert expand(spec) == runs  # the same runs, by their keys
    assert finished_rows(out, runs, inputs_of(spec, runs)) == {}
    assert plan(spec, out, check=False)[1] == runs


# --- through the real bench ------------------------------------------------------------------


def _reach_points(trace: Path, inputs: StudyInputs) -> np.ndarray:
    with np.load(trace) as z:
        return inputs.host.arm.forward_kinematics(z["q_ref"].astype(np.float64))


@pytest.mark.crossprocess
def test_compare_on_the_small_arm_through_the_bench(tmp_path: Path) -> None:
    inputs = _small(tmp_path)
    specs = [
        s if s.kind == "matrix" else dataclasses.replace(s, duration_s=1.0)
        for s in matrix(True, ["ctpd"], inputs)
    ]
    out = tmp_path / "compare"
    rows = run_compare(out, workers=2, specs=specs, inputs=inputs)
    assert [(r["kind"], r["status"]) for r in rows] == [("matrix", "ok"), ("closed", "ok")], rows
    assert rows[0]["cycles"] == 1500
    # ctpd on the arm it models: within 10 mm RMS of the path from the (0.05, -0.05) rad
    # initial error (35 mm at the tip) on, under the paper's 2.285 N tip force
    assert 0 < rows[0]["rms_cartesian_error_full_m"] < 0.01
    # the reference is the CSV's path on the host's arm: its waypoints by forward kinematics
    path = _reach_points(out / "runs" / f"{rows[0]['run_id']}.npz", inputs)
    np.testing.assert_allclose(path[0], (0.45, 0.10), atol=1e-9)
    np.testing.assert_allclose(path[750], (0.42, 0.18), atol=1e-9)
    lobes = _reach_points(out / "runs" / f"{rows[1]['run_id']}.npz", inputs)
    assert float(np.max(np.linalg.norm(lobes - (0.42, 0.105), axis=1))) <= 0.105 + 1e-9
    world = (out / "scenarios" / "case2-a2.toml").read_text()
    assert world.startswith(f'base = "{SMALL / "scenario.toml"}"')
    with open(out / "results.csv", newline="") as fh:
        assert [r["run_id"] for r in csv.DictReader(fh)] == [rows[0]["run_id"]]
    report = write_report(out, rows, inputs.host.arm, True, "test", inputs).read_text()
    assert str(SMALL / "host.toml") in report and "0–1.5 s window (all of the run)" in report
    assert "Against the paper's reported errors" not in report
    assert run_compare(out, workers=2, specs=specs, inputs=inputs) == rows  # resumed


@pytest.mark.crossprocess
def test_faults_on_the_small_arm_through_the_bench(tmp_path: Path) -> None:
    inputs = _small(tmp_path)
    runs = [r for r in campaign(True) if r.fault in ("none", "drop")]
    out = tmp_path / "faults"
    assert faults_command(out, True, 2, runs=runs, inputs=inputs) == 0
    with open(out / "faults.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["status"] for r in rows] == ["survived", "survived"], rows
    # ctpd (default) on the small arm, no disturbance: well within the bound scaled to its
    # 0.7 m reach (3.5 mm)
    assert all(0 < float(r["max_cartesian_error_mm"]) < 3.5 for r in rows)
    assert int(rows[1]["frames_lost"]) > 0 and math.isclose(float(rows[1]["rms_ratio"]), 1.0)
    report = (out / "report.md").read_text()
    assert "within 3.5 mm" in report and str(SMALL / "host.toml") in report


@pytest.mark.crossprocess
def test_a_sweep_with_a_host_config_through_the_bench(tmp_path: Path) -> None:
    folder = _sweep_folder(tmp_path)
    spec = parse_spec(
        {
            "fixed": {
                "trajectory": "reach.csv",
                "scenario": "world.toml",
                "host_config": "host.toml",
                "initial_error_rad": [0.02, -0.02],
            },
            "grid": {"model_error": [0.0, 0.1]},
        },
        "small.toml",
        folder,
    )
    out = tmp_path / "sweep"
    result = run_sweep(spec, out, workers=1)
    assert [r["status"] for r in result.rows] == ["ok", "ok"], result.rows
    assert all(r["cycles"] == 1500 and r["host_config"] == "host.toml" for r in result.rows)
    assert all(0 < r["rms_cartesian_error_m"] < 0.005 for r in result.rows)
    assert all(set(r["inputs"]) == {"host_config", "trajectory", "scenario"} for r in result.rows)
    assert plan(spec, out, check=False)[1] == []
