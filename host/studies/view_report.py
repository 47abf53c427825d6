"""``report.html`` of ``canarm view``: a run's interactive plots (plotly), its metrics table and
its animation, in one page that opens offline.

plotly.js is written once beside the page as ``plotly.min.js`` (not inlined): the page stays
small enough to read and diff, a view folder is complete on its own (copy it anywhere), and a
browser loads the script once for every plot. Every plot is of recorded data only; a panel
whose data are all NaN is left out rather than drawn empty, and what could not be drawn is
said in the page's notes.
"""

from __future__ import annotations

import html
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from host.studies.view import FramePlan, RunView

__all__ = ["MAX_POINTS", "PLOTLY_JS", "Panel", "ReportFiles", "read_run_log", "write_report"]

MAX_POINTS = 5000
"""At most this many points per plotted line: a longer run is plotted every k-th cycle."""
PLOTLY_JS = "plotly.min.js"
MAX_SIGNALS = 12
"""At most this many of a controller's diagnostics are plotted (the first by name)."""


@dataclass(frozen=True, slots=True)
class Panel:
    """One subplot: ``series`` are (x, y, name, dash) with some finite y."""

    title: str
    y_label: str
    series: list[tuple[np.ndarray, np.ndarray, str, str]] = field(default_factory=list)

    def add(self, x: np.ndarray, y: np.ndarray, name: str, dash: str = "solid") -> None:
        if np.isfinite(y).any():
            self.series.append((x, y, name, dash))


@dataclass(frozen=True, slots=True)
class ReportFiles:
    """What :func:`write_report` wrote: the page, its plot count, plotly.js if written."""

    report: Path
    figures: int
    script: Path | None


def read_run_log(path: Path) -> tuple[tuple[np.ndarray, np.ndarray] | None, dict[str, Any]]:
    """From a ``run.mcap`` (host.run.channels' topics, JSON messages): the held feedback
    (t, (N, 2) cycles) if logged, and each controller diagnostic's (t, values)."""
    from mcap.reader import make_reader

    held_t: list[float] = []
    held: list[tuple[float, float]] = []
    diag: dict[str, tuple[list[float], list[float]]] = {}
    with open(path, "rb") as fh:
        for _schema, channel, message in make_reader(fh).iter_messages():
            if channel.topic != "/arm/state" and not channel.topic.startswith("/controller/"):
                continue
            msg = json.loads(message.data)
            t = float(msg.get("t", math.nan))
            if channel.topic == "/arm/state":
                held_t.append(t)
                held.append((_num(msg.get("held1")), _num(msg.get("held2"))))
                continue
            name = channel.topic.rsplit("/", 1)[-1]
            for key, value in msg.items():
                if key != "t":
                    ts, vs = diag.setdefault(f"{name}.{key}", ([], []))
                    ts.append(t)
                    vs.append(_num(value))
    held_out = (np.asarray(held_t), np.asarray(held, dtype=float)) if held_t else None
    return held_out, {k: (np.asarray(ts), np.asarray(vs)) for k, (ts, vs) in diag.items()}


def _num(value: Any) -> float:
    return float(value) if isinstance(value, int | float) else math.nan


def _thin(n: int) -> int:
    return max(1, math.ceil(n / MAX_POINTS))


