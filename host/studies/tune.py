"""``canarm tune``: multi-objective search over a controller's gains, every trial a set of
lockstep runs through the bench (the training cells), each run a task on Dask.

Optuna's NSGA-II (a genetic search: a whole generation is asked at once and evaluated in
parallel, then told) minimises two objectives aggregated over the cells, with constraints
(no run unstable, stopped or faulted; the drives' torque limit rarely reached). The study
lives in ``OUT/tune.journal`` and every finished run's row in ``OUT/runs/<key>.json``, so a
killed tune loses no finished run and a rerun finishes only what is missing. Repeatable: the
sampler is seeded afresh for each trial from (seed, generation, index in it), and results
are told in trial-number order once their batch is done, whichever worker finished first.
"""

from __future__ import annotations

import math
import platform
import tempfile
import time
import uuid
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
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
from host.studies.sweep import RunTask, dask_client, finished_rows, inputs_of
from host.studies.sweep_runs import (
    controller_spec,
    expand,
    gain_overrides,
    host_of,
    resolve_path,
    world_toml,
)
from host.studies.sweep_spec import SweepRun
from host.studies.tune_output import TuneOutputs, write_outputs
from host.studies.tune_spec import ControllerSpace, TuneSpec

__all__ = [
    "GENERATION_KEY",
    "JOURNAL",
    "TuneResult",
    "TrialOutcome",
    "evaluate",
    "run_cell",
    "run_tune",
    "study_name",
]

JOURNAL = "tune.journal"
GENERATION_KEY = "NSGAIISampler:generation"
"""The system attribute in which Optuna's NSGA-II keeps a trial's generation."""
NOT_OK = "runs_not_ok"
OVER_LIMIT = "torque_limited_share_over"


OnTrial = Callable[[str, int, Mapping[str, float], "TrialOutcome"], None]
"""Called as each trial is told: controller, trial number, its parameters, its outcome."""


def study_name(controller: str) -> str:
    return f"tune-{controller}"


# --- one run, in a worker ------------------------------------------------------------------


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


# --- the study -----------------------------------------------------------------------------


def _optuna() -> Any:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def _distributions(optuna: Any, space: ControllerSpace) -> dict[str, Any]:
    return {
        d.name: optuna.distributions.FloatDistribution(d.low, d.high, log=d.log) for d in space.dims
    }


def _seed(seed: int, generation: int, index: int) -> int:
    return int(np.random.SeedSequence([seed, generation, index]).generate_state(1)[0])


def _generation(complete: Sequence[Any], population: int) -> tuple[int, int]:
    """The generation the next trial joins and how many of its trials are complete (as
    NSGA-II counts: by the latest generation among the complete trials)."""
    gens = [t.system_attrs.get(GENERATION_KEY) for t in complete]
    gens = [g for g in gens if isinstance(g, int)]
    if not gens:
        return 0, 0
    gen = max(gens)
    done = gens.count(gen)
    return (gen + 1, 0) if done >= population else (gen, done)


def _open_study(optuna: Any, out: Path, controller: str, record: Mapping[str, Any]) -> Any:
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    storage = JournalStorage(JournalFileBackend(str(out / JOURNAL)))
    study = optuna.create_study(
        study_name=study_name(controller),
        storage=storage,
        directions=["minimize", "minimize"],
        load_if_exists=True,
    )
    held = study.user_attrs.get("canarm_tune")
    if held is None:
        study.set_user_attr("canarm_tune", dict(record))
    elif held != record:
        raise CanarmError(
            f"{out / JOURNAL} holds a tune of {controller} with another space, training set, "
            "objectives, seed or population: give another --out, or the same settings"
        )
    return study


def _recover(optuna: Any, study: Any) -> int:
    """Trials a kill left running: failed, and their parameters asked again in order."""
    left = [
        t for t in study.get_trials(deepcopy=False) if t.state == optuna.trial.TrialState.RUNNING
    ]
    for t in left:
        study._storage.set_trial_state_values(t._trial_id, optuna.trial.TrialState.FAIL)
        study.enqueue_trial(dict(t.params), user_attrs={"rerun_of": t.number})
    return len(left)


