"""canarm sweep: spec parsing and run keys, the generated worlds, bad input, and a sweep on a
local Dask cluster killed half way (SIGKILL, SIGINT) and resumed."""

from __future__ import annotations

import csv
import importlib.util
import json
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import psutil
import pytest
from click.testing import CliRunner

from drive_emulator import load_scenario
from host.cli.main import main
from host.studies.sweep_check import check_runs
from host.studies.sweep_runs import expand, gain_overrides, world_toml
from host.studies.sweep_spec import SweepSpecError, load_spec, parse_spec

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "docs" / "sweeps" / "tiny.toml"
EXAMPLE = ROOT / "docs" / "sweeps" / "example.toml"
CANARM = [sys.executable, "-c", "from host.cli.main import main; main()"]


def _spec(**tables: Any) -> Any:
    return parse_spec(tables, "spec.toml", ROOT)


# --- specs and keys ------------------------------------------------------------------------


def test_grid_is_every_combination_in_order_with_stable_keys() -> None:
    spec = _spec(
        fixed={"duration_s": 1, "case": 1},
        grid={"amplitude": ["a1", 2.0], "gain.kp_per_s2": [100, 200, 300]},
    )
    runs = expand(spec)
    assert [(r.params["amplitude"], r.params["gain.kp_per_s2"]) for r in runs] == [
        (0.363, 100),
        (0.363, 200),
        (0.363, 300),
        (2.0, 100),
        (2.0, 200),
        (2.0, 300),
    ]
    assert len({r.key for r in runs}) == 6
    # the same runs spelt differently (1 vs 1.0, preset named or defaulted) keep their keys
    again = _spec(
        fixed={"duration_s": 1.0, "case": 1, "preset": "default"},
        grid={"amplitude": ["a1", 2], "gain.kp_per_s2": [100, 200, 300]},
    )
    assert [r.key for r in expand(again)] == [r.key for r in runs]
    assert runs[0].params["window_s"] == [0.0, 1.0]  # the last 2 s, cut to the run
    assert runs[0].params["controller"] == "ctpd" and runs[0].params["preset"] == "default"


def test_random_draws_are_per_seed_and_a_growing_spec_keeps_its_runs() -> None:
    base = {
        "sweep": {"samples": 3, "random_seed": 5},
        "grid": {"model_error": [0.0, 0.1]},
        "random": {"payload_kg": {"uniform": [0.5, 1.5]}, "gain.kp_per_s2": {"choice": [1, 2]}},
    }
    runs = expand(_spec(**base))
    assert len(runs) == 6 and [r.params["seed"] for r in runs] == [1, 2, 3, 1, 2, 3]
    draws = [r.params["payload_kg"] for r in runs]
    assert all(0.5 <= d <= 1.5 for d in draws) and len(set(draws)) == 3
    assert draws[:3] == draws[3:]  # the same seed draws the same world at every grid point
    grown = expand(_spec(**{**base, "grid": {"model_error": [0.0, 0.1, 0.2]}}))
    assert {r.key for r in runs} < {r.key for r in grown}
    other = expand(_spec(**{**base, "sweep": {"samples": 3, "random_seed": 6}}))
    assert {r.key for r in runs}.isdisjoint(r.key for r in other)


def test_example_spec_is_the_documented_100_runs() -> None:
    spec = load_spec(EXAMPLE)
    runs = expand(spec)
    assert len(runs) == 100 and len({r.key for r in runs}) == 100
    assert {r.params["controller"] for r in runs} == {"at2fsmc", "smc-sat"}
    check_runs(spec, runs, world=False)


def test_world_is_a_scenario_the_emulator_reads(tmp_path: Path) -> None:
    (run,) = expand(
        _spec(
            fixed={
                "case": 2,
                "amplitude": 1.5,
                "payload_kg": 0.75,
                "coulomb_friction_nm": [2.0, 1.0],
                "viscous_friction_nm_s_per_rad": 0.3,
                "fault.drop": 0.01,
                "scenario.physics.substep_hz": 10000,
            }
        )
    )
    path = tmp_path / "world.toml"
    path.write_text(world_toml(run.params, ROOT))
    world = load_scenario(path)
    default = load_scenario("default")
    assert world.arm.payload_kg == 0.75 and world.substep_hz == 10000
    assert (world.arm.link1.coulomb_friction_nm, world.arm.link2.coulomb_friction_nm) == (2, 1)
    assert world.arm.link2.viscous_friction_nm_s_per_rad == 0.3
    assert world.arm.link1.mass_kg == default.arm.link1.mass_kg  # the rest is the base's
    assert world.faults.drop == 0.01 and world.drives == default.drives
    assert sorted((d.kind, d.axis, d.amplitude) for d in world.disturbances) == [
        ("tip_force", "x", 1.5),
        ("tip_force", "y", 1.5),
    ]


