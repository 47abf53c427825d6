"""``canarm play``: one trajectory through the bench, recorded.

Interrupts are handled by the run's phase (host/cli/interrupts.py), so that a Ctrl-C or
SIGTERM ends the run safely and keeps its results; once everything is written and closed
the program leaves at once (``Finished``).
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import click
import numpy as np

from host.arm.trajectories import DEFAULT_TRAJECTORY, INTERPOLATIONS, file_duration_s
from host.cli.interrupts import InterruptShield
from host.cli.options import (
    EXIT_CHECK_FAILED,
    EXIT_INTERRUPTED,
    EXIT_PARTIAL,
    CliError,
    Finished,
    FloatRange,
    prepare_out,
    sigterm_interrupts,
)
from host.cli.progress import bar, on_terminal
from host.cli.summary import print_summary
from host.config import (
    HostConfig,
    check_hardware_config,
    check_joint_limits,
    load_host_config,
    uncommissioned_warning,
)
from host.controllers.overrides import parse_assignments
from host.drives.client import PEER_TIMEOUT_S
from host.errors import CanarmError
from host.live.view import LiveView, live_view
from host.run.loop import RunSettings
from host.run.output import write_metrics
from host.run.plan import plan_run
from host.run.results import load_result_modules, write_run_results
from host.run.rtsched import use_fifo
from host.run.script import load_script
from host.run.session import LOG_FORMATS, BusChoice, SessionResult, run_session
from host.run.verdicts import Check, evaluate, parse_checks, record_checks

__all__ = ["PlayOptions", "play_cmd"]


@click.command("play")
@click.argument("trajectory", default=DEFAULT_TRAJECTORY, metavar="[TRAJECTORY]")
@click.option(
    "--interpolation",
    type=click.Choice(INTERPOLATIONS),
    default=None,
    help="Join a CSV's waypoints by spline (C2 cubic; can overshoot), linear (straight, "
    "corners blended) or monotone (smooth, no overshoot). Default: the file's "
    "'# interpolation:' line, else spline. Built-in trajectories ignore it.",
)
@click.option(
    "--controller",
    default="ctpd",
    show_default=True,
    help="Controller: a name (canarm controllers), or your own as PATH.py:NAME or MODULE:NAME.",
)
@click.option("--preset", default=None, help="Gain preset (default: the controller's first).")
@click.option(
    "--scenario", default="default", show_default=True, help="Emulator scenario: name or TOML."
)
@click.option("--duration", type=FloatRange(0.01, 3600), help="s (default: a CSV's, else 10).")
@click.option("--rate", type=FloatRange(100, 2000), default=1000.0, show_default=True, help="Hz")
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
    type=FloatRange(0.1, 60),
    default=3.0,
    show_default=True,
    help="Approach duration with --hardware, s.",
)
@click.option(
    "--host-config", type=click.Path(dir_okay=False, path_type=Path), help="Host config TOML."
)
@click.option(
    "--model-error",
    type=FloatRange(0.0, 0.9),
    default=0.0,
    show_default=True,
    help="Scale the host model's masses and inertias by (1 - this).",
)
@click.option(
    "--initial-error",
    type=(FloatRange(), FloatRange()),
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
    "--set kv_per_s=20,10 (at2fsmc, smc, nns-smc); for your own NAME(model, **gains), a "
    "keyword argument.",
)
@click.option(
    "--feedback-timeout",
    type=FloatRange(0.01, 60),
    default=None,
    help="Real time: stop if the drives are silent this long, s (default 0.3). A lockstep "
    "step waits while the emulator lives: see --peer-timeout.",
)
@click.option(
    "--peer-timeout",
    type=FloatRange(0.2, 3600),
    default=None,
    help="Lockstep on an attached emulator: stop when it is silent this long, s (default "
    "1.5), its keep-alives included (an emulator canarm starts is waited for while its "
    "process lives).",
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
    type=FloatRange(0.001, 10.0),
    default=None,
    metavar="RAD",
    help="Stop safely once a measured joint angle is this far from the reference, rad "
    "(default: no limit; canarm faults uses 0.1).",
)
@click.option(
    "--feedback-hold",
    type=FloatRange(0.0, 10.0),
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
@click.option(
    "--check",
    "checks",
    multiple=True,
    metavar="'NAME OP NUMBER'",
    help="A verdict on a metrics.json figure, e.g. 'rms_cartesian_error_m<=0.001' "
    "(repeatable; OP: <= < >= > == !=; NAME[i], NAME.KEY): a failed one exits 3.",
)
@click.option(
    "--script",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Scripted events (TOML): commands and drive faults at stated times, expectations on "
    "the drives' state within a bound (docs/testing.md); a failed expectation exits 3.",
)
@click.option("--live", is_flag=True, help="Stream the run as it plays (docs/live-view.md).")
@click.option(
    "--live-port",
    type=click.IntRange(0, 65535),
    help="The live view's Foxglove WebSocket port (implies --live; default 8765; 0: any free).",
)
@click.option("--quiet", "-q", is_flag=True, help="No progress bar or table.")
def play_cmd(**options: Any) -> None:
    """Play TRAJECTORY (a built-in name or a CSV file) through the bench and record the run.

    By default a drive emulator is started on a fresh interface-local udp_multicast bus of
    its own; --attach uses whatever answers on the bus given by python-can's settings.
    """
    with sigterm_interrupts():
        try:
            code = _play(PlayOptions(**options))
        except CanarmError as exc:
            raise CliError(str(exc)) from None
    if code == EXIT_INTERRUPTED:
        # Interrupted before the run, or the writing of its results abandoned: a log's tail may
        # still sit in a file object, so the interpreter's own teardown ends this one.
        sys.exit(code)
    raise Finished(code)  # every result is written and closed, the emulator is gone


@dataclass(frozen=True, slots=True)
class PlayOptions:
    """``canarm play``'s options, as click parsed them (one field per option)."""

    trajectory: str
    interpolation: str | None
    controller: str
    preset: str | None
    scenario: str
    duration: float | None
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
    peer_timeout: float | None
    fault: str | None
    feedback_hold: float
    max_following_error: float | None
    log_format: str
    pace_bitrate: int | None
    rt_priority: int | None
    compiled_emulator: bool | None
    checks: tuple[str, ...]
    script: Path | None
    live: bool
    live_port: int | None
    quiet: bool


