"""The runs of a sweep spec: every grid point with its Monte Carlo draws and defaults
resolved, each with a stable key, and the emulator world written for each.

Draws are a function of ``(random_seed, seed, parameter name)`` only, so the same seed sees
the same draws at every grid point (worlds compared like for like) and a spec that grows
keeps the runs it had. A run's key is a hash of its resolved parameters: the same run in
another spec, or after an interruption, has the same key. The user's files a run reads (a
host config, a CSV trajectory, a scenario file and its bases) are recorded by their
contents beside it (:func:`run_inputs`), so an edited file runs its runs again.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import os
import zlib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from host.arm.trajectories import BUILTIN_TRAJECTORIES, file_duration_s
from host.config import HostConfig, load_host_config
from host.controllers import resolve_controller
from host.controllers.overrides import gain_overrides
from host.controllers.plugins import anchored
from host.errors import CanarmError
from host.studies.compare.matrix import AMPLITUDES, scenario_toml
from host.studies.identity import file_identity, resolved_scenario
from host.studies.sweep_spec import (
    OPTIONAL_PARAMS,
    PARAMS,
    WORLD_PARAMS,
    SweepRun,
    SweepSpec,
    SweepSpecError,
)

__all__ = [
    "KEY_VERSION",
    "controller_spec",
    "expand",
    "gain_overrides",
    "host_config_path",
    "host_of",
    "resolve_path",
    "run_inputs",
    "run_key",
    "varied_columns",
    "world_toml",
]

KEY_VERSION = 1
"""Part of every run key: bump it when what a parameter means changes."""


def _draw(spec: SweepSpec, name: str, kind: str, args: tuple[Any, ...], seed: int) -> Any:
    rng = np.random.default_rng([spec.random_seed, seed, zlib.crc32(name.encode())])
    if kind == "choice":
        return args[int(rng.integers(len(args)))]
    if kind == "integers":
        return int(rng.integers(args[0], args[1], endpoint=True))
    if kind == "loguniform":
        value = math.exp(rng.uniform(math.log(args[0]), math.log(args[1])))
    else:
        value = rng.uniform(args[0], args[1])
    return float(f"{value:.9g}")  # readable in the CSV; still a pure function of the seed


def run_key(params: Mapping[str, Any]) -> str:
    """A stable 16-hex-digit key for a run's resolved parameters."""
    text = json.dumps({"_v": KEY_VERSION, **params}, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def controller_spec(params: Mapping[str, Any], folder: Path) -> str:
    """The run's controller as :func:`host.controllers.resolve_controller` takes it: a
    ``PATH.py:NAME`` read relative to the spec's folder (the key keeps it as written)."""
    return anchored(str(params["controller"]), folder)


def _duration_s(params: Mapping[str, Any], where: str, folder: Path) -> float:
    """A run's default duration: a CSV trajectory's (its last waypoint's time), else 10 s."""
    trajectory = resolve_path(params["trajectory"], folder, ".csv")
    try:
        ends = file_duration_s(trajectory)
    except CanarmError as exc:
        raise SweepSpecError(f"{where}: trajectory: {exc}") from None
    if ends is None:
        return float(PARAMS["duration_s"].default)
    if not 0.01 <= ends <= 3600.0:
        raise SweepSpecError(
            f"{where}: {params['trajectory']} ends at t = {ends:g} s: give duration_s (0.01-3600)"
        )
    return ends


def _resolve(
    params: dict[str, Any], where: str, folder: Path, durations: dict[str, float]
) -> dict[str, Any]:
    if "duration_s" not in params:
        trajectory = params.get("trajectory", PARAMS["trajectory"].default)
        if trajectory not in durations:  # a file read once per spec, not once per run
            durations[trajectory] = _duration_s({"trajectory": trajectory}, where, folder)
        params["duration_s"] = durations[trajectory]
    for name, p in PARAMS.items():
        if name not in OPTIONAL_PARAMS:
            params.setdefault(name, p.default)
    try:
        entry = resolve_controller(controller_spec(params, folder))
    except CanarmError as exc:
        raise SweepSpecError(f"{where}: {exc}") from None
    if not params["preset"]:
        params["preset"] = entry.default_preset
    elif params["preset"] not in entry.presets:
        raise SweepSpecError(
            f"{where}: controller {params['controller']} has no preset {params['preset']!r} "
            f"(presets: {', '.join(entry.presets)})"
        )
    if params["case"] == 0:
        params["amplitude"] = None  # no disturbance of ours: no amplitude either
    elif isinstance(params["amplitude"], str):
        params["amplitude"] = AMPLITUDES[params["amplitude"]]
    duration = params["duration_s"]
    if params["window_s"] is None:
        params["window_s"] = [max(0.0, duration - 2.0), duration]
    t0, t1 = params["window_s"]
    if not t0 < t1:
        raise SweepSpecError(
            f"{where}: window_s {params['window_s']}: its start must come before its end"
        )
    if not 0.0 <= t0 < t1 <= duration + 1e-9:
        raise SweepSpecError(
            f"{where}: window_s {params['window_s']} is not inside [0, {duration}]"
        )
    return params


def expand(spec: SweepSpec) -> list[SweepRun]:
    """Every run of the spec, in order (grid axes vary last-fastest), with its key."""
    runs: list[SweepRun] = []
    seen: dict[str, int] = {}
    durations: dict[str, float] = {}
    names = [n for n, _ in spec.grid]
    for i, point in enumerate(itertools.product(*(v for _, v in spec.grid))):
        params = {**spec.fixed, **dict(zip(names, point, strict=True))}
        seed = int(params.get("seed", 0))
        for name, kind, args in spec.random:
            params[name] = _draw(spec, name, kind, args, seed)
        params = _resolve(params, f"{spec.source}: run {i}", spec.folder, durations)
        key = run_key(params)
        if key in seen:
            raise SweepSpecError(
                f"{spec.source}: runs {seen[key]} and {i} are the same run "
                "(a parameter that does not apply, e.g. amplitude with case 0?)"
            )
        seen[key] = i
        runs.append(SweepRun(i, key, params))
    return runs


def host_config_path(params: Mapping[str, Any], folder: Path) -> Path | None:
    """The run's host config file (relative to the spec's folder), None: the defaults."""
    value = params.get("host_config")
    return None if value is None else (folder / str(value)).resolve()


def host_of(
    params: Mapping[str, Any], folder: Path, cache: dict[Path | None, HostConfig] | None = None
) -> HostConfig:
    """The run's host config, loaded (once per file with ``cache``); SweepSpecError if it
    cannot be."""
    path = host_config_path(params, folder)
    if cache is not None and path in cache:
        return cache[path]
    try:
        host = load_host_config(path)
    except CanarmError as exc:
        raise SweepSpecError(f"host_config: {exc}") from None
    if cache is not None:
        cache[path] = host
    return host


def run_inputs(params: Mapping[str, Any], folder: Path) -> dict[str, Any]:
    """The user's files the run reads, by their contents: the host config, a CSV trajectory,
    a scenario file and the bases it starts from ({} for a run of built-ins only)."""
    out: dict[str, Any] = {}
    host = host_config_path(params, folder)
    if host is not None:
        out["host_config"] = file_identity(host)
    trajectory = resolve_path(params["trajectory"], folder, ".csv")
    if trajectory not in BUILTIN_TRAJECTORIES:
        out["trajectory"] = file_identity(trajectory)
    scenario = resolve_path(params["scenario"], folder, ".toml")
    if Path(scenario).is_absolute():
        text = f"base = {json.dumps(scenario)}\n"
        out["scenario"] = resolved_scenario(text, Path(scenario).parent)["bases"]
    return out


def resolve_path(value: str, folder: Path, suffix: str) -> str:
    """A scenario or trajectory given as a path (has a '/' or the suffix) is read relative to
    the spec's folder; a bare name is a built-in and passes unchanged."""
    if "/" in value or os.sep in value or value.endswith(suffix):
        return str((folder / value).resolve())
    return value


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a TOML basic string
    return repr(value)


def world_toml(params: Mapping[str, Any], folder: Path) -> str:
    """The run's scenario file: the base scenario, the disturbance case, then its tables."""
    base = resolve_path(params["scenario"], folder, ".toml")
    amplitude = params["amplitude"] if params["case"] else 0.0
    text = scenario_toml(params["case"], amplitude, base)
    tables: dict[str, dict[str, Any]] = {}

    def put(table: str, key: str, value: Any, name: str) -> None:
        slot = tables.setdefault(table, {})
        if key in slot:
            raise SweepSpecError(
                f"{name}: scenario key {table}.{key} is already set by {slot[key][1]}"
            )
        slot[key] = (value, name)

    if params.get("payload_kg") is not None:
        put("arm", "payload_kg", params["payload_kg"], "payload_kg")
    for name in WORLD_PARAMS[1:]:
        value = params.get(name)
        if value is not None:
            pair = value if isinstance(value, list) else [value, value]
            for link, v in zip(("arm.link1", "arm.link2"), pair, strict=True):
                put(link, name, v, name)
    for name in sorted(params):
        if name.startswith("fault."):
            put("faults", name.removeprefix("fault."), params[name], name)
        elif name.startswith("scenario."):
            table, _, key = name.removeprefix("scenario.").rpartition(".")
            put(table, key, params[name], name)
    lines = [text.rstrip("\n")]
    for table, items in tables.items():
        lines.append(f"[{table}]")
        lines += [f"{key} = {_toml_value(v)}" for key, (v, _) in items.items()]
    return "\n".join(lines) + "\n"


def varied_columns(spec: SweepSpec, runs: Sequence[SweepRun]) -> list[str]:
    """Parameter columns for sweep.csv: the varied ones first, then the others that any run
    sets (a world parameter left to the base scenario everywhere has no column)."""
    names: list[str] = list(spec.varied)
    for run in runs:
        for name, value in run.params.items():
            if name not in names and value is not None:
                names.append(name)
    return names
