"""``canarm compare``: the paper's experiments, every controller through the real bench.

Each run is a full bench session (emulator process, CAN over udp_multicast, lockstep, the
``default`` realistic drives) with the paper's disturbance on top: case 1 (a·sin(πt) torque
on both joints) or case 2 (tip force [a·sin(πt), a·sin(2πt)] N), amplitudes a1, a2, a3 of
Table 3, and the host's model exact or 10 % light. The emulator's world for each cell is a
small scenario file written into the output folder (``base = "default"`` plus the
disturbance), so every run can be repeated by hand with ``canarm play --scenario``.

Runs go to a pool of worker processes (one per core by default); each run records its
trace to ``runs/<id>.npz`` for the report's figures. A run that goes unstable or trips a
drive is a result (``status`` unstable / drive-fault), not a crash.

Resumable: the moment a run finishes, its row and what it ran are written next to its
trace, ``runs/<id>.json`` (atomically: a temporary file, fsync, rename; the trace too). What
it ran is what the run resolved to, not just its name: the spec, the controller's gains as
resolved (preset and overrides), the world (the run's scenario file and the text of each
base it names, ``default`` included), the run settings, the initial error, the host config,
and the code (canarm's version, a digest of the source of the host and the emulator: any
edit to it, committed or not, runs everything again; the versions of the libraries a run
computes with, Python's). The json also holds the trace's size and SHA-256. The next
invocation with the same ``--out`` reuses a run's row only if all of that is the same and
the trace on disk is the one recorded; every other run is run
again, its old row and trace deleted first (so a row is never paired with another run's
trace, even if an interrupt lands between the two writes). Runs that could not start
(status ``error``) are tried again. An interrupt (Ctrl-C) starts no further run, keeps
every row that finished, writes results.csv and closed_curve.csv from them and raises
:class:`BatchInterrupted`, a KeyboardInterrupt. A run the interrupt stopped half way is
not a result: it leaves no row and runs again next time.
"""

from __future__ import annotations

import contextlib
import csv
import functools
import hashlib
import importlib.metadata
import importlib.util
import json
import math
import multiprocessing
import os
import platform
import signal
import subprocess
import sys
import tomllib
from collections.abc import Callable, Iterable, Mapping, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass, is_dataclass
from pathlib import Path
from typing import Any

import numpy as np

from host.arm.model import ArmParams
from host.config import HostConfig
from host.controllers import CONTROLLERS
from host.controllers.overrides import apply_overrides
from host.errors import CanarmError
from host.run.loop import RunRecord, RunSettings
from host.run.metrics import compute_metrics, hf_power_fraction
from host.run.output import replace_atomically, write_atomic
from host.run.plan import plan_run
from host.run.rtsched import throughput_worker
from host.run.session import BusChoice, SessionResult, run_session

__all__ = [
    "RunLines",
    "AMPLITUDES",
    "BatchInterrupted",
    "CASES",
    "RunSpec",
    "ABLATIONS",
    "matrix",
    "scenario_toml",
    "execute",
    "record_metrics",
    "run_through_bench",
    "run_compare",
    "run_in_workers",
    "write_csv",
    "RESULT_COLUMNS",
]

AMPLITUDES = {"a1": 0.363, "a2": 2.285, "a3": 1.702}
CASES = (1, 2)
WINDOW_S = (8.0, 10.0)
RUNS_DIR = "runs"
UNSTABLE_ERROR_M = 0.5
"""A run whose Cartesian error passes this is called unstable (the arm is 2 m long)."""

ABLATIONS: tuple[tuple[str, tuple[tuple[str, str], ...]], ...] = (
    ("type-1 sets (blur 0)", (("blur", "0"),)),
    ("no low-pass filter Q", (("filter", "none"),)),
    ("Q on the total torque", (("filter", "torque"),)),
    ("fixed boundary layer", (("adaptive_psi", "false"),)),
    ("no adaptation", (("adapt", "false"),)),
    ("adaptation rate 0.4", (("eta", "0.4"),)),
    ("adaptation rate 4", (("eta", "4"),)),
    ("KM type reducer", (("reducer", "km"),)),
    ("Nie-Tan type reducer", (("reducer", "nie-tan"),)),
)
"""AT2FSMC variants run on the headline cell (spec §10's ablations and η sweep)."""

CLOSED_CURVE_TRAJECTORY = "figure8"
CLOSED_CURVE_PERIOD_S = 8.0
CLOSED_CURVE_LAPS = 3

