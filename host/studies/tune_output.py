"""What ``canarm tune`` writes from its studies: trials.csv, pareto.csv, front.png and the
chosen point as a preset file (chosen.toml), and the Pareto filter and choice rule behind them.

The chosen point's file is a one-run sweep spec (``[fixed]`` controller, preset and
``gain.*``): ``canarm sweep`` runs it, and :func:`load_chosen` reads it back as a controller,
a preset and ``--set`` overrides.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from host.controllers import resolve_controller
from host.controllers.overrides import gain_overrides, load_preset_file
from host.errors import CanarmError
from host.run.output import write_atomic
from host.studies.store import write_csv
from host.studies.tune_spec import TuneSpec

__all__ = [
    "RULE",
    "TuneOutputs",
    "choose",
    "chosen_rows",
    "load_chosen",
    "pareto_front",
    "trial_rows",
    "write_outputs",
]

RULE = (
    "among the feasible non-dominated trials, the lowest {0} whose {1} is at most the budget "
    "({2:g}); if none is within it, the lowest {1}"
)
"""The rule that picks the chosen point (objective names and the budget filled in)."""
GENERATION_KEY = "NSGAIISampler:generation"


@dataclass(frozen=True, slots=True)
class TuneOutputs:
    trials_csv: Path
    pareto_csv: Path
    front_png: Path | None
    chosen: Mapping[str, Path | None]
    """Per controller: its chosen point's preset file (None: no feasible trial)."""
    rows: Sequence[Mapping[str, Any]]
    holdout_csv: Path | None = None
    """The chosen points on the held-out cells (None: not run, e.g. after an interrupt)."""


def pareto_front(points: Sequence[tuple[float, float]]) -> list[int]:
    """Indices of the non-dominated points of ``points`` (both coordinates minimised; equal
    points do not dominate each other), in the order given."""
    order = sorted(range(len(points)), key=lambda i: (points[i][0], points[i][1]))
    keep: set[int] = set()
    best_b = math.inf
    best: tuple[float, float] | None = None
    for i in order:
        a, b = points[i]
        if b < best_b:
            keep.add(i)
            best_b, best = b, (a, b)
        elif best is not None and (a, b) == best:
            keep.add(i)  # a duplicate of a point on the front
    return sorted(keep)


def choose(
    rows: Sequence[Mapping[str, Any]], objectives: Sequence[str], budget: float
) -> Mapping[str, Any] | None:
    """The chosen row among the front's ``rows`` (:data:`RULE`); None when there is none."""
    if not rows:
        return None
    first, second = objectives
    within = [r for r in rows if r[second] <= budget]
    if within:
        return min(within, key=lambda r: (r[first], r[second], r["trial"]))
    return min(rows, key=lambda r: (r[second], r[first], r["trial"]))


def _gains_text(gains: Mapping[str, Any]) -> str:
    return " ".join(f"{k}={v}" for k, v in gain_overrides(gains).items())


def trial_rows(controller: str, trials: Sequence[Any], spec: TuneSpec) -> list[dict[str, Any]]:
    """One row per trial of a controller's study, by trial number."""
    space = spec.spaces[controller]
    rows = []
    for t in sorted(trials, key=lambda t: t.number):
        row: dict[str, Any] = {
            "controller": controller,
            "trial": t.number,
            "state": t.state.name.lower(),
            "generation": t.system_attrs.get(GENERATION_KEY),
            "rerun_of": t.user_attrs.get("rerun_of"),
            **{d.name: t.params.get(d.name) for d in space.dims},
            "gains": _gains_text(space.gains(t.params))
            if len(t.params) == len(space.dims)
            else None,
        }
        values = t.values if t.state.name == "COMPLETE" else None
        for i, m in enumerate(spec.objectives):
            row[m] = values[i] if values else None
            row[f"mean_{m}"] = t.user_attrs.get(f"mean_{m}")
            row[f"worst_{m}"] = t.user_attrs.get(f"worst_{m}")
        constraints = t.constraints if hasattr(t, "constraints") else {}
        for k, v in sorted(constraints.items()):
            row[k] = v
        row["feasible"] = (
            bool(values) and bool(constraints) and all(v <= 0 for v in constraints.values())
        )
        row["torque_limited_share_max"] = t.user_attrs.get("torque_limited_share_max")
        row["statuses"] = t.user_attrs.get("statuses")
        cells = t.user_attrs.get("cells")
        row["cells"] = None if cells is None else json.dumps(cells, separators=(",", ":"))
        rows.append(row)
    return rows


