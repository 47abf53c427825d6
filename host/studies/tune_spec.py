"""A ``canarm tune`` spec: the controllers' gain spaces (host.studies.tune_spaces), the training
cells a trial runs, the held-out cells the chosen points are judged on, the objectives,
constraints and the budget of the choice rule: built-in defaults, overridden by a TOML file
(:func:`load_tune_spec`, docs/tune.md); bad input is a one-line :class:`TuneSpecError`.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from host.controllers import resolve_controller
from host.errors import CanarmError
from host.studies.sweep_runs import expand, gain_overrides
from host.studies.sweep_spec import PARAMS, SweepSpec, SweepSpecError, parse_spec
from host.studies.tune_spaces import (
    DEFAULT_SPACES,
    ControllerSpace,
    Dimension,
    TuneSpecError,
    check_name,
    is_number,
)

__all__ = [
    "DEFAULT_HOLDOUT",
    "DEFAULT_SPACES",
    "DEFAULT_TRAINING",
    "OBJECTIVE_METRICS",
    "QUICK_HOLDOUT",
    "QUICK_TRAINING",
    "ControllerSpace",
    "Dimension",
    "TuneSpec",
    "TuneSpecError",
    "default_spec",
    "load_tune_spec",
    "parse_tune_spec",
]


OBJECTIVE_METRICS = (
    "rms_cartesian_error_m",
    "max_cartesian_error_m",
    "rms_joint_error_rad",
    "max_joint_error_rad",
    "torque_tv_rate_nm_s",
    "hf_torque_power_fraction",
    "rms_torque_nm",
    "peak_torque_nm",
)
"""Metrics of a run's row (host.studies.runner.record_metrics) a tune may minimise."""

DEFAULT_TRAINING: Mapping[str, Any] = {
    "case": 1,
    "amplitude": ["a1", "a2", "a3"],
    "model_error": [0.0, 0.1],
    "seed": [1, 2],
}
"""The issue's training set: case 1, a1-a3, model error 0 and 0.1, two seeds (12 runs of 10 s)."""

QUICK_TRAINING: Mapping[str, Any] = {
    "case": 1,
    "amplitude": "a2",
    "model_error": 0.1,
    "seed": 1,
    "duration_s": 3.0,
    "window_s": [1.0, 3.0],
}
"""``--quick``: one cell of 3 s (metrics on 1-3 s), for a look or a test."""

DEFAULT_HOLDOUT: Mapping[str, Any] = {"case": 2, "amplitude": "a2", "model_error": 0.1}
"""The chosen points' held-out cell: ``canarm compare``'s headline cell, not trained on."""
QUICK_HOLDOUT: Mapping[str, Any] = {**DEFAULT_HOLDOUT, "duration_s": 3.0, "window_s": [1.0, 3.0]}

DEFAULTS = "the built-in tune spec"
"""The source of a spec made without a file."""
TV_BUDGET = 5000.0
"""The chosen point's budget on the second objective (the torque TV rate, N·m/s): the tuned
presets' budget (scripts/tune.py)."""
MAX_TORQUE_LIMITED_SHARE = 0.01
"""A trial is infeasible if a drive limited its torque in more than this share of a run's cycles."""


@dataclass(frozen=True, slots=True)
class TuneSpec:
    spaces: Mapping[str, ControllerSpace]
    training: Mapping[str, Any]
    """The training cells as [training] gives them: a list is a grid axis, a scalar fixed."""
    holdout: Mapping[str, Any] = dataclasses.field(default_factory=lambda: dict(DEFAULT_HOLDOUT))
    """The held-out cells ([holdout], the same form) each chosen point is run on."""
    objectives: tuple[str, str] = ("rms_cartesian_error_m", "torque_tv_rate_nm_s")
    aggregate: str = "mean"
    """How a trial's objective comes from its cells' values: their mean or their worst."""
    max_torque_limited_share: float = MAX_TORQUE_LIMITED_SHARE
    tv_budget: float = TV_BUDGET
    source: str = DEFAULTS
    folder: Path = dataclasses.field(default_factory=Path.cwd)

    def cells(self, controller: str, gains: Mapping[str, Any], holdout: bool = False) -> SweepSpec:
        """The sweep spec of one trial's runs: the training (or held-out) cells with ``gains``."""
        space = self.spaces[controller]
        table = self.holdout if holdout else self.training
        fixed = {k: v for k, v in table.items() if not _is_axis(k, v)}
        grid = {k: v for k, v in table.items() if _is_axis(k, v)}
        fixed.update(controller=controller, preset=space.preset, **gains)
        data = {"sweep": {"name": f"tune-{controller}"}, "fixed": fixed, "grid": grid}
        where = "[holdout]" if holdout else "[training]"
        try:
            return parse_spec(data, f"{self.source}: {where}", self.folder)
        except SweepSpecError as exc:
            raise TuneSpecError(str(exc)) from None

    def as_record(self, controller: str) -> dict[str, Any]:
        """What a study was made for: a different record in OUT is a different tune."""
        return json.loads(
            json.dumps(
                {
                    "space": self.spaces[controller].as_record(),
                    "training": dict(self.training),
                    "objectives": list(self.objectives),
                    "aggregate": self.aggregate,
                    "max_torque_limited_share": self.max_torque_limited_share,
                },
                sort_keys=True,
            )
        )


