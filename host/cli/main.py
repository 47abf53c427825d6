"""``canarm``: trajectory playback through the firmware-in-the-loop bench."""

from __future__ import annotations

import contextlib
import math
import os
import signal
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import click
import numpy as np

from host.arm.trajectories import DEFAULT_TRAJECTORY, describe
from host.cli.summary import print_summary
from host.config import HostConfig, check_joint_limits, load_host_config
from host.controllers import CONTROLLERS
from host.controllers.overrides import parse_assignments
from host.errors import CanarmError, DriveNotFound
from host.run.loop import RunSettings
from host.run.output import plot_tracking, write_metrics, write_trace
from host.run.plan import plan_run
from host.run.rtsched import use_fifo
from host.run.session import LOG_FORMATS, BusChoice, SessionResult, run_session
from host.run.summary import run_metrics

__all__ = ["main"]

EXIT_BAD_INPUT = 2
EXIT_PARTIAL = 1
EXIT_INTERRUPTED = 130


class _CliError(click.ClickException):
    exit_code = EXIT_BAD_INPUT

    def show(self, file: Any = None) -> None:
        click.echo(f"canarm: error: {self.message}", err=True)


class _FloatRange(click.FloatRange):
    """click's ``FloatRange``, without NaN: NaN compares false with every bound, so click lets
    it through any range (``--duration nan`` then failed deep inside a run)."""

    name = "float"

    def convert(self, value: Any, param: click.Parameter | None, ctx: click.Context | None) -> Any:
        number = super().convert(value, param, ctx)
        if math.isnan(number):
            self.fail(f"{value!r} is not a number", param, ctx)
        return number


class _OneLineErrors(click.Group):
    """Click's usage errors (a bad option value, a missing argument) as one line, exit 2.

    Click prints usage, a hint and the error on three lines; a bench's logs and CI output
    read better with the one line that names the problem, like every other canarm error.
    """

    def main(self, *args: Any, **kwargs: Any) -> Any:
        kwargs["standalone_mode"] = False
        try:
            return super().main(*args, **kwargs)
        except click.exceptions.Exit as exc:
            sys.exit(exc.exit_code)
        except click.Abort:
            click.echo("canarm: aborted", err=True)
            sys.exit(EXIT_PARTIAL)
        except click.ClickException as exc:
            # Plain ``canarm``: the help (click >= 8.2 raises NoArgsIsHelpError for it).
            if type(exc).__name__ == "NoArgsIsHelpError":
                click.echo(exc.format_message())
                sys.exit(EXIT_BAD_INPUT)
            click.echo(f"canarm: error: {exc.format_message()}", err=True)
            sys.exit(exc.exit_code if isinstance(exc, _CliError) else EXIT_BAD_INPUT)
        except CanarmError as exc:  # one a command did not turn into a _CliError itself
            click.echo(f"canarm: error: {exc}", err=True)
            sys.exit(EXIT_BAD_INPUT)


@click.group(cls=_OneLineErrors, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="canarm")
def main() -> None:
    """canarm: a drive firmware-in-the-loop bench over CAN for robot-arm controllers."""


class _Finished(SystemExit):
    """The end of a command that has written and closed everything it made (its files, its
    buses, its emulator): the program may leave at once (``entry``)."""


def entry() -> None:
    """The ``canarm`` program: ``main``; after a command that ends with ``_Finished`` (play),
    out without the interpreter's teardown of numpy, scipy, matplotlib and numba, ~0.2 s
    that nothing needs."""
    try:
        main()
    except _Finished as done:
        code = done.code if isinstance(done.code, int) else 0 if done.code is None else 1
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(OSError):  # a reader gone (canarm play | head)
                stream.flush()
        os._exit(code)


@main.command("trajectories")
def trajectories_cmd() -> None:
    """List the built-in trajectories."""
    click.echo(describe())


@main.command("controllers")
def controllers_cmd() -> None:
    """List the controllers and their gain presets."""
    from host.controllers import describe as describe_controllers

    click.echo(describe_controllers())


