"""canarm tune: the search spaces and spec files, the objectives and constraints of a trial,
the Pareto filter and the choice rule, the chosen point's preset file, bad input, the search
loop interrupted and killed (runs faked), and a tiny real tune on a local Dask cluster
extended by a rerun and repeated from its seed."""

from __future__ import annotations

import csv
import itertools
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

from host.cli.main import main
from host.controllers import resolve_controller
from host.errors import CanarmError
from host.studies.compare.matrix import AMPLITUDES
from host.studies.sweep_runs import expand, gain_overrides
from host.studies.sweep_spec import load_spec
from host.studies.tune_output import choose, load_chosen, pareto_front, write_outputs
from host.studies.tune_runs import evaluate
from host.studies.tune_spec import (
    DEFAULT_SPACES,
    TuneSpecError,
    default_spec,
    parse_tune_spec,
)

ROOT = Path(__file__).resolve().parents[1]
CANARM = [sys.executable, "-c", "from host.cli.main import main; main()"]
ERROR, TV = "rms_cartesian_error_m", "torque_tv_rate_nm_s"


# --- spaces and specs ----------------------------------------------------------------------


@pytest.mark.parametrize("controller", sorted(DEFAULT_SPACES))
def test_every_default_space_builds_its_controller_at_its_corners(controller: str) -> None:
    spec = default_spec([controller])
    space = spec.spaces[controller]
    entry = resolve_controller(controller)
    for corner in itertools.product(*((d.low, d.high) for d in space.dims)):
        values = dict(zip((d.name for d in space.dims), corner, strict=True))
        entry.config(space.preset, gain_overrides(space.gains(values)))  # raises if it cannot


def test_derived_dimensions_map_as_the_tuning_script_does() -> None:
    spec = default_spec(["ctpd", "fpid"])
    ctpd = spec.spaces["ctpd"].gains({"omega_n_rad_s": 20.0, "integral_factor": 0.5})
    assert ctpd == {"gain.kp_per_s2": 400.0, "gain.kd_per_s": 40.0, "gain.ki_per_s3": 500.0}
    fpid = spec.spaces["fpid"].gains({"kp_factor": 2.0, "kd_factor": 0.5})
    assert fpid == {
        "gain.kp_nm_per_rad": [2 * 195.387, 2 * 190.113],
        "gain.kd_nm_s_per_rad": [0.5 * 897.191, 0.5 * 549.105],
    }
    sliding = default_spec(["at2fsmc"]).spaces["at2fsmc"]
    assert sliding.preset == "tuned"
    assert sliding.gains({"lambda_per_s": 7.0})["gain.lambda_per_s"] == [7.0, 7.0]


def test_spec_overrides_ranges_fixes_values_and_picks_presets() -> None:
    spec = parse_tune_spec(
        {
            "params": {
                "lambda_per_s": {"low": 3, "high": 30, "log": True},  # every controller
                "kv_per_s": 12.5,  # held fixed
                "smc-sat": {"preset": "paper", "psi_rad_s": {"low": 0.01, "high": 0.1}},
                "ctpd": {"omega_n_rad_s": {"low": 5, "high": 10}},  # not tuned: ignored
            }
        },
        ["at2fsmc", "smc-sat"],
    )
    at2 = spec.spaces["at2fsmc"]
    assert [(d.name, d.low, d.high, d.log) for d in at2.dims] == [
        ("b_psi_per_s", 5.0, 100.0, True),
        ("lambda_per_s", 3.0, 30.0, True),
    ]
    assert at2.fixed == {"kv_per_s": 12.5}
    assert at2.gains({"lambda_per_s": 4.0, "b_psi_per_s": 9.0})["gain.kv_per_s"] == [12.5, 12.5]
    sat = spec.spaces["smc-sat"]
    assert sat.preset == "paper"
    assert {d.name: (d.low, d.high, d.log) for d in sat.dims}["psi_rad_s"] == (0.01, 0.1, False)


