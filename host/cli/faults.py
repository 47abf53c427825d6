"""``canarm faults``: the fault campaign run, reported, and its exit code.

The campaign (host.studies.campaign) is imported only when the command runs.
"""

from __future__ import annotations

import os
import platform
import sys
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from host.cli.options import CliError
from host.cli.progress import BatchLines
from host.cli.study_options import study_inputs, study_options
from host.errors import CanarmError
from host.run.rtsched import use_fifo

if TYPE_CHECKING:
    from host.studies.campaign import CampaignRun
    from host.studies.inputs import StudyInputs

__all__ = ["faults_cmd", "faults_command"]


@click.command("faults")
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("runs/faults"),
    show_default=True,
)
@click.option("--quick", is_flag=True, help="A few short runs (CI).")
@click.option(
    "--workers", type=click.IntRange(1, 64), default=None, help="Parallel runs (default: cores)."
)
@click.option(
    "--rt-priority",
    type=click.IntRange(1, 99),
    default=None,
    help="SCHED_FIFO priority for the real-time runs (run one at a time in any case).",
)
@click.option(
    "--controller",
    default="ctpd",
    show_default=True,
    help="The campaign's controller: a name (canarm controllers), or your own as PATH.py:NAME "
    "or MODULE:NAME.",
)
@click.option("--preset", default=None, help="Its gain preset (default: the controller's first).")
@study_options("the campaign's circle (the runs keep their durations)")
def faults_cmd(
    out: Path,
    quick: bool,
    workers: int | None,
    rt_priority: int | None,
    controller: str,
    preset: str | None,
    scenario: str | None,
    trajectory: str | None,
    interpolation: str | None,
    host_config: Path | None,
) -> None:
    """Run a fault campaign through the bench (one run per fault type and level); write
    faults.csv and report.md to OUT. Exit 1 if any run crashed."""
    inputs = study_inputs(scenario, trajectory, interpolation, host_config)
    try:
        code = faults_command(
            out, quick, workers, rt_priority, controller=(controller, preset), inputs=inputs
        )
    except CanarmError as exc:
        raise CliError(str(exc)) from None
    sys.exit(code)


def faults_command(
    out: Path,
    quick: bool,
    workers: int | None,
    rt_priority: int | None = None,
    *,
    runs: Sequence[CampaignRun] | None = None,
    run: Callable[[CampaignRun, Path, int | None], dict[str, Any]] | None = None,
    controller: tuple[str, str | None] | None = None,
    inputs: StudyInputs | None = None,
) -> int:
    """``canarm faults``: run (what ``out`` does not hold yet), report, and the exit code (0,
    1 if any run crashed, 130 if interrupted: faults.csv and report.md then hold the runs
    that finished). ``run`` executes one run (default: through the bench). ``controller``:
    (name, preset or None for its first) of every run (default: the campaign's, ctpd).
    ``inputs``: the user's world, trajectory and arm of every run (default: the runs' own,
    the paper's)."""
    from host.controllers import make_controller, resolve_controller
    from host.studies.campaign import STATUSES, campaign, execute, run_campaign, write_report
    from host.studies.campaign.runs import CONTROLLER
    from host.studies.compare import BatchInterrupted
    from host.studies.inputs import PAPER

    if inputs is not None:
        runs = [replace(r, inputs=inputs) for r in (runs if runs is not None else campaign(quick))]
    chosen_inputs = inputs or (runs[0].inputs if runs else PAPER)
    chosen = CONTROLLER
    if controller is not None:
        name, preset = controller
        preset = preset or resolve_controller(name).default_preset
        make_controller(name, preset, chosen_inputs.host.arm)  # one line now if it fails
        chosen = (name, preset)
        runs = [
            replace(r, controller=name, preset=preset)
            for r in (runs if runs is not None else campaign(quick))
        ]

    try:
        out.mkdir(parents=True, exist_ok=True)
        (out / ".canarm-write-test").write_text("")
        (out / ".canarm-write-test").unlink()
    except OSError as exc:
        raise CanarmError(f"cannot write to output directory {out}: {exc}") from None
    machine = f"{platform.machine()} ({os.cpu_count()} cores), Python {platform.python_version()}"
    lines = BatchLines("faults", out)
    try:
        if rt_priority is not None:
            use_fifo(rt_priority)  # fails here, in one line, if it cannot be had
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        rows = run_campaign(
            out,
            quick,
            workers,
            lines.line,
            runs,
            rt_priority,
            run=execute if run is None else run,
            on_start=lines.start,
        )
    except BatchInterrupted as exc:
        report = write_report(
            out,
            exc.rows,
            quick,
            machine,
            interrupted_of=exc.total,
            controller=chosen,
            inputs=chosen_inputs,
        )
        click.echo(
            f"canarm: fault campaign interrupted: {len(exc.rows)} of {exc.total} runs "
            f"finished, in {out / 'faults.csv'} and {report}; the same command again runs "
            "only the others",
            err=True,
        )
        return 130
    except KeyboardInterrupt:
        click.echo("canarm: fault campaign interrupted before any run", err=True)
        return 130
    report = write_report(out, rows, quick, machine, controller=chosen, inputs=chosen_inputs)
    crashed = [r["run_id"] for r in rows if r["status"] == "crashed"]
    counts = {s: sum(r["status"] == s for r in rows) for s in STATUSES}
    click.echo(
        f"canarm: {len(rows)} fault runs: "
        + ", ".join(f"{n} {s}" for s, n in counts.items() if n)
        + f"; report in {report}"
    )
    if crashed:
        click.echo(f"canarm: crashed: {', '.join(crashed)}", err=True)
        return 1
    return 0