def _bus_options(f: Callable[..., Any]) -> Callable[..., Any]:
    for opt in reversed(
        [
            click.option("--interface", "-i", help="python-can interface (default: its config)."),
            click.option("--channel", "-c", help="python-can channel."),
            click.option("--bitrate", type=int, help="Bitrate, for interfaces that take one."),
            click.option("--port", type=click.IntRange(1, 65535), help="udp_multicast port."),
            click.option(
                "--nodes", default="0,1", show_default=True, help="Comma-separated node IDs."
            ),
        ]
    ):
        f = opt(f)
    return f


def _bus_name(bus: Any) -> str:
    """Which bus a one-off command listened on, for its error message."""
    udp = getattr(bus, "_multicast", None)  # python-can's udp_multicast bus (and ours)
    if udp is not None:
        return f"udp_multicast {udp.group} port {udp.port}"
    info = str(getattr(bus, "channel_info", "") or "")
    return info if info and info != "unknown" else f"the {type(bus).__name__}"


def _drive_command(action: str, **bus: Any) -> None:
    """Open the bus, act on each node, and show what the drives' heartbeats say."""
    from host.config import JointConfig
    from host.run.session import open_client

    given = str(bus.pop("nodes"))
    try:
        nodes = [int(n, 0) for n in given.split(",") if n.strip()]
    except ValueError:
        raise _CliError(f"--nodes {given!r}: expected node IDs like 0,1") from None
    try:
        joints = [JointConfig(n) for n in nodes]
    except CanarmError as exc:
        raise _CliError(f"--nodes: {exc}") from None
    try:
        with open_client(joints, **bus) as client:
            try:
                client.wait_present(3.0)
            except DriveNotFound as exc:
                raise DriveNotFound(f"{exc} on {_bus_name(client.bus)}") from None
            if action == "estop":
                client.estop_all()
            elif action == "clear-errors":
                client.clear_errors_all()
            client.refresh_heartbeats(0.3)
            for axis in client.axes:
                click.echo(axis.describe_state())
    except CanarmError as exc:
        raise _CliError(str(exc)) from None


@main.command("estop")
@_bus_options
def estop_cmd(**bus: Any) -> None:
    """Send Estop to the drives (they disarm and latch ESTOP_REQUESTED), then show them."""
    _drive_command("estop", **bus)


@main.command("clear-errors")
@_bus_options
def clear_errors_cmd(**bus: Any) -> None:
    """Send Clear_Errors to the drives, then show their state and error bits."""
    _drive_command("clear-errors", **bus)


@main.command("status")
@_bus_options
def status_cmd(**bus: Any) -> None:
    """Show each drive's state and error bits, from its heartbeat."""
    _drive_command("status", **bus)


@main.command("bench")
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("runs/bench"),
    show_default=True,
)
@click.option("--quick", is_flag=True, help="Shorter runs, fewer repetitions (CI).")
@click.option(
    "--duration",
    type=_FloatRange(0.5, 3600),
    default=None,
    help="Real-time run, s (60; 3 with --quick).",
)
@click.option(
    "--rt-priority",
    type=int,
    default=None,
    metavar="1-99",
    help="Measure under SCHED_FIFO at this priority (emulators inherit it; needs root or "
    "CAP_SYS_NICE).",
)
def bench_cmd(out: Path, quick: bool, duration: float | None, rt_priority: int | None) -> None:
    """Measure controller steps, the fuzzy core against pyit2fls, lockstep and real-time
    performance and bus load on this machine; write bench.json and print a table. Reports
    only: nothing here passes or fails on speed."""
    from host.studies.bench import format_table, run_bench

    _prepare_out(out)
    if rt_priority is not None:
        try:
            use_fifo(rt_priority)
        except CanarmError as exc:
            raise _CliError(str(exc)) from None
    result = run_bench(out, quick, duration, progress=lambda k: click.echo(f"bench: {k}", err=True))
    click.echo(format_table(result))