def test_training_cells_default_quick_and_pairs() -> None:
    runs = expand(default_spec(["smc"]).cells("smc", {}))
    cells = [(r.params["case"], r.params["amplitude"], r.params["model_error"], r.params["seed"])
             for r in runs]  # fmt: skip
    assert cells == [
        (1, AMPLITUDES[a], e, s) for a in ("a1", "a2", "a3") for e in (0.0, 0.1) for s in (1, 2)
    ]
    assert all(r.params["duration_s"] == 10.0 and r.params["window_s"] == [8.0, 10.0] for r in runs)
    (quick,) = expand(default_spec(["smc"], quick=True).cells("smc", {}))
    assert (quick.params["duration_s"], quick.params["window_s"]) == (3.0, [1.0, 3.0])
    # the held-out cell: compare's headline cell (case 2, a2, model error 0.1), 10 s
    (held,) = expand(default_spec(["smc"]).cells("smc", {}, holdout=True))
    headline = (2, AMPLITUDES["a2"], 0.1, 10.0)
    assert (held.params["case"], held.params["amplitude"], held.params["model_error"],
            held.params["duration_s"]) == headline  # fmt: skip
    (held,) = expand(default_spec(["smc"], quick=True).cells("smc", {}, holdout=True))
    assert (held.params["case"], held.params["duration_s"]) == (2, 3.0)
    # a pair parameter's list of numbers is one value; a list of pairs is a grid axis
    fixed = parse_tune_spec({"training": {"initial_error_rad": [0.1, 0.0]}}, ["smc"])
    assert [r.params["initial_error_rad"] for r in expand(fixed.cells("smc", {}))] == [[0.1, 0.0]]
    axis = parse_tune_spec({"training": {"initial_error_rad": [[0.1, 0.0], [0.0, 0.1]]}}, ["smc"])
    assert len(expand(axis.cells("smc", {}))) == 2


@pytest.mark.parametrize(
    ("data", "controllers", "fragment"),
    [
        ({"tune": {}}, ["smc"], "unknown table 'tune'"),
        ({"objectives": {"metric": []}}, ["smc"], "objectives.metric: unknown key"),
        ({"params": {"kv_per_s": {"low": 5, "high": 5}}}, ["smc"], "needs low < high"),
        ({"params": {"kv_per_s": {"low": 0, "high": 5, "log": True}}}, ["smc"], "low > 0"),
        ({"params": {"kv_per_s": {"low": 1, "hi": 5}}}, ["smc"], "unknown key 'hi'"),
        ({"params": {"kv_per_s": "fast"}}, ["smc"], "params.kv_per_s: give {low"),
        ({"params": {"k_v": {"low": 1, "high": 5}}}, ["smc"], "smc has no numeric gain 'k_v'"),
        ({"params": {"smc": {"preset": "best"}}}, ["smc"], "'best' is not one of paper, tuned"),
        ({"training": {"case": 3}}, ["smc"], "[training]: fixed.case: case must be one of"),
        ({"training": {"controller": "ctpd"}}, ["smc"], "training.controller"),
        ({"training": {"gain.kv_per_s": 3}}, ["smc"], "gains go in [params]"),
        ({"holdout": {"preset": "paper"}}, ["smc"], "holdout.preset"),
        ({"holdout": {"amplitude": "a9"}}, ["smc"], "[holdout]: fixed.amplitude"),
        ({"objectives": {"metrics": [ERROR]}}, ["smc"], "a list of two metric names"),
        ({"objectives": {"metrics": [ERROR, "speed"]}}, ["smc"], "unknown metric 'speed'"),
        ({"objectives": {"aggregate": "median"}}, ["smc"], "'mean' or 'worst'"),
        ({"constraints": {"max_torque_limited_share": 2}}, ["smc"], "must be in [0, 1]"),
        ({"choose": {"tv_budget": -1}}, ["smc"], "choose.tv_budget"),
        ({}, ["drive-pos"], "nothing to search for drive-pos"),
        ({}, ["nope"], "unknown controller 'nope'"),
        ({}, ["smc", "smc"], "named twice"),
    ],
)
def test_bad_specs_are_one_line_errors_naming_the_key(
    data: dict[str, Any], controllers: list[str], fragment: str
) -> None:
    with pytest.raises(TuneSpecError) as err:
        parse_tune_spec(data, controllers, "tune.toml")
    assert fragment in str(err.value) and "\n" not in str(err.value)


