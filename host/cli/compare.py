"""``canarm compare``: every controller through the bench's matrix of cases, then the report.

The batch is resumable: runs an earlier invocation finished in OUT are not run again. The
matrix stays the paper's; --scenario, --trajectory and --host-config put it on the user's
world, path and arm.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Any

import click

from host.cli.options import EXIT_INTERRUPTED, EXIT_PARTIAL, CliError, prepare_out
from host.cli.progress import BatchLines, bar, on_terminal
from host.cli.study_options import study_inputs, study_options
from host.controllers import resolve_controller
from host.errors import CanarmError

__all__ = ["compare_cmd"]


@click.command("compare")
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("runs/compare"),
    show_default=True,
)
@click.option("--quick", is_flag=True, help="The headline cell only (every controller, tuned).")
@click.option(
    "--workers", type=click.IntRange(1, 64), default=None, help="Parallel runs (default: cores)."
)
@click.option(
    "--controller",
    "controllers",
    multiple=True,
    help="Only these controllers (repeatable): names (canarm controllers) or your own as "
    "PATH.py:NAME or MODULE:NAME, which run in the matrix beside the built-ins given.",
)
@study_options("the matrix's circle (a CSV: runs as long as the file, measured on its last 2 s)")
def compare_cmd(
    out: Path,
    quick: bool,
    workers: int | None,
    controllers: tuple[str, ...],
    scenario: str | None,
    trajectory: str | None,
    interpolation: str | None,
    host_config: Path | None,
) -> None:
    """Run every controller x preset x disturbance case x amplitude x model error through the
    bench, then write results.csv, closed_curve.csv, report.md and figures to OUT."""
    import platform

    from host.studies.compare import BatchInterrupted, matrix, run_compare
    from host.studies.report import write_report

    inputs = study_inputs(scenario, trajectory, interpolation, host_config)
    try:
        for name in controllers:
            resolve_controller(name)  # one line, before anything runs, if it cannot be had
    except CanarmError as exc:
        raise CliError(str(exc)) from None
    prepare_out(out)
    total = len(matrix(quick, controllers or None, inputs))
    failures = 0
    lines = BatchLines("compare", out)

    def count(row: dict[str, Any]) -> None:
        nonlocal failures
        failures += row["status"] == "error"

    def progress_line(done: int, total: int, row: dict[str, Any]) -> None:
        count(row)  # not a terminal (CI, a pipe): a line per run, as faults and sweep do
        lines.line(done, total, row)

    try:
        if on_terminal():
            with bar("compare", total, elapsed=True, described=True) as shown:

                def tick(done: int, total: int, row: dict[str, Any]) -> None:
                    count(row)
                    shown.update(completed=done, description=f"{row['run_id']}: {row['status']}")

                rows = run_compare(
                    out,
                    quick,
                    workers,
                    controllers or None,
                    tick,
                    on_start=lines.start,
                    inputs=inputs,
                )
        else:
            rows = run_compare(
                out,
                quick,
                workers,
                controllers or None,
                progress_line,
                on_start=lines.start,
                inputs=inputs,
            )
    except BatchInterrupted as exc:
        click.echo(
            f"canarm: compare interrupted: {len(exc.rows)} of {exc.total} runs finished, in "
            f"{out / 'results.csv'}; the same command again runs only the rest",
            err=True,
        )
        sys.exit(EXIT_INTERRUPTED)
    except KeyboardInterrupt:  # before the runs were handed out
        click.echo("canarm: compare interrupted before any run finished", err=True)
        sys.exit(EXIT_INTERRUPTED)
    machine = f"{platform.machine()} ({os.cpu_count()} cores), Python {platform.python_version()}"
    report = write_report(out, rows, inputs.host.arm, quick, machine, inputs)
    click.echo(f"canarm: {len(rows)} runs ({failures} could not start); report in {report}")
    if failures:
        sys.exit(EXIT_PARTIAL)
