"""``canarm view``: the animation and the HTML report of a recorded run, and of a study's runs.

Each test opens what the command wrote: the GIF's frames with Pillow, the report's plotly
figures parsed out of its ``Plotly.newPlot`` calls, and its metrics table.
"""

from __future__ import annotations

import base64
import csv
import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image, ImageSequence

from host.config import HostConfig
from host.run.output import TRACE_COLUMNS
from host.studies import report as compare_report
from host.studies.campaign.report import write_report as write_faults_report
from host.studies.view import RunView, ViewOptions, frame_plan
from host.studies.view_links import view_link

ROOT = Path(__file__).resolve().parents[1]
ENTRY = "import sys; sys.argv[0] = 'canarm'; from host.program import entry; entry()"
CANARM = [sys.executable, "-c", ENTRY]
PERIOD_S = 0.001


def _canarm(
    *args: str, timeout: float = 300, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [*CANARM, *args], cwd=ROOT, capture_output=True, text=True, timeout=timeout, env=env
    )


def _synthetic_run(path: Path, duration_s: float = 2.0, nan_from_s: float | None = None) -> Path:
    """A run directory as ``canarm play`` leaves it: q1 turns from 0 to pi/2 rad (q2 fixed
    at 0.5 rad), the true state 2 mrad behind the reference; from ``nan_from_s`` on the true
    state is unknown (NaN) and only the measured one is there."""
    path.mkdir(parents=True)
    n = round(duration_s / PERIOD_S)
    t = np.arange(n) * PERIOD_S
    q_ref = np.column_stack([np.linspace(0, math.pi / 2, n), np.full(n, 0.5)])
    q = q_ref - 0.002
    q_meas = q + 1e-4
    if nan_from_s is not None:
        q[t >= nan_from_s] = np.nan
    cols = {
        "t": t,
        "q1_ref": q_ref[:, 0],
        "q2_ref": q_ref[:, 1],
        "q1": q[:, 0],
        "q2": q[:, 1],
        "dq1": np.gradient(q[:, 0], t),
        "dq2": np.zeros(n),
        "q1_meas": q_meas[:, 0],
        "q2_meas": q_meas[:, 1],
        "dq1_meas": np.zeros(n),
        "dq2_meas": np.zeros(n),
        "tau1": 10 * np.sin(t),
        "tau2": np.cos(t),
    }
    with open(path / "trace.csv", "w", encoding="utf-8") as fh:
        fh.write(",".join(TRACE_COLUMNS) + "\n")
        for k in range(n):
            fh.write(",".join(f"{cols[c][k]:.17g}" for c in TRACE_COLUMNS) + "\n")
    metrics = {
        "controller": "ctpd",
        "control_period_s": PERIOD_S,
        "cycles": n,
        "partial": nan_from_s is not None,
        "stop_reason": "stopped by a test" if nan_from_s is not None else "",
        "rms_cartesian_error_m": 0.00123456789,
        "held_cycles": 0,
        "degraded": ["held feedback on 3% of cycles"] if nan_from_s is not None else [],
        "drive_limits": {"0": {"torque_limited_cycles": 2}},
    }
    (path / "metrics.json").write_text(json.dumps(metrics), encoding="utf-8")
    return path


def _frames(gif: Path) -> list[np.ndarray]:
    with Image.open(gif) as im:
        assert im.size == (640, 480)
        return [np.asarray(f.convert("RGB"), dtype=float) for f in ImageSequence.Iterator(im)]


def _dark(frame: np.ndarray) -> np.ndarray:
    """The pixels of the links (drawn 0.2 grey: 51 of 255; the text and axes are black)."""
    return (np.abs(frame - 51).max(axis=2) < 25).astype(float)


def _assert_arm_moves(frames: list[np.ndarray]) -> None:
    """No frame is blank, and the links' pixels of the last frame are mostly elsewhere than
    the first's (a still arm draws the very same pixels: a share of 0; the base, its marker
    and the legend's line stay put)."""
    for f in frames:
        assert f.std() > 10, "a blank frame"
    first, last = _dark(frames[0]) > 0, _dark(frames[-1]) > 0
    assert first.sum() > 200 and last.sum() > 200  # two 3-px links of ~150 px each, at least
    moved = 1 - (first & last).sum() / (first | last).sum()
    assert moved > 0.5, moved


