"""The runs of ``canarm tune``'s trials: one run in a Dask worker (the sweep's row plus the
drives' torque-limited share), every run of a set through the cluster, each finished row kept
in ``OUT/runs/<key>.json``, and a trial's objectives and constraints from its rows.
"""

from __future__ import annotations

import math
import platform
import tempfile
import time
import uuid
from collections.abc import Callable, Mapping, MutableMapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from host.arm.trajectories.registry import reach_scale
from host.config import HostConfig
from host.errors import CanarmError
from host.run.loop import RunRecord, RunSettings
from host.run.output import jsonable, write_json
from host.run.rtsched import throughput_worker
from host.studies.runner import UNSTABLE_ERROR_M, record_metrics, run_through_bench
from host.studies.store import RUNS_DIR
from host.studies.sweep import RunTask, finished_rows, inputs_of
from host.studies.sweep_runs import (
    controller_spec,
    gain_overrides,
    host_of,
    resolve_path,
    world_toml,
)
from host.studies.sweep_spec import SweepRun, SweepSpec
from host.studies.tune_spec import TuneSpec

__all__ = [
    "NOT_OK",
    "OVER_LIMIT",
    "TrialOutcome",
    "evaluate",
    "run_all",
    "run_cell",
    "store_row",
]

NOT_OK = "runs_not_ok"
OVER_LIMIT = "torque_limited_share_over"


def _limited_share(rec: RunRecord) -> float | None:
    """The largest share of the run's cycles in which a drive limited the torque (the
    emulator's own count); None when the emulator gave no counts."""
    limits = (rec.emulator or {}).get("drive_limits")
    if not isinstance(limits, Mapping) or not rec.cycles:
        return None
    got = [c.get("torque_limited_cycles") for c in limits.values() if isinstance(c, Mapping)]
    counts = [float(c) for c in got if isinstance(c, int | float)]
    return max(counts) / rec.cycles if counts else None


def run_cell(task: RunTask) -> dict[str, Any]:
    """One run of a trial through the bench, in a Dask worker: the sweep's row
    (:func:`host.studies.sweep.execute_task`'s columns, no trace) plus
    ``torque_limited_share``, which needs the run's record; never raises for a failed run."""
    p = task.params
    host = task.host or HostConfig()
    started = time.monotonic()
    throughput_worker()
    with tempfile.TemporaryDirectory(prefix=f"canarm-tune-{task.key}-") as tmp:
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
    row["worker_host"] = platform.node()
    return row


# --- a trial from its runs' rows -----------------------------------------------------------


@dataclass(frozen=True, slots=True)
class TrialOutcome:
    """A trial's objectives (aggregated over its cells; inf where a cell has no value),
    constraints (feasible when all are <= 0) and what trials.csv shows of its cells."""

    values: tuple[float, float]
    constraints: Mapping[str, float]
    attrs: Mapping[str, Any]

    @property
    def feasible(self) -> bool:
        return all(v <= 0 for v in self.constraints.values())


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value) if math.isfinite(value) else None


def evaluate(rows: Sequence[Mapping[str, Any]], spec: TuneSpec) -> TrialOutcome:
    """The outcome of a trial whose runs gave ``rows`` (in cell order)."""
    attrs: dict[str, Any] = {}
    values = []
    for metric in spec.objectives:
        got = [_number(r.get(metric)) for r in rows]
        finite = [v for v in got if v is not None]
        complete = bool(rows) and len(finite) == len(got)
        mean = float(np.mean(finite)) if complete else math.inf
        worst = max(finite) if complete else math.inf
        attrs[f"mean_{metric}"] = mean
        attrs[f"worst_{metric}"] = worst
        values.append(mean if spec.aggregate == "mean" else worst)
    shares = [_number(r.get("torque_limited_share")) for r in rows]
    share = max((s for s in shares if s is not None), default=0.0)
    not_ok = sum(r.get("status") != "ok" for r in rows)
    statuses: dict[str, int] = {}
    for r in rows:
        statuses[str(r.get("status"))] = statuses.get(str(r.get("status")), 0) + 1
    attrs["torque_limited_share_max"] = share
    attrs["statuses"] = " ".join(f"{k}={n}" for k, n in sorted(statuses.items()))
    attrs["cells"] = [
        [
            r.get("status"),
            *(_number(r.get(m)) for m in spec.objectives),
            _number(r.get("torque_limited_share")),
        ]
        for r in rows
    ]
    constraints = {OVER_LIMIT: share - spec.max_torque_limited_share, NOT_OK: float(not_ok)}
    return TrialOutcome((values[0], values[1]), constraints, attrs)


def store_row(
    out: Path, run: SweepRun, row: Mapping[str, Any], inputs: Mapping[str, Any]
) -> dict[str, Any]:
    """Record a finished run's row as ``runs/<key>.json`` (the sweep's form: key, parameters,
    row, the user's files it read); returns the record as it reads back."""
    extra = {"inputs": dict(inputs)} if inputs else {}
    record: dict[str, Any] = jsonable(
        {"key": run.key, **run.params, **row, **extra}, keep_infinity=True
    )
    write_json(out / RUNS_DIR / f"{run.key}.json", record, indent=1, keep_infinity=True)
    return record


def run_all(
    client: Callable[[], Any], out: Path, cells: SweepSpec, runs: Sequence[SweepRun],
    rows: MutableMapping[str, dict[str, Any]],
) -> int:  # fmt: skip
    """Every run of ``runs`` not in ``rows`` (by key): taken from ``OUT/runs`` if it finished
    there, else run on the cluster ``client()`` gives (asked only then); ``rows`` filled as
    each finishes (an interrupt leaves what finished). ``cells``: the spec the runs come
    from (its folder). Returns the runs taken from ``OUT/runs``."""
    from dask.distributed import as_completed

    inputs = inputs_of(cells, runs)
    before = len(rows)
    rows.update(finished_rows(out, [r for r in runs if r.key not in rows], inputs))
    reused = len(rows) - before
    token = uuid.uuid4().hex[:8]
    futures: dict[str, tuple[Any, SweepRun]] = {}
    hosts: dict[Path | None, HostConfig] = {}
    submitted: set[str] = set()
    folder = cells.folder
    for run in runs:
        if run.key in rows or run.key in submitted:
            continue  # finished before, or the same run of another trial (the same gains)
        submitted.add(run.key)
        p = run.params
        task = RunTask(
            run.key,
            p,
            world_toml(p, folder),
            resolve_path(p["trajectory"], folder, ".csv"),
            controller_spec(p, folder),
            host_of(p, folder, hosts) if "host_config" in p else None,
            keep_trace=False,
        )
        future = client().submit(run_cell, task, key=f"canarm-tune-{run.key}-{token}", pure=False)
        futures[future.key] = (future, run)
    try:
        for future in as_completed([f for f, _ in futures.values()]):
            _, run = futures[future.key]
            try:
                row = future.result()
            except Exception as exc:  # a worker died or the task broke: the run is an error
                row = {"status": "error", "stop_reason": f"{type(exc).__name__}: {exc}"}
            rows[run.key] = store_row(out, run, row, inputs.get(run.key, {}))
            future.release()
    finally:
        if futures:
            client().cancel([f for f, _ in futures.values() if not f.done()])
    return reused
