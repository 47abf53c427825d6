"""The runs of ``canarm tune``'s trials: every run of a set through the cluster (each the
sweep's task, :func:`host.studies.sweep.execute_task`, without its trace), each finished row
kept in ``OUT/runs/<key>.json``, and a trial's objectives and constraints from its rows.
"""

from __future__ import annotations

import math
import uuid
from collections.abc import Callable, Mapping, MutableMapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from host.config import HostConfig
from host.run.output import jsonable, write_json
from host.studies.store import RUNS_DIR
from host.studies.sweep import RunTask, execute_task, finished_rows, inputs_of
from host.studies.sweep_runs import (
    controller_spec,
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
    "store_row",
]

NOT_OK = "runs_not_ok"
OVER_LIMIT = "torque_limited_share_over"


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
        future = client().submit(
            execute_task, task, key=f"canarm-tune-{run.key}-{token}", pure=False
        )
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