RESULT_COLUMNS = (
    "controller",
    "preset",
    "case",
    "amplitude",
    "amplitude_value",
    "model_error",
    "status",
    "rms_cartesian_error_m",
    "max_cartesian_error_m",
    "rms_cartesian_error_full_m",
    "max_cartesian_error_full_m",
    "rms_joint_error_rad",
    "max_joint_error_rad",
    "torque_tv_rate_nm_s",
    "hf_torque_power_fraction",
    "rms_torque_nm",
    "peak_torque_nm",
    "in_boundary_layer_fraction",
    "step_time_us_median",
    "cycles",
    "wall_time_s",
    "stop_reason",
    "run_id",
)


@dataclass(frozen=True, slots=True)
class RunSpec:
    controller: str
    preset: str
    case: int
    amplitude: str
    model_error: float
    trajectory: str = "circle"
    duration_s: float = 10.0
    kind: str = "matrix"
    overrides: tuple[tuple[str, str], ...] = ()

    @property
    def run_id(self) -> str:
        me = f"{self.model_error:g}".replace(".", "p")
        rid = f"{self.kind}-{self.controller}-{self.preset}-case{self.case}-{self.amplitude}-me{me}"
        if self.overrides:
            rid += "-" + "-".join(f"{k}={v}" for k, v in self.overrides).replace(",", "_")
        return rid


def _entries(names: Sequence[str] | None) -> list[tuple[str, str]]:
    out: list[tuple[str, str]] = []
    for name, entry in CONTROLLERS.items():
        if names is not None and name not in names:
            continue
        presets = [p for p in ("paper", "tuned") if p in entry.presets] or [entry.default_preset]
        out.extend((name, p) for p in presets)
    return out


def matrix(quick: bool = False, controllers: Sequence[str] | None = None) -> list[RunSpec]:
    """Every controller x preset x case x amplitude x model error (0, 0.1), and the
    closed-curve runs; ``quick``: the headline cell (case 2, a2, error 0.1), tuned presets."""
    specs: list[RunSpec] = []
    entries = _entries(controllers)
    if quick:
        by_name: dict[str, str] = {}
        for name, preset in entries:
            by_name[name] = preset  # the last one: tuned where there is one
        entries = list(by_name.items())
        specs = [RunSpec(n, p, 2, "a2", 0.1) for n, p in entries]
        specs.append(
            RunSpec(
                "at2fsmc" if "at2fsmc" in by_name else entries[0][0],
                by_name.get("at2fsmc", entries[0][1]),
                2,
                "a2",
                0.1,
                CLOSED_CURVE_TRAJECTORY,
                CLOSED_CURVE_PERIOD_S * 2,
                "closed",
            )
        )
        return specs
    for name, preset in entries:
        for case in CASES:
            for amp in AMPLITUDES:
                for me in (0.0, 0.1):
                    specs.append(RunSpec(name, preset, case, amp, me))
        specs.append(
            RunSpec(
                name,
                preset,
                2,
                "a2",
                0.1,
                CLOSED_CURVE_TRAJECTORY,
                CLOSED_CURVE_PERIOD_S * CLOSED_CURVE_LAPS,
                "closed",
            )
        )
    at2 = [p for n, p in entries if n == "at2fsmc"]
    if at2:
        specs += [
            RunSpec("at2fsmc", at2[-1], 2, "a2", 0.1, kind="ablation", overrides=o)
            for _, o in ABLATIONS
        ]
    return specs


def scenario_toml(case: int, amplitude: float, base: str = "default") -> str:
    """The emulator world for one cell: the base drives plus the paper's disturbance (case 0:
    the base scenario's own disturbances, unchanged)."""
    stem = Path(base).stem
    lines = [f"base = {json.dumps(base)}"]  # a JSON string is a TOML one
    if case == 0:
        lines += [f'name = "{stem}"', f'description = "{stem}, its own disturbances"']
    else:
        lines += [
            f'name = "{stem}-case{case}-a{amplitude:g}"',
            f'description = "{stem} drives, disturbance case {case}, amplitude {amplitude:g}"',
        ]
    if case == 0:
        pass
    elif case == 1:
        for joint in (1, 2):
            lines += [
                "[[disturbance]]",
                'kind = "joint_torque"',
                f"joint = {joint}",
                f"amplitude = {amplitude!r}",
                "frequency_hz = 0.5",
            ]
    elif case == 2:
        for axis, f in (("x", 0.5), ("y", 1.0)):
            lines += [
                "[[disturbance]]",
                'kind = "tip_force"',
                f'axis = "{axis}"',
                f"amplitude = {amplitude!r}",
                f"frequency_hz = {f}",
            ]
    else:
        raise CanarmError(f"unknown disturbance case {case}")
    return "\n".join(lines) + "\n"