def test_gain_overrides_are_set_style_text() -> None:
    params = {"gain.kv_per_s": [20, 10.5], "gain.adapt": False, "gain.eta": 0.4, "gain.n": 3}
    assert gain_overrides({**params, "model_error": 0.1}) == {
        "kv_per_s": "20,10.5",
        "adapt": "false",
        "eta": "0.4",
        "n": "3",
    }


@pytest.mark.parametrize(
    ("tables", "fragment"),
    [
        ({"grids": {}}, "unknown key 'grids'"),
        ({"grid": {"amplitud": [1.0]}}, "grid.amplitud: unknown parameter 'amplitud'"),
        ({"grid": {"model_error": []}}, "grid.model_error: empty grid axis"),
        ({"grid": {"model_error": 0.1}}, "grid.model_error: a grid axis must be a list"),
        ({"fixed": {"duration_s": "long"}}, "fixed.duration_s: duration_s must be a number"),
        ({"fixed": {"case": 3}}, "fixed.case: case must be one of 0, 1, 2"),
        ({"fixed": {"model_error": 2.0}}, "model_error = 2.0 is outside [0, 0.9]"),
        ({"fixed": {"seed": -5}}, "seed = -5 is outside [0, 4294967295]"),
        (
            {"fixed": {"duration_s": 10.0, "window_s": [5.0, 3.0]}},
            "window_s [5.0, 3.0]: its start must come before its end",
        ),
        ({"fixed": {"fault.drop": [0.1]}}, "fixed.fault.drop: fault.drop must be a number"),
        ({"fixed": {"scenario.seed": 3}}, "scenario.seed: a scenario key needs its table"),
        ({"sweep": {"sample": 3}}, "sweep.sample: unknown key"),
        ({"sweep": {"metrics": ["rms"]}}, "unknown metric 'rms'"),
        ({"random": {"payload_kg": {"uniform": [0, 1]}}}, "give sweep.samples"),
        ({"sweep": {"samples": 2}, "random": {"payload_kg": {"gauss": [0, 1]}}}, "'gauss'"),
        (
            {"sweep": {"samples": 2}, "random": {"payload_kg": {"uniform": [-1, 1]}}},
            "payload_kg = -1.0 is outside",
        ),
        ({"sweep": {"samples": 2}, "grid": {"seed": [1]}}, "drop the 'seed' parameter"),
        ({"fixed": {"controller": "pid"}}, "unknown controller 'pid'"),
        ({"fixed": {"preset": "fast"}}, "has no preset 'fast'"),
        ({"grid": {"amplitude": [1.0, 2.0]}}, "are the same run"),  # case 0: no amplitude
    ],
)
def test_bad_specs_name_the_key(tables: dict[str, Any], fragment: str) -> None:
    with pytest.raises(SweepSpecError) as info:
        expand(_spec(**tables))
    assert fragment in str(info.value)


def test_a_dry_run_checks_the_output_folder_and_leaves_no_trace(tmp_path: Path) -> None:
    spec = tmp_path / "ok.toml"
    spec.write_text("[grid]\ncase = [0, 1]\n")
    bad = CliRunner().invoke(main, ["sweep", str(spec), "--dry-run", "--out", "/proc/canarm-x"])
    assert bad.exit_code == 2 and "cannot write to output directory /proc/canarm-x" in bad.output
    good = CliRunner().invoke(
        main, ["sweep", str(spec), "--dry-run", "--out", str(tmp_path / "a" / "b")]
    )
    assert good.exit_code == 0 and "2 runs" in good.output, good.output
    assert not (tmp_path / "a").exists()  # the check made the folders and took them away


def test_unknown_gain_is_refused_before_anything_runs() -> None:
    spec = _spec(grid={"gain.kp": [1.0]})
    with pytest.raises(SweepSpecError, match="unknown gain 'kp'"):
        check_runs(spec, expand(spec), world=False)


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("[grid]\nmodel_errors = [0.1]\n", "grid.model_errors: unknown parameter"),
        ("[fixed]\npayload_kg = true\n", "fixed.payload_kg: payload_kg must be a number"),
        ("[grid]\ncase = []\n", "grid.case: empty grid axis"),
        ("[grid\n", "not valid TOML"),
        # a scenario key only the emulator knows is wrong: it is asked before anything runs
        ("[fixed]\n'scenario.arm.link1.colour' = 1\n", "unknown key 'colour'"),
        ("[grid]\n'fault.drop' = [0.0, 1.5]\n", "drop"),
        ("[sweep]\nsamples = 100000000\n", "at most 100,000 runs in one sweep"),
        (
            "[sweep]\nsamples = 1000\n[grid]\ncase = [0, 1, 2]\n'gain.kd_per_s' = "
            + str([float(v) for v in range(1, 41)])
            + "\n",
            "the spec makes 120,000 runs; at most 100,000",
        ),
    ],
)
def test_cli_bad_spec_is_one_line_and_exit_2(text: str, fragment: str, tmp_path: Path) -> None:
    spec = tmp_path / "bad.toml"
    spec.write_text(text)
    result = CliRunner().invoke(main, ["sweep", str(spec), "--out", str(tmp_path / "out")])
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("canarm: error: ") and fragment in lines[0]
    assert "canarm-drive: error" not in lines[0]  # the emulator's complaint, without its prefix
    assert "Traceback" not in result.output
    assert not (tmp_path / "out" / "runs").exists()