@main.command("replay")
@click.argument("bus_log", type=click.Path(exists=True, dir_okay=False, path_type=Path))
@click.option("--scenario", default=None, help="Default: the one in metrics.json beside the log.")
@click.option(
    "--seed", type=click.IntRange(0, 2**32 - 1), default=None, help="Default: as recorded."
)
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Where the replay's emulator log and truth go (default: replay/ beside the log).",
)
def replay_cmd(bus_log: Path, scenario: str | None, seed: int | None, out: Path | None) -> None:
    """Replay a lockstep run's host frames into a fresh emulator; check it answers bit for bit."""
    import json

    from host.studies.replay import replay

    meta_path = bus_log.parent / "metrics.json"
    meta: dict[str, Any] | None = None
    why = "there is none"
    try:
        loaded = json.loads(meta_path.read_text(encoding="utf-8"))
        meta = loaded if isinstance(loaded, dict) else None
        why = "it is not a JSON object"
    except FileNotFoundError:
        pass
    except (OSError, ValueError) as exc:
        why = f"it cannot be read: {exc}"
    if meta is None:
        if scenario is None or seed is None:
            raise _CliError(
                f"no readable metrics.json beside {bus_log} ({why}): give --scenario and --seed"
            )
        meta = {}
    if meta.get("mode", "lockstep") != "lockstep":
        raise _CliError(
            f"{bus_log} is from a {meta['mode']} run: only lockstep runs replay exactly"
        )
    faults = meta.get("faults")
    if faults:
        given = (
            ",".join(f"{k}={v}" for k, v in faults.items()) if isinstance(faults, dict) else faults
        )
        raise _CliError(
            f"{bus_log} is from a run with injected faults ({given}): its log holds the "
            "faults' retries and resent frames, and replay compares fault-free runs only"
        )
    world = scenario or meta.get("scenario") or "default"
    if world == "attached":
        raise _CliError(
            f"{bus_log} is from a run on drives canarm did not start: give --scenario and --seed"
        )
    try:
        chosen_seed = seed if seed is not None else int(meta.get("seed") or 0)
    except (TypeError, ValueError):
        raise _CliError(f"{meta_path}: seed {meta.get('seed')!r} is not an integer") from None
    target = out or bus_log.parent / "replay"  # not among the recorded run's own files
    try:
        _prepare_out(target)
        result = replay(bus_log, world, chosen_seed, target)
    except CanarmError as exc:
        raise _CliError(str(exc)) from None
    if result.identical:
        click.echo(
            f"canarm: replay identical: {result.resets} reset(s), {result.steps} steps, "
            f"{result.frames_compared} drive frames equal bit for bit"
        )
        return
    click.echo(f"canarm: replay diverged at {result.first_divergence}", err=True)
    sys.exit(EXIT_PARTIAL)


