"""``canarm replay``: a lockstep run's host frames replayed into a fresh emulator, whose
answers must equal the recorded ones bit for bit. The recording is the run's bus log or its
``run.mcap`` (the same frames)."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import click

from host.cli.options import EXIT_PARTIAL, CliError, prepare_out
from host.errors import CanarmError

__all__ = ["replay_cmd"]


@click.command("replay")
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
    """Replay a lockstep run's host frames into a fresh emulator; check it answers bit for bit.

    BUS_LOG is the run's bus log (bus.log, bus.asc, bus.blf) or its run.mcap."""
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
            raise CliError(
                f"no readable metrics.json beside {bus_log} ({why}): give --scenario and --seed"
            )
        meta = {}
    if meta.get("mode", "lockstep") != "lockstep":
        raise CliError(f"{bus_log} is from a {meta['mode']} run: only lockstep runs replay exactly")
    faults = meta.get("faults")
    if faults:
        given = (
            ",".join(f"{k}={v}" for k, v in faults.items()) if isinstance(faults, dict) else faults
        )
        raise CliError(
            f"{bus_log} is from a run with injected faults ({given}): its log holds the "
            "faults' retries and resent frames, and replay compares fault-free runs only"
        )
    world = scenario or meta.get("scenario") or "default"
    if world == "attached":
        raise CliError(
            f"{bus_log} is from a run on drives canarm did not start: give --scenario and --seed"
        )
    try:
        chosen_seed = seed if seed is not None else int(meta.get("seed") or 0)
    except (TypeError, ValueError):
        raise CliError(f"{meta_path}: seed {meta.get('seed')!r} is not an integer") from None
    target = out or bus_log.parent / "replay"  # not among the recorded run's own files
    try:
        prepare_out(target)
        result = replay(bus_log, world, chosen_seed, target)
    except CanarmError as exc:
        raise CliError(str(exc)) from None
    if result.identical:
        click.echo(
            f"canarm: replay identical: {result.resets} reset(s), {result.steps} steps, "
            f"{result.frames_compared} drive frames equal bit for bit"
        )
        return
    click.echo(f"canarm: replay diverged at {result.first_divergence}", err=True)
    sys.exit(EXIT_PARTIAL)