def _play(o: PlayOptions) -> int:
    checks = parse_checks(o.checks)  # a typo is bad input, before anything starts
    script = load_script(o.script) if o.script is not None else None
    if script is not None and script.faults and o.attach:
        raise CanarmError(
            "the script's faults are injected by the emulator canarm starts: drop --attach"
        )
    if o.hardware and not o.attach:
        raise CanarmError("--hardware talks to real drives: it needs --attach")
    if o.hardware and o.mode != "realtime":
        raise CanarmError("real drives run in real time: use --mode realtime with --hardware")
    if o.hardware and o.host_config is None:
        raise CanarmError(
            "--hardware needs --host-config: real drives' gear ratios, directions, zero "
            "offsets and torque limits are never assumed (docs/host-config.md)"
        )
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
    if o.peer_timeout is not None and o.mode != "lockstep":
        raise CanarmError(
            "--peer-timeout is for lockstep runs: in real time --feedback-timeout and the "
            "drives' watchdogs bound silence"
        )
    if o.feedback_timeout is not None and o.mode == "lockstep":
        raise CanarmError(
            "--feedback-timeout is for real-time runs: a lockstep step waits while the "
            "emulator lives (--peer-timeout bounds an attached emulator's silence)"
        )
    if not o.attach and (o.interface or o.channel or o.bitrate or o.port):
        raise CanarmError(
            "--interface/--channel/--bitrate/--port pick an existing bus: add --attach"
        )
    config = load_host_config(o.host_config)
    if o.hardware:
        check_hardware_config(config)  # every joint's torque limit finite
        if (line := uncommissioned_warning(config)) is not None:
            click.echo(f"canarm: warning: {line}", err=True)
    duration_s = _duration_s(o)
    settings = RunSettings(
        rate_hz=o.rate,
        duration_s=duration_s,
        mode=o.mode,
        feedback_timeout_s=o.feedback_timeout,
        peer_timeout_s=o.peer_timeout if o.peer_timeout is not None else PEER_TIMEOUT_S,
        feedback_hold_s=o.feedback_hold,
        max_following_error_rad=o.max_following_error,
        script=script,
    )
    if script is not None:
        script.check_nodes([j.node_id for j in config.joints], duration_s)
    plan = plan_run(
        config,
        settings,
        o.controller,
        o.preset,
        parse_assignments(o.gains),
        o.trajectory,
        o.model_error,
        elbow=1 if o.elbow == "up" else -1,
        interpolation=o.interpolation,
    )
    ctrl, preset, traj, ref = plan.controller, plan.preset, plan.trajectory, plan.ref
    check_joint_limits(config, ref.t, ref.q + np.asarray(o.initial_error))
    ends = traj.duration_s
    if ends is not None and ends < duration_s and not o.quiet:
        click.echo(
            f"canarm: note: {traj.name} ends at {ends:g} s; its last point is held for the rest "
            f"of the {duration_s:g} s run",
            err=True,
        )
    prepare_out(o.out)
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
        faults=",".join(filter(None, (o.fault, *(script.faults if script else ())))) or None,
        pace_bitrate=o.pace_bitrate,
        # Lockstep runs as fast as the emulator steps: compiled there; in real time, Python.
        compiled_emulator=(
            not o.attach
            and (o.compiled_emulator if o.compiled_emulator is not None else o.mode == "lockstep")
        ),
    )
    live = live_view(config, ctrl, o.live, o.live_port)  # before the run: a port in use is
    if live is not None:  # one line, and no run
        click.echo(live.line(), err=True)
    with InterruptShield() as shield, live or contextlib.nullcontext():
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
                    record_diagnostics=True,  # the controller's own signals, for run.mcap
                    log_format=o.log_format,
                    meanwhile=load_result_modules,
                    loop_ended=shield.closing,
                    observe=None if live is None else live.observer,
                )
        except KeyboardInterrupt:  # only the first interrupt raises, and only before the loop
            click.echo("canarm: interrupted before the run started; drives set to IDLE", err=True)
            return EXIT_INTERRUPTED
        shield.writing()
        try:
            return _write_results(o, result, plan.name, preset, traj.name, config, checks, live)
        except KeyboardInterrupt:
            click.echo("canarm: writing the results abandoned; they may be incomplete", err=True)
            return EXIT_INTERRUPTED


