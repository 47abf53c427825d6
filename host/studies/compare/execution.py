"""``canarm compare``: every run of the matrix as a full bench session (emulator process, CAN
over udp_multicast, lockstep, the cell's world written to ``OUT/scenarios/`` so any run can be
repeated with ``canarm play --scenario``), in a pool of worker processes.

Every run is on its spec's inputs (host.studies.inputs: the user's scenario, host config and
trajectory, or the paper's). Resumable (host.studies.batch, host.studies.store): a run's row
is reused only if what it ran (the spec and what it resolves to: gains, world, settings,
initial error, host config and trajectory file by their contents, code) is the same and its
trace is the one recorded; ``error`` rows run again. An interrupt keeps
the finished rows, writes results.csv and closed_curve.csv and raises BatchInterrupted.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

from host.arm.model import ArmParams
from host.errors import CanarmError
from host.run.loop import RunRecord, RunSettings
from host.run.metrics import compute_metrics
from host.run.rtsched import throughput_worker
from host.studies.batch import BatchInterrupted, resume, run_in_workers
from host.studies.compare.matrix import (
    AMPLITUDES,
    CASES,
    CLOSED_CURVE_PERIOD_S,
    RESULT_COLUMNS,
    RunSpec,
    matrix,
    scenario_toml,
)
from host.studies.identity import code_identity, controller_config, resolved_scenario
from host.studies.inputs import PAPER, StudyInputs
from host.studies.precheck import PlannedReference, check_references, check_scenario
from host.studies.runner import UNSTABLE_ERROR_M, record_metrics, run_through_bench
from host.studies.store import (
    RUNS_DIR,
    save_trace,
    store_row,
    stored_row,
    trace_arrays,
    write_csv,
)

__all__ = ["execute", "run_compare", "summarise", "write_results"]


def summarise(spec: RunSpec, rec: RunRecord, arm: ArmParams, wall: float) -> dict[str, Any]:
    """One results.csv row from a run record."""
    return {
        "controller": spec.controller,
        "preset": spec.preset,
        "case": spec.case,
        "amplitude": spec.amplitude,
        "amplitude_value": AMPLITUDES[spec.amplitude],
        "model_error": spec.model_error,
        "run_id": spec.run_id,
        **record_metrics(rec, arm, wall, spec.window_s, _unstable_error_m(spec)),
    }


def _unstable_error_m(spec: RunSpec) -> float:
    return UNSTABLE_ERROR_M * spec.inputs.reach_scale


def _fields(spec: RunSpec) -> dict[str, Any]:
    """The spec's own fields (its inputs are recorded apart, by what they read)."""
    return {k: v for k, v in asdict(spec).items() if k != "inputs"}


def _settings(spec: RunSpec) -> RunSettings:
    return RunSettings(duration_s=spec.duration_s)


def _initial_error(spec: RunSpec) -> tuple[float, float]:
    # The paper's initial error (spec §2) for the tracking runs; the closed curves start on
    # the curve, so every lap measures tracking, not the initial transient.
    return (0.0, 0.0) if spec.kind == "closed" else (0.05, -0.05)


def _scenario_path(out: Path, spec: RunSpec) -> Path:
    return out / "scenarios" / f"case{spec.case}-{spec.amplitude}.toml"


def execute(spec: RunSpec, out: Path) -> dict[str, Any]:
    """Run one cell through the bench (in a worker process); never raises for run failures."""
    host = spec.inputs.host
    runs = out / RUNS_DIR
    try:
        result = run_through_bench(
            spec.controller,
            spec.preset,
            dict(spec.overrides),
            spec.model_error,
            spec.trajectory,
            _settings(spec),
            str(_scenario_path(out, spec)),
            runs / spec.run_id,
            _initial_error(spec),
            host=host,
            interpolation=spec.inputs.interpolation,
        )
    except CanarmError as exc:
        return {
            **_fields(spec),
            "run_id": spec.run_id,
            "status": "error",
            "stop_reason": str(exc),
            "overrides": ";".join(f"{k}={v}" for k, v in spec.overrides),
        }
    rec = result.record
    if rec.stop_kind == "interrupted":
        raise KeyboardInterrupt  # stopped half way by a Ctrl-C: not a result (run_in_workers)
    save_trace(runs / f"{spec.run_id}.npz", trace_arrays(rec))
    row = summarise(spec, rec, host.arm, result.wall_total_s)
    if spec.kind == "closed":
        m = compute_metrics(
            rec.t, rec.q_ref, rec.q, rec.tau, host.arm, period_s=CLOSED_CURVE_PERIOD_S
        )
        row["laps"] = [asdict(c) for c in m.cycles]
    row["kind"] = spec.kind
    row["trajectory"] = spec.trajectory
    row["overrides"] = ";".join(f"{k}={v}" for k, v in spec.overrides)
    return row


