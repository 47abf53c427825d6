"""``canarm view``: a recorded run as an animation of the arm and an HTML report.

It reads what a run left on disk — a ``canarm play`` run directory (``trace.csv``,
``metrics.json``, ``run.mcap`` if there is one) or a study's run (``runs/<id>.npz`` and
``runs/<id>.json`` of ``compare`` or ``faults``) — and writes ``arm.gif`` (or ``.mp4``) and
``report.html`` (host.studies.view_report) into its view folder. Nothing is re-run: the
figures are the recorded ones, the arm is drawn from the recorded joint angles.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Generator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from host.arm.model import ArmParams
from host.config import HostConfig, load_host_config
from host.errors import CanarmError
from host.run.output import TRACE_COLUMNS, read_trace
from host.studies.view_links import VIEW_DIR, VIEW_REPORT, study_view_dir

__all__ = [
    "FORMATS",
    "MAX_FRAMES",
    "FramePlan",
    "RunView",
    "ViewError",
    "ViewOptions",
    "Written",
    "default_out",
    "frame_plan",
    "load_run_dir",
    "load_study_run",
    "render_frames",
    "study_run_ids",
    "view_study",
    "write_animation",
    "write_view",
]

FORMATS = ("gif", "mp4")
MAX_FRAMES = 600
"""At most this many frames in an animation: a longer run is sampled more sparsely."""


class ViewError(CanarmError):
    """What ``canarm view`` was given cannot be viewed (one line says why)."""


@dataclass(frozen=True, slots=True)
class ViewOptions:
    """How the animation is made: ``fps`` frames per second of playback, ``speed`` simulated
    seconds per second of playback, ``size_px`` (width, height), ``fmt`` gif or mp4."""

    fps: float = 20.0
    speed: float = 1.0
    size_px: tuple[int, int] = (640, 480)
    fmt: str = "gif"
    max_frames: int = MAX_FRAMES


@dataclass(frozen=True, slots=True)
class RunView:
    """One recorded run, as the view draws it. Arrays are per control cycle: ``t_s`` (N,),
    the others (N, 2); ``q_rad`` is the true state (NaN where not known); ``held_cycles``
    and ``diagnostics`` are None / empty where the run did not record them. ``metrics``:
    metrics.json (a play run) or the study's row; ``notes``: what the view could not show."""

    name: str
    source: str
    t_s: np.ndarray
    q_ref_rad: np.ndarray
    q_rad: np.ndarray
    arm: ArmParams
    arm_note: str
    period_s: float
    metrics: Mapping[str, Any]
    q_meas_rad: np.ndarray | None = None
    tau_nm: np.ndarray | None = None
    held_cycles: np.ndarray | None = None
    held_t_s: np.ndarray | None = None
    diagnostics: Mapping[str, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    notes: tuple[str, ...] = ()

    @property
    def duration_s(self) -> float:
        return len(self.t_s) * self.period_s

    def drawn_q_rad(self) -> tuple[np.ndarray, np.ndarray]:
        """The angles the arm is drawn from: the true ones, the measured where the true are
        NaN; and per cycle whether it fell back to the measured."""
        q = self.q_rad
        bad = ~np.isfinite(q).all(axis=1)
        if self.q_meas_rad is None or not bad.any():
            return q, np.zeros(len(q), dtype=bool)
        return np.where(bad[:, None], self.q_meas_rad, q), bad


@dataclass(frozen=True, slots=True)
class Written:
    """A file ``canarm view`` wrote, and its summary line."""

    path: Path
    summary: str


# --- reading --------------------------------------------------------------------------------


def _default_arm(why: str) -> tuple[ArmParams, str]:
    arm = HostConfig().arm
    return arm, (
        f"{why}: drawn with the default host config's arm (links {arm.l1_m:g} m and "
        f"{arm.l2_m:g} m); pass --host-config FILE for another"
    )


def _arm_of(host_config: Path | None, why: str) -> tuple[ArmParams, str]:
    if host_config is None:
        return _default_arm(why)
    arm = load_host_config(host_config).arm
    return arm, f"the arm of {host_config} (links {arm.l1_m:g} m and {arm.l2_m:g} m)"


def _period_s(t: np.ndarray, metrics: Mapping[str, Any]) -> float:
    period = metrics.get("control_period_s")
    if isinstance(period, int | float) and period > 0:
        return float(period)
    steps = np.diff(t)
    return float(np.median(steps)) if steps.size else 1e-3


def load_run_dir(run_dir: Path, host_config: Path | None = None) -> RunView:
    """A ``canarm play`` run directory. Raises ViewError for one that is not (no trace.csv,
    an empty or unreadable one)."""
    trace = run_dir / "trace.csv"
    if not trace.is_file():
        raise ViewError(
            f"{run_dir} is neither a run directory (no trace.csv) nor a study folder (no runs/)"
        )
    try:
        cols = read_trace(trace)
    except (OSError, ValueError, IndexError) as exc:
        raise ViewError(f"{trace}: cannot read it as a canarm trace: {exc}") from None
    missing = [c for c in TRACE_COLUMNS if c not in cols]
    if missing:
        raise ViewError(f"{trace}: not a canarm trace: no column {', '.join(missing)}")
    if len(cols["t"]) == 0:
        raise ViewError(f"{trace} is empty: the run recorded no control cycle")
    notes: list[str] = []
    metrics: dict[str, Any] = {}
    try:
        metrics = json.loads((run_dir / "metrics.json").read_text(encoding="utf-8"))
    except FileNotFoundError:
        notes.append("no metrics.json in the run directory: no metrics table")
    except (OSError, ValueError) as exc:
        notes.append(f"metrics.json cannot be read ({exc}): no metrics table")
    recorded = _recorded_arm(run_dir / "run.mcap") if host_config is None else None
    if recorded is not None:
        arm, arm_note = recorded
    else:
        arm, arm_note = _arm_of(host_config, "the run directory does not record the arm")

    def pair(a: str, b: str) -> np.ndarray:
        return np.column_stack([cols[a], cols[b]])

    t = cols["t"]
    view = RunView(
        name=run_dir.resolve().name,
        source=str(trace),
        t_s=t,
        q_ref_rad=pair("q1_ref", "q2_ref"),
        q_rad=pair("q1", "q2"),
        q_meas_rad=pair("q1_meas", "q2_meas"),
        tau_nm=pair("tau1", "tau2"),
        arm=arm,
        arm_note=arm_note,
        period_s=_period_s(t, metrics),
        metrics=metrics,
    )
    return _with_log(view, run_dir / "run.mcap", notes)


def _with_log(view: RunView, log: Path, notes: list[str]) -> RunView:
    """``view`` with the held feedback and controller diagnostics of ``run.mcap``, if the run
    has one (trace.csv holds neither)."""
    from host.studies.view_report import read_run_log

    held = None
    diagnostics: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    if log.is_file():
        try:
            held, diagnostics = read_run_log(log)
        except Exception as exc:  # a log being written, or of another layout: still a view
            notes.append(f"run.mcap cannot be read ({type(exc).__name__}: {exc})")
    else:
        notes.append(
            "no run.mcap: the per-cycle held feedback and the controller's diagnostics are "
            "not in trace.csv (metrics.json counts the held cycles)"
        )
    return dataclasses.replace(
        view,
        held_t_s=held[0] if held else None,
        held_cycles=held[1] if held else None,
        diagnostics=diagnostics,
        notes=(*view.notes, *notes),
    )


def study_run_ids(study: Path) -> list[str]:
    """The runs of a study folder that have a trace to view (``runs/<id>.npz`` with its
    record). Raises ViewError if it is no study, or keeps no per-run trace."""
    runs = study / "runs"
    if not runs.is_dir():
        raise ViewError(
            f"{study} is neither a run directory (no trace.csv) nor a study folder (no runs/)"
        )
    ids = sorted(p.stem for p in runs.glob("*.npz") if (runs / f"{p.stem}.json").is_file())
    if not ids:
        if any(runs.glob("*.json")):
            raise ViewError(
                f"{study}: its runs keep no trace (runs/*.json only: a sweep run with "
                "--no-traces): nothing to view"
            )
        raise ViewError(f"{study}: no finished run in {runs}")
    return ids


def _recorded_arm(log: Path) -> tuple[ArmParams, str] | None:
    """The arm a run's run.mcap recorded (its ``arm`` metadata), or None (no such file, no
    such record, or one that is not an arm)."""
    if not log.is_file():
        return None
    try:
        from mcap.reader import make_reader

        with open(log, "rb") as fh:
            record = next(
                (m.metadata for m in make_reader(fh).iter_metadata() if m.name == "arm"), None
            )
        if record is None:
            return None
        arm = ArmParams.from_record(record)
    except Exception:  # a damaged or foreign file: the default arm, said
        return None
    return arm, f"the arm the run recorded (run.mcap: links {arm.l1_m:g} m and {arm.l2_m:g} m)"


def _arm_from_record(record: Mapping[str, Any]) -> tuple[ArmParams, str]:
    """A compare or faults run's arm (its spec's host inputs), or a sweep run's (``arm``)."""
    inputs = (record.get("spec") or {}).get("inputs") or {}
    arm = ((inputs.get("host") or {}).get("arm")) if isinstance(inputs, dict) else None
    where = (inputs.get("host_config") if isinstance(inputs, dict) else None) or (
        "the default host config"
    )
    if not isinstance(arm, dict):
        arm, where = record.get("arm"), "its record"
    if isinstance(arm, dict):
        try:
            params = ArmParams.from_record(arm)
        except (TypeError, ValueError, CanarmError):
            pass
        else:
            return params, (
                f"the arm the run recorded ({where}: links {params.l1_m:g} m and {params.l2_m:g} m)"
            )
    return _default_arm("the run's record holds no arm")


def load_study_run(study: Path, run_id: str) -> RunView:
    """Run ``run_id`` of a ``compare``, ``faults`` or ``sweep`` folder: its trace ``runs/<id>.npz``
    (t, q_ref, q, and tau, held, diag_* where the study keeps them) and its record."""
    runs = study / "runs"
    try:
        record = json.loads((runs / f"{run_id}.json").read_text(encoding="utf-8"))
        with np.load(runs / f"{run_id}.npz") as npz:
            arrays = {k: np.asarray(npz[k]) for k in npz.files}
    except (OSError, ValueError) as exc:
        raise ViewError(f"{runs / run_id}: cannot read the run: {exc}") from None
    if not {"t", "q_ref", "q"} <= set(arrays) or len(arrays["t"]) == 0:
        raise ViewError(f"{runs / run_id}.npz: no trace of t, q_ref and q in it")
    row = record.get("row") if isinstance(record, dict) else None
    if row is None and isinstance(record, dict) and record.get("key") == run_id:
        row = record  # a sweep's record: its parameters and row in one flat table
    metrics: dict[str, Any] = dict(row) if isinstance(row, dict) else {}
    arm, arm_note = _arm_from_record(record if isinstance(record, dict) else {})
    t = arrays["t"].astype(float)
    diagnostics = {
        k[len("diag_") :]: (t, arrays[k].astype(float))
        for k in sorted(arrays)
        if k.startswith("diag_") and len(arrays[k]) == len(t)
    }
    notes = [] if "tau" in arrays else ["the study keeps no torques of its runs"]
    held = arrays.get("held")
    return RunView(
        name=run_id,
        source=str(runs / f"{run_id}.npz"),
        t_s=t,
        q_ref_rad=arrays["q_ref"].astype(float),
        q_rad=arrays["q"].astype(float),
        tau_nm=arrays["tau"].astype(float) if "tau" in arrays else None,
        held_t_s=t if held is not None else None,
        held_cycles=held.astype(float) if held is not None else None,
        diagnostics=diagnostics,
        arm=arm,
        arm_note=arm_note,
        period_s=_period_s(t, metrics),
        metrics=metrics,
        notes=tuple(notes),
    )


# --- the animation --------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class FramePlan:
    """The cycles the animation's frames show (``indices``), its playback ``fps``, and
    whether it was thinned below the asked fps to keep to ``MAX_FRAMES``."""

    indices: np.ndarray
    fps: float
    thinned: bool


def frame_plan(view: RunView, options: ViewOptions) -> FramePlan:
    """One frame every ``speed / fps`` simulated seconds over the run, from its first
    cycle: ``duration * fps / speed`` frames (at least one), or ``max_frames`` spread over
    the run at a lower fps when that is more."""
    duration = view.duration_s
    n = max(1, round(duration * options.fps / options.speed))
    step_s, fps = options.speed / options.fps, options.fps
    thinned = n > options.max_frames
    if thinned:
        n = options.max_frames
        step_s = duration / n
        fps = options.speed / step_s
    times = view.t_s[0] + np.arange(n) * step_s
    idx = np.clip(np.searchsorted(view.t_s, times + 1e-9, side="right") - 1, 0, len(view.t_s) - 1)
    return FramePlan(indices=idx, fps=fps, thinned=thinned)


def _limits(points: Sequence[np.ndarray], reach: float) -> tuple[tuple[float, float], ...]:
    """Square axis limits around the base and every drawn point, with a margin."""
    xy = np.vstack([np.zeros((1, 2)), *[p[np.isfinite(p).all(axis=1)] for p in points]])
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    centre, half = (lo + hi) / 2, max(float((hi - lo).max()) / 2, 0.05 * reach)
    half *= 1.1
    return (centre[0] - half, centre[0] + half), (centre[1] - half, centre[1] + half)


def render_frames(
    view: RunView, indices: Sequence[int] | np.ndarray, size_px: tuple[int, int]
) -> Generator[np.ndarray, None, None]:
    """The arm's motion, one RGB frame ((height, width, 3) uint8, the caller's own) per cycle
    of ``indices``: both links from the drawn angles, the reference path, the end effector's
    path so far, the Cartesian error and the simulated time. The still figure is drawn once,
    each frame only what moves over it. The GIF and the MP4 are both made of these frames."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    arm = view.arm
    q, measured = view.drawn_q_rad()
    tip = arm.forward_kinematics(q)
    elbow = np.column_stack([arm.l1_m * np.cos(q[:, 0]), arm.l1_m * np.sin(q[:, 0])])
    ref = arm.forward_kinematics(view.q_ref_rad)
    err_mm = np.linalg.norm(tip - ref, axis=1) * 1e3
    w, h = size_px
    fig = Figure(figsize=(w / 100, h / 100), dpi=100)  # no pyplot: nothing to close
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes((0.1, 0.1, 0.85, 0.8))
    xlim, ylim = _limits([tip, elbow, ref], arm.l1_m + arm.l2_m)
    ax.set(xlim=xlim, ylim=ylim, xlabel="x [m]", ylabel="y [m]", aspect="equal")
    ax.set_title(f"{view.name}: {view.metrics.get('controller', '')}", fontsize=10)
    ax.plot(ref[:, 0], ref[:, 1], "-", color="tab:red", lw=4, alpha=0.3, label="reference")
    (trail,) = ax.plot([], [], "-", color="tab:blue", lw=1.0, label="end effector")
    (links,) = ax.plot([], [], "-o", color="0.2", lw=3, ms=5, label="arm")
    text = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", fontsize=9, family="monospace")
    moving = (trail, links, text)
    for artist in moving:
        artist.set_animated(True)
    ax.legend(loc="lower right", fontsize=8)
    stride = max(1, len(view.t_s) // 4000)  # the trail: at most ~4000 points drawn
    canvas.draw()
    still = canvas.copy_from_bbox(fig.bbox)
    for k in (int(i) for i in indices):
        trail.set_data(tip[: k + 1 : stride, 0], tip[: k + 1 : stride, 1])
        links.set_data([0.0, elbow[k, 0], tip[k, 0]], [0.0, elbow[k, 1], tip[k, 1]])
        label = " (measured angles)" if measured[k] else ""
        text.set_text(f"t = {view.t_s[k]:6.2f} s\n|e| = {err_mm[k]:7.2f} mm{label}")
        canvas.restore_region(still)
        for artist in moving:
            ax.draw_artist(artist)
        yield np.asarray(canvas.buffer_rgba())[:, :, :3].copy()


def write_animation(
    view: RunView, path: Path, options: ViewOptions
) -> tuple[FramePlan, int, tuple[int, int]]:
    """The frames of render_frames as ``path``: a GIF by Pillow, an MP4 by ffmpeg
    (host.studies.view_video). Returns the plan, the frames written and their size in
    pixels (width, height)."""
    plan = frame_plan(view, options)
    if options.fmt == "gif":
        return (plan, *_write_gif(view, plan, options.size_px, path))
    from host.studies.view_video import ffmpeg_exe, write_mp4

    exe = ffmpeg_exe()  # before any drawing: no ffmpeg is a ViewError
    frames = render_frames(view, plan.indices, options.size_px)
    return (plan, *write_mp4(frames, plan.fps, path, exe))


def _write_gif(
    view: RunView, plan: FramePlan, size_px: tuple[int, int], path: Path
) -> tuple[int, tuple[int, int]]:
    """The frames as a GIF, every one on one 64-colour palette (that of the last frame, whose
    trail is the whole path, rendered first), so colours do not flicker; each frame is held
    quantized (a byte a pixel) until the file is written."""
    from PIL import Image

    rendered = render_frames(view, [plan.indices[-1], *plan.indices], size_px)
    palette = Image.fromarray(next(rendered)).quantize(colors=64)
    frames = [
        Image.fromarray(f).quantize(palette=palette, dither=Image.Dither.NONE) for f in rendered
    ]
    frames[0].save(
        path,
        format="GIF",
        save_all=True,
        append_images=frames[1:],
        duration=round(1000 / plan.fps),
        loop=0,
    )
    return len(frames), frames[0].size


# --- everything ---------------------------------------------------------------------------


def _size(path: Path) -> str:
    size = path.stat().st_size
    return f"{size / 1e6:.1f} MB" if size >= 1e5 else f"{size / 1e3:.0f} kB"


def write_view(view: RunView, out: Path, options: ViewOptions) -> list[Written]:
    """The animation and report of ``view`` in ``out``; one Written per file."""
    from host.studies.view_report import write_report

    out.mkdir(parents=True, exist_ok=True)
    anim = out / f"arm.{options.fmt}"
    plan, frames, (w, h) = write_animation(view, anim, options)
    thinned = (
        f"; thinned to {options.max_frames} frames at {plan.fps:.3g} fps (asked "
        f"{options.fps:g} fps)"
        if plan.thinned
        else ""
    )
    fallback = int(view.drawn_q_rad()[1].sum())
    measured = f"; {fallback} cycles drawn from the measured angles" if fallback else ""
    written = [
        Written(
            anim,
            f"{anim}: {frames} frames, {w}x{h}, {plan.fps:.3g} fps, "
            f"{view.duration_s:g} s simulated at {options.speed:g}x{thinned}{measured} "
            f"({_size(anim)})",
        )
    ]
    files = write_report(view, out / VIEW_REPORT, anim.name, plan)
    written.append(
        Written(files.report, f"{files.report}: {files.figures} plots ({_size(files.report)})")
    )
    if files.script is not None:
        written.append(Written(files.script, f"{files.script}: plotly.js ({_size(files.script)})"))
    return written


def view_study(study: Path, options: ViewOptions) -> list[Written]:
    """Every run of a study folder that has a trace, each into its ``runs/<id>/view/``."""
    written: list[Written] = []
    for run_id in study_run_ids(study):
        written += write_view(load_study_run(study, run_id), study_view_dir(study, run_id), options)
    return written


def default_out(run_dir: Path) -> Path:
    """Where ``canarm view RUN_DIR`` writes without ``--out``."""
    return run_dir / VIEW_DIR