def _decode(value: Any) -> np.ndarray:
    if isinstance(value, dict) and "bdata" in value:  # plotly's typed-array encoding
        return np.frombuffer(base64.b64decode(value["bdata"]), dtype=np.dtype(value["dtype"]))
    return np.asarray(value, dtype=float)


def _plotly_figures(page: str) -> list[tuple[list[dict[str, Any]], dict[str, Any]]]:
    """Every ``Plotly.newPlot(id, data, layout, ...)`` of the page: (data, layout)."""
    dec = json.JSONDecoder()
    out = []
    pos = page.find("Plotly.newPlot(")
    while pos >= 0:
        i = pos + len("Plotly.newPlot(")
        parsed = []
        for _ in range(3):
            while page[i] in " \n\t,":
                i += 1
            value, i = dec.raw_decode(page, i)
            parsed.append(value)
        out.append((parsed[1], parsed[2]))
        pos = page.find("Plotly.newPlot(", i)
    return out


def _assert_no_empty_axes(page: str, expected_titles: set[str]) -> None:
    figures = _plotly_figures(page)
    assert figures
    titles: set[str] = set()
    for data, layout in figures:
        axes = [k for k in layout if k.startswith("yaxis")]
        assert axes
        for axis in axes:
            ref = "y" + axis[len("yaxis") :]
            traces = [d for d in data if d.get("yaxis", "y") == ref]
            assert any(np.isfinite(_decode(d["y"])).any() for d in traces), (axis, layout)
        for d in data:
            assert len(_decode(d["x"])) == len(_decode(d["y"])) > 1
        titles |= {a["text"] for a in layout.get("annotations", [])}
    assert expected_titles <= titles, titles


def test_view_of_a_run_directory(tmp_path: Path) -> None:
    run = _synthetic_run(tmp_path / "run")
    res = _canarm("view", str(run))
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    out = run / "view"
    assert [line.split(":")[0] for line in lines] == [
        str(out / "arm.gif"),
        str(out / "report.html"),
        str(out / "plotly.min.js"),
    ]
    assert "40 frames, 640x480, 20 fps, 2 s simulated at 1x" in lines[0]
    frames = _frames(out / "arm.gif")
    assert len(frames) == 40  # 2 s x 20 fps / speed 1
    with Image.open(out / "arm.gif") as im:
        assert im.info["duration"] == 50  # ms a frame: 20 fps
    _assert_arm_moves(frames)
    page = (out / "report.html").read_text(encoding="utf-8")
    assert '<img src="arm.gif"' in page and '<script src="plotly.min.js">' in page
    assert page.count("<script src=") == 1  # plotly.js once, beside the page
    _assert_no_empty_axes(
        page, {"joint 1", "joint 2", "joint 1 error", "end effector", "joint 2 torque"}
    )
    assert "<th>rms_cartesian_error_m</th><td>0.00123457</td>" in page
    assert "<summary>drive_limits</summary>" in page
    assert "the run directory does not record the arm" in page
    assert 'class="banner"' not in page  # neither partial nor degraded

    # again: the same plotly.js is there, so not written again; --speed 2: half the frames
    res = _canarm("view", str(run), "--speed", "2", "--out", str(tmp_path / "fast"))
    assert res.returncode == 0, res.stderr
    assert len(_frames(tmp_path / "fast" / "arm.gif")) == 20


def test_a_partial_run_without_the_true_state_is_drawn_from_the_measured(tmp_path: Path) -> None:
    run = _synthetic_run(tmp_path / "run", duration_s=1.0, nan_from_s=0.5)
    res = _canarm("view", str(run), "--fps", "10", "--size", "320x240")
    assert res.returncode == 0, res.stderr
    assert "10 frames, 320x240, 10 fps" in res.stdout
    assert "500 cycles drawn from the measured angles" in res.stdout
    with Image.open(run / "view" / "arm.gif") as im:
        assert im.size == (320, 240) and im.n_frames == 10
    page = (run / "view" / "report.html").read_text(encoding="utf-8")
    assert '<div class="banner">Partial run: stopped by a test</div>' in page
    assert '<div class="banner">Degraded: held feedback on 3% of cycles</div>' in page
    _assert_no_empty_axes(page, {"joint 1", "end effector"})