def _front_rows(
    rows: Sequence[Mapping[str, Any]], objectives: Sequence[str]
) -> list[Mapping[str, Any]]:
    ok = [
        r
        for r in rows
        if r["feasible"]
        and all(isinstance(r[m], float) and math.isfinite(r[m]) for m in objectives)
    ]
    front = pareto_front([(r[objectives[0]], r[objectives[1]]) for r in ok])
    return sorted((ok[i] for i in front), key=lambda r: (r[objectives[0]], r["trial"]))


def _columns(spec: TuneSpec, rows: Sequence[Mapping[str, Any]]) -> list[str]:
    head = ["controller", "trial", "state", "generation", "rerun_of"]
    dims: list[str] = []
    for space in spec.spaces.values():
        dims += [d.name for d in space.dims if d.name not in dims]
    objectives = [
        c for m in spec.objectives for c in (m, f"mean_{m}", f"worst_{m}")
    ]  # fmt: skip
    tail = ["runs_not_ok", "torque_limited_share_over", "feasible", "torque_limited_share_max",
            "statuses", "cells"]  # fmt: skip
    return [*head, *dims, "gains", *objectives, *tail]


def _toml_value(value: Any) -> str:
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, bool):
        return "true" if value else "false"
    return repr(value)


def _chosen_text(
    controller: str, row: Mapping[str, Any], spec: TuneSpec, held: Mapping[str, Any] | None
) -> str:
    space = spec.spaces[controller]
    gains = space.gains({d.name: row[d.name] for d in space.dims})
    first, second = spec.objectives
    sets = " ".join(f"--set {k}={v}" for k, v in gain_overrides(gains).items())
    lines = [
        f"# canarm tune: the chosen point of {controller}, trial {row['trial']}",
        "# rule: " + RULE.format(first, second, spec.tv_budget),
        f"# {spec.aggregate} over the training cells: {first} = {row[first]:.6g}, "
        f"{second} = {row[second]:.6g}",
        *(
            [
                f"# held out ({json.dumps(dict(spec.holdout), separators=(',', '='))}): "
                f"{first} = {held['values'][0]:.6g}, {second} = {held['values'][1]:.6g}"
                + ("" if held["feasible"] else f" (infeasible: {held['statuses']})")
            ]
            if held
            else []
        ),
        f"# play it: canarm play --controller {controller} --preset THIS_FILE.toml",
        f"# (the same: --preset {space.preset} {sets})",
        "# or run it with `canarm sweep THIS_FILE.toml` (one run, the sweep's defaults)",
        "",
        "[sweep]",
        f"name = {json.dumps(f'{controller}-chosen')}",
        "",
        "[fixed]",
        f"controller = {json.dumps(controller)}",
        f"preset = {json.dumps(space.preset)}",
    ]
    lines += [f"{json.dumps(k)} = {_toml_value(v)}" for k, v in gains.items()]
    return "\n".join(lines) + "\n"


def load_chosen(path: Path) -> tuple[str, str, dict[str, str]]:
    """A chosen point's file as (controller, preset, ``--set`` overrides), checked: the
    controller builds its config from them (CanarmError, one line, if not)."""
    file = load_preset_file(path)
    entry = resolve_controller(file.controller)
    if file.preset not in entry.presets:
        raise CanarmError(f"{path}: controller {file.controller} has no preset {file.preset!r}")
    entry.config(file.preset, file.overrides)
    return file.controller, file.preset, file.overrides