@dataclass(slots=True)
class _Batch:
    study: Any
    trials: list[Any]
    runs: list[list[SweepRun]]
    rows: dict[str, dict[str, Any]] = field(default_factory=dict)

    def finished(self, i: int) -> bool:
        return all(r.key in self.rows for r in self.runs[i])


def _store(
    out: Path, run: SweepRun, row: Mapping[str, Any], inputs: Mapping[str, Any]
) -> dict[str, Any]:
    extra = {"inputs": dict(inputs)} if inputs else {}
    record: dict[str, Any] = jsonable(
        {"key": run.key, **run.params, **row, **extra}, keep_infinity=True
    )
    write_json(out / RUNS_DIR / f"{run.key}.json", record, indent=1, keep_infinity=True)
    return record


@dataclass(slots=True)
class _Context:
    optuna: Any
    client: Any
    out: Path
    spec: TuneSpec
    population: int
    seed: int
    on_trial: OnTrial | None
    told: int = 0
    reused: int = 0


def _evaluate_batch(ctx: _Context, controller: str, batch: _Batch) -> None:
    """Run what the batch's trials still miss, then tell them in trial-number order; on an
    interrupt, tell the finished ones up to the first unfinished (the rest stay for the
    rerun, their finished runs kept in runs/) and raise."""
    from dask.distributed import as_completed

    spec, out = ctx.spec, ctx.out
    every = [r for runs in batch.runs for r in runs]
    cells = spec.cells(controller, {})
    inputs = inputs_of(cells, every)
    batch.rows.update(finished_rows(out, every, inputs))
    ctx.reused += len(batch.rows)
    token = uuid.uuid4().hex[:8]
    futures: dict[str, tuple[Any, SweepRun]] = {}
    hosts: dict[Path | None, HostConfig] = {}
    for run in every:
        if run.key in batch.rows or any(run.key == r.key for _, r in futures.values()):
            continue
        p = run.params
        task = RunTask(
            run.key,
            p,
            world_toml(p, spec.folder),
            resolve_path(p["trajectory"], spec.folder, ".csv"),
            controller_spec(p, spec.folder),
            host_of(p, spec.folder, hosts) if "host_config" in p else None,
            keep_trace=False,
        )
        future = ctx.client.submit(run_cell, task, key=f"canarm-tune-{run.key}-{token}", pure=False)
        futures[future.key] = (future, run)
    told = 0
    try:
        for future in as_completed([f for f, _ in futures.values()]):
            _, run = futures[future.key]
            try:
                row = future.result()
            except Exception as exc:  # a worker died or the task broke: the run is an error
                row = {"status": "error", "stop_reason": f"{type(exc).__name__}: {exc}"}
            batch.rows[run.key] = _store(out, run, row, inputs.get(run.key, {}))
            future.release()
    except KeyboardInterrupt:
        while told < len(batch.trials) and batch.finished(told):
            _tell(ctx, controller, batch, told)
            told += 1
        raise
    finally:
        ctx.client.cancel([f for f, _ in futures.values() if not f.done()])
    for i in range(told, len(batch.trials)):
        _tell(ctx, controller, batch, i)


def _tell(ctx: _Context, controller: str, batch: _Batch, i: int) -> None:
    trial = batch.trials[i]
    rows = [batch.rows[r.key] for r in batch.runs[i]]
    outcome = evaluate(rows, ctx.spec)
    for key, value in outcome.constraints.items():
        trial.set_constraint(key, value)
    for key, value in outcome.attrs.items():
        trial.set_user_attr(key, value)
    batch.study.tell(trial, list(outcome.values))
    ctx.told += 1
    if ctx.on_trial is not None:
        ctx.on_trial(controller, trial.number, trial.params, outcome)


