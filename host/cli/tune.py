"""``canarm tune``: controllers in, a multi-objective search through the bench, fronts out.

The tune (host.studies.tune: Optuna, Dask) is imported only when a tune actually runs, so
``canarm --help`` loads neither.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from host.cli.options import CliError, sigterm_interrupts
from host.cli.progress import bar, line, on_terminal
from host.errors import CanarmError

if TYPE_CHECKING:
    from host.studies.tune import OnTrial, TuneResult
    from host.studies.tune_runs import TrialOutcome

__all__ = ["tune_cmd", "tune_command"]

EXIT_INTERRUPTED = 130


@click.command("tune")
@click.argument("controllers", nargs=-1, required=True)
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("runs/tune"),
    show_default=True,
)
@click.option(
    "--trials",
    type=click.IntRange(1, 100_000),
    default=100,
    show_default=True,
    help="Complete trials wanted per controller (those already in OUT count).",
)
@click.option(
    "--population",
    type=click.IntRange(2, 10_000),
    default=20,
    show_default=True,
    help="NSGA-II's generation size: the trials asked, run and told together.",
)
@click.option("--seed", type=click.IntRange(0, 2**32 - 1), default=1, show_default=True)
@click.option(
    "--spec",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="Tune spec TOML: search ranges, training cells, objectives (docs/tune.md).",
)
@click.option("--quick", is_flag=True, help="One training cell of 3 s instead of the 12 of 10 s.")
@click.option(
    "--workers", type=click.IntRange(1, 256), default=None, help="Local workers (default: cores)."
)
@click.option("--scheduler", default=None, help="An existing Dask scheduler, tcp://HOST:PORT.")
@click.option("--quiet", "-q", is_flag=True, help="No progress output.")
def tune_cmd(**options: Any) -> None:
    """Search CONTROLLERS' gains (at2fsmc, smc, smc-sat, nns-smc, fpid, ctpd, or any with a
    --spec space) for the front of RMS Cartesian error against torque variation, each trial
    a set of lockstep runs on Dask; write trials.csv, pareto.csv, front.png, chosen.toml and
    holdout.csv (the chosen point on held-out cells) to OUT. Resumable: a rerun into OUT
    finishes only the trials missing."""
    import host.studies.tune  # noqa: F401  (loaded before SIGTERM is taken over)

    with sigterm_interrupts():
        try:
            code = tune_command(**options)
        except CanarmError as exc:
            raise CliError(str(exc)) from None
    sys.exit(code)


def _summary(objectives: tuple[str, str], outcome: TrialOutcome, short: bool = False) -> str:
    a, b = outcome.values
    first = f"{a * 1e3:.3f} mm" if objectives[0].endswith("_m") else f"{a:.4g}"
    if short:  # a bar's description
        return f"{first}, {b:.4g}" + ("" if outcome.feasible else " (x)")
    return f"{objectives[0]} {first}, {objectives[1]} {b:.4g}" + (
        "" if outcome.feasible else " (infeasible)"
    )


@contextlib.contextmanager
def _progress(
    quiet: bool, total: int, objectives: tuple[str, str]
) -> Iterator[tuple[Any, OnTrial | None]]:
    """A bar on a terminal, a line per trial when piped, nothing when quiet."""
    if quiet:
        yield None, None
        return
    counts: dict[str, int] = {}

    if not on_terminal():

        def start_line(controller: str, wanted: int, done: int) -> None:
            counts[controller] = done
            line(f"tune: {controller}: {wanted} trials wanted, {done} already done")

        def tick_line(
            controller: str, number: int, params: Mapping[str, float], outcome: TrialOutcome
        ) -> None:
            counts[controller] += 1
            line(
                f"tune: {controller} {counts[controller]}/{total} trial {number}: "
                + _summary(objectives, outcome)
            )

        yield start_line, tick_line
        return
    with bar(
        "tune", None, elapsed=True, remaining=True, described=True, description="starting"
    ) as shown:

        def start(controller: str, wanted: int, done: int) -> None:
            counts[controller] = done
            shown.update(total=wanted, completed=done, description=f"{controller}")

        def tick(
            controller: str, number: int, params: Mapping[str, float], outcome: TrialOutcome
        ) -> None:
            counts[controller] += 1
            shown.update(
                total=total,
                completed=counts[controller],
                description=f"{controller} #{number}: " + _summary(objectives, outcome, True),
            )

        yield start, tick


def tune_command(
    controllers: tuple[str, ...],
    out: Path,
    trials: int,
    population: int,
    seed: int,
    spec: Path | None,
    quick: bool,
    workers: int | None,
    scheduler: str | None,
    quiet: bool,
) -> int:
    """Run the tune; the exit code (0, 130 if interrupted)."""
    from host.studies.tune import run_tune
    from host.studies.tune_spec import default_spec, load_tune_spec

    if scheduler and workers:
        raise CanarmError("--workers sizes the local cluster: the one at --scheduler has its own")
    tune = load_tune_spec(spec, controllers, quick) if spec else default_spec(controllers, quick)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CanarmError(f"cannot write to output directory {out}: {exc}") from None
    with _progress(quiet, trials, tune.objectives) as (start, tick):
        result = run_tune(
            tune,
            out,
            trials,
            population=population,
            seed=seed,
            workers=workers,
            scheduler=scheduler,
            on_start=start,
            on_trial=tick,
        )
    return _report(out, result)


def _report(out: Path, r: TuneResult) -> int:
    done = ", ".join(f"{c} {n}" for c, n in r.complete.items())
    click.echo(
        f"canarm: tune: complete trials: {done}; {r.told} finished now"
        + (f" ({r.rerun} asked again after an interruption)" if r.rerun else "")
        + f" in {r.wall_s:.1f} s"
        + (f" ({r.run_phase_s:.1f} s once the cluster was up)" if r.run_phase_s else "")
        + f"; {r.outputs.trials_csv}, {r.outputs.pareto_csv.name}"
        + (f", {r.outputs.front_png.name}" if r.outputs.front_png else "")
        + (f", {r.outputs.holdout_csv.name}" if r.outputs.holdout_csv else "")
    )
    for c, path in r.outputs.chosen.items():
        click.echo(
            f"canarm: tune: {c}: chosen point in {path}"
            if path
            else f"canarm: tune: {c}: no feasible trial yet: no chosen point"
        )
    if r.interrupted:
        click.echo(
            "canarm: tune interrupted: run the same command again to finish the trials missing",
            err=True,
        )
        return EXIT_INTERRUPTED
    return 0