def test_a_long_run_is_thinned_to_the_frame_limit() -> None:
    n = 60_000  # 60 s at 1 kHz: 1200 frames at 20 fps, over the limit
    t = np.arange(n) * PERIOD_S
    q = np.zeros((n, 2))
    arm = HostConfig().arm
    view = RunView("long", "test", t, q, q, arm, "", PERIOD_S, {})
    plan = frame_plan(view, ViewOptions())
    assert plan.thinned and len(plan.indices) == 600 and plan.fps == pytest.approx(10.0)
    assert plan.indices[1] == 100 and plan.indices[-1] == 59_900  # one every 0.1 s
    plan = frame_plan(view, ViewOptions(speed=4.0))  # 60 s at 4x: 300 frames, at 20 fps
    assert not plan.thinned and len(plan.indices) == 300 and plan.fps == 20.0


@pytest.mark.parametrize(
    ("args", "says"),
    [
        (["view", "{tmp}/nothing"], "no such directory"),
        (["view", "{tmp}/empty"], "neither a run directory"),
        (["view", "{tmp}/header"], "is empty"),
        (["view", "{tmp}/garbage"], "cannot read it as a canarm trace"),
        (["view", "{tmp}/sweep"], "keep no trace"),
        (["view", "{tmp}/header", "--fps", "0"], "--fps"),
        (["view", "{tmp}/header", "--size", "big"], "--size"),
        (["view", "{tmp}/header", "--format", "avi"], "--format"),
    ],
)
def test_bad_input_is_one_line_and_a_failure(tmp_path: Path, args: list[str], says: str) -> None:
    (tmp_path / "empty").mkdir()
    (tmp_path / "header").mkdir()
    (tmp_path / "header" / "trace.csv").write_text(",".join(TRACE_COLUMNS) + "\n")
    (tmp_path / "garbage").mkdir()
    (tmp_path / "garbage" / "trace.csv").write_text("t,q1\n0,1,2,3\nx\n")
    (tmp_path / "sweep" / "runs").mkdir(parents=True)
    (tmp_path / "sweep" / "runs" / "abc.json").write_text("{}")
    res = _canarm(*(a.format(tmp=tmp_path) for a in args))
    assert res.returncode == 2, res
    assert res.stdout == ""
    assert len(res.stderr.splitlines()) == 1 and res.stderr.startswith("canarm: error: ")
    assert says in res.stderr, res.stderr


def _study(tmp_path: Path) -> Path:
    """A faults folder as the campaign leaves it: a run with a trace and a crashed one
    without; the arm recorded in the run's spec is a small one (0.4 m and 0.3 m links)."""
    study = tmp_path / "faults"
    runs = study / "runs"
    runs.mkdir(parents=True)
    n = 1000
    t = np.arange(n) * PERIOD_S
    q_ref = np.column_stack([np.linspace(0, 2.0, n), np.full(n, 0.8)])
    held = np.zeros((n, 2), dtype=np.int32)
    held[400:420, 0] = np.arange(1, 21)
    np.savez_compressed(runs / "lockstep-drop-0.05.npz", t=t, q_ref=q_ref, q=q_ref, held=held)
    arm = {"l1_m": 0.4, "l2_m": 0.3, "m1_kg": 1.0, "m2_kg": 1.0, "lc1_m": 0.2, "lc2_m": 0.15}
    arm |= {"ic1_kgm2": 0.01, "ic2_kgm2": 0.01}
    rows = [
        {"fault": "drop", "level": "0.05", "mode": "lockstep", "status": "survived"},
        {"fault": "delay", "level": "5 ms", "mode": "lockstep", "status": "crashed"},
    ]
    rows[0] |= {"run_id": "lockstep-drop-0.05", "held_cycles": 20, "rms_cartesian_error_mm": 0.5}
    rows[1] |= {"run_id": "lockstep-delay-5ms", "stop_reason": "could not run: a test"}
    for row in rows:
        record = {"run_id": row["run_id"], "spec": {"inputs": {"host": {"arm": arm}}}, "row": row}
        (runs / f"{row['run_id']}.json").write_text(json.dumps(record))
    write_faults_report(study, rows, True, "test")
    return study