def _recorded_spec(spec: RunSpec, out: Path) -> dict[str, Any]:
    """What a run ran, as recorded with its row: a row is reused only for the same. Not only
    the spec: what it resolves to (gains, world, settings, host, code), which can change
    under the same spec (a re-tuned preset, an edited scenario, host config or trajectory
    file, a new version)."""
    scenario = scenario_toml(spec.case, AMPLITUDES[spec.amplitude], spec.inputs.scenario)
    return {
        **_fields(spec),
        "inputs": spec.inputs.identity(spec.trajectory),
        "gains": controller_config(spec.controller, spec.preset, spec.overrides),
        "scenario": resolved_scenario(scenario, _scenario_path(out, spec).parent),
        "settings": asdict(_settings(spec)),
        "initial_error_rad": _initial_error(spec),
        "seed": 0,
        "window_s": spec.window_s,
        "unstable_error_m": _unstable_error_m(spec),
        "closed_curve_period_s": CLOSED_CURVE_PERIOD_S,
        "code": code_identity(),
    }


def _error_row(spec: RunSpec, exc: Exception) -> dict[str, Any]:
    return {
        **_fields(spec),
        "run_id": spec.run_id,
        "status": "error",
        "stop_reason": f"{type(exc).__name__}: {exc}",
        "overrides": ";".join(f"{k}={v}" for k, v in spec.overrides),
    }


def _reusable(runs: Path, spec: RunSpec, recorded: Mapping[str, Any]) -> dict[str, Any] | None:
    row = stored_row(runs, spec.run_id, recorded)
    if row is None or row.get("status") == "error":
        return None  # not run yet, run differently, could not start, or its trace is not it
    return row


def write_results(out: Path, rows: Sequence[dict[str, Any]]) -> None:
    """results.csv (the matrix runs) and closed_curve.csv (the laps) from ``rows``."""
    matrix_rows = [r for r in rows if r.get("kind", "matrix") == "matrix"]
    write_csv(out / "results.csv", matrix_rows, RESULT_COLUMNS)
    laps = [
        {
            "controller": r["controller"],
            "preset": r["preset"],
            "status": r["status"],
            "cycle": lap["index"],
            **lap,
        }
        for r in rows
        if r.get("kind") == "closed"
        for lap in r.get("laps", [])
    ]
    write_csv(
        out / "closed_curve.csv",
        laps,
        (
            "controller",
            "preset",
            "status",
            "cycle",
            "t_start_s",
            "t_end_s",
            "complete",
            "max_cartesian_error_m",
            "rms_cartesian_error_m",
        ),
    )


def run_compare(
    out: Path,
    quick: bool = False,
    workers: int | None = None,
    controllers: Sequence[str] | None = None,
    progress: Callable[[int, int, dict[str, Any]], None] | None = None,
    *,
    specs: Sequence[RunSpec] | None = None,
    run: Callable[[RunSpec, Path], dict[str, Any]] = execute,
    on_start: Callable[[int, int], None] | None = None,
    inputs: StudyInputs = PAPER,
) -> list[dict[str, Any]]:
    """Run the matrix on ``inputs`` (or ``specs``, on their own), except the runs already
    finished in ``out``; write results.csv and closed_curve.csv; return every run's row, in
    matrix order.

    ``progress(done, total, row)`` after each run, the reused ones first; ``on_start(total,
    reused)`` before. Interrupted: :class:`BatchInterrupted` (see the module docstring).
    A scenario file the emulator refuses, or a reference outside the host's joint limits,
    raises CanarmError before anything is written."""
    specs = list(specs) if specs is not None else matrix(quick, controllers, inputs)
    bases = list(dict.fromkeys(s.inputs.scenario for s in specs)) or [inputs.scenario]
    if len(bases) > 1:
        raise CanarmError(f"one compare, one scenario: the runs name {', '.join(bases)}")
    check_scenario(bases[0])  # once, before any run: not an error in every run
    check_references(
        PlannedReference(
            s.trajectory, _settings(s), _initial_error(s), s.inputs.host, s.inputs.interpolation
        )
        for s in specs
    )
    (out / "scenarios").mkdir(parents=True, exist_ok=True)
    for case in CASES:
        for name, value in AMPLITUDES.items():
            text = scenario_toml(case, value, bases[0])
            (out / "scenarios" / f"case{case}-{name}.toml").write_text(text)
    runs = out / RUNS_DIR
    runs.mkdir(exist_ok=True)
    recorded = [_recorded_spec(spec, out) for spec in specs]
    done, tick = resume(
        runs,
        [s.run_id for s in specs],
        lambda i: _reusable(runs, specs[i], recorded[i]),
        progress,
        on_start,
    )
    todo = [i for i in range(len(specs)) if i not in done]

    def finished(j: int, row: dict[str, Any]) -> None:
        i = todo[j]
        done[i] = store_row(runs, specs[i].run_id, recorded[i], row)

    try:
        for i in sorted(done):
            tick(done[i])  # reused runs count as done
        if todo:
            # Throughput, not latency: the other workers' runs need the CPU (rtsched.py).
            run_in_workers(
                run,
                [(specs[i], out) for i in todo],
                workers or max(1, os.cpu_count() or 1),
                throughput_worker,
                finished,
                lambda j, row: tick(row),
                lambda j, exc: _error_row(specs[todo[j]], exc),
            )
    except KeyboardInterrupt as exc:
        rows = [done[i] for i in sorted(done)]
        write_results(out, rows)
        raise BatchInterrupted(rows, len(specs)) from exc
    rows = [done[i] for i in sorted(done)]
    write_results(out, rows)
    return rows
