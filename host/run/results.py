"""A finished run's result files, written the one way every player writes them: the metrics
(``metrics.json``), the trace (``trace.csv``), optionally the tracking figure
(``tracking.png``) and, last, the run log (``run.mcap``, host.run.runlog). ``canarm play``
and the pytest plugin (host/testing) both write here, so a test's run directory holds what
``canarm play`` would have written for the same run.
"""

from __future__ import annotations

import contextlib
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from host.arm.model import ArmParams
from host.run.output import plot_tracking, write_metrics, write_trace
from host.run.runlog import RUN_MCAP, library_versions, write_run_mcap
from host.run.session import LOG_FORMATS, SessionResult
from host.run.summary import run_metrics

__all__ = ["load_result_modules", "write_run_results"]


def write_run_results(
    result: SessionResult,
    out: Path,
    arm: ArmParams,
    *,
    controller: str,
    preset: str | None,
    trajectory: str,
    scenario: str,
    mode: str,
    model_error: float,
    truth_source: str = "simulation",
    seed: int = 0,
    figure: bool = True,
    emulator_started: bool = False,
    mcap: bool = True,
    gains: Mapping[str, Any] | None = None,
    node_ids: Sequence[int] | None = None,
    bus_log: Path | None = None,
) -> dict[str, Any]:
    """Write ``trace.csv``, ``metrics.json``, (``figure``) ``tracking.png`` and (``mcap``)
    ``run.mcap`` of ``result`` into ``out``; returns the metrics (what ``metrics.json``
    holds, before JSON's NaN to null). ``arm`` is the host's true arm (the Cartesian errors
    are computed on it); ``emulator_started``: the session started the emulator
    (run_metrics). run.mcap is written last, from ``bus_log`` (default: the newest of
    bus.log / bus.asc / bus.blf in ``out``), with ``gains`` (default: ``RunRecord.gains``;
    for its metadata) and ``node_ids`` (default: the emulator's, else 0 and 1); metrics'
    ``run_mcap`` is its name, or why it was not written (said on stderr too)."""
    rec = result.record
    metrics = run_metrics(
        rec,
        arm,
        controller=controller,
        preset=preset,
        trajectory=trajectory,
        scenario=scenario,
        mode=mode,
        settings=result.settings,
        stats=result.stats,
        model_error=model_error,
        wall_total_s=result.wall_total_s,
        truth_source=truth_source,
        seed=seed,
        emulator_started=emulator_started,
    )
    if rec.script is not None:
        metrics["script"] = rec.script
    write_trace(out / "trace.csv", rec)
    write_metrics(out / "metrics.json", metrics)
    if figure:
        where = f"scenario '{metrics['scenario']}', {mode}"
        title = f"{controller} ({preset}) on '{trajectory}', {where}"
        plot_tracking(out / "tracking.png", rec, arm, title)
    if mcap:
        _write_mcap(result, out, arm, metrics, gains, node_ids, bus_log)
        write_metrics(out / "metrics.json", metrics)
    return metrics


def _write_mcap(
    result: SessionResult,
    out: Path,
    arm: ArmParams,
    metrics: dict[str, Any],
    gains: Mapping[str, Any] | None,
    node_ids: Sequence[int] | None,
    bus_log: Path | None,
) -> None:
    """run.mcap, or the one line saying why not (metrics' ``run_mcap``); never raises for
    a file that cannot be written."""
    rec = result.record
    emulator = rec.emulator or {}
    nodes = list(node_ids) if node_ids is not None else list(emulator.get("nodes") or (0, 1))
    log = bus_log if bus_log is not None else _newest_bus_log(out)
    run_keys = ("controller", "preset", "trajectory", "scenario", "mode", "seed", "model_error",
                "duration_s", "cycles", "partial", "stop_reason")  # fmt: skip
    metadata = {
        "run": {k: metrics.get(k) for k in run_keys},
        "gains": dict(gains if gains is not None else rec.gains),
        "arm": arm.as_record(),
        "versions": library_versions(),
        "metrics": {k: v for k, v in metrics.items() if not isinstance(v, dict)},
    }
    started = time.perf_counter()
    try:
        counts = write_run_mcap(
            out / RUN_MCAP,
            rec,
            bus_log=log,
            metadata=metadata,
            emulator_summary=rec.emulator,
            node_ids=nodes,
            controller=str(metrics["controller"]),
            period_s=result.settings.period_s,
        )
    except (OSError, ValueError) as exc:  # disk full, a bus log that does not read
        why = f"not written: {exc}"
    except Exception as exc:  # whatever else: said, and the other results kept
        why = f"not written: {type(exc).__name__}: {exc}"
    else:
        why = ""
    if why:
        with contextlib.suppress(OSError):  # an earlier run's file is not this run's
            (out / RUN_MCAP).unlink(missing_ok=True)
        metrics["run_mcap"] = why
        print(f"canarm: run.mcap {why}", file=sys.stderr, flush=True)
        return
    metrics["run_mcap"] = RUN_MCAP
    metrics["run_mcap_write_s"] = time.perf_counter() - started
    metrics["run_mcap_frames_not_decoded"] = counts["frames"] - counts["decoded"]


def _newest_bus_log(out: Path) -> Path | None:
    """The bus log this run wrote: the newest of the formats' files (an older run's log of
    another format may be beside it)."""
    found = []
    for name in LOG_FORMATS.values():
        try:
            found.append(((out / name).stat().st_mtime_ns, out / name))
        except OSError:
            continue
    return max(found)[1] if found else None


def load_result_modules(figure: bool = True) -> None:
    """Import what :func:`write_run_results` needs (scipy.signal for the metrics, matplotlib
    for the figure), e.g. as ``run_session``'s ``meanwhile`` while the emulator starts."""
    import scipy.signal  # noqa: F401

    if figure:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot  # noqa: F401
