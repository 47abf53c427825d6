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

import contextlib
import time
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from host.errors import CanarmError
from host.studies.store import RUNS_DIR
from host.studies.sweep import dask_client
from host.studies.sweep_runs import expand
from host.studies.sweep_spec import SweepRun
from host.studies.tune_output import TuneOutputs, chosen_rows, write_outputs
from host.studies.tune_runs import TrialOutcome, evaluate, run_all
from host.studies.tune_spec import ControllerSpace, TuneSpec

__all__ = [
    "GENERATION_KEY",
    "JOURNAL",
    "OnTrial",
    "TuneResult",
    "run_tune",
    "study_name",
]

JOURNAL = "tune.journal"
GENERATION_KEY = "NSGAIISampler:generation"
"""The system attribute in which Optuna's NSGA-II keeps a trial's generation."""

OnTrial = Callable[[str, int, Mapping[str, float], TrialOutcome], None]
"""Called as each trial is told: controller, trial number, its parameters, its outcome."""


def study_name(controller: str) -> str:
    return f"tune-{controller}"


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


@dataclass(slots=True)
class _Context:
    optuna: Any
    client: Callable[[], Any]
    """The cluster's client, started when first asked for."""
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
    every = [r for runs in batch.runs for r in runs]
    try:
        ctx.reused += run_all(
            ctx.client, ctx.out, ctx.spec.cells(controller, {}), every, batch.rows
        )
    except KeyboardInterrupt:
        told = 0
        while told < len(batch.trials) and batch.finished(told):
            _tell(ctx, controller, batch, told)
            told += 1
        raise
    for i in range(len(batch.trials)):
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


class _Cluster:
    """The Dask client, started on first use only (a tune with nothing left to run starts
    no cluster)."""

    def __init__(self, workers: int | None, scheduler: str | None) -> None:
        self._stack = contextlib.ExitStack()
        self._workers, self._scheduler = workers, scheduler
        self._client: Any = None
        self.ready: float | None = None
        """When the cluster was up (None: never started)."""

    def client(self) -> Any:
        if self._client is None:
            self._client = self._stack.enter_context(dask_client(self._workers, self._scheduler))
            self.ready = time.monotonic()
        return self._client

    def close(self) -> None:
        self._stack.close()


def _holdout(ctx: _Context, trials: Mapping[str, Sequence[Any]]) -> dict[str, dict[str, Any]]:
    """Each controller's chosen point run on the held-out cells: its values, feasibility,
    statuses and cells (what holdout.csv shows)."""
    held = {}
    for c, row in chosen_rows(ctx.spec, trials).items():
        if row is None:
            continue
        space = ctx.spec.spaces[c]
        gains = space.gains({d.name: row[d.name] for d in space.dims})
        cells = ctx.spec.cells(c, gains, holdout=True)
        runs = expand(cells)
        rows: dict[str, dict[str, Any]] = {}
        run_all(ctx.client, ctx.out, cells, runs, rows)
        outcome = evaluate([rows[r.key] for r in runs], ctx.spec)
        held[c] = {
            "values": outcome.values,
            "feasible": outcome.feasible,
            "statuses": outcome.attrs["statuses"],
            "cells": outcome.attrs["cells"],
        }
    return held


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
    pending = {
        c: s for c, s in studies.items()
        if len(s.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,))) < trials
    }  # fmt: skip
    for c, s in studies.items():
        if on_start is not None:
            done = len(s.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)))
            on_start(c, trials, done)
    held: dict[str, dict[str, Any]] = {}
    cluster = _Cluster(workers, scheduler)
    ctx = _Context(optuna, cluster.client, out, spec, population, seed, on_trial)
    ended = time.monotonic()
    try:
        try:
            for c, study in pending.items():
                _tune_one(ctx, c, trials, study)
            held = _holdout(ctx, {c: s.get_trials(deepcopy=False) for c, s in studies.items()})
        finally:
            ended = time.monotonic()
            cluster.close()
    except KeyboardInterrupt:
        interrupted = True
    run_phase_s = ended - cluster.ready if cluster.ready is not None else 0.0
    complete = {
        c: len(s.get_trials(deepcopy=False, states=(optuna.trial.TrialState.COMPLETE,)))
        for c, s in studies.items()
    }
    outputs = write_outputs(
        out, spec, {c: s.get_trials(deepcopy=False) for c, s in studies.items()}, held
    )
    return TuneResult(
        controllers=list(spec.spaces),
        complete=complete,
        told=ctx.told,
        reused_runs=ctx.reused,
        rerun=rerun,
        interrupted=interrupted,
        wall_s=time.monotonic() - started,
        run_phase_s=run_phase_s,
        outputs=outputs,
    )
