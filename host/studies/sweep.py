"""``canarm sweep``: grids and Monte Carlo over scenario and controller parameters, on Dask.

Every run is a full bench session (host.studies.runner), one task on a Dask cluster: a local
cluster of worker processes by default (one per core, one thread each, loopback only, no
dashboard), or an existing one (``scheduler``, docs/sweeps.md). Resumable: each finished
run's row goes to ``OUT/runs/<key>.json`` atomically the moment its task completes, and the
next invocation skips every run whose row is there (``error`` rows run again), so an
interruption loses only the runs still going; a row is not reused once a file of the user's
that its run read (host config, CSV trajectory, scenario) has changed. ``sweep.csv`` (and
``sweep.parquet`` where pyarrow is importable) and the plots are assembled from the run
files, in spec order.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import platform
import signal
import tempfile
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from host.arm.trajectories.registry import reach_scale
from host.config import HostConfig
from host.errors import CanarmError
from host.run.loop import RunRecord, RunSettings
from host.run.output import jsonable, write_json
from host.run.rtsched import throughput_worker
from host.studies.runner import UNSTABLE_ERROR_M, record_metrics, run_through_bench
from host.studies.store import RUNS_DIR, as_stored, save_trace, trace_arrays, write_csv
from host.studies.sweep_check import check_runs
from host.studies.sweep_runs import (
    controller_spec,
    expand,
    gain_overrides,
    host_of,
    resolve_path,
    run_inputs,
    varied_columns,
    world_toml,
)
from host.studies.sweep_spec import METRIC_COLUMNS, SweepRun, SweepSpec
from host.studies.view_links import view_link

__all__ = [
    "TRACE",
    "RunTask",
    "SweepResult",
    "execute_task",
    "finished_rows",
    "inputs_of",
    "plan",
    "run_sweep",
]


TRACE = "trace"
"""The key of a worker's row that carries the run's trace to the client (never stored)."""


@dataclass(frozen=True, slots=True)
class RunTask:
    """What a worker needs for one run: the parameters, the world, the resolved trajectory."""

    key: str
    params: Mapping[str, Any]
    scenario_text: str
    trajectory: str
    controller: str = ""
    """The controller as resolved (a file's path made absolute); "": ``params``' own."""
    host: HostConfig | None = None
    """The host config of ``params``' ``host_config`` (None: the defaults)."""
    keep_trace: bool = True
    """Return the run's trace (:func:`~host.studies.store.trace_arrays`) with its row, for
    ``runs/<key>.npz`` and ``canarm view``."""


@dataclass(slots=True)
class SweepResult:
    runs: list[SweepRun]
    rows: list[dict[str, Any]]
    """One row per finished run, in spec order (runs still missing are left out)."""
    skipped: int
    """Runs already finished by an earlier invocation."""
    ran: int
    errors: int
    interrupted: bool
    wall_s: float
    run_phase_s: float
    """From the cluster being ready to the last result (throughput without start-up)."""
    csv_path: Path
    parquet_path: Path | None
    plots: list[Path]


def _limited_share(rec: RunRecord) -> float | None:
    """The largest share of the run's cycles in which a drive limited the torque (the
    emulator's own count); None when the emulator gave no counts."""
    limits = (rec.emulator or {}).get("drive_limits")
    if not isinstance(limits, Mapping) or not rec.cycles:
        return None
    got = [c.get("torque_limited_cycles") for c in limits.values() if isinstance(c, Mapping)]
    counts = [float(c) for c in got if isinstance(c, int | float)]
    return max(counts) / rec.cycles if counts else None


def execute_task(task: RunTask) -> dict[str, Any]:
    """One run through the bench, in a Dask worker; never raises for a run that fails."""
    p = task.params
    host = task.host or HostConfig()
    started = time.monotonic()
    # Throughput, not latency: the other workers' runs need the CPU (rtsched.py).
    throughput_worker()
    with tempfile.TemporaryDirectory(prefix=f"canarm-sweep-{task.key}-") as tmp:
        work = Path(tmp)
        scenario = work / "scenario.toml"
        scenario.write_text(task.scenario_text, encoding="utf-8")
        try:
            result = run_through_bench(
                task.controller or p["controller"],
                p["preset"],
                gain_overrides(p),
                p["model_error"],
                task.trajectory,
                RunSettings(rate_hz=p["rate_hz"], duration_s=p["duration_s"]),
                str(scenario),
                work,
                (p["initial_error_rad"][0], p["initial_error_rad"][1]),
                seed=p["seed"],
                host=host,
                interpolation=p.get("interpolation"),
            )
        except CanarmError as exc:
            row: dict[str, Any] = {
                "status": "error",
                "stop_reason": str(exc),
                "wall_time_s": round(time.monotonic() - started, 3),
            }
        else:
            window = (p["window_s"][0], p["window_s"][1])
            unstable_m = UNSTABLE_ERROR_M * reach_scale(host.arm)
            row = record_metrics(result.record, host.arm, result.wall_total_s, window, unstable_m)
            row["step_retries"] = result.stats.step_retries
            row["torque_limited_share"] = _limited_share(result.record)
            row["arm"] = host.arm.as_record()
            if task.keep_trace:
                row[TRACE] = trace_arrays(result.record)
    row["worker_host"] = platform.node()
    return row


# --- results on disk ---------------------------------------------------------------------


def _store(
    out: Path, run: SweepRun, row: Mapping[str, Any], inputs: Mapping[str, Any]
) -> dict[str, Any]:
    """Record a finished run: its key, parameters and row (NaN as null: an empty CSV cell),
    and the user's files it read (``inputs``, if any)."""
    extra = {"inputs": dict(inputs)} if inputs else {}
    row = dict(row)
    arrays = row.pop(TRACE, None)
    trace = out / RUNS_DIR / f"{run.key}.npz"
    if arrays is not None:  # the trace first: a row on disk has its trace beside it
        save_trace(trace, arrays)
    else:
        trace.unlink(missing_ok=True)  # an earlier invocation's: not this row's
    record: dict[str, Any] = jsonable(
        {"key": run.key, **run.params, **row, **extra}, keep_infinity=True
    )
    write_json(out / RUNS_DIR / f"{run.key}.json", record, indent=1, keep_infinity=True)
    return record


def inputs_of(spec: SweepSpec, runs: Sequence[SweepRun]) -> dict[str, dict[str, Any]]:
    """Each run's :func:`~host.studies.sweep_runs.run_inputs`, by key (each file read once)."""
    seen: dict[str, dict[str, Any]] = {}
    out: dict[str, dict[str, Any]] = {}
    for run in runs:
        which = json.dumps([run.params.get(k) for k in ("host_config", "trajectory", "scenario")])
        if which not in seen:
            seen[which] = as_stored(run_inputs(run.params, spec.folder))
        out[run.key] = seen[which]
    return out


def finished_rows(
    out: Path, runs: Sequence[SweepRun], inputs: Mapping[str, Mapping[str, Any]] | None = None
) -> dict[str, dict[str, Any]]:
    """The stored row of every run of ``runs`` that finished (status other than ``error``)
    on the same user's files (``inputs`` by key, :func:`inputs_of`; None: built-ins only)."""
    done: dict[str, dict[str, Any]] = {}
    for run in runs:
        path = out / RUNS_DIR / f"{run.key}.json"
        try:
            row = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            continue  # missing (or unreadable): the run is run again
        if not isinstance(row, dict) or row.get("key") != run.key or row.get("status") == "error":
            continue
        if row.get("inputs", {}) == (inputs or {}).get(run.key, {}):
            done[run.key] = row
    return done


def plan(spec: SweepSpec, out: Path, check: bool = True) -> tuple[list[SweepRun], list[SweepRun]]:
    """All runs of the spec and those not finished yet in ``out``; the spec is checked first."""
    runs = expand(spec)
    done = finished_rows(out, runs, inputs_of(spec, runs))
    pending = [r for r in runs if r.key not in done]
    if check:
        check_runs(spec, pending or runs, world=bool(pending))
    return runs, pending


# --- the cluster ---------------------------------------------------------------------------


@contextlib.contextmanager
def dask_client(workers: int | None, scheduler: str | None) -> Iterator[Any]:
    """A distributed Client: on ``scheduler``, or on a fresh local cluster of processes."""
    from dask.distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout=20)
        except (OSError, TimeoutError, ValueError) as exc:
            raise CanarmError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
        try:
            yield client
        finally:
            client.close()
        return
    # The workers start with SIGINT ignored (inherited; Python then installs no handler of
    # its own), so a terminal's Ctrl-C reaches only this process, which then stops them in
    # order instead of each dying with a traceback.
    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main_thread else None
    try:
        cluster = LocalCluster(
            n_workers=workers or os.cpu_count() or 1,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",  # scheduler, workers and nannies listen on loopback only
            scheduler_port=0,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        )
    finally:
        if main_thread:
            signal.signal(signal.SIGINT, previous)
    try:
        client = Client(cluster)
        try:
            yield client
        finally:
            client.close()
    finally:
        cluster.close()