# --- a trial's outcome, the front and the choice --------------------------------------------


def _row(status: str = "ok", error: float | None = 1e-3, tv: float | None = 100.0,
         share: float | None = 0.0) -> dict[str, Any]:  # fmt: skip
    return {"status": status, ERROR: error, TV: tv, "torque_limited_share": share}


def test_objectives_aggregate_over_cells_and_constraints_mark_infeasible() -> None:
    spec = default_spec(["smc"])
    ok = evaluate([_row(error=1e-3, tv=100.0), _row(error=3e-3, tv=300.0)], spec)
    assert ok.values == pytest.approx((2e-3, 200.0)) and ok.feasible
    worst = parse_tune_spec({"objectives": {"aggregate": "worst"}}, ["smc"])
    assert evaluate([_row(error=1e-3, tv=500.0), _row(error=3e-3, tv=300.0)], worst).values == (
        3e-3,
        500.0,
    )
    for status in ("unstable", "drive-fault", "stopped", "error"):
        bad = evaluate([_row(), _row(status=status)], spec)
        assert not bad.feasible and bad.constraints["runs_not_ok"] == 1.0
    at_bound = evaluate([_row(share=spec.max_torque_limited_share)], spec)
    assert at_bound.feasible  # "more than the share" is infeasible, the share itself is not
    over = evaluate([_row(share=spec.max_torque_limited_share + 0.001)], spec)
    assert not over.feasible
    assert over.constraints["torque_limited_share_over"] == pytest.approx(0.001)
    missing = evaluate([_row(), _row(status="unstable", error=None, tv=None)], spec)
    assert missing.values == (math.inf, math.inf) and not missing.feasible


def _dominated(p: tuple[float, float], q: tuple[float, float]) -> bool:
    return q[0] <= p[0] and q[1] <= p[1] and q != p


@pytest.mark.parametrize("seed", range(20))
def test_pareto_front_matches_brute_force(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 40))
    # small integers: many ties and exact duplicates
    points = [(float(a), float(b)) for a, b in rng.integers(0, 8, size=(n, 2))]
    expected = [i for i, p in enumerate(points) if not any(_dominated(p, q) for q in points)]
    assert pareto_front(points) == expected


def test_choice_rule_lowest_error_within_budget_else_smoothest() -> None:
    front = [
        {"trial": 0, ERROR: 1e-3, TV: 9000.0},
        {"trial": 1, ERROR: 2e-3, TV: 4000.0},
        {"trial": 2, ERROR: 5e-3, TV: 1000.0},
    ]
    assert choose(front, (ERROR, TV), 5000.0)["trial"] == 1  # type: ignore[index]
    assert choose(front, (ERROR, TV), 1e9)["trial"] == 0  # type: ignore[index]
    assert choose(front, (ERROR, TV), 10.0)["trial"] == 2  # type: ignore[index]
    assert choose([], (ERROR, TV), 5000.0) is None


def _trial(
    number: int, values: tuple[float, float], feasible: bool, params: dict[str, float]
) -> Any:
    import optuna

    space = default_spec(["ctpd"]).spaces["ctpd"]
    dists = {
        d.name: optuna.distributions.FloatDistribution(d.low, d.high, log=d.log) for d in space.dims
    }
    trial = optuna.trial.create_trial(
        params=params,
        distributions=dists,
        values=list(values),
        system_attrs={"constraints:runs_not_ok": 0.0 if feasible else 1.0},
    )
    trial.number = number
    return trial


