"""The ``canarm sweep`` command's body: spec in, progress out, exit code back.

Kept apart from host/cli/main.py so that click's command there is only its options; Dask is
imported only when a sweep actually runs.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import click

from host.errors import CanarmError
from host.studies.sweep import SweepResult, plan, run_sweep
from host.studies.sweep_spec import SweepRun, load_spec

__all__ = ["sweep_command"]

EXIT_PARTIAL = 1
EXIT_INTERRUPTED = 130

Tick = Callable[[int, int, SweepRun, dict[str, Any]], None]


def _line(done: int, total: int, run: SweepRun, row: dict[str, Any]) -> None:
    click.echo(
        f"sweep: {done}/{total} {run.key} {row.get('status')} ({row.get('wall_time_s', 0):.1f} s)",
        err=True,
    )


@contextlib.contextmanager
def _progress(quiet: bool) -> Iterator[tuple[Tick | None, Callable[[int, int], None]]]:
    """A rich bar on a terminal, a line per finished run when piped, nothing when quiet."""
    if quiet:
        yield None, lambda total, done: None
        return
    if not sys.stderr.isatty():
        yield (
            _line,
            lambda total, done: click.echo(f"sweep: {total} runs, {done} already done", err=True),
        )
        return
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    with Progress(
        TextColumn("[bold]sweep"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        TextColumn("{task.description}"),
    ) as bar:
        task = bar.add_task("starting the cluster", total=None)

        def start(total: int, done: int) -> None:
            bar.update(task, total=total, completed=done, description=f"{done} already done")

        def tick(done: int, total: int, run: SweepRun, row: dict[str, Any]) -> None:
            bar.update(task, completed=done, description=f"{run.key}: {row.get('status')}")

        yield tick, start


def _prepare(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise CanarmError(f"cannot write to output directory {out}: {exc}") from None


def _check_writable(out: Path) -> None:
    """That a real run could write to ``out``, leaving no trace of the check: the folders it
    had to make are removed again."""
    made: list[Path] = []
    try:
        for folder in reversed([out, *out.parents]):
            if not folder.exists():
                folder.mkdir()
                made.append(folder)
        probe = out / ".canarm-write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise CanarmError(f"cannot write to output directory {out}: {exc}") from None
    finally:
        for folder in reversed(made):
            with contextlib.suppress(OSError):  # someone else's files in it meanwhile: keep
                folder.rmdir()


def sweep_command(
    spec: Path,
    out: Path,
    workers: int | None,
    scheduler: str | None,
    dry_run: bool,
    quiet: bool,
) -> int:
    if scheduler and workers:
        raise CanarmError("--workers sizes the local cluster: the one at --scheduler has its own")
    sweep = load_spec(spec)
    if dry_run:
        _check_writable(out)
        runs, pending = plan(sweep, out)
        click.echo(
            f"canarm: sweep '{sweep.name}': {len(runs)} runs, {len(runs) - len(pending)} "
            f"already done in {out}, {len(pending)} to run"
        )
        return 0
    _prepare(out)
    with _progress(quiet) as (tick, start):
        result = run_sweep(sweep, out, workers, scheduler, progress=tick, on_start=start)
    return _report(sweep.name, out, result)


def _report(name: str, out: Path, r: SweepResult) -> int:
    missing = len(r.runs) - len(r.rows)
    click.echo(
        f"canarm: sweep '{name}': {len(r.runs)} runs, {r.skipped} already done, {r.ran} run now "
        f"({r.errors} could not run) in {r.wall_s:.1f} s; results in {r.csv_path}"
        + (f", {r.parquet_path.name}" if r.parquet_path else "")
        + (f", {len(r.plots)} plots in {out / 'plots'}" if r.plots else "")
    )
    if r.interrupted:
        click.echo(
            f"canarm: sweep interrupted: {missing} runs missing; run the same command again "
            "to finish them",
            err=True,
        )
        return EXIT_INTERRUPTED
    return EXIT_PARTIAL if r.errors else 0
