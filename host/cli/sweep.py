"""``canarm sweep``: spec in, progress out, exit code back.

The sweep (host.studies.sweep, Dask) is imported only when a sweep actually runs.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from host.cli.options import CliError, sigterm_interrupts
from host.cli.progress import bar, line, on_terminal
from host.errors import CanarmError

if TYPE_CHECKING:
    from host.studies.sweep import SweepResult
    from host.studies.sweep_spec import SweepRun

__all__ = ["sweep_cmd", "sweep_command"]

EXIT_PARTIAL = 1
EXIT_INTERRUPTED = 130

Tick = Callable[[int, int, "SweepRun", dict[str, Any]], None]


@click.command("sweep")
@click.argument("spec", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("runs/sweep"),
    show_default=True,
)
@click.option(
    "--workers", type=click.IntRange(1, 256), default=None, help="Local workers (default: cores)."
)
@click.option("--scheduler", default=None, help="An existing Dask scheduler, tcp://HOST:PORT.")
@click.option(
    "--traces/--no-traces",
    default=True,
    show_default=True,
    help="Keep each run's trace (runs/<key>.npz, for `canarm view OUT`).",
)
@click.option("--dry-run", is_flag=True, help="Check the spec, count the runs; run nothing.")
@click.option("--quiet", "-q", is_flag=True, help="No progress output.")
def sweep_cmd(**options: Any) -> None:
    """Run the grid / Monte Carlo sweep SPEC (TOML, docs/sweeps.md) on Dask; write sweep.csv
    and plots to OUT. Runs already finished in OUT are skipped (resumable)."""
    import host.studies.sweep  # noqa: F401  (loaded before SIGTERM is taken over)

    with sigterm_interrupts():
        try:
            code = sweep_command(**options)
        except CanarmError as exc:
            raise CliError(str(exc)) from None
    sys.exit(code)


def _line(done: int, total: int, run: SweepRun, row: dict[str, Any]) -> None:
    line(f"sweep: {done}/{total} {run.key} {row.get('status')} ({row.get('wall_time_s', 0):.1f} s)")


@contextlib.contextmanager
def _progress(quiet: bool) -> Iterator[tuple[Tick | None, Callable[[int, int], None]]]:
    """A bar on a terminal, a line per finished run when piped, nothing when quiet."""
    if quiet:
        yield None, lambda total, done: None
        return
    if not on_terminal():
        yield _line, lambda total, done: line(f"sweep: {total} runs, {done} already done")
        return
    with bar(
        "sweep",
        None,
        elapsed=True,
        remaining=True,
        described=True,
        description="starting the cluster",
    ) as shown:

        def start(total: int, done: int) -> None:
            shown.update(total=total, completed=done, description=f"{done} already done")

        def tick(done: int, total: int, run: SweepRun, row: dict[str, Any]) -> None:
            shown.update(completed=done, description=f"{run.key}: {row.get('status')}")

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
    traces: bool = True,
) -> int:
    """Check, plan or run the sweep ``spec`` into ``out``; the exit code (0, 1 if any run
    could not run, 130 if interrupted)."""
    from host.studies.sweep import plan, run_sweep
    from host.studies.sweep_spec import load_spec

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
        result = run_sweep(
            sweep, out, workers, scheduler, progress=tick, on_start=start, keep_traces=traces
        )
    return _report(sweep.name, out, result)


def _report(name: str, out: Path, r: SweepResult) -> int:
    missing = len(r.runs) - len(r.rows)
    click.echo(
        f"canarm: sweep '{name}': {len(r.runs)} runs, {r.skipped} already done, {r.ran} run now "
        f"({r.errors} could not run) in {r.wall_s:.1f} s; results in {r.csv_path}"
        + (f", {r.parquet_path.name}" if r.parquet_path else "")
        + (f", {len(r.plots)} plots in {out / 'plots'}" if r.plots else "")
    )
    if any(row.get("view") for row in r.rows):
        click.echo(f"canarm: each run's view (sweep.csv's view column): canarm view {out}")
    if r.interrupted:
        click.echo(
            f"canarm: sweep interrupted: {missing} runs missing; run the same command again "
            "to finish them",
            err=True,
        )
        return EXIT_INTERRUPTED
    return EXIT_PARTIAL if r.errors else 0