def _combined_hf(tau: np.ndarray, fs: float) -> float:
    """Share of torque power above 10 Hz, both joints together (power-weighted)."""
    var = np.var(tau, axis=0)
    if not np.all(np.isfinite(var)) or var.sum() <= 0:
        return math.nan
    fractions = np.array([hf_power_fraction(tau[:, j], fs) for j in range(tau.shape[1])])
    return float(np.sum(fractions * var) / var.sum())


def summarise(spec: RunSpec, rec: RunRecord, arm: ArmParams, wall: float) -> dict[str, Any]:
    """One results.csv row from a run record."""
    return {
        "controller": spec.controller,
        "preset": spec.preset,
        "case": spec.case,
        "amplitude": spec.amplitude,
        "amplitude_value": AMPLITUDES[spec.amplitude],
        "model_error": spec.model_error,
        "run_id": spec.run_id,
        **record_metrics(rec, arm, wall),
    }


def record_metrics(
    rec: RunRecord, arm: ArmParams, wall: float, window: tuple[float, float] = WINDOW_S
) -> dict[str, Any]:
    """A run's status and metric columns: over the whole run (``*_full_m``) and, when the run
    covered all of it, over ``window`` (s). Shared by ``compare`` and ``sweep``."""
    row: dict[str, Any] = {
        "cycles": rec.cycles,
        "wall_time_s": round(wall, 3),
        "stop_reason": rec.stop_reason,
        "step_time_us_median": float(np.median(rec.step_time_us)) if rec.cycles else math.nan,
    }
    finite = rec.cycles >= 2 and bool(np.isfinite(rec.q).all() and np.isfinite(rec.tau).all())
    if finite:
        full = compute_metrics(rec.t, rec.q_ref, rec.q, rec.tau, arm)
        row.update(
            rms_cartesian_error_full_m=full.rms_cartesian_error_m,
            max_cartesian_error_full_m=full.max_cartesian_error_m,
        )
        if not rec.partial and rec.t[-1] > window[1] - 0.01:  # the whole window ran
            w = compute_metrics(rec.t, rec.q_ref, rec.q, rec.tau, arm, window=window)
            mask = (rec.t >= window[0]) & (rec.t <= window[1])
            tau_w = rec.tau[mask]
            row.update(
                rms_cartesian_error_m=w.rms_cartesian_error_m,
                max_cartesian_error_m=w.max_cartesian_error_m,
                rms_joint_error_rad=w.rms_joint_error_norm_rad,
                max_joint_error_rad=w.max_joint_error_norm_rad,
                torque_tv_rate_nm_s=w.torque_tv_rate_nm_s,
                hf_torque_power_fraction=_combined_hf(tau_w, 1.0 / float(rec.t[1] - rec.t[0])),
                rms_torque_nm=float(np.sqrt(np.mean(np.sum(tau_w**2, axis=1)))),
                peak_torque_nm=w.peak_torque_nm,
            )
            layer = rec.diagnostics.get("in_boundary_layer")
            if layer is not None:
                row["in_boundary_layer_fraction"] = float(np.mean(layer[mask]))
    if rec.partial and "drive fault" in rec.stop_reason:
        row["status"] = "drive-fault"
    elif rec.partial:
        row["status"] = "stopped"
    elif not finite or row.get("max_cartesian_error_full_m", math.inf) > UNSTABLE_ERROR_M:
        row["status"] = "unstable"
    else:
        row["status"] = "ok"
    return row


def run_through_bench(
    controller: str,
    preset: str,
    overrides: Mapping[str, str],
    model_error: float,
    trajectory: str,
    settings: RunSettings,
    scenario: str,
    work: Path,
    initial_error: tuple[float, float],
    seed: int = 0,
    host: HostConfig | None = None,
) -> SessionResult:
    """One full bench session (emulator process on a private udp_multicast bus, lockstep)
    with controller diagnostics recorded; ``work`` gets the emulator's log. Raises
    CanarmError when the run cannot start. Shared by ``compare`` and ``sweep``."""
    host = host or HostConfig()
    plan = plan_run(host, settings, controller, preset, overrides, trajectory, model_error)
    work.mkdir(parents=True, exist_ok=True)
    return run_session(
        plan.controller,
        plan.ref,
        settings,
        host,
        BusChoice(scenario=scenario, seed=seed),
        work,
        initial_error=initial_error,
        record_diagnostics=True,
        log_bus=False,
    )