# --- a sweep on a local Dask cluster, killed and resumed ---------------------------------------


def _start(out: Path) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [*CANARM, "sweep", str(TINY), "--out", str(out), "--workers", "2"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )


def _wait_for_runs(out: Path, n: int, proc: subprocess.Popen[str]) -> None:
    deadline = time.monotonic() + 60
    while len(list((out / "runs").glob("*.json"))) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "the sweep finished no run in 60 s"
        time.sleep(0.05)


def _snapshot(out: Path) -> dict[str, tuple[int, bytes]]:
    return {p.stem: (p.stat().st_mtime_ns, p.read_bytes()) for p in (out / "runs").glob("*.json")}


def _rerun(out: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*CANARM, "sweep", str(TINY), "--out", str(out), "--workers", "2", "--quiet"],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )


def _keys() -> list[str]:
    return [r.key for r in expand(load_spec(TINY))]


def _check_complete(out: Path, before: dict[str, tuple[int, bytes]], done_now: str) -> None:
    keys = _keys()
    after = _snapshot(out)
    assert set(after) == set(keys)
    assert all(after[k] == v for k, v in before.items())  # finished runs were not run again
    n, missing = len(keys), len(keys) - len(before)
    assert f"{n} runs, {len(before)} already done, {missing} run now (0 could not run)" in done_now
    with open(out / "sweep.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["key"] for r in rows] == keys  # spec order, each run once
    # every run is a result; on a starved machine a run can end early ("stopped": the emulator
    # gave up on a host silent for 1 s), which is still a finished run with its metrics
    outcome = [(r["status"], r["stop_reason"]) for r in rows]
    assert all(status in ("ok", "stopped") for status, _ in outcome), outcome
    assert all(float(r["rms_cartesian_error_full_m"]) > 0 for r in rows), outcome
    assert (out / "plots" / "rms_cartesian_error_full_m.png").stat().st_size > 0
    stored = json.loads((out / "runs" / f"{keys[0]}.json").read_text())
    assert stored["key"] == keys[0] and stored["duration_s"] == 0.3


@pytest.mark.crossprocess
def test_interrupted_sweep_loses_no_finished_run_and_resumes_only_the_missing(
    tmp_path: Path,
) -> None:
    out = tmp_path / "sweep"
    total = len(_keys())
    # 1. Ctrl-C: the sweep stops its cluster in order, assembles what finished, exits 130
    proc = _start(out)
    _wait_for_runs(out, 1, proc)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "sweep interrupted" in stderr, stderr
    assert "Traceback" not in stderr, stderr
    first = _snapshot(out)
    with open(out / "sweep.csv", newline="") as fh:
        assert sorted(r["key"] for r in csv.DictReader(fh)) == sorted(first)
    # 2. SIGKILL half way through the rest: nothing of the sweep's own process cleans up
    proc = _start(out)
    _wait_for_runs(out, len(first) + 1, proc)
    family = psutil.Process(proc.pid).children(recursive=True)
    proc.kill()
    proc.communicate(timeout=30)
    _, alive = psutil.wait_procs(family, timeout=30)  # workers and emulators follow it
    assert not alive, f"left running after SIGKILL: {[p.pid for p in alive]}"
    second = _snapshot(out)
    assert all(second[k] == v for k, v in first.items())  # the first's runs were not redone
    assert len(first) < len(second) < total
    # 3. the same command again runs exactly the missing runs
    done = _rerun(out)
    assert done.returncode == 0, done.stderr
    _check_complete(out, second, done.stdout)
    if importlib.util.find_spec("pyarrow") is None:  # optional: canarm[parquet]
        assert not (out / "sweep.parquet").exists()
    else:
        import pyarrow.parquet as pq

        table = pq.read_table(out / "sweep.parquet")
        assert table.num_rows == total and table.column("key").to_pylist() == list(_keys())