def test_outputs_front_and_chosen_preset_file(tmp_path: Path) -> None:
    spec = default_spec(["ctpd"])
    points = [  # (error, tv, feasible)
        (1e-3, 8000.0, True),
        (2e-3, 3000.0, True),
        (3e-3, 3500.0, True),  # dominated by trial 1
        (0.5e-3, 100.0, False),  # would dominate everything, but infeasible
        (4e-3, 900.0, True),
    ]
    trials = [
        _trial(i, (e, tv), ok, {"omega_n_rad_s": 10.0 + i, "integral_factor": 0.5})
        for i, (e, tv, ok) in enumerate(points)
    ]
    held = {"ctpd": {"values": (2.5e-3, 3100.0), "feasible": True, "statuses": "ok=1",
                     "cells": [["ok", 2.5e-3, 3100.0, 0.0]]}}  # fmt: skip
    outputs = write_outputs(tmp_path, spec, {"ctpd": trials}, held)
    with open(outputs.pareto_csv, newline="") as fh:
        front = list(csv.DictReader(fh))
    assert [int(r["trial"]) for r in front] == [0, 1, 4]
    with open(outputs.trials_csv, newline="") as fh:
        assert [r["feasible"] for r in csv.DictReader(fh)] == ["True"] * 3 + ["False", "True"]
    assert outputs.front_png is not None and outputs.front_png.stat().st_size > 0
    chosen = outputs.chosen["ctpd"]
    assert chosen == tmp_path / "chosen.toml"  # trial 1: the lowest error at TV <= 5000
    controller, preset, overrides = load_chosen(chosen)
    w = 11.0
    assert (controller, preset) == ("ctpd", "tuned")
    assert overrides == gain_overrides(
        {"gain.kp_per_s2": w * w, "gain.kd_per_s": 2 * w, "gain.ki_per_s3": 0.5 * w**3 / 8}
    )
    config = resolve_controller(controller).config(preset, overrides)
    assert (config.kp_per_s2, config.kd_per_s) == (121.0, 22.0)  # type: ignore[attr-defined]
    (run,) = expand(load_spec(chosen))  # and `canarm sweep chosen.toml` runs it once
    assert run.params["gain.kp_per_s2"] == 121.0
    assert "rms_cartesian_error_m = 0.0025, torque_tv_rate_nm_s = 3100" in chosen.read_text()
    assert outputs.holdout_csv is not None
    (row,) = _rows(outputs.holdout_csv)
    assert (row["trial"], row["training_rms_cartesian_error_m"]) == ("1", "0.002")
    assert (row["holdout_rms_cartesian_error_m"], row["holdout_feasible"]) == ("0.0025", "True")
    # no held-out results (an interrupted tune): no holdout.csv of other points left behind
    assert write_outputs(tmp_path, spec, {"ctpd": trials}).holdout_csv is None
    assert not (tmp_path / "holdout.csv").exists()


def test_a_file_that_is_no_preset_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "x.toml"
    path.write_text("[fixed]\ncase = 1\n")
    with pytest.raises(CanarmError, match=r"needs \[fixed\] controller and preset"):
        load_chosen(path)
    path.write_text('[fixed]\ncontroller = "ctpd"\npreset = "tuned"\n"gain.kd" = 3\n')
    with pytest.raises(Exception, match="unknown gain"):
        load_chosen(path)


# --- the command -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["tune", "nope"], "unknown controller 'nope'"),
        (["tune", "drive-pos"], "nothing to search for drive-pos"),
        (["tune", "smc", "--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "--workers sizes"),
        (["tune", "smc", "--population", "1"], "--population"),
    ],
)
def test_cli_bad_input_is_one_line_and_exit_2(
    args: list[str], fragment: str, tmp_path: Path
) -> None:
    result = CliRunner().invoke(main, [*args, "--out", str(tmp_path / "out")])
    assert result.exit_code == 2, result.output
    assert fragment in result.output and "Traceback" not in result.output
    assert not (tmp_path / "out" / "tune.journal").exists()


def test_cli_bad_spec_file_is_one_line(tmp_path: Path) -> None:
    spec = tmp_path / "t.toml"
    spec.write_text("[params]\nkv_per_s = {low = 3, high = 1}\n")
    result = CliRunner().invoke(main, ["tune", "smc", "--spec", str(spec), "--out", str(tmp_path)])
    assert result.exit_code == 2
    assert (
        result.output.strip()
        == f"canarm: error: {spec}: params.kv_per_s: needs low < high, got low=3.0 high=1.0"
    )