def _figures(view: RunView) -> tuple[list[tuple[str, list[Panel], bool]], list[str]]:
    """The report's figures, (title, panels, x is time), and notes of what is not drawn."""
    notes: list[str] = []
    t, ref, q = view.t_s, view.q_ref_rad, view.q_rad
    meas = view.q_meas_rad
    figs: list[tuple[str, list[Panel], bool]] = []
    tracking, errors = [], []
    for j in range(2):
        joint = Panel(f"joint {j + 1}", "angle [rad]")
        joint.add(t, ref[:, j], f"q{j + 1} reference", "dash")
        joint.add(t, q[:, j], f"q{j + 1} true")
        if meas is not None:
            joint.add(t, meas[:, j], f"q{j + 1} measured", "dot")
        tracking.append(joint)
        e = Panel(f"joint {j + 1} error", "q - q_ref [mrad]")
        e.add(t, (q[:, j] - ref[:, j]) * 1e3, f"e{j + 1} true")
        if meas is not None:
            e.add(t, (meas[:, j] - ref[:, j]) * 1e3, f"e{j + 1} measured", "dot")
        errors.append(e)
    figs += [("Joint tracking", tracking, True), ("Joint errors", errors, True)]
    drawn, _ = view.drawn_q_rad()
    p_ref, p = view.arm.forward_kinematics(ref), view.arm.forward_kinematics(drawn)
    path = Panel("end effector", "y [m]")
    path.add(p_ref[:, 0], p_ref[:, 1], "reference", "dash")
    path.add(p[:, 0], p[:, 1], "end effector")
    figs.append(("Cartesian path", [path], False))
    cart = Panel("Cartesian error", "|p - p_ref| [mm]")
    cart.add(t, np.linalg.norm(p - p_ref, axis=1) * 1e3, "|e|")
    figs.append(("Cartesian error", [cart], True))
    if view.tau_nm is not None:
        torques = []
        for j in range(2):
            tp = Panel(f"joint {j + 1} torque", "τ [N·m]")
            tp.add(t, view.tau_nm[:, j], f"tau{j + 1}")
            torques.append(tp)
        figs.append(("Torques", torques, True))
    if view.held_cycles is not None and view.held_t_s is not None:
        if np.nanmax(view.held_cycles, initial=0.0) > 0:
            hp = Panel("held feedback", "consecutive held cycles")
            for j in range(2):
                hp.add(view.held_t_s, view.held_cycles[:, j], f"joint {j + 1}")
            figs.append(("Held feedback", [hp], True))
        else:
            notes.append("no cycle ran on held feedback")
    elif view.metrics.get("held_cycles"):
        notes.append(f"{view.metrics['held_cycles']} cycles ran on held feedback (not per cycle)")
    diag = _diagnostic_panels(view.diagnostics)
    if len(view.diagnostics) > MAX_SIGNALS:
        notes.append(
            f"the first {MAX_SIGNALS} of {len(view.diagnostics)} controller diagnostics plotted"
        )
    if diag:
        figs.append(("Controller diagnostics", diag, True))
    for title, panels, _ in figs:
        empty = [pn.title for pn in panels if not pn.series]
        if empty:
            notes.append(f"{title}: no finite data for {', '.join(empty)} (left out)")
    kept = [(title, [pn for pn in panels if pn.series], x) for title, panels, x in figs]
    return [f for f in kept if f[1]], notes


def _diagnostic_panels(diagnostics: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> list[Panel]:
    panels = []
    for name in sorted(diagnostics)[:MAX_SIGNALS]:
        t, values = diagnostics[name]
        flat = values.reshape(len(values), -1)
        panel = Panel(name, name)
        for c in range(flat.shape[1]):
            panel.add(t, flat[:, c], name if flat.shape[1] == 1 else f"{name}[{c + 1}]")
        panels.append(panel)
    return panels


def _plotly_div(panels: Sequence[Panel], x_is_time: bool) -> str:
    import plotly.graph_objects as go
    import plotly.io as pio
    from plotly.subplots import make_subplots

    fig = make_subplots(
        rows=len(panels),
        cols=1,
        shared_xaxes=x_is_time,
        subplot_titles=[pn.title for pn in panels],
        vertical_spacing=min(0.12, 0.3 / len(panels)),
    )
    for row, pn in enumerate(panels, start=1):
        for x, y, name, dash in pn.series:
            k = _thin(len(x))
            fig.add_trace(
                go.Scatter(
                    x=np.asarray(x[::k], dtype=np.float64),
                    y=np.asarray(y[::k], dtype=np.float32),
                    name=name,
                    mode="lines",
                    line={"dash": dash, "width": 1.2},
                ),
                row=row,
                col=1,
            )
        fig.update_yaxes(title_text=pn.y_label, row=row, col=1)
    fig.update_xaxes(title_text="t [s]" if x_is_time else "x [m]", row=len(panels), col=1)
    if not x_is_time:
        fig.update_yaxes(scaleanchor="x", scaleratio=1)
    fig.update_layout(
        title=None,
        height=260 * len(panels) + 120,
        template="plotly_white",
        margin={"l": 70, "r": 20, "t": 80, "b": 50},
    )
    return str(pio.to_html(fig, include_plotlyjs=False, full_html=False))


def _cell(value: Any) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, list) and all(not isinstance(v, dict | list) for v in value):
        return ", ".join(_cell(v) for v in value) or "(none)"
    return str(value)