def _tune_one(ctx: _Context, controller: str, trials: int, study: Any) -> None:
    """Tune ``controller`` until ``trials`` trials are complete."""
    optuna = ctx.optuna
    space = ctx.spec.spaces[controller]
    dists = _distributions(optuna, space)
    complete_state = (optuna.trial.TrialState.COMPLETE,)
    while True:
        complete = study.get_trials(deepcopy=False, states=complete_state)
        if len(complete) >= trials:
            return
        gen, in_gen = _generation(complete, ctx.population)
        size = min(ctx.population - in_gen, trials - len(complete))
        batch = _Batch(study, [], [])
        for i in range(size):
            study.sampler = optuna.samplers.NSGAIISampler(
                population_size=ctx.population, seed=_seed(ctx.seed, gen, in_gen + i)
            )
            trial = study.ask(dists)
            if GENERATION_KEY not in study._storage.get_trial_system_attrs(trial._trial_id):
                # a trial asked again (enqueued) skips NSGA-II's relative sampling, which
                # would have recorded its generation: without it, it would not count
                study._storage.set_trial_system_attr(trial._trial_id, GENERATION_KEY, gen)
            batch.trials.append(trial)
            batch.runs.append(expand(ctx.spec.cells(controller, space.gains(trial.params))))
        _evaluate_batch(ctx, controller, batch)


@dataclass(slots=True)
class TuneResult:
    controllers: list[str]
    complete: dict[str, int]
    """Complete trials per controller, in OUT (this invocation's and earlier ones')."""
    told: int
    """Trials finished by this invocation."""
    reused_runs: int
    rerun: int
    """Trials a killed invocation left unfinished, asked again with their parameters."""
    interrupted: bool
    wall_s: float
    run_phase_s: float
    outputs: TuneOutputs


def run_tune(
    spec: TuneSpec,
    out: Path,
    trials: int,
    *,
    population: int = 20,
    seed: int = 1,
    workers: int | None = None,
    scheduler: str | None = None,
    on_start: Callable[[str, int, int], None] | None = None,
    on_trial: OnTrial | None = None,
) -> TuneResult:
    """Tune each controller of ``spec`` to ``trials`` complete trials in ``out`` (resuming
    what is there), then write the outputs. A KeyboardInterrupt stops it cleanly: the
    finished trials told, outputs written from them, ``interrupted`` set."""
    if trials < 1:
        raise CanarmError("--trials must be at least 1")
    if population < 2:
        raise CanarmError("--population must be at least 2 (NSGA-II's crossover needs two)")
    started = time.monotonic()
    optuna = _optuna()
    warnings.filterwarnings("ignore", category=optuna.exceptions.ExperimentalWarning)
    (out / RUNS_DIR).mkdir(parents=True, exist_ok=True)
    studies = {}
    rerun = 0
    for c in spec.spaces:
        record = {**spec.as_record(c), "seed": seed, "population": population}
        studies[c] = _open_study(optuna, out, c, record)
        rerun += _recover(optuna, studies[c])
    interrupted = False
    run_phase_s = 0.0
    ctx: _Context | None = None
    pending = {
        c: s for c, s in studies.items()
        if len(s.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))) < trials
    }  # fmt: skip
    for c, s in studies.items():
        if on_start is not None:
            done = len(s.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)))
            on_start(c, trials, done)
    if pending:
        try:
            with dask_client(workers, scheduler) as client:
                ready = time.monotonic()
                ctx = _Context(optuna, client, out, spec, population, seed, on_trial)
                try:
                    for c, study in pending.items():
                        _tune_one(ctx, c, trials, study)
                finally:
                    run_phase_s = time.monotonic() - ready
        except KeyboardInterrupt:
            interrupted = True
    complete = {
        c: len(s.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)))
        for c, s in studies.items()
    }
    outputs = write_outputs(
        out, spec, {c: s.get_trials(deepcopy=False) for c, s in studies.items()}
    )
    return TuneResult(
        controllers=list(spec.spaces),
        complete=complete,
        told=ctx.told if ctx else 0,
        reused_runs=ctx.reused if ctx else 0,
        rerun=rerun,
        interrupted=interrupted,
        wall_s=time.monotonic() - started,
        run_phase_s=run_phase_s,
        outputs=outputs,
    )