def test_the_cli_starts_without_optuna_or_dask() -> None:
    code = "import sys, host.cli.main; print(sorted({'optuna', 'dask'} & set(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.stdout.strip() == "[]", out.stderr


# --- a tiny real tune --------------------------------------------------------------------------


def _tune(out: Path, spec: Path, trials: int) -> subprocess.CompletedProcess[str]:
    args = ["tune", "ctpd", "--spec", str(spec), "--out", str(out), "--trials", str(trials)]
    args += ["--population", "2", "--workers", "1", "--seed", "7"]
    return subprocess.run([*CANARM, *args], capture_output=True, text=True, timeout=600, cwd=ROOT)


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


@pytest.mark.crossprocess
def test_a_tiny_tune_resumes_to_more_trials_and_repeats_from_its_seed(tmp_path: Path) -> None:
    spec = tmp_path / "tiny.toml"
    spec.write_text(
        '[training]\ncase = 1\namplitude = "a2"\nmodel_error = 0.1\nseed = 1\nduration_s = 0.3\n'
        '[holdout]\ncase = 2\namplitude = "a2"\nmodel_error = 0.1\nduration_s = 0.3\n'
    )
    out = tmp_path / "a"
    first = _tune(out, spec, 4)
    assert first.returncode == 0, first.stderr
    rows = _rows(out / "trials.csv")
    assert [(r["trial"], r["state"]) for r in rows] == [(str(i), "complete") for i in range(4)]
    assert [r["generation"] for r in rows] == ["0", "0", "1", "1"]
    for r in rows:
        assert math.isfinite(float(r[ERROR])) and float(r[ERROR]) > 0
        assert math.isfinite(float(r[TV])) and float(r[TV]) > 0
    feasible = [(float(r[ERROR]), float(r[TV])) for r in rows if r["feasible"] == "True"]
    front = [(float(r[ERROR]), float(r[TV])) for r in _rows(out / "pareto.csv")]
    assert front and set(front) <= set(feasible)
    assert all(not any(_dominated(p, q) for q in feasible) for p in front)
    assert len(front) == sum(not any(_dominated(p, q) for q in feasible) for p in feasible)
    controller, preset, overrides = load_chosen(out / "chosen.toml")
    assert (controller, preset) == ("ctpd", "tuned") and set(overrides) == {
        "kp_per_s2",
        "kd_per_s",
        "ki_per_s3",
    }
    (held,) = _rows(out / "holdout.csv")  # the chosen point on the held-out cell
    assert held["holdout_statuses"] == "ok=1"
    assert math.isfinite(float(held[f"holdout_{ERROR}"])) and float(held[f"holdout_{TV}"]) > 0
    before = (out / "trials.csv").read_text().splitlines()
    # a rerun asking 6 in all runs only the 2 missing: the first 4 rows stay as they were
    more = _tune(out, spec, 6)
    assert more.returncode == 0, more.stderr
    assert "complete trials: ctpd 6; 2 finished now" in more.stdout
    after = (out / "trials.csv").read_text().splitlines()
    assert after[:5] == before and len(after) == 7
    assert [r["trial"] for r in _rows(out / "trials.csv")] == [str(i) for i in range(6)]
    # the same seed in a fresh folder asks the same trials
    again = _tune(tmp_path / "b", spec, 4)
    assert again.returncode == 0, again.stderr
    dims = ("omega_n_rad_s", "integral_factor")
    assert [[r[d] for d in dims] for r in _rows(tmp_path / "b" / "trials.csv")] == [
        [r[d] for d in dims] for r in rows
    ]


# --- the search loop, with runs faked (no bench): resuming and repeating ---------------------


class _Killed(BaseException):
    """What a SIGKILL leaves: the tune stops where it is, nothing of it cleans up."""