def _metrics_html(metrics: Mapping[str, Any]) -> str:
    rows, nested = [], []
    for key, value in metrics.items():
        if isinstance(value, dict) or (
            isinstance(value, list) and any(isinstance(v, dict | list) for v in value)
        ):
            nested.append((key, value))
            continue
        rows.append(f"<tr><th>{html.escape(key)}</th><td>{html.escape(_cell(value))}</td></tr>")
    out = ['<table class="metrics">', *rows, "</table>"]
    for key, value in nested:
        text = html.escape(json.dumps(value, indent=1))
        out.append(f"<details><summary>{html.escape(key)}</summary><pre>{text}</pre></details>")
    return "\n".join(out)


def _status(metrics: Mapping[str, Any]) -> list[str]:
    """The banner lines: a partial run, a degraded one, a study run that did not end ok."""
    lines = []
    if metrics.get("partial"):
        lines.append(f"Partial run: {metrics.get('stop_reason') or 'stopped early'}")
    status = metrics.get("status")
    if isinstance(status, str) and status not in ("ok", "survived"):
        reason = metrics.get("stop_reason")
        lines.append(f"Status {status}" + (f": {reason}" if reason else ""))
    for item in metrics.get("degraded") or []:
        lines.append(f"Degraded: {item}")
    return lines


STYLE = """body{font-family:sans-serif;margin:1.5em auto;max-width:1100px;color:#222}
.banner{background:#fde2e1;border-left:5px solid #c0392b;padding:.5em 1em;margin:.5em 0}
table.metrics{border-collapse:collapse;font-size:90%}
table.metrics th,table.metrics td{border:1px solid #ccc;padding:2px 8px;text-align:left}
table.metrics th{font-weight:normal;font-family:monospace}
.notes{color:#555;font-size:90%} pre{font-size:80%}"""


def write_report(view: RunView, path: Path, animation: str, plan: FramePlan) -> ReportFiles:
    """``path`` (report.html) for ``view``, with ``animation`` (a file beside it) shown;
    plotly.min.js written beside it unless the same is there already."""
    import plotly.offline

    figs, notes = _figures(view)
    thinned = _thin(len(view.t_s))
    if thinned > 1:
        notes.append(f"plots show every {thinned}th cycle of {len(view.t_s)}")
    notes = [*view.notes, *notes]
    e = html.escape
    title = f"canarm view: {view.name}"
    if animation.endswith(".mp4"):
        media = f'<video src="{e(animation)}" controls loop width="640"></video>'
    else:
        media = f'<img src="{e(animation)}" alt="the arm\'s motion">'
    frames = f"{len(plan.indices)} frames at {plan.fps:.3g} fps" + (
        " (thinned to the frame limit)" if plan.thinned else ""
    )
    m = view.metrics
    what = ", ".join(
        f"{k} {m[k]}"
        for k in ("controller", "preset", "trajectory", "scenario", "mode")
        if m.get(k)
    )
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{e(title)}</title>",
        f'<script src="{PLOTLY_JS}"></script>',
        f"<style>{STYLE}</style></head><body>",
        f"<h1>{e(title)}</h1>",
        *(f'<div class="banner">{e(line)}</div>' for line in _status(m)),
        f"<p>{e(what)}. {view.duration_s:g} s simulated, {len(view.t_s)} cycles, from "
        f"<code>{e(view.source)}</code>. Arm: {e(view.arm_note)}.</p>",
        f"<h2>Motion</h2><p>{media}</p><p class='notes'>{e(frames)}</p>",
    ]
    if notes:
        parts.append('<ul class="notes">' + "".join(f"<li>{e(n)}</li>" for n in notes) + "</ul>")
    for fig_title, panels, x_is_time in figs:
        parts += [f"<h2>{e(fig_title)}</h2>", _plotly_div(panels, x_is_time)]
    parts += ["<h2>Metrics</h2>", _metrics_html(m) if m else "<p>No metrics recorded.</p>"]
    parts.append("</body></html>")
    path.write_text("\n".join(parts) + "\n", encoding="utf-8")
    script = path.parent / PLOTLY_JS
    js = plotly.offline.get_plotlyjs()
    fresh = None
    if not script.is_file() or script.stat().st_size != len(js.encode("utf-8")):
        script.write_text(js, encoding="utf-8")
        fresh = script
    return ReportFiles(path, len(figs), fresh)
