"""Summary plots of a sweep: each metric against each varied parameter, spread over seeds.

One figure per metric (``plots/<metric>.png``), one panel per varied parameter. On a grid
axis, each line is one combination of the other grid axes (seeds excepted; all pooled into
one line past :data:`MAX_LINES`): the mean over seeds (and Monte Carlo draws) at each value,
with a band from the smallest to the largest. A drawn (random) parameter is a scatter of
every run. Runs that did not finish ``ok`` are left out (their count is in the title).
"""

from __future__ import annotations

import math
from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from host.studies.sweep_spec import SweepSpec

__all__ = ["plot_summary", "MAX_LINES"]

MAX_LINES = 6


def _number(value: Any) -> float | None:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    return float(value) if math.isfinite(value) else None


def _label(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def _positions(values: Sequence[Any]) -> tuple[list[float], list[str] | None]:
    """x positions of a grid axis's values: the numbers themselves, or 0, 1, ... with labels."""
    if all(_number(v) is not None for v in values):
        return [float(v) for v in values], None
    return [float(i) for i in range(len(values))], [_label(v) for v in values]


def _key(value: Any) -> str:
    return repr(value)


def plot_summary(folder: Path, spec: SweepSpec, rows: Sequence[Mapping[str, Any]]) -> list[Path]:
    """Write the figures; returns their paths (none when nothing varies or nothing ran ok)."""
    grid = [(n, list(v)) for n, v in spec.grid if n != "seed"]
    drawn = [n for n, _, _ in spec.random]
    if not grid and not drawn:
        return []
    ok = [r for r in rows if r.get("status") == "ok"]
    if not ok:
        return []
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    panels = [(n, v) for n, v in grid] + [(n, None) for n in drawn]
    for metric in spec.metrics:
        cols = min(3, len(panels))
        nrows = math.ceil(len(panels) / cols)
        fig, axes = plt.subplots(nrows, cols, figsize=(4.6 * cols, 3.4 * nrows), squeeze=False)
        for ax, (name, values) in zip(axes.flat, panels, strict=False):
            if values is None:
                pts = [(_number(r.get(name)), _number(r.get(metric))) for r in ok]
                xy = [(x, y) for x, y in pts if x is not None and y is not None]
                ax.scatter([x for x, _ in xy], [y for _, y in xy], s=10, alpha=0.6)
            else:
                _grid_panel(ax, name, values, [n for n, _ in grid if n != name], ok, metric)
            ax.set_xlabel(name)
            ax.set_ylabel(metric)
            ax.grid(True, alpha=0.3)
        for ax in list(axes.flat)[len(panels) :]:
            ax.set_visible(False)
        left_out = len(rows) - len(ok)
        note = f" ({left_out} runs not ok left out)" if left_out else ""
        fig.suptitle(f"sweep '{spec.name}': {metric}, {len(ok)} runs{note}")
        fig.tight_layout()
        path = folder / f"{metric}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def _grid_panel(
    ax: Any,
    name: str,
    values: Sequence[Any],
    others: Sequence[str],
    rows: Sequence[Mapping[str, Any]],
    metric: str,
) -> None:
    xs, labels = _positions(values)
    where = {_key(v): x for v, x in zip(values, xs, strict=True)}
    lines: dict[tuple[str, ...], dict[float, list[float]]] = defaultdict(lambda: defaultdict(list))
    combos = {tuple(_key(r.get(o)) for o in others) for r in rows}
    pooled = len(combos) > MAX_LINES
    for r in rows:
        x = where.get(_key(r.get(name)))
        y = _number(r.get(metric))
        if x is None or y is None:
            continue
        line = () if pooled else tuple(f"{o}={_label(r.get(o))}" for o in others)
        lines[line][x].append(y)
    for line, points in sorted(lines.items()):
        px = sorted(points)
        mean = [sum(points[x]) / len(points[x]) for x in px]
        lo = [min(points[x]) for x in px]
        hi = [max(points[x]) for x in px]
        label = ", ".join(line) if line else ("all runs" if pooled else None)
        (handle,) = ax.plot(px, mean, marker="o", label=label)
        ax.fill_between(px, lo, hi, color=handle.get_color(), alpha=0.2)
    if labels is not None:
        ax.set_xticks(xs, labels, rotation=20)
    if any(lines) or pooled:
        ax.legend(fontsize=7)