def _is_axis(name: str, value: Any) -> bool:
    """A [training] list is a grid axis, except a pair parameter's list of numbers."""
    if not isinstance(value, list):
        return False
    p = PARAMS.get(name)
    if p is not None and p.kind in ("pair", "float_or_pair"):
        return bool(value) and all(isinstance(v, list) for v in value)
    return True


def _dimension(name: str, value: Any, where: str) -> Dimension | float:
    if is_number(value):
        return float(value)  # held fixed
    if not isinstance(value, Mapping):
        raise TuneSpecError(f"{where}: give {{low = L, high = H, log = true}} or a number")
    extra = set(value) - {"low", "high", "log"}
    if extra:
        raise TuneSpecError(f"{where}: unknown key {sorted(extra)[0]!r} (allowed: low, high, log)")
    low, high, log = value.get("low"), value.get("high"), value.get("log", False)
    if not (is_number(low) and is_number(high)):
        raise TuneSpecError(f"{where}: needs numbers low < high, got low={low!r} high={high!r}")
    low, high = float(low), float(high)  # type: ignore[arg-type]
    if not low < high:
        raise TuneSpecError(f"{where}: needs low < high, got low={low!r} high={high!r}")
    if not isinstance(log, bool):
        raise TuneSpecError(f"{where}: log must be true or false, got {log!r}")
    if log and low <= 0:
        raise TuneSpecError(f"{where}: a log-scale range needs low > 0, got {low!r}")
    return Dimension(name, float(low), float(high), log)


def _space(
    controller: str,
    shared: Mapping[str, Any],
    own: Mapping[str, Any],
    source: str,
) -> ControllerSpace:
    try:
        entry = resolve_controller(controller)
    except CanarmError as exc:
        raise TuneSpecError(str(exc)) from None
    preset, base = DEFAULT_SPACES.get(controller, (entry.default_preset, ()))
    preset = own.get("preset", preset)
    if not isinstance(preset, str) or preset not in entry.presets:
        raise TuneSpecError(
            f"{source}: params.{controller}.preset: {preset!r} is not one of "
            f"{', '.join(entry.presets)}"
        )
    dims = {d.name: d for d in base}
    fixed: dict[str, float] = {}
    for table, items in (("params", shared), (f"params.{controller}", own)):
        for name, value in items.items():
            if name == "preset" and table != "params":
                continue
            where = f"{source}: {table}.{name}"
            check_name(controller, preset, name, where)
            got = _dimension(name, value, where)
            dims.pop(name, None)
            fixed.pop(name, None)
            if isinstance(got, Dimension):
                dims[name] = got
            else:
                fixed[name] = got
    if not dims:
        where = "" if source == DEFAULTS else f"{source}: "
        raise TuneSpecError(
            f"{where}nothing to search for {controller}: give a --spec with [params.{controller}] "
            "NAME = {low = L, high = H} (docs/tune.md)"
        )
    space = ControllerSpace(controller, preset, tuple(dims.values()), fixed)
    try:
        mid = {
            d.name: math.sqrt(d.low * d.high) if d.log else (d.low + d.high) / 2
            for d in dims.values()
        }
        entry.config(preset, gain_overrides(space.gains(mid)))
    except CanarmError as exc:
        raise TuneSpecError(f"{source}: {controller}: the middle of the space: {exc}") from None
    return space


def default_spec(controllers: Sequence[str], quick: bool = False) -> TuneSpec:
    """The built-in spaces of ``controllers`` on the default (or ``quick``) training set."""
    return parse_tune_spec({}, controllers, quick=quick)


