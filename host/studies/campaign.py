"""``canarm faults``: a fault campaign through the bench, one run per fault type and level.

Every run is a full bench session (``host.studies.compare.run_through_bench``: an emulator process
on a private udp_multicast bus of its own) whose scenario is ``default`` plus a ``[faults]``
table, written into ``OUT/scenarios/`` so any run can be repeated by hand with
``canarm play --scenario``. The host runs the campaign's supervision: the feedback hold
(``RunSettings.feedback_hold_s``) and a following-error limit of
:data:`FOLLOWING_ERROR_RAD`. A fault-free run in each time mode is the baseline.

What each run is called (``status``):

* ``survived``: the run completed and the arm's true Cartesian error stayed within
  :data:`SURVIVE_ERROR_M` all the way;
* ``safe-stopped``: the run stopped early because the host or a drive detected a fault
  (missing feedback, a drive error, the following error), and every axis was disarmed;
* ``degraded``: the run completed but the error left the bound, and nothing noticed: a
  finding, not a crash;
* ``crashed``: the session could not run, raised, the emulator died or left an axis
  armed, or the run stopped for a reason that is not a detection. Any crash fails the
  campaign (exit code 1).

Times are simulated seconds from the fault's onset: ``detect_s`` to the host's first
reaction (a cycle run on held feedback, or the stop), ``safe_s`` to the moment the last
axis was disarmed (from the emulator's own record). ``frames_lost`` are the frames the
emulator dropped or did not send (drop, drop_in, bus-off, feedback dropout).

Resumable, as ``canarm compare`` is (host/studies/compare.py): each finished run's row and what it
ran go to ``OUT/runs/<id>.json`` atomically the moment it ends, next to its trace (written
atomically too, its size and SHA-256 in the json). What it ran: its spec, its world (its
scenario file and the built-in ``default`` it starts from, as text), the controller's
resolved gains, the run settings (the campaign's supervision included), the host config
and the code (version, source digest, libraries). The same command again reuses a row only
if all of that is the same and the trace is the one recorded, and runs the rest, deleting
their old row and trace first. A ``crashed`` run is always run again: it could not run,
its worker broke, the emulator died or the run stopped for no detection (a crash fails the
campaign; as ``compare`` retries its ``error`` runs, a re-run must not report an old crash
as if it were the code's answer now). The baseline columns are computed afresh from the
traces each time. Interrupted (Ctrl-C), the campaign starts no further run and writes
faults.csv and report.md for the runs that finished, the report headed as interrupted
("interrupted: N of M runs"); a run the interrupt stopped half way has no row and runs
again next time.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dbc.transport.udp import no_spin_in_this_process_tree
from host.arm.model import ArmParams
from host.config import HostConfig
from host.errors import CanarmError
from host.run.loop import RunRecord, RunSettings
from host.run.metrics import cartesian_error_m
from host.run.rtsched import throughput_worker, use_fifo
from host.studies.compare import (
    RUNS_DIR,
    BatchInterrupted,
    code_identity,
    controller_config,
    resolved_scenario,
    resume,
    run_in_workers,
    run_through_bench,
    save_trace,
    store_row,
    stored_row,
    write_csv,
)

__all__ = [
    "CampaignRun",
    "FAULTS_COLUMNS",
    "FOLLOWING_ERROR_RAD",
    "SURVIVE_ERROR_M",
    "campaign",
    "classify",
    "execute",
    "run_campaign",
    "write_report",
]

SURVIVE_ERROR_M = 0.01
"""A run survives a fault if the true end effector stays within 10 mm of the reference
(0.5 % of the arm's 2 m reach; the fault-free ctpd run stays within ~1.2 mm)."""
FOLLOWING_ERROR_RAD = 0.1
"""The campaign host's following-error limit (measured joint angle against the reference),
as a drive's following-error window: 0.1 rad, ~100 times the fault-free run's error."""
CONTROLLER = ("ctpd", "default")
TRAJECTORY = "circle"

LOST_COUNTS = ("drop", "drop_in", "bus_off_frames", "feedback_dropout")
STATUSES = ("survived", "safe-stopped", "degraded", "crashed")

FAULTS_COLUMNS = (
    "fault",
    "level",
    "mode",
    "status",
    "onset_s",
    "detect_s",
    "safe_s",
    "rms_cartesian_error_mm",
    "max_cartesian_error_mm",
    "baseline_rms_mm",
    "baseline_max_mm",
    "rms_ratio",
    "frames_lost",
    "faults_injected",
    "held_cycles",
    "step_retries",
    "cycles",
    "stop_reason",
    "wall_time_s",
    "run_id",
    "fault_text",
)


@dataclass(frozen=True, slots=True)
class CampaignRun:
    """One run: a fault at one level (``faults`` in ``--fault`` syntax; empty: baseline)."""

    fault: str
    level: str
    faults: str
    mode: str = "lockstep"
    duration_s: float = 4.0
    onset_s: float = 0.0

    @property
    def run_id(self) -> str:
        level = re.sub(r"[^A-Za-z0-9.]+", "", self.level.replace("/", "per").replace("±", "pm"))
        return f"{self.mode}-{self.fault}-{level}"


def campaign(quick: bool = False) -> list[CampaignRun]:
    """The runs: every fault type at its levels, in lockstep and (the timing and bus faults)
    in real time; ``quick``: one or two levels each, short, lockstep only."""
    d = 1.0 if quick else 4.0
    t0 = 0.3 if quick else 1.0
    rt = 1.0 if quick else 3.0

    def run(fault: str, level: str, text: str, onset: float = 0.0, mode: str = "lockstep"):
        return CampaignRun(fault, level, text, mode, rt if mode == "realtime" else d, onset)

    if quick:
        return [
            run("none", "baseline", ""),
            run("drop", "0.05", "drop=0.05"),
            run("delay", "5 ms", "delay_s=0.005"),
            run("bus_off", "20 ms", f"bus_off={t0}:0.02", t0),
            run("bus_off", "300 ms", f"bus_off={t0}:0.3", t0),
            run("babble", "2 kHz", f"babble_hz=2000,babble_start_s={t0},babble_duration_s=0.5", t0),
            run("stuck_encoder", "node 1", f"stuck_encoder={t0}@1", t0),
            run("encoder_dropout", "node 0", f"encoder_dropout={t0}@0", t0),
            run("feedback_dropout", "node 0", f"feedback_dropout={t0}@0", t0),
            run("torque_limit", "100 N·m node 0", f"torque_limit={t0}:100@0", t0),
            run("payload", "1 kg", f"payload={t0}:1", t0),
        ]  # lockstep only: what a real-time run tracks depends on the machine's load
    runs = [run("none", "baseline", "")]
    for name, levels in (
        ("drop", ("0.01", "0.05")),
        ("drop_in", ("0.05",)),
        ("duplicate", ("0.05",)),
        ("reorder", ("0.05",)),
        ("corrupt", ("0.001", "0.01")),
        ("short_dlc", ("0.05",)),
    ):
        runs += [run(name, lv, f"{name}={lv}") for lv in levels]
    runs += [
        run("delay", "2 ms", "delay_s=0.002"),
        run("delay", "10 ms", "delay_s=0.01"),
        run("delay", "5 ± 4 ms", "delay_s=0.005,jitter_s=0.004"),
        run("bus_off", "20 ms", f"bus_off={t0}:0.02", t0),
        run("bus_off", "300 ms", f"bus_off={t0}:0.3", t0),
        run("bus_off", "2/s of 10 ms", "bus_off=2/s:0.01"),
        run("babble", "1 kHz on 0x000", f"babble_hz=1000,babble_start_s={t0}", t0),
        run("babble", "5 kHz on 0x000", f"babble_hz=5000,babble_start_s={t0}", t0),
        run(
            "babble",
            "1 kHz on node 0's heartbeat",
            f"babble_hz=1000,babble_id=0x001,babble_start_s={t0}",
            t0,
        ),
        run("encoder_noise", "10 counts", "encoder_noise_counts=10"),
        run("encoder_noise", "100 counts", "encoder_noise_counts=100"),
        run("stuck_encoder", "node 0", f"stuck_encoder={t0}@0", t0),
        run("stuck_encoder", "node 1", f"stuck_encoder={t0}@1", t0),
        run("encoder_dropout", "node 0", f"encoder_dropout={t0}@0", t0),
        run("feedback_dropout", "20 ms node 0", f"feedback_dropout={t0}:0.02@0", t0),
        run("feedback_dropout", "node 1", f"feedback_dropout={t0}@1", t0),
        run("torque_limit", "200 N·m node 0", f"torque_limit={t0}:200@0", t0),
        run("torque_limit", "100 N·m node 0", f"torque_limit={t0}:100@0", t0),
        run("torque_limit", "20 N·m node 1", f"torque_limit={t0}:20@1", t0),
        run("payload", "1 kg", f"payload={t0}:1", t0),
        run("payload", "5 kg", f"payload={t0}:5", t0),
        run("none", "baseline", "", mode="realtime"),
        run("drop", "0.05", "drop=0.05", mode="realtime"),
        run("delay", "2 ± 1 ms", "delay_s=0.002,jitter_s=0.001", mode="realtime"),
        run("delay", "20 ms", "delay_s=0.02", mode="realtime"),
        run("bus_off", "20 ms", f"bus_off={t0}:0.02", t0, mode="realtime"),
        run("bus_off", "300 ms", f"bus_off={t0}:0.3", t0, mode="realtime"),
        run("babble", "2 kHz on 0x000", f"babble_hz=2000,babble_start_s={t0}", t0, "realtime"),
        run("feedback_dropout", "node 0", f"feedback_dropout={t0}@0", t0, mode="realtime"),
    ]
    return runs


def scenario_text(spec: CampaignRun, base: str = "default") -> str:
    """The run's world: the base scenario plus its faults as a ``[faults]`` table."""
    lines = [f'base = "{base}"', f'name = "{base}+{spec.run_id}"']
    if spec.faults:
        lines.append("[faults]")
        for item in spec.faults.split(","):
            key, _, value = item.partition("=")
            lines.append(f'{key} = "{value}"')
    return "\n".join(lines) + "\n"


def _onset_index(rec: RunRecord, onset_s: float) -> int:
    return int(np.searchsorted(rec.t, onset_s - 1e-9))


def classify(
    rec: RunRecord, emulator: dict[str, Any] | None, onset_s: float, error_m: np.ndarray
) -> tuple[str, float | None, float | None]:
    """(status, detect_s, safe_s) of one run; see the module docstring."""
    k0 = _onset_index(rec, onset_s)
    held = np.flatnonzero(rec.held[k0:].max(axis=1) > 0) if rec.cycles else np.zeros(0, int)
    stop_t = float(rec.t[rec.cycles - 1]) if rec.cycles else 0.0
    detect: float | None = None
    if held.size and onset_s > 0.0:
        detect = float(rec.t[k0 + held[0]]) - onset_s
    elif rec.partial:
        detect = stop_t - onset_s
    safe: float | None = None
    if emulator is not None:
        times = [d["t_s"] for d in emulator.get("disarms", []) if d["t_s"] >= onset_s - 1e-9]
        nodes = {d["node"] for d in emulator.get("disarms", []) if d["t_s"] >= onset_s - 1e-9}
        if rec.partial and times and len(nodes) >= len(emulator.get("nodes", nodes)):
            safe = (
                max(
                    min(
                        d["t_s"]
                        for d in emulator["disarms"]
                        if d["node"] == n and d["t_s"] >= onset_s
                    )
                    for n in nodes
                )
                - onset_s
            )
    if emulator is None or emulator.get("crashed"):
        return "crashed", detect, safe
    if rec.partial:
        if (
            rec.stop_kind in ("feedback", "drive-fault", "following-error", "controller", "bus")
            and safe is not None
        ):
            return "safe-stopped", detect, safe
        return "crashed", detect, safe
    worst = float(np.max(error_m)) if error_m.size else math.inf
    return ("survived" if worst <= SURVIVE_ERROR_M else "degraded"), detect, None


INITIAL_ERROR_RAD = (0.0, 0.0)


def _settings(spec: CampaignRun) -> RunSettings:
    """The run's settings: the campaign's supervision (the feedback hold of RunSettings'
    default and :data:`FOLLOWING_ERROR_RAD`)."""
    return RunSettings(
        duration_s=spec.duration_s,
        mode=spec.mode,
        max_following_error_rad=FOLLOWING_ERROR_RAD,
    )


def _scenario_path(out: Path, spec: CampaignRun) -> Path:
    return out / "scenarios" / f"{spec.run_id}.toml"


def execute(spec: CampaignRun, out: Path, rt_priority: int | None = None) -> dict[str, Any]:
    """One campaign run (in a worker process); never raises for a run that fails."""
    if rt_priority is not None and spec.mode == "realtime":
        use_fifo(rt_priority)  # the emulator this run starts inherits it
    host = HostConfig()
    work = out / RUNS_DIR / spec.run_id
    scenario = _scenario_path(out, spec)
    row: dict[str, Any] = {
        "fault": spec.fault,
        "level": spec.level,
        "mode": spec.mode,
        "onset_s": spec.onset_s,
        "run_id": spec.run_id,
        "fault_text": spec.faults,
    }
    try:
        result = run_through_bench(
            CONTROLLER[0],
            CONTROLLER[1],
            {},
            0.0,
            TRAJECTORY,
            _settings(spec),
            str(scenario),
            work,
            INITIAL_ERROR_RAD,
            host=host,
        )
    except CanarmError as exc:
        return {**row, "status": "crashed", "stop_reason": f"could not run: {exc}"}
    rec = result.record
    if rec.stop_kind == "interrupted":
        raise KeyboardInterrupt  # stopped half way by a Ctrl-C: not a result (run_in_workers)
    save_trace(
        out / RUNS_DIR / f"{spec.run_id}.npz",
        {"t": rec.t, "q_ref": rec.q_ref, "q": rec.q, "held": rec.held},
    )
    error = cartesian_error_m(host.arm, rec.q_ref, rec.q) if rec.cycles else np.zeros(0)
    status, detect, safe = classify(rec, rec.emulator, spec.onset_s, error)
    counts = (rec.emulator or {}).get("fault_counts", {})
    row.update(
        status=status,
        detect_s=detect,
        safe_s=safe,
        rms_cartesian_error_mm=float(np.sqrt(np.mean(error**2))) * 1e3 if error.size else None,
        max_cartesian_error_mm=float(np.max(error)) * 1e3 if error.size else None,
        frames_lost=sum(int(counts.get(k, 0)) for k in LOST_COUNTS),
        faults_injected=sum(int(v) for v in counts.values()),
        held_cycles=int(np.count_nonzero(rec.held.max(axis=1))) if rec.cycles else 0,
        step_retries=result.stats.step_retries,
        cycles=rec.cycles,
        stop_reason=rec.stop_reason,
        wall_time_s=round(result.wall_total_s, 2),
    )
    return row


def _with_baseline(rows: list[dict[str, Any]], out: Path, arm: ArmParams) -> None:
    """Each run's error against its mode's fault-free run over the same span."""
    base = {r["mode"]: r for r in rows if r["fault"] == "none"}
    for row in rows:
        b = base.get(row["mode"])
        path = out / "runs" / f"{row['run_id']}.npz"
        bpath = out / "runs" / f"{b['run_id']}.npz" if b else None
        if b is None or bpath is None or not path.exists() or not bpath.exists():
            continue
        with np.load(path) as run, np.load(bpath) as ref:
            n = min(len(run["t"]), len(ref["t"]))
            if n < 2:
                continue
            e = cartesian_error_m(arm, ref["q_ref"][:n], ref["q"][:n])
        rms = float(np.sqrt(np.mean(e**2))) * 1e3
        row["baseline_rms_mm"] = rms
        row["baseline_max_mm"] = float(np.max(e)) * 1e3
        if row.get("rms_cartesian_error_mm") is not None and rms > 0:
            row["rms_ratio"] = row["rms_cartesian_error_mm"] / rms


def _recorded_spec(spec: CampaignRun, out: Path, rt_priority: int | None) -> dict[str, Any]:
    """What a run ran, as recorded with its row: a row is reused only for the same. Not only
    the spec: what it resolves to (gains, world, settings, host, code), which can change
    under the same spec (a re-tuned preset, an edited built-in scenario, a new version)."""
    return {
        **asdict(spec),
        "scenario": resolved_scenario(scenario_text(spec), _scenario_path(out, spec).parent),
        "controller": list(CONTROLLER),
        "gains": controller_config(*CONTROLLER, {}),
        "trajectory": TRAJECTORY,
        "settings": asdict(_settings(spec)),
        "initial_error_rad": INITIAL_ERROR_RAD,
        "seed": 0,
        "host": asdict(HostConfig()),
        "rt_priority": rt_priority if spec.mode == "realtime" else None,
        "following_error_rad": FOLLOWING_ERROR_RAD,
        "survive_error_m": SURVIVE_ERROR_M,
        "code": code_identity(),
    }


def _reusable(runs: Path, spec: CampaignRun, recorded: dict[str, Any]) -> dict[str, Any] | None:
    row = stored_row(runs, spec.run_id, recorded)
    # A crashed run is run again (the module docstring): it could not run, its worker broke,
    # or it crashed; so is one with no row for this spec, or whose trace is not the one.
    if row is None or row.get("status") == "crashed":
        return None
    return row


def _assemble(out: Path, rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows with their baseline columns (from the traces); faults.csv of them."""
    rows = [dict(r) for r in rows]  # the stored rows stay as stored
    _with_baseline(rows, out, HostConfig().arm)
    write_csv(out / "faults.csv", rows, FAULTS_COLUMNS)
    return rows


def run_campaign(
    out: Path,
    quick: bool = False,
    workers: int | None = None,
    progress: Callable[[int, int, dict[str, Any]], None] | None = None,
    runs: Sequence[CampaignRun] | None = None,
    rt_priority: int | None = None,
    *,
    run: Callable[[CampaignRun, Path, int | None], dict[str, Any]] = execute,
    on_start: Callable[[int, int], None] | None = None,
) -> list[dict[str, Any]]:
    """Run the campaign, except the runs already finished in ``out``: the lockstep runs in
    a pool of worker processes, then the real-time ones one at a time (a real-time run must
    not share the machine with another; with ``rt_priority`` under SCHED_FIFO). Write
    faults.csv; return the rows in campaign order.

    ``progress(done, total, row)`` after each run, the reused ones first; ``on_start(total,
    reused)`` before. Interrupted: faults.csv of the finished runs, then
    :class:`~host.studies.compare.BatchInterrupted` (a KeyboardInterrupt) carrying their rows."""
    specs = list(runs) if runs is not None else campaign(quick)
    (out / "scenarios").mkdir(parents=True, exist_ok=True)
    store = out / RUNS_DIR
    store.mkdir(parents=True, exist_ok=True)
    for spec in specs:
        _scenario_path(out, spec).write_text(scenario_text(spec))
    recorded = [_recorded_spec(spec, out, rt_priority) for spec in specs]
    done, tick = resume(
        store,
        [s.run_id for s in specs],
        lambda i: _reusable(store, specs[i], recorded[i]),
        progress,
        on_start,
    )

    stages = (
        ([i for i, s in enumerate(specs) if s.mode != "realtime"], workers or os.cpu_count() or 1),
        ([i for i, s in enumerate(specs) if s.mode == "realtime"], 1),
    )
    try:
        for i in sorted(done):
            tick(done[i])  # reused runs count as done
        for stage, n_workers in stages:
            todo = [i for i in stage if i not in done]
            if not todo:
                continue

            def finished(j: int, row: dict[str, Any], todo: list[int] = todo) -> None:
                i = todo[j]
                done[i] = store_row(store, specs[i].run_id, recorded[i], row)

            def broken(j: int, exc: Exception, todo: list[int] = todo) -> dict[str, Any]:
                return _crash_row(specs[todo[j]], exc)

            # Lockstep runs in parallel: throughput, not latency (rtsched.py); the real-time
            # runs, one at a time, keep the CPU wake-up latency request.
            run_in_workers(
                run,
                [(specs[i], out, rt_priority) for i in todo],
                n_workers,
                throughput_worker if n_workers > 1 else no_spin_in_this_process_tree,
                finished,
                lambda j, row: tick(row),
                broken,
            )
    except KeyboardInterrupt as exc:
        rows = _assemble(out, [done[i] for i in sorted(done)])
        raise BatchInterrupted(rows, len(specs)) from exc
    return _assemble(out, [done[i] for i in sorted(done)])


def _crash_row(spec: CampaignRun, exc: Exception) -> dict[str, Any]:
    """A bug in a run is the campaign's failure: a crash row."""
    return {
        "fault": spec.fault,
        "level": spec.level,
        "mode": spec.mode,
        "run_id": spec.run_id,
        "status": "crashed",
        "stop_reason": f"{type(exc).__name__}: {exc}",
    }


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "–"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def _ms(seconds: float | None) -> str:
    return _fmt(seconds * 1e3 if seconds is not None else None, 1)


def write_report(
    out: Path,
    rows: Sequence[dict[str, Any]],
    quick: bool,
    machine: str,
    interrupted_of: int | None = None,
) -> Path:
    """``report.md``: the table, what the statuses mean, and the crashes if any.
    ``interrupted_of``: the campaign was interrupted, and had this many runs in all."""
    counts: dict[str, int] = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    title = f"# Fault campaign{' (quick)' if quick else ''}"
    lines = [title, ""]
    if interrupted_of is not None:
        lines[0] += ", interrupted"
        lines += [
            f"**Partial: interrupted: {len(rows)} of {interrupted_of} runs.** The table holds "
            "the runs that finished; the same command again (same output folder) runs only "
            "the others.",
            "",
        ]
    lines += [
        f"{len(rows)} runs through the bench ({CONTROLLER[0]} ({CONTROLLER[1]}) on "
        f"'{TRAJECTORY}', scenario 'default' plus each run's faults; {machine}). "
        + ", ".join(f"{n} {s}" for s, n in sorted(counts.items()))
        + ".",
        "",
        f"survived: completed within {SURVIVE_ERROR_M * 1e3:g} mm of the reference; "
        "safe-stopped: a fault was detected (held feedback ran out, a drive error, a "
        f"following error over {FOLLOWING_ERROR_RAD:g} rad) and every axis was disarmed; "
        "degraded: completed outside the bound with nothing noticing; crashed: anything "
        "else. Times in simulated seconds from the onset; errors of the true arm state.",
        "",
        "| fault | level | mode | status | detect (ms) | safe (ms) | RMS e_x (mm) | "
        "max e_x (mm) | RMS vs fault-free | frames lost | injected | held cycles | retries |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ratio = r.get("rms_ratio")
        cells = [
            r["fault"],
            r["level"],
            r["mode"],
            r["status"],
            _ms(r.get("detect_s")),
            _ms(r.get("safe_s")),
            _fmt(r.get("rms_cartesian_error_mm")),
            _fmt(r.get("max_cartesian_error_mm")),
            f"{ratio:.2f}×" if ratio is not None else "–",
            *(_fmt(r.get(k)) for k in ("frames_lost", "faults_injected", "held_cycles")),
            _fmt(r.get("step_retries")),
        ]
        lines.append("| " + " | ".join(str(c) for c in cells) + " |")
    stops = [r for r in rows if r.get("stop_reason")]
    if stops:
        lines += ["", "## Why runs stopped", ""]
        lines += [f"- {r['run_id']}: {r['stop_reason']}" for r in stops]
    path = out / "report.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path