def _duration_s(o: PlayOptions) -> float:
    """--duration, else a CSV file's duration (its last waypoint's time), else 10 s."""
    ends = file_duration_s(o.trajectory) if o.duration is None else None
    if ends is not None and not 0.01 <= ends <= 3600.0:
        raise CanarmError(f"{o.trajectory} ends at t = {ends:g} s: give --duration (0.01-3600)")
    return o.duration or ends or 10.0


def _write_results(
    o: PlayOptions,
    result: SessionResult,
    controller: str,
    preset: str | None,
    trajectory: str,
    config: HostConfig,
    checks: list[Check],
    live: LiveView | None = None,
) -> int:
    metrics = write_run_results(
        result,
        o.out,
        config.arm,
        controller=controller,
        preset=preset,
        trajectory=trajectory,
        scenario=o.scenario if not o.attach else "attached",
        mode=o.mode,
        model_error=o.model_error,
        truth_source="encoder" if o.hardware else "simulation",
        seed=o.seed,
        emulator_started=not o.attach,
    )
    if live is not None:  # the results are written: the view has nothing more to show
        click.echo(live.stop_into(metrics), err=True)
    results = evaluate(checks, metrics)
    passed = record_checks(metrics, results)
    write_metrics(o.out / "metrics.json", metrics)  # again, with the verdicts
    if not o.quiet:
        print_summary(metrics, o.out, LOG_FORMATS[o.log_format])
    if metrics["degraded"]:  # quiet or not: CI logs are where a degraded run must show
        click.echo(f"canarm: warning: degraded run: {', '.join(metrics['degraded'])}", err=True)
    for r in results:
        if not r.passed:
            click.echo(f"canarm: check failed: {r.why}", err=True)
    for e in (metrics.get("script") or {}).get("expectations") or []:
        if not e["passed"]:
            click.echo(f"canarm: expectation failed: {e['message']}", err=True)
            passed = False
    if result.record.partial:  # a run that stopped early is exit 1, whatever its checks say
        click.echo(f"canarm: run stopped early ({metrics['stop_reason']}); results kept", err=True)
        return EXIT_PARTIAL
    return 0 if passed else EXIT_CHECK_FAILED


@contextlib.contextmanager
def _progress(total: int, quiet: bool) -> Iterator[Callable[[int], None] | None]:
    """A progress bar on a terminal; nothing when quiet or piped."""
    if quiet or not on_terminal():
        yield None
        return
    with bar(
        "playing", total, unit="cycles", remaining=True, description="run", transient=True
    ) as shown:
        every = max(1, total // 200)

        def tick(k: int) -> None:
            if k % every == 0:
                shown.update(completed=k)

        yield tick