def load_tune_spec(path: Path, controllers: Sequence[str], quick: bool = False) -> TuneSpec:
    """Read and check a tune spec file; TuneSpecError (one line, naming the key) if it is bad."""
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise TuneSpecError(f"cannot read tune spec {path}: {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise TuneSpecError(f"{path}: not valid TOML: {exc}") from None
    return parse_tune_spec(data, controllers, str(path), path.resolve().parent, quick)


TABLES: Mapping[str, tuple[str, ...] | None] = {
    "params": None,
    "training": None,
    "holdout": None,
    "objectives": ("metrics", "aggregate"),
    "constraints": ("max_torque_limited_share",),
    "choose": ("tv_budget",),
}


def parse_tune_spec(
    data: Mapping[str, Any],
    controllers: Sequence[str],
    source: str = DEFAULTS,
    folder: Path | None = None,
    quick: bool = False,
) -> TuneSpec:
    """The spec of a tune of ``controllers`` from a spec file's ``data`` (``{}``: defaults);
    ``quick``: the one-cell training set (a [training] table given still wins)."""
    if not controllers:
        raise TuneSpecError("name at least one controller to tune")
    for key, value in data.items():
        if key not in TABLES:
            raise TuneSpecError(f"{source}: unknown table {key!r} (allowed: {', '.join(TABLES)})")
        if not isinstance(value, Mapping):
            raise TuneSpecError(f"{source}: [{key}] must be a table")
        allowed = TABLES[key]
        for k in value:
            if allowed is not None and k not in allowed:
                raise TuneSpecError(
                    f"{source}: {key}.{k}: unknown key (allowed: {', '.join(allowed)})"
                )
    params = data.get("params", {})
    own_tables = {*DEFAULT_SPACES, *controllers}
    shared = {k: v for k, v in params.items() if k not in own_tables}
    spaces = {}
    for c in controllers:
        if c in spaces:
            raise TuneSpecError(f"controller {c} is named twice")
        own = params.get(c, {})
        if not isinstance(own, Mapping):
            raise TuneSpecError(f"{source}: params.{c} must be a table")
        spaces[c] = _space(c, shared, own, source)

    training = dict(data.get("training", QUICK_TRAINING if quick else DEFAULT_TRAINING))
    holdout = dict(data.get("holdout", QUICK_HOLDOUT if quick else DEFAULT_HOLDOUT))
    for name, table in (("training", training), ("holdout", holdout)):
        for key in table:
            if key in ("controller", "preset"):
                raise TuneSpecError(f"{source}: {name}.{key}: the controller is the one tuned")
            if key.startswith("gain."):
                raise TuneSpecError(f"{source}: {name}.{key}: gains go in [params]")

    objectives = data.get("objectives", {})
    metrics = objectives.get("metrics", ["rms_cartesian_error_m", "torque_tv_rate_nm_s"])
    if not isinstance(metrics, list) or len(metrics) != 2 or len(set(metrics)) != 2:
        raise TuneSpecError(f"{source}: objectives.metrics must be a list of two metric names")
    for m in metrics:
        if m not in OBJECTIVE_METRICS:
            raise TuneSpecError(
                f"{source}: objectives.metrics: unknown metric {m!r} "
                f"(known: {', '.join(OBJECTIVE_METRICS)})"
            )
    aggregate = objectives.get("aggregate", "mean")
    if aggregate not in ("mean", "worst"):
        raise TuneSpecError(f"{source}: objectives.aggregate must be 'mean' or 'worst'")
    share = data.get("constraints", {}).get("max_torque_limited_share", MAX_TORQUE_LIMITED_SHARE)
    if not is_number(share) or not 0.0 <= share <= 1.0:
        raise TuneSpecError(
            f"{source}: constraints.max_torque_limited_share must be in [0, 1], got {share!r}"
        )
    budget = data.get("choose", {}).get("tv_budget", TV_BUDGET)
    if not is_number(budget) or budget < 0:
        raise TuneSpecError(f"{source}: choose.tv_budget must be a number >= 0, got {budget!r}")
    spec = TuneSpec(
        spaces=spaces,
        training=training,
        holdout=holdout,
        objectives=(metrics[0], metrics[1]),
        aggregate=aggregate,
        max_torque_limited_share=float(share),
        tv_budget=float(budget),
        source=source,
        folder=folder or Path.cwd(),
    )
    for c, space in spaces.items():  # the cells resolve (a bad key stops here)
        low = space.gains({d.name: d.low for d in space.dims})
        try:
            expand(spec.cells(c, low))
            expand(spec.cells(c, low, holdout=True))
        except SweepSpecError as exc:
            raise TuneSpecError(str(exc)) from None
    return spec