def _plot(path: Path, by_controller: Mapping[str, Sequence[Mapping[str, Any]]], spec: TuneSpec,
          chosen: Mapping[str, Mapping[str, Any] | None]) -> Path | None:  # fmt: skip
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    first, second = spec.objectives
    scale = 1e3 if first.endswith("_m") else 1.0
    unit = " (mm)" if scale == 1e3 else ""
    fig, ax = plt.subplots(figsize=(7.5, 5.0))
    drawn = False
    for controller, rows in by_controller.items():
        pts = [
            (r[first] * scale, r[second], r["feasible"])
            for r in rows
            if isinstance(r[first], float) and math.isfinite(r[first])
            and isinstance(r[second], float) and math.isfinite(r[second])
        ]  # fmt: skip
        if not pts:
            continue
        drawn = True
        ok = [(a, b) for a, b, f in pts if f]
        bad = [(a, b) for a, b, f in pts if not f]
        if ok:
            ax.scatter([a for a, _ in ok], [b for _, b in ok], s=10, color="0.7", zorder=1)
        if bad:
            ax.scatter([a for a, _ in bad], [b for _, b in bad], s=10, c="0.7", marker="x")
        front = _front_rows(rows, spec.objectives)
        if front:
            xs = [r[first] * scale for r in front]
            ys = [r[second] for r in front]
            ax.plot(xs, ys, marker="o", ms=4, label=f"{controller} ({len(rows)} trials)", zorder=2)
        pick = chosen.get(controller)
        if pick is not None:
            ax.scatter(
                [pick[first] * scale], [pick[second]], marker="*", s=160, color="k", zorder=3
            )
    if not drawn:
        plt.close(fig)
        return None
    ax.set_xlabel(f"{spec.aggregate} {first}{unit}")
    ax.set_ylabel(f"{spec.aggregate} {second}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.set_title("canarm tune: grey all trials (x infeasible), lines the fronts, * chosen")
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize="small")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def chosen_rows(spec: TuneSpec, trials: Mapping[str, Sequence[Any]]) -> dict[str, Any]:
    """Each controller's chosen trial's row (None: no feasible trial), by :data:`RULE`."""
    out = {}
    for c, ts in trials.items():
        front = _front_rows(trial_rows(c, ts, spec), spec.objectives)
        out[c] = choose(front, spec.objectives, spec.tv_budget)
    return out


def _holdout_rows(
    spec: TuneSpec, chosen: Mapping[str, Any], holdout: Mapping[str, Mapping[str, Any]]
) -> list[dict[str, Any]]:
    rows = []
    for c, got in holdout.items():
        row = chosen[c]
        out: dict[str, Any] = {"controller": c, "trial": row["trial"], "gains": row["gains"]}
        for i, m in enumerate(spec.objectives):
            out[f"training_{m}"] = row[m]
            out[f"holdout_{m}"] = got["values"][i]
        out["holdout_feasible"] = got["feasible"]
        out["holdout_statuses"] = got["statuses"]
        out["holdout_cells"] = json.dumps(got["cells"], separators=(",", ":"))
        rows.append(out)
    return rows


def write_outputs(
    out: Path,
    spec: TuneSpec,
    trials: Mapping[str, Sequence[Any]],
    holdout: Mapping[str, Mapping[str, Any]] | None = None,
) -> TuneOutputs:
    """trials.csv, pareto.csv, front.png and the chosen points' files, from each
    controller's trials (Optuna FrozenTrials); holdout.csv from ``holdout`` (per controller:
    its chosen trial's ``values``, ``feasible``, ``statuses`` and ``cells`` on the held-out
    cells), which the chosen points' files quote too."""
    holdout = holdout or {}
    by_controller = {c: trial_rows(c, ts, spec) for c, ts in trials.items()}
    rows = [r for rs in by_controller.values() for r in rs]
    cols = _columns(spec, rows)
    write_csv(out / "trials.csv", rows, cols)
    fronts = {c: _front_rows(rs, spec.objectives) for c, rs in by_controller.items()}
    write_csv(out / "pareto.csv", [dict(r) for f in fronts.values() for r in f], cols)
    chosen_rows = {c: choose(f, spec.objectives, spec.tv_budget) for c, f in fronts.items()}
    chosen: dict[str, Path | None] = {}
    for c, row in chosen_rows.items():
        name = (
            "chosen.toml"
            if len(trials) == 1
            else f"chosen-{c.replace('/', '_').replace(':', '_')}.toml"
        )
        path = out / name
        if row is None:
            path.unlink(missing_ok=True)
            chosen[c] = None
            continue
        write_atomic(path, _chosen_text(c, row, spec, holdout.get(c)))
        chosen[c] = path
    held = _holdout_rows(spec, chosen_rows, {c: h for c, h in holdout.items() if chosen_rows[c]})
    held_csv = out / "holdout.csv"
    if held:
        first = [f"{k}_{m}" for m in spec.objectives for k in ("training", "holdout")]
        tail = ["holdout_feasible", "holdout_statuses", "holdout_cells"]
        write_csv(held_csv, held, ["controller", "trial", "gains", *first, *tail])
    else:
        held_csv.unlink(missing_ok=True)  # an earlier invocation's: not these points'
    front = _plot(out / "front.png", by_controller, spec, chosen_rows)
    return TuneOutputs(
        out / "trials.csv", out / "pareto.csv", front, chosen, rows, held_csv if held else None
    )