def _fake_runs(stop_at: int | None = None, how: type[BaseException] = KeyboardInterrupt) -> Any:
    """A stand-in for tune_runs.run_all: every run ok, its metrics a function of its gains;
    on the ``stop_at``-th call, only the first trial's runs finish, then ``how`` is raised."""
    calls = [0]

    def run_all(client: Any, out: Path, cells: Any, runs: Any, rows: dict[str, Any]) -> int:
        calls[0] += 1
        for i, run in enumerate(runs):
            if stop_at is not None and calls[0] == stop_at and i == 1:
                raise how()
            p = run.params
            kp, kd, ki = p["gain.kp_per_s2"], p["gain.kd_per_s"], p["gain.ki_per_s3"]
            rows[run.key] = _row(error=1.0 / kp + ki * 1e-9, tv=kp * kd / 100.0, share=0.0)
        return 0

    return run_all


def _params(out: Path) -> list[tuple[str, str, str]]:
    rows = _rows(out / "trials.csv")
    return [(r["state"], r["omega_n_rad_s"], r["integral_factor"]) for r in rows]


def test_interrupted_and_killed_tunes_resume_to_the_trials_of_an_uninterrupted_one(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import host.studies.tune as tune

    spec = default_spec(["ctpd"], quick=True)
    monkeypatch.setattr(tune, "run_all", _fake_runs())
    whole = tune.run_tune(spec, tmp_path / "whole", 8, population=2, seed=3)
    assert whole.complete == {"ctpd": 8} and not whole.interrupted
    reference = _params(tmp_path / "whole")
    assert [s for s, _, _ in reference] == ["complete"] * 8
    # Ctrl-C in the third generation, its first trial's runs done: that trial is told
    out = tmp_path / "resumed"
    monkeypatch.setattr(tune, "run_all", _fake_runs(stop_at=3))
    stopped = tune.run_tune(spec, out, 8, population=2, seed=3)
    assert stopped.interrupted and stopped.complete == {"ctpd": 5}
    assert [s for s, _, _ in _params(out)] == ["complete"] * 5 + ["running"]
    # killed in the next generation: both its trials left running
    monkeypatch.setattr(tune, "run_all", _fake_runs(stop_at=2, how=_Killed))
    with pytest.raises(_Killed):
        tune.run_tune(spec, out, 8, population=2, seed=3)
    monkeypatch.setattr(tune, "run_all", _fake_runs())
    done = tune.run_tune(spec, out, 8, population=2, seed=3)
    assert done.complete == {"ctpd": 8} and done.rerun == 2
    got = _params(out)
    assert [p for p in got if p[0] == "complete"] == reference  # the same trials, in order
    assert [p[0] for p in got].count("fail") == 3  # the 3 asked again, each once
    # a tune of other settings into the same folder is refused
    with pytest.raises(Exception, match="another space"):
        tune.run_tune(default_spec(["ctpd"]), out, 8, population=2, seed=3)
    with pytest.raises(Exception, match="another space"):
        tune.run_tune(spec, out, 8, population=2, seed=4)


def test_canarm_play_takes_a_preset_file_for_its_controller(tmp_path: Path) -> None:
    from host.config import HostConfig
    from host.run.loop import RunSettings
    from host.run.plan import plan_run

    path = tmp_path / "chosen.toml"
    path.write_text('[fixed]\ncontroller = "ctpd"\npreset = "tuned"\n"gain.kp_per_s2" = 121.0\n')
    settings = RunSettings(rate_hz=1000.0, duration_s=0.01)
    plan = plan_run(HostConfig(), settings, "ctpd", str(path), {"kd_per_s": "30"})
    assert plan.preset == "tuned"
    assert plan.controller.config.kp_per_s2 == 121.0  # the file's gain
    assert plan.controller.config.kd_per_s == 30.0  # --set over the file
    with pytest.raises(CanarmError, match="is a preset of ctpd: add --controller ctpd"):
        plan_run(HostConfig(), settings, "smc", str(path))
    with pytest.raises(CanarmError, match="preset file .*missing.toml"):
        plan_run(HostConfig(), settings, "ctpd", str(tmp_path / "missing.toml"))