def _settings(spec: RunSpec) -> RunSettings:
    return RunSettings(duration_s=spec.duration_s)


def _initial_error(spec: RunSpec) -> tuple[float, float]:
    # The paper's initial error (spec §2) for the tracking runs; the closed curves start on
    # the curve, so every lap measures tracking, not the initial transient.
    return (0.0, 0.0) if spec.kind == "closed" else (0.05, -0.05)


def _scenario_path(out: Path, spec: RunSpec) -> Path:
    return out / "scenarios" / f"case{spec.case}-{spec.amplitude}.toml"


def execute(spec: RunSpec, out: Path) -> dict[str, Any]:
    """Run one cell through the bench (in a worker process); never raises for run failures."""
    host = HostConfig()
    runs = out / RUNS_DIR
    try:
        result = run_through_bench(
            spec.controller,
            spec.preset,
            dict(spec.overrides),
            spec.model_error,
            spec.trajectory,
            _settings(spec),
            str(_scenario_path(out, spec)),
            runs / spec.run_id,
            _initial_error(spec),
            host=host,
        )
    except CanarmError as exc:
        return {
            **asdict(spec),
            "run_id": spec.run_id,
            "status": "error",
            "stop_reason": str(exc),
            "overrides": ";".join(f"{k}={v}" for k, v in spec.overrides),
        }
    rec = result.record
    if rec.stop_kind == "interrupted":
        raise KeyboardInterrupt  # stopped half way by a Ctrl-C: not a result (run_in_workers)
    arrays: dict[str, np.ndarray] = {
        "t": rec.t,
        "q_ref": rec.q_ref.astype(np.float32),
        "q": rec.q.astype(np.float32),
        "tau": rec.tau.astype(np.float32),
    }
    arrays.update({f"diag_{k}": v.astype(np.float32) for k, v in rec.diagnostics.items()})
    save_trace(runs / f"{spec.run_id}.npz", arrays)
    row = summarise(spec, rec, host.arm, result.wall_total_s)
    if spec.kind == "closed":
        m = compute_metrics(
            rec.t, rec.q_ref, rec.q, rec.tau, host.arm, period_s=CLOSED_CURVE_PERIOD_S
        )
        row["laps"] = [asdict(c) for c in m.cycles]
    row["kind"] = spec.kind
    row["trajectory"] = spec.trajectory
    row["overrides"] = ";".join(f"{k}={v}" for k, v in spec.overrides)
    return row


def write_csv(path: Path, rows: Iterable[dict[str, Any]], columns: Sequence[str]) -> None:
    """``rows`` as CSV with these columns (None and NaN as empty cells)."""
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(columns), extrasaction="ignore")
        w.writeheader()
        for row in rows:
            w.writerow({k: ("" if _empty(row.get(k)) else row.get(k)) for k in columns})


def _empty(value: object) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


# --- finished runs on disk (shared with ``canarm faults``) ---------------------------------


def save_trace(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    """A run's trace, ``np.savez_compressed`` of ``arrays``, written atomically."""
    replace_atomically(path, lambda fh: np.savez_compressed(fh, **arrays))  # type: ignore[arg-type]


def _json_safe(value: Any) -> Any:
    """``value`` as JSON keeps it: NaN as None (an empty cell in the CSV either way)."""
    if isinstance(value, float) and math.isnan(value):
        return None
    if isinstance(value, Mapping):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_safe(v) for v in value]
    if isinstance(value, np.generic):
        return _json_safe(value.item())
    return value


def _as_stored(value: Any) -> Any:
    """``value`` as it reads back from a row file."""
    return json.loads(json.dumps(_json_safe(value)))


def _trace_digest(path: Path) -> dict[str, Any] | None:
    """What ties a row to its trace: the file's size and SHA-256 (None: no trace)."""
    digest = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            size = os.fstat(fh.fileno()).st_size
            for block in iter(lambda: fh.read(1 << 20), b""):
                digest.update(block)
    except FileNotFoundError:
        return None
    return {"size": size, "sha256": digest.hexdigest()}