def _execute(
    out: Path,
    spec: SweepSpec,
    pending: Sequence[SweepRun],
    client: Any,
    on_row: Callable[[SweepRun, dict[str, Any]], None],
    keep_traces: bool = True,
) -> None:
    from dask.distributed import as_completed

    token = uuid.uuid4().hex[:8]
    by_key = {}
    futures = []
    hosts: dict[Path | None, HostConfig] = {}
    inputs = inputs_of(spec, pending)
    for run in pending:
        task = RunTask(
            run.key,
            run.params,
            world_toml(run.params, spec.folder),
            resolve_path(run.params["trajectory"], spec.folder, ".csv"),
            controller_spec(run.params, spec.folder),
            host_of(run.params, spec.folder, hosts) if "host_config" in run.params else None,
            keep_traces,
        )
        (out / "scenarios" / f"{run.key}.toml").write_text(task.scenario_text, encoding="utf-8")
        future = client.submit(execute_task, task, key=f"canarm-{run.key}-{token}", pure=False)
        by_key[future.key] = run
        futures.append(future)
    try:
        for future in as_completed(futures):
            run = by_key[future.key]
            try:
                row = future.result()
            except Exception as exc:  # a worker died or the task itself broke: an error row
                row = {"status": "error", "stop_reason": f"{type(exc).__name__}: {exc}"}
            on_row(run, _store(out, run, row, inputs[run.key]))
            future.release()
    finally:
        client.cancel([f for f in futures if not f.done()])