@main.command("compare")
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
    "--controller", "controllers", multiple=True, help="Only these controllers (repeatable)."
)
def compare_cmd(out: Path, quick: bool, workers: int | None, controllers: tuple[str, ...]) -> None:
    """Run every controller x preset x disturbance case x amplitude x model error through the
    bench, then write results.csv, closed_curve.csv, report.md and figures to OUT."""
    import platform

    from host.studies.compare import BatchInterrupted, RunLines, matrix, run_compare
    from host.studies.report import write_report

    unknown = [c for c in controllers if c not in CONTROLLERS]
    if unknown:
        raise _CliError(f"unknown controller {unknown[0]!r}; known: {', '.join(CONTROLLERS)}")
    _prepare_out(out)
    total = len(matrix(quick, controllers or None))
    failures = 0
    lines = RunLines("compare", out)

    def count(row: dict[str, Any]) -> None:
        nonlocal failures
        failures += row["status"] == "error"

    def progress_line(done: int, total: int, row: dict[str, Any]) -> None:
        count(row)  # not a terminal (CI, a pipe): a line per run, as faults and sweep do
        lines.line(done, total, row)

    try:
        if sys.stderr.isatty():
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
            )

            with Progress(
                TextColumn("[bold]compare"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeElapsedColumn(),
                TextColumn("{task.description}"),
            ) as bar:
                task = bar.add_task("", total=total)

                def tick(done: int, total: int, row: dict[str, Any]) -> None:
                    count(row)
                    bar.update(
                        task, completed=done, description=f"{row['run_id']}: {row['status']}"
                    )

                rows = run_compare(
                    out, quick, workers, controllers or None, tick, on_start=lines.start
                )
        else:
            rows = run_compare(
                out, quick, workers, controllers or None, progress_line, on_start=lines.start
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
    report = write_report(out, rows, load_host_config(None).arm, quick, machine)
    click.echo(f"canarm: {len(rows)} runs ({failures} could not start); report in {report}")
    if failures:
        sys.exit(EXIT_PARTIAL)


@main.command("faults")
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
def faults_cmd(out: Path, quick: bool, workers: int | None, rt_priority: int | None) -> None:
    """Run a fault campaign through the bench (one run per fault type and level); write
    faults.csv and report.md to OUT. Exit 1 if any run crashed."""
    from host.cli.faults import faults_command

    try:
        code = faults_command(out, quick, workers, rt_priority)
    except CanarmError as exc:
        raise _CliError(str(exc)) from None
    sys.exit(code)


@main.command("sweep")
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
@click.option("--dry-run", is_flag=True, help="Check the spec, count the runs; run nothing.")
@click.option("--quiet", "-q", is_flag=True, help="No progress output.")
def sweep_cmd(**options: Any) -> None:
    """Run the grid / Monte Carlo sweep SPEC (TOML, docs/sweeps.md) on Dask; write sweep.csv
    and plots to OUT. Runs already finished in OUT are skipped (resumable)."""
    from host.cli.sweep import sweep_command

    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        code = sweep_command(**options)
    except CanarmError as exc:
        raise _CliError(str(exc)) from None
    finally:
        signal.signal(signal.SIGTERM, previous)
    sys.exit(code)


@main.command("play")
@click.argument("trajectory", default=DEFAULT_TRAJECTORY, metavar="[TRAJECTORY]")
@click.option("--controller", default="ctpd", show_default=True, help="Controller name.")
@click.option("--preset", default=None, help="Gain preset (default: the controller's first).")
@click.option(
    "--scenario", default="default", show_default=True, help="Emulator scenario: name or TOML."
)
@click.option("--duration", type=_FloatRange(0.01, 3600), default=10.0, show_default=True, help="s")
@click.option("--rate", type=_FloatRange(100, 2000), default=1000.0, show_default=True, help="Hz")
@click.option(
    "--mode", type=click.Choice(["lockstep", "realtime"]), default="lockstep", show_default=True
)
@click.option(
    "--seed",
    type=click.IntRange(0, 2**32 - 1),
    default=0,
    show_default=True,
    help="Emulator seed (0: the scenario's).",
)
@click.option(
    "--out",
    type=click.Path(file_okay=False, path_type=Path),
    default=Path("runs/latest"),
    show_default=True,
)
@click.option("--interface", "-i", help="python-can interface (with --attach).")
@click.option("--channel", "-c", help="python-can channel (with --attach).")
@click.option("--bitrate", type=int, help="Bitrate, for interfaces that take one.")
@click.option("--port", type=click.IntRange(1, 65535), help="udp_multicast port (with --attach).")
@click.option("--attach", is_flag=True, help="Use drives already on the bus; start no emulator.")
@click.option(
    "--hardware",
    is_flag=True,
    help="Real drives: no simulation frames; start with an approach from where the arm is.",
)
@click.option(
    "--approach",
    type=_FloatRange(0.1, 60),
    default=3.0,
    show_default=True,
    help="Approach duration with --hardware, s.",
)
@click.option(
    "--host-config", type=click.Path(dir_okay=False, path_type=Path), help="Host config TOML."
)
@click.option(
    "--model-error",
    type=_FloatRange(0.0, 0.9),
    default=0.0,
    show_default=True,
    help="Scale the host model's masses and inertias by (1 - this).",
)
@click.option(
    "--initial-error",
    type=(_FloatRange(), _FloatRange()),
    default=(0.0, 0.0),
    show_default=True,
    help="Initial joint offset from the reference, rad (simulation only).",
)
@click.option(
    "--elbow",
    type=click.Choice(["up", "down"]),
    default="up",
    show_default=True,
    help="IK branch: up means q2 >= 0.",
)
@click.option(
    "--set",
    "gains",
    multiple=True,
    metavar="NAME=VALUE",
    help="Override a gain of the preset (repeatable), e.g. --set kd_per_s=40 (ctpd) or "
    "--set kv_per_s=20,10 (at2fsmc, smc, nns-smc).",
)
@click.option(
    "--feedback-timeout",
    type=_FloatRange(0.01, 60),
    default=None,
    help="Stop if the drives are silent this long, s (default 0.3 real time, 1 lockstep).",
)
@click.option(
    "--fault",
    default=None,
    metavar="NAME=RATE,...",
    help="Inject seeded faults at the emulator: drop, drop_in, duplicate, reorder, corrupt, "
    "short_dlc, delay_s, jitter_s, bus_off, babble, encoder faults, ... (docs/faults.md).",
)
@click.option(
    "--max-following-error",
    type=_FloatRange(0.001, 10.0),
    default=None,
    metavar="RAD",
    help="Stop safely once a measured joint angle is this far from the reference, rad "
    "(default: no limit; canarm faults uses 0.1).",
)
@click.option(
    "--feedback-hold",
    type=_FloatRange(0.0, 10.0),
    default=0.1,
    show_default=True,
    help="Real time: hold (extrapolate) missing feedback this long, s, then stop safely.",
)
@click.option(
    "--log-format",
    type=click.Choice(sorted(LOG_FORMATS)),
    default="log",
    show_default=True,
    help="Bus log format: candump log, Vector ASC or BLF (python-can's writers).",
)
@click.option(
    "--pace-bitrate",
    type=click.IntRange(10_000, 1_000_000),
    default=None,
    metavar="BIT/S",
    help="The emulator holds every frame for its wire time on a real bus of this bitrate.",
)
@click.option(
    "--rt-priority",
    type=int,
    default=None,
    metavar="1-99",
    help="Real time: run host and emulator under SCHED_FIFO at this priority (needs root or "
    "CAP_SYS_NICE).",
)
@click.option(
    "--compiled-emulator/--python-emulator",
    default=None,
    help="The emulator canarm starts runs physics+firmware in its compiled kernel "
    "(canarm-drive --compiled) or in Python: the same results, bit for bit. Default: "
    "compiled in lockstep (~20 % faster; its ~0.5 s load overlaps canarm's own start-up), "
    "Python in real time.",
)
@click.option("--quiet", "-q", is_flag=True, help="No progress bar or table.")
def play_cmd(**options: Any) -> None:
    """Play TRAJECTORY (a built-in name or a CSV file) through the bench and record the run.

    By default a drive emulator is started on a fresh interface-local udp_multicast bus of
    its own; --attach uses whatever answers on the bus given by python-can's settings.
    """
    previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        code = _play(PlayOptions(**options))
    except CanarmError as exc:
        raise _CliError(str(exc)) from None
    finally:
        signal.signal(signal.SIGTERM, previous)
    if code == EXIT_INTERRUPTED:
        # Interrupted before the run, or the writing of its results abandoned: a log's tail may
        # still sit in a file object, so the interpreter's own teardown ends this one.
        sys.exit(code)
    raise _Finished(code)  # every result is written and closed, the emulator is gone


def _terminate(signum: int, frame: object) -> None:
    raise KeyboardInterrupt  # a run stopped from outside ends like Ctrl-C: safely, results kept


@dataclass(frozen=True, slots=True)
class PlayOptions:
    trajectory: str
    controller: str
    preset: str | None
    scenario: str
    duration: float
    rate: float
    mode: str
    seed: int
    out: Path
    interface: str | None
    channel: str | None
    bitrate: int | None
    port: int | None
    attach: bool
    hardware: bool
    approach: float
    host_config: Path | None
    model_error: float
    initial_error: tuple[float, float]
    elbow: str
    gains: tuple[str, ...]
    feedback_timeout: float | None
    fault: str | None
    feedback_hold: float
    max_following_error: float | None
    log_format: str
    pace_bitrate: int | None
    rt_priority: int | None
    compiled_emulator: bool | None
    quiet: bool


def _prepare_out(out: Path) -> None:
    if out.exists() and not out.is_dir():
        raise CanarmError(
            f"cannot write to output directory {out}: it exists and is not a directory"
        )
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".canarm-write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise CanarmError(f"cannot write to output directory {out}: {exc}") from None


def _play(o: PlayOptions) -> int:
    if o.hardware and not o.attach:
        raise CanarmError("--hardware talks to real drives: it needs --attach")
    if o.hardware and o.mode != "realtime":
        raise CanarmError("real drives run in real time: use --mode realtime with --hardware")
    if o.fault and o.attach:
        raise CanarmError("--fault is injected by the emulator canarm starts: drop --attach")
    if o.pace_bitrate and o.attach:
        raise CanarmError(
            "--pace-bitrate paces the emulator canarm starts: drop --attach (or give "
            "canarm-drive --pace-bitrate)"
        )
    if o.compiled_emulator is not None and o.attach:
        flag = "--compiled-emulator" if o.compiled_emulator else "--python-emulator"
        raise CanarmError(
            f"{flag} is for the emulator canarm starts; an attached canarm-drive takes "
            "--compiled itself"
        )
    if o.rt_priority is not None and o.mode != "realtime":
        raise CanarmError("--rt-priority is for real-time runs: add --mode realtime")
    if not o.attach and (o.interface or o.channel or o.bitrate or o.port):
        raise CanarmError(
            "--interface/--channel/--bitrate/--port pick an existing bus: add --attach"
        )
    config = load_host_config(o.host_config)
    settings = RunSettings(
        rate_hz=o.rate,
        duration_s=o.duration,
        mode=o.mode,
        feedback_timeout_s=o.feedback_timeout,
        feedback_hold_s=o.feedback_hold,
        max_following_error_rad=o.max_following_error,
    )
    plan = plan_run(
        config,
        settings,
        o.controller,
        o.preset,
        parse_assignments(o.gains),
        o.trajectory,
        o.model_error,
        elbow=1 if o.elbow == "up" else -1,
    )
    ctrl, preset, traj, ref = plan.controller, plan.preset, plan.trajectory, plan.ref
    check_joint_limits(config, ref.t, ref.q + np.asarray(o.initial_error))
    ends = traj.duration_s
    if ends is not None and ends < o.duration and not o.quiet:
        click.echo(
            f"canarm: note: {traj.name} ends at {ends:g} s; its last point is held for the rest "
            f"of the {o.duration:g} s run",
            err=True,
        )
    _prepare_out(o.out)
    if o.rt_priority is not None:
        use_fifo(o.rt_priority)  # before the emulator starts: it inherits the policy
    bus_choice = BusChoice(
        attach=o.attach,
        interface=o.interface,
        channel=o.channel,
        bitrate=o.bitrate,
        port=o.port,
        scenario=o.scenario,
        seed=o.seed,
        hardware=o.hardware,
        approach_s=o.approach,
        faults=o.fault,
        pace_bitrate=o.pace_bitrate,
        # Lockstep runs as fast as the emulator steps: its compiled kernel is the default
        # there. In real time the emulator only has to keep up, which Python does.
        compiled_emulator=(
            not o.attach
            and (o.compiled_emulator if o.compiled_emulator is not None else o.mode == "lockstep")
        ),
    )
    with _InterruptShield() as shield:
        try:
            with _progress(len(ref.t), o.quiet) as tick:
                result = run_session(
                    ctrl,
                    ref,
                    settings,
                    config,
                    bus_choice,
                    o.out,
                    o.initial_error,
                    progress=tick,
                    log_format=o.log_format,
                    meanwhile=_load_result_modules,
                    loop_ended=shield.closing,
                )
        except KeyboardInterrupt:  # only the first interrupt raises, and only before the loop
            click.echo("canarm: interrupted before the run started; drives set to IDLE", err=True)
            return EXIT_INTERRUPTED
        shield.writing()
        try:
            return _write_results(o, result, ctrl.name, preset, traj.name, config)
        except KeyboardInterrupt:
            click.echo("canarm: writing the results abandoned; they may be incomplete", err=True)
            return EXIT_INTERRUPTED


class _InterruptShield:
    """SIGINT and SIGTERM while ``canarm play`` runs, in three phases.

    * Running (start-up and the control loop): the first interrupt raises
      KeyboardInterrupt, which ends the loop (the record is kept, marked partial) or the
      start-up, and moves to closing at once, so that no second one can escape the loop's
      own handling.
    * Closing (the drives made safe, the emulator and the bus closed; ``closing()``, which
      ``run_session`` calls as the loop ends): every interrupt is deferred and said to be.
      This part is bounded by its own timeouts, and abandoning it could leave armed drives.
    * Writing the results (``writing()``): deferred too; the third abandons the writing.
    """

    ABANDON_AT = 3

    def __init__(self) -> None:
        self.phase = "running"
        self.while_writing = 0
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> _InterruptShield:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()

    def closing(self) -> None:
        if self.phase == "running":
            self.phase = "closing"

    def writing(self) -> None:
        self.phase = "writing"

    def _handle(self, signum: int, frame: object) -> None:
        if self.phase == "running":
            self.phase = "closing"
            _say("canarm: interrupted; closing the run safely")
            raise KeyboardInterrupt
        if self.phase == "closing":
            _say("canarm: still closing the run safely (drives to IDLE, the emulator stopped)")
            return
        self.while_writing += 1
        left = self.ABANDON_AT - self.while_writing
        if left <= 0:
            raise KeyboardInterrupt
        _say(f"canarm: writing the run's results; interrupt {left} more time(s) to abandon them")


def _say(line: str) -> None:
    """One line to stderr from a signal handler: never an error of its own (a closed
    stream, or a write the handler interrupted)."""
    with contextlib.suppress(OSError, RuntimeError, ValueError):
        click.echo(line, err=True)


def _write_results(
    o: PlayOptions,
    result: SessionResult,
    controller: str,
    preset: str,
    trajectory: str,
    config: HostConfig,
) -> int:
    rec = result.record
    metrics = run_metrics(
        rec,
        config.arm,
        controller=controller,
        preset=preset,
        trajectory=trajectory,
        scenario=o.scenario if not o.attach else "attached",
        mode=o.mode,
        settings=result.settings,
        stats=result.stats,
        model_error=o.model_error,
        wall_total_s=result.wall_total_s,
        truth_source="encoder" if o.hardware else "simulation",
        seed=o.seed,
    )
    write_trace(o.out / "trace.csv", rec)
    write_metrics(o.out / "metrics.json", metrics)
    title = f"{controller} ({preset}) on '{trajectory}', scenario '{metrics['scenario']}', {o.mode}"
    plot_tracking(o.out / "tracking.png", rec, config.arm, title)
    if not o.quiet:
        print_summary(metrics, o.out, LOG_FORMATS[o.log_format])
    if rec.partial:
        click.echo(f"canarm: run stopped early ({rec.stop_reason}); results kept", err=True)
        return EXIT_PARTIAL
    return 0


def _load_result_modules() -> None:
    """Load what the results need (scipy.signal for the metrics, matplotlib for the figure,
    ~0.8 s together) while the emulator starts up, instead of after the run."""
    import matplotlib
    import scipy.signal  # noqa: F401

    matplotlib.use("Agg")
    import matplotlib.pyplot  # noqa: F401


@contextlib.contextmanager
def _progress(total: int, quiet: bool) -> Iterator[Callable[[int], None] | None]:
    """A rich progress bar on a terminal; nothing when quiet or piped."""
    if quiet or not sys.stderr.isatty():
        yield None
        return
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    with Progress(
        TextColumn("[bold]playing"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total} cycles"),
        TimeRemainingColumn(),
        transient=True,
    ) as bar:
        task = bar.add_task("run", total=total)
        every = max(1, total // 200)

        def tick(k: int) -> None:
            if k % every == 0:
                bar.update(task, completed=k)

        yield tick