def store_row(
    runs: Path, run_id: str, spec: Mapping[str, Any], row: Mapping[str, Any]
) -> dict[str, Any]:
    """Record a finished run: ``runs/<run_id>.json`` holds its row, ``spec`` (what it ran)
    and the size and SHA-256 of its trace ``runs/<run_id>.npz`` as it is now (None if there
    is none). Returns the row as stored, which is what a later invocation reuses."""
    record = {
        "run_id": run_id,
        "spec": _json_safe(spec),
        "trace": _trace_digest(runs / f"{run_id}.npz"),
        "source_commit": source_commit(),  # for the reader: not compared (code_identity is)
        "row": _json_safe(row),
    }
    text = json.dumps(record, indent=1) + "\n"
    write_atomic(runs / f"{run_id}.json", text)
    stored: dict[str, Any] = json.loads(text)["row"]
    return stored


def stored_row(runs: Path, run_id: str, spec: Mapping[str, Any]) -> dict[str, Any] | None:
    """The row recorded in ``runs/<run_id>.json`` if it was recorded for this very ``spec``
    and next to the trace ``runs/<run_id>.npz`` holds now (None if there is none, it is
    unreadable, it ran something else, it had no trace, or the trace is not the same)."""
    try:
        record = json.loads((runs / f"{run_id}.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or record.get("run_id") != run_id:
        return None
    row = record.get("row")
    if record.get("spec") != _as_stored(spec) or not isinstance(row, dict):
        return None
    trace = record.get("trace")
    if trace is None or trace != _trace_digest(runs / f"{run_id}.npz"):
        return None
    return row


def resume(
    runs: Path,
    run_ids: Sequence[str],
    reusable: Callable[[int], dict[str, Any] | None],
    progress: Callable[[int, int, dict[str, Any]], None] | None,
    on_start: Callable[[int, int], None] | None,
) -> tuple[dict[int, dict[str, Any]], Callable[[dict[str, Any]], None]]:
    """Where a resumed batch (compare, a fault campaign) starts: the rows a previous
    invocation finished that still apply (``reusable(i)``), by run index; every other run's
    old row and trace deleted (``forget_run``); ``on_start(total, reused)`` told; and the
    ``tick(row)`` that counts a run as done for ``progress`` (the caller ticks the reused
    rows first)."""
    done: dict[int, dict[str, Any]] = {}
    for i in range(len(run_ids)):
        row = reusable(i)
        if row is not None:
            done[i] = row
    for i, run_id in enumerate(run_ids):
        if i not in done:
            forget_run(runs, run_id)
    if on_start is not None:
        on_start(len(run_ids), len(done))
    count = 0

    def tick(row: dict[str, Any]) -> None:
        nonlocal count
        count += 1
        if progress is not None:
            progress(count, len(run_ids), row)

    return done, tick


class RunLines:
    """The plain progress lines of a resumed batch (``canarm faults``; ``canarm compare`` off
    a terminal): one line for the runs an earlier invocation finished (``start``, as
    ``on_start``), then one per run this one runs (``line``, as ``progress``)."""

    def __init__(self, command: str, out: Path) -> None:
        self._command = command
        self._out = out
        self.reused = 0

    def start(self, total: int, already: int) -> None:
        self.reused = already
        if already:
            _stderr(
                f"{self._command}: {already} of {total} runs already finished in {self._out}: "
                "not run again"
            )

    def line(self, done: int, total: int, row: Mapping[str, Any]) -> None:
        if done > self.reused:
            _stderr(f"{self._command}: {done}/{total} {row['run_id']}: {row['status']}")


def _stderr(text: str) -> None:
    print(text, file=sys.stderr, flush=True)


def forget_run(runs: Path, run_id: str) -> None:
    """Delete a run's row and trace before it runs again: until it finishes, no row of it is
    there to be paired with the new trace (or the old trace with the new row)."""
    for suffix in (".json", ".npz"):
        with contextlib.suppress(FileNotFoundError):
            (runs / f"{run_id}{suffix}").unlink()


# --- what a run resolves to (recorded with its row) ----------------------------------------

SOURCE_PACKAGES = ("host", "drive_emulator", "firmware_model", "dbc")
"""The packages a bench run executes: the host's and the emulator's (a child process)."""
SOURCE_SUFFIXES = (".py", ".toml", ".dbc", ".csv")
RUN_LIBRARIES = ("numpy", "scipy", "pymunk", "numba", "python-can", "cantools", "msgpack")
"""The libraries whose versions can change a run's numbers."""


def _package_dir(name: str) -> Path | None:
    # find_spec of a top-level package locates it without importing it: the host still
    # never imports the emulator. It is the package ``python -m drive_emulator`` runs (the
    # same interpreter and environment: host/drives/spawn.py).
    try:
        found = importlib.util.find_spec(name)
    except (ImportError, ValueError):
        return None
    if found is None or not found.submodule_search_locations:
        return None
    return Path(next(iter(found.submodule_search_locations)))


def _version(name: str) -> str | None:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return None


@functools.cache
def code_identity() -> dict[str, Any]:
    """The code a run executes: canarm's version, a SHA-256 over the source files of
    :data:`SOURCE_PACKAGES` (committed or not), the versions of :data:`RUN_LIBRARIES` and
    Python's. Computed once per process (~10 ms)."""
    digest = hashlib.sha256()
    for name in SOURCE_PACKAGES:
        folder = _package_dir(name)
        digest.update(f"{name}:{folder is not None}\0".encode())
        if folder is None:
            continue
        files = sorted(
            p
            for p in folder.rglob("*")
            if p.suffix in SOURCE_SUFFIXES and "__pycache__" not in p.parts and p.is_file()
        )
        for path in files:
            digest.update(f"{path.relative_to(folder).as_posix()}\0".encode())
            digest.update(hashlib.sha256(path.read_bytes()).digest())
    return {
        "canarm": _version("canarm"),
        "source_sha256": digest.hexdigest(),
        "libraries": {name: _version(name) for name in RUN_LIBRARIES},
        "python": platform.python_version(),
    }


@functools.cache
def source_commit() -> str | None:
    """The git commit of the source tree, if it is a git checkout (for the record only:
    :func:`code_identity` is what decides, and sees uncommitted changes too)."""
    folder = _package_dir("host")
    if folder is None or not (folder.parent / ".git").exists():
        return None
    try:
        done = subprocess.run(
            ["git", "-C", str(folder.parent), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    commit = done.stdout.strip()
    return commit if done.returncode == 0 and commit else None


def builtin_scenarios_dir() -> Path | None:
    """drive_emulator's folder of built-in scenarios (found, not imported)."""
    folder = _package_dir("drive_emulator")
    return folder / "scenarios" if folder is not None else None


def resolved_scenario(text: str, folder: Path | None) -> dict[str, Any]:
    """A scenario file's world as the emulator resolves it: its text, and the text of each
    base it starts from (``base = "default"``: a built-in name, else a path relative to the
    file's ``folder``), in order. A base that cannot be read is recorded as such (the run
    itself then says why it cannot start)."""
    bases: list[dict[str, Any]] = []
    current = text
    for _ in range(16):  # a longer chain loops (the emulator refuses it)
        try:
            base = tomllib.loads(current).get("base")
        except tomllib.TOMLDecodeError as exc:
            bases.append({"error": f"not valid TOML: {exc}"})
            break
        if not isinstance(base, str):
            break
        builtin = builtin_scenarios_dir()
        path: Path | None = None
        if builtin is not None and "/" not in base and (builtin / f"{base}.toml").is_file():
            path = builtin / f"{base}.toml"
        elif folder is not None:
            path = folder / base
        try:
            if path is None:
                raise OSError("no folder to find it in")
            current = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            bases.append({"base": base, "error": str(exc)})
            break
        bases.append({"base": base, "text": current})
        folder = None if path.parent == builtin else path.parent  # as the emulator's _read
    return {"text": text, "bases": bases}


def controller_config(
    controller: str, preset: str, overrides: Mapping[str, str] | Iterable[tuple[str, str]]
) -> dict[str, Any]:
    """The controller's gains as a run resolves them: its preset's config with the overrides
    applied, every field (a controller or preset that does not exist: the error, which the
    run itself reports)."""
    entry = CONTROLLERS.get(controller)
    try:
        if entry is None or preset not in entry.presets:
            raise CanarmError(f"no preset {preset!r} of controller {controller!r}")
        config = apply_overrides(entry.presets[preset], dict(overrides))
    except CanarmError as exc:
        return {"error": str(exc)}
    if is_dataclass(config) and not isinstance(config, type):
        return {"type": type(config).__qualname__, **asdict(config)}
    return {"type": type(config).__qualname__, "repr": repr(config)}


class BatchInterrupted(KeyboardInterrupt):
    """``compare`` or ``faults`` stopped by an interrupt. ``rows``: the runs that finished
    (reused ones included), in run order, already written to the command's CSV files;
    ``total``: how many runs there were."""

    def __init__(self, rows: list[dict[str, Any]], total: int) -> None:
        super().__init__(f"{len(rows)} of {total} runs finished")
        self.rows = rows
        self.total = total


# --- the worker processes (shared with ``canarm faults``) ----------------------------------

_stop: Any = None
"""In a worker process: the batch's stop event (set once the batch is interrupted)."""


def _worker_init(stop: Any, then: Callable[[], None] | None) -> None:
    # A terminal's Ctrl-C reaches every process of its group, the workers too. Between runs
    # a worker ignores it (the parent stops the batch, in order); during one it stops the
    # run (_in_worker), which is then not a result.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    global _stop
    _stop = stop
    if then is not None:
        then()


def _in_worker(run: Callable[..., dict[str, Any]], *args: Any) -> dict[str, Any] | None:
    if _stop is not None and _stop.is_set():
        return None  # queued before the interrupt, not started: never started
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return run(*args)
    except KeyboardInterrupt:
        if _stop is not None:
            _stop.set()  # before this worker (or another) can take up its next run
        raise
    finally:
        signal.signal(signal.SIGINT, signal.SIG_IGN)


def run_in_workers(
    run: Callable[..., dict[str, Any]],
    jobs: Sequence[tuple[Any, ...]],
    workers: int,
    initializer: Callable[[], None] | None,
    finished: Callable[[int, dict[str, Any]], None],
    progress: Callable[[int, dict[str, Any]], None],
    broken: Callable[[int, Exception], dict[str, Any]],
) -> None:
    """``run(*jobs[i])`` for every job in a pool of ``workers`` processes (``run`` returns
    the run's row and never raises for a run that fails). As each run ends, in this process:
    ``finished(i, row)`` (recording it), then ``progress(i, row)``; a run that raised gets
    the row ``broken(i, exc)``. A KeyboardInterrupt (in this process, a callback's included,
    or from a run: a terminal's Ctrl-C reaches the workers, and the runs going stop) ends the
    batch: no run starts any more, the runs still going are waited for, those of them that
    finished are handed to ``finished`` (progress is not reported any more), and the
    KeyboardInterrupt is raised again. A run that was interrupted has no row."""
    ctx = multiprocessing.get_context()
    stop = ctx.Event()
    collected: set[Future[dict[str, Any] | None]] = set()

    def collect(future: Future[dict[str, Any] | None], i: int) -> dict[str, Any] | None:
        try:
            row = future.result()
        except KeyboardInterrupt:
            raise  # the run was stopped half way (Ctrl-C): not a result
        except Exception as exc:  # the worker died, or the run itself broke
            row = broken(i, exc)
        if row is not None:
            finished(i, row)
        # Only now: an interrupt before this line (in finished too) leaves the future to the
        # except path below, which hands its row to finished (again, if finished had
        # recorded it already: the same row, written the same way).
        collected.add(future)
        return row

    with ProcessPoolExecutor(
        max_workers=max(1, min(workers, len(jobs))),
        mp_context=ctx,
        initializer=_worker_init,
        initargs=(stop, initializer),
    ) as pool:
        futures = {pool.submit(_in_worker, run, *job): i for i, job in enumerate(jobs)}
        try:
            for future in as_completed(futures):
                row = collect(future, futures[future])
                if row is not None:
                    progress(futures[future], row)
        except KeyboardInterrupt:
            stop.set()
            left = [f for f in futures if f not in collected]
            for future in left:
                future.cancel()  # those not handed to a worker yet
            for future in as_completed(left):  # a second interrupt abandons them
                if not future.cancelled():
                    with contextlib.suppress(KeyboardInterrupt):
                        collect(future, futures[future])
            raise


# --- the command -----------------------------------------------------------------------------


def _recorded_spec(spec: RunSpec, out: Path) -> dict[str, Any]:
    """What a run ran, as recorded with its row: a row is reused only for the same. Not only
    the spec: what it resolves to (gains, world, settings, host, code), which can change
    under the same spec (a re-tuned preset, an edited built-in scenario, a new version)."""
    scenario = scenario_toml(spec.case, AMPLITUDES[spec.amplitude])
    return {
        **asdict(spec),
        "gains": controller_config(spec.controller, spec.preset, spec.overrides),
        "scenario": resolved_scenario(scenario, _scenario_path(out, spec).parent),
        "settings": asdict(_settings(spec)),
        "initial_error_rad": _initial_error(spec),
        "seed": 0,
        "host": asdict(HostConfig()),
        "window_s": WINDOW_S,
        "unstable_error_m": UNSTABLE_ERROR_M,
        "closed_curve_period_s": CLOSED_CURVE_PERIOD_S,
        "code": code_identity(),
    }


def _error_row(spec: RunSpec, exc: Exception) -> dict[str, Any]:
    return {
        **asdict(spec),
        "run_id": spec.run_id,
        "status": "error",
        "stop_reason": f"{type(exc).__name__}: {exc}",
        "overrides": ";".join(f"{k}={v}" for k, v in spec.overrides),
    }


def _reusable(runs: Path, spec: RunSpec, recorded: Mapping[str, Any]) -> dict[str, Any] | None:
    row = stored_row(runs, spec.run_id, recorded)
    if row is None or row.get("status") == "error":
        return None  # not run yet, run differently, could not start, or its trace is not it
    return row


def write_results(out: Path, rows: Sequence[dict[str, Any]]) -> None:
    """results.csv (the matrix runs) and closed_curve.csv (the laps) from ``rows``."""
    matrix_rows = [r for r in rows if r.get("kind", "matrix") == "matrix"]
    write_csv(out / "results.csv", matrix_rows, RESULT_COLUMNS)
    laps = [
        {
            "controller": r["controller"],
            "preset": r["preset"],
            "status": r["status"],
            "cycle": lap["index"],
            **lap,
        }
        for r in rows
        if r.get("kind") == "closed"
        for lap in r.get("laps", [])
    ]
    write_csv(
        out / "closed_curve.csv",
        laps,
        (
            "controller",
            "preset",
            "status",
            "cycle",
            "t_start_s",
            "t_end_s",
            "complete",
            "max_cartesian_error_m",
            "rms_cartesian_error_m",
        ),
    )


def run_compare(
    out: Path,
    quick: bool = False,
    workers: int | None = None,
    controllers: Sequence[str] | None = None,
    progress: Callable[[int, int, dict[str, Any]], None] | None = None,
    *,
    specs: Sequence[RunSpec] | None = None,
    run: Callable[[RunSpec, Path], dict[str, Any]] = execute,
    on_start: Callable[[int, int], None] | None = None,
) -> list[dict[str, Any]]:
    """Run the matrix (or ``specs``), except the runs already finished in ``out``; write
    results.csv and closed_curve.csv; return every run's row, in matrix order.

    ``progress(done, total, row)`` after each run, the reused ones first; ``on_start(total,
    reused)`` before. Interrupted: :class:`BatchInterrupted` (see the module docstring)."""
    specs = list(specs) if specs is not None else matrix(quick, controllers)
    (out / "scenarios").mkdir(parents=True, exist_ok=True)
    for case in CASES:
        for name, value in AMPLITUDES.items():
            (out / "scenarios" / f"case{case}-{name}.toml").write_text(scenario_toml(case, value))
    runs = out / RUNS_DIR
    runs.mkdir(exist_ok=True)
    recorded = [_recorded_spec(spec, out) for spec in specs]
    done, tick = resume(
        runs,
        [s.run_id for s in specs],
        lambda i: _reusable(runs, specs[i], recorded[i]),
        progress,
        on_start,
    )
    todo = [i for i in range(len(specs)) if i not in done]

    def finished(j: int, row: dict[str, Any]) -> None:
        i = todo[j]
        done[i] = store_row(runs, specs[i].run_id, recorded[i], row)

    try:
        for i in sorted(done):
            tick(done[i])  # reused runs count as done
        if todo:
            # Throughput, not latency: the other workers' runs need the CPU (rtsched.py).
            run_in_workers(
                run,
                [(specs[i], out) for i in todo],
                workers or max(1, os.cpu_count() or 1),
                throughput_worker,
                finished,
                lambda j, row: tick(row),
                lambda j, exc: _error_row(specs[todo[j]], exc),
            )
    except KeyboardInterrupt as exc:
        rows = [done[i] for i in sorted(done)]
        write_results(out, rows)
        raise BatchInterrupted(rows, len(specs)) from exc
    rows = [done[i] for i in sorted(done)]
    write_results(out, rows)
    return rows