def columns(spec: SweepSpec, runs: Sequence[SweepRun]) -> list[str]:
    return [
        "key",
        "status",
        *varied_columns(spec, runs),
        *METRIC_COLUMNS,
        "worker_host",
        "stop_reason",
        "view",
    ]


def _write_parquet(path: Path, rows: Sequence[Mapping[str, Any]], cols: Sequence[str]) -> bool:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return False
    arrays = {}
    for col in cols:
        values = [row.get(col) for row in rows]
        try:
            arrays[col] = pa.array(values)
        except (pa.ArrowInvalid, pa.ArrowTypeError):  # mixed types: keep them as text
            arrays[col] = pa.array([None if v is None else json.dumps(v) for v in values])
    pq.write_table(pa.table(arrays), path)
    return True


def assemble(
    out: Path, spec: SweepSpec, runs: Sequence[SweepRun]
) -> tuple[list[dict[str, Any]], Path | None, list[Path]]:
    """sweep.csv (+ sweep.parquet) and the plots from the stored rows of ``runs``."""
    from host.studies.sweep_plots import plot_summary

    stored: list[dict[str, Any]] = []
    for run in runs:
        path = out / RUNS_DIR / f"{run.key}.json"
        try:
            stored.append(json.loads(path.read_text(encoding="utf-8")))
        except (OSError, ValueError):
            continue
    cols = columns(spec, runs)
    for r in stored:
        r["view"] = view_link(out, str(r.get("key")))  # None: the run kept no trace
    flat = [
        {k: (json.dumps(v) if isinstance(v, list) else v) for k, v in r.items()} for r in stored
    ]
    write_csv(out / "sweep.csv", flat, cols)
    parquet = out / "sweep.parquet"
    wrote = _write_parquet(parquet, stored, cols)
    plots = plot_summary(out / "plots", spec, stored)
    return stored, parquet if wrote else None, plots


def run_sweep(
    spec: SweepSpec,
    out: Path,
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Callable[[int, int, SweepRun, dict[str, Any]], None] | None = None,
    on_start: Callable[[int, int], None] | None = None,
    keep_traces: bool = True,
) -> SweepResult:
    """Run every run of ``spec`` not yet finished in ``out``, then assemble the results;
    each run's trace kept as ``runs/<key>.npz`` unless not ``keep_traces``.
    A KeyboardInterrupt stops it: what finished is kept and assembled, ``interrupted`` set."""
    started = time.monotonic()
    runs, pending = plan(spec, out)  # a bad spec stops here, before anything is written
    (out / RUNS_DIR).mkdir(parents=True, exist_ok=True)
    (out / "scenarios").mkdir(exist_ok=True)
    if on_start is not None:
        on_start(len(runs), len(runs) - len(pending))
    ran = errors = 0
    interrupted = False

    def on_row(run: SweepRun, row: dict[str, Any]) -> None:
        nonlocal ran, errors
        ran += 1
        errors += row.get("status") == "error"
        if progress is not None:
            progress(len(runs) - len(pending) + ran, len(runs), run, row)

    run_phase_s = 0.0
    if pending:
        try:
            with dask_client(workers, scheduler) as client:
                ready = time.monotonic()
                try:
                    _execute(out, spec, pending, client, on_row, keep_traces)
                finally:
                    run_phase_s = time.monotonic() - ready
        except KeyboardInterrupt:
            interrupted = True
    rows, parquet, plots = assemble(out, spec, runs)
    return SweepResult(
        runs=runs,
        rows=rows,
        skipped=len(runs) - len(pending),
        ran=ran,
        errors=errors,
        interrupted=interrupted,
        wall_s=time.monotonic() - started,
        run_phase_s=run_phase_s,
        csv_path=out / "sweep.csv",
        parquet_path=parquet,
        plots=plots,
    )