def test_a_studys_report_links_each_run_to_its_view(tmp_path: Path) -> None:
    study = _study(tmp_path)
    report = (study / "report.md").read_text(encoding="utf-8")
    link = "runs/lockstep-drop-0.05/view/report.html"
    row = next(line for line in report.splitlines() if line.startswith("| drop "))
    assert row.endswith(f"| [view]({link}) |")
    crashed = next(line for line in report.splitlines() if line.startswith("| delay "))
    assert crashed.endswith("| – |")  # no trace kept: no link
    assert "which `canarm view` of this report's folder writes" in report
    assert report.count("\n| ") == 3  # the header and the two runs: no line more

    res = _canarm("view", str(study))
    assert res.returncode == 0, res.stderr
    assert (study / link).is_file()  # the link resolves now
    assert res.stdout.splitlines()[0].startswith(str(study / "runs/lockstep-drop-0.05/view/arm"))
    assert "20 frames" in res.stdout  # 1 s x 20 fps
    page = (study / link).read_text(encoding="utf-8")
    assert "links 0.4 m and 0.3 m" in page  # the arm the run recorded
    assert "the study keeps no torques of its runs" in page
    _assert_no_empty_axes(page, {"joint 1", "held feedback", "Cartesian error"})
    assert '<div class="banner">' not in page  # survived
    _assert_arm_moves(_frames(study / "runs/lockstep-drop-0.05/view/arm.gif"))
    res = _canarm("view", str(study), "--out", str(tmp_path / "x"))
    assert res.returncode == 2 and "is a study folder" in res.stderr


def test_the_compare_report_links_the_rows_that_kept_a_trace(tmp_path: Path) -> None:
    (tmp_path / "runs").mkdir()
    np.savez_compressed(tmp_path / "runs" / "a.npz", t=np.zeros(1))
    rows = [
        {"run_id": "a", "controller": "ctpd", "preset": "default", "status": "ok"},
        {"run_id": "b", "controller": "smc", "preset": "tuned", "status": "error"},
    ]
    lines = compare_report._table(rows, out=tmp_path)
    assert lines[2].startswith("| [ctpd (default)](runs/a/view/report.html) | ok |")
    assert lines[3].startswith("| smc (tuned) | error |")
    assert view_link(tmp_path, "a") == "runs/a/view/report.html"
    assert view_link(tmp_path, "b") is None


@pytest.mark.crossprocess
def test_view_of_a_real_lockstep_run(tmp_path: Path) -> None:
    run = tmp_path / "run"
    res = _canarm("play", "--duration", "2", "--out", str(run), "--quiet")
    assert res.returncode == 0, res.stderr
    res = _canarm("view", str(run))
    assert res.returncode == 0, res.stderr
    frames = _frames(run / "view" / "arm.gif")
    assert len(frames) == 40  # 2 s x 20 fps
    _assert_arm_moves(frames)  # the circle's first half: the tip moves 0.6 m
    page = (run / "view" / "report.html").read_text(encoding="utf-8")
    _assert_no_empty_axes(
        page, {"joint 1", "joint 2 error", "end effector", "Cartesian error", "joint 1 torque"}
    )
    assert "the arm the run recorded (run.mcap: links 1 m and 1 m)" in page
    metrics = json.loads((run / "metrics.json").read_text())
    for key in ("rms_cartesian_error_m", "max_joint_error_rad", "frames_sent"):
        value = metrics[key]
        cell = f"{value:.6g}" if isinstance(value, float) else str(value)
        assert f"<th>{key}</th><td>{cell}</td>" in page, key


@pytest.mark.crossprocess
def test_view_of_a_fault_campaign_through_the_bench(tmp_path: Path) -> None:
    from host.cli.faults import faults_command
    from host.studies.campaign import CampaignRun

    out = tmp_path / "faults"
    runs = [CampaignRun("none", "baseline", "", duration_s=0.5)]
    assert faults_command(out, True, 1, runs=runs) == 0
    link = f"runs/{runs[0].run_id}/view/report.html"
    assert f"[view]({link})" in (out / "report.md").read_text(encoding="utf-8")
    res = _canarm("view", str(out))
    assert res.returncode == 0, res.stderr
    assert "10 frames" in res.stdout  # 0.5 s x 20 fps
    page = (out / link).read_text(encoding="utf-8")
    _assert_no_empty_axes(page, {"joint 1", "end effector"})
    assert "the arm the run recorded (the default host config: links 1 m and 1 m)" in page


def _run_log(path: Path, n: int) -> None:
    """A ``run.mcap`` with host.run.channels' topics: /arm/state (joint 2 held on cycles
    300-309) and a controller's diagnostics (a scalar and a joint-wise pair)."""
    from mcap.writer import Writer

    from host.run.channels import TOPIC_STATE, controller_topic, schema

    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        state_schema = json.dumps(schema(TOPIC_STATE)).encode()
        state = w.register_channel(
            TOPIC_STATE, "json", w.register_schema("state", "jsonschema", state_schema)
        )
        ctrl = w.register_channel(
            controller_topic("ctpd"), "json", w.register_schema("ctpd", "jsonschema", b"{}")
        )
        for k in range(n):
            t_ns = k * 1_000_000
            held = k - 299 if 300 <= k < 310 else 0
            msg = {"t": k * PERIOD_S, "q1": 0.0, "held1": 0, "held2": held}
            w.add_message(state, t_ns, json.dumps(msg).encode(), t_ns)
            diag = {"t": k * PERIOD_S, "s_norm": math.sin(k / 100), "u_1": 1.0, "u_2": None}
            w.add_message(ctrl, t_ns, json.dumps(diag).encode(), t_ns)
        w.finish()


def test_the_run_log_adds_the_held_feedback_and_the_diagnostics(tmp_path: Path) -> None:
    run = _synthetic_run(tmp_path / "run", duration_s=0.5)
    _run_log(run / "run.mcap", 500)
    res = _canarm("view", str(run))
    assert res.returncode == 0, res.stderr
    page = (run / "view" / "report.html").read_text(encoding="utf-8")
    assert "no run.mcap" not in page and "cannot be read" not in page
    # u_2 is all null: its panel would be empty, and is left out (said so)
    _assert_no_empty_axes(page, {"held feedback", "ctpd.s_norm", "ctpd.u_1"})
    assert "no finite data for ctpd.u_2 (left out)" in page
    held = next(d for data, _ in _plotly_figures(page) for d in data if d.get("name") == "joint 2")
    assert _decode(held["y"]).max() == 10 and np.count_nonzero(_decode(held["y"])) == 10


SWEEP_SPEC = """[sweep]
name = "two"
metrics = ["rms_cartesian_error_full_m"]

[fixed]
controller = "ctpd"
duration_s = 0.5

[grid]
model_error = [0.0, 0.1]
"""


@pytest.mark.crossprocess
def test_a_sweeps_runs_keep_traces_that_its_table_links_to_their_views(tmp_path: Path) -> None:
    spec = tmp_path / "two.toml"
    spec.write_text(SWEEP_SPEC, encoding="utf-8")
    out = tmp_path / "sweep"
    res = _canarm("sweep", str(spec), "--out", str(out), "--workers", "1", "--quiet")
    assert res.returncode == 0, res.stderr
    assert f"canarm view {out}" in res.stdout
    with open(out / "sweep.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2
    for row in rows:
        assert row["view"] == f"runs/{row['key']}/view/report.html"
        with np.load(out / "runs" / f"{row['key']}.npz") as npz:
            assert {"t", "q_ref", "q", "tau"} <= set(npz.files)
            assert len(npz["t"]) == 500  # 0.5 s at 1 kHz
    res = _canarm("view", str(out))
    assert res.returncode == 0, res.stderr
    assert res.stdout.count("10 frames") == 2  # 0.5 s x 20 fps, each run
    page = (out / rows[1]["view"]).read_text(encoding="utf-8")
    assert "the arm the run recorded (its record: links 1 m and 1 m)" in page
    _assert_no_empty_axes(page, {"joint 1", "end effector", "joint 1 torque"})
    assert "<th>model_error</th><td>0.1</td>" in page  # the run's own row

    bare = tmp_path / "bare"
    res = _canarm("sweep", str(spec), "--out", str(bare), "--workers", "1", "--no-traces", "-q")
    assert res.returncode == 0, res.stderr
    assert not list((bare / "runs").glob("*.npz"))
    with open(bare / "sweep.csv", newline="") as fh:
        assert [r["view"] for r in csv.DictReader(fh)] == ["", ""]
    res = _canarm("view", str(bare))
    assert res.returncode == 2 and "--no-traces" in res.stderr and "\n" == res.stderr[-1:]
    assert res.stderr.count("\n") == 1
