"""``canarm compare`` and ``canarm faults`` are resumable: every finished run's row is kept
next to its trace (``runs/<id>.json``), a second invocation reuses it instead of running it
again, and an interrupted one writes its CSV (and the campaign its report, marked as
interrupted) from the runs that finished.

Most tests run the real batch machinery (the worker pool, the row files, the resume and
interrupt logic) with a stand-in for the bench run, quick and deterministic, that counts its
executions in files (runs execute in worker processes) and can be told, per run, to fail
to start or to be hit by a Ctrl-C half way. Two tests at the end use the real bench."""

from __future__ import annotations

import csv
import dataclasses
import functools
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import uuid
from collections import Counter
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np
import pytest

import host.studies.campaign.execution
import host.studies.compare.execution
import host.studies.identity
from host.cli.faults import faults_command
from host.config import HostConfig, JointConfig
from host.controllers import _REGISTRY
from host.run.loop import RunSettings
from host.studies.campaign import CampaignRun, run_campaign
from host.studies.compare import BatchInterrupted, RunSpec, run_compare, run_in_workers
from host.studies.inputs import StudyInputs

# --- the stand-in runs ---------------------------------------------------------------------


def _begin(out: Path, run_id: str) -> str:
    """Count one execution of ``run_id``; the test's order for it, if any (used up)."""
    marks = out / "executed"
    marks.mkdir(exist_ok=True)
    (marks / f"{run_id}.{uuid.uuid4().hex}").write_text("")
    order = out / "orders" / run_id
    if not order.exists():
        return ""
    what = order.read_text()
    order.unlink()
    if what == "ctrl-c":  # as a terminal's Ctrl-C reaches the workers during a run
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(10)
        raise AssertionError("the run was not interrupted")
    return what


def _executions(out: Path) -> Counter[str]:
    return Counter(p.name.rsplit(".", 1)[0] for p in (out / "executed").glob("*"))


def _order(out: Path, run_id: str, what: str) -> None:
    (out / "orders").mkdir(parents=True, exist_ok=True)
    (out / "orders" / run_id).write_text(what)


def fake_compare(spec: RunSpec, out: Path) -> dict[str, Any]:
    what = _begin(out, spec.run_id)
    base = {
        "controller": spec.controller,
        "preset": spec.preset,
        "case": spec.case,
        "amplitude": spec.amplitude,
        "model_error": spec.model_error,
        "run_id": spec.run_id,
        "kind": spec.kind,
        "trajectory": spec.trajectory,
        "overrides": "",
    }
    if what == "error":  # (next to a trace an earlier run of it left)
        np.savez_compressed(out / "runs" / f"{spec.run_id}.npz", t=np.arange(3.0))
        return {**base, "status": "error", "stop_reason": "could not start"}
    if what == "trace-then-ctrl-c":  # the Ctrl-C lands between its trace and its row
        np.savez_compressed(out / "runs" / f"{spec.run_id}.npz", t=np.arange(spec.duration_s))
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(10)
        raise AssertionError("the run was not interrupted")
    time.sleep(0.25 * spec.duration_s)
    np.savez_compressed(out / "runs" / f"{spec.run_id}.npz", t=np.arange(3.0))
    x = (len(spec.run_id) + spec.case) * 1e-4 + spec.duration_s * 1e-6
    row = {
        **base,
        "amplitude_value": 2.285,
        "status": "ok",
        "rms_cartesian_error_m": x,
        "rms_cartesian_error_full_m": 2 * x,
        "hf_torque_power_fraction": math.nan,  # as a run whose torque never varied
        "cycles": int(spec.duration_s * 1000),
        "wall_time_s": 0.25,
        "stop_reason": "",
    }
    if spec.kind == "closed":
        row["laps"] = [
            {"index": k, "t_start_s": 8.0 * k, "t_end_s": 8.0 * (k + 1), "complete": k < 1,
             "max_cartesian_error_m": x * (k + 2), "rms_cartesian_error_m": math.nan}
            for k in range(2)
        ]  # fmt: skip
    return row


def fake_campaign(spec: CampaignRun, out: Path, rt_priority: int | None) -> dict[str, Any]:
    what = _begin(out, spec.run_id)
    row: dict[str, Any] = {
        "fault": spec.fault,
        "level": spec.level,
        "mode": spec.mode,
        "onset_s": spec.onset_s,
        "run_id": spec.run_id,
        "fault_text": spec.faults,
    }
    if what == "could-not-run":  # (next to a trace an earlier run of it left)
        np.savez_compressed(out / "runs" / f"{spec.run_id}.npz", t=np.zeros(1))
        return {**row, "status": "crashed", "stop_reason": "could not run: no emulator"}
    time.sleep(0.2 * spec.duration_s)
    n = 50
    t = np.arange(n) * 1e-3
    q_ref = np.stack([0.3 + 0.1 * t, 0.6 - 0.1 * t], axis=1)
    q = q_ref + (1e-4 * (1 + len(spec.faults))) * np.ones((n, 2))
    np.savez_compressed(out / "runs" / f"{spec.run_id}.npz", t=t, q_ref=q_ref, q=q, held=q * 0)
    err_mm = 0.1 * (1 + len(spec.faults))
    row.update(
        status="survived",
        detect_s=None,
        safe_s=None,
        rms_cartesian_error_mm=err_mm,
        max_cartesian_error_mm=2 * err_mm,
        frames_lost=len(spec.faults),
        faults_injected=len(spec.faults),
        held_cycles=0,
        step_retries=0,
        cycles=n,
        stop_reason="",
        wall_time_s=0.2,
    )
    if what == "crash":  # it ran, with a trace, and then the emulator died
        row.update(status="crashed", stop_reason="the emulator died")
    return row


# --- the batches ---------------------------------------------------------------------------

SPECS = [
    RunSpec("smc", "tuned", 2, "a2", 0.1, duration_s=1.0),
    RunSpec("smc", "tuned", 1, "a1", 0.0, duration_s=1.0),
    RunSpec("ctpd", "default", 2, "a2", 0.1, duration_s=1.0),
    RunSpec("ctpd", "default", 1, "a3", 0.0, duration_s=1.0),
    RunSpec("at2fsmc", "tuned", 2, "a2", 0.1, "figure8", 2.0, "closed"),
    RunSpec("smc", "paper", 2, "a2", 0.1, duration_s=1.0),
]
IDS = [s.run_id for s in SPECS]

CAMPAIGN = [
    CampaignRun("none", "baseline", "", duration_s=1.0),
    CampaignRun("drop", "0.05", "drop=0.05", duration_s=1.0),
    CampaignRun("delay", "5 ms", "delay_s=0.005", duration_s=1.0),
    CampaignRun("payload", "1 kg", "payload=0.3:1", duration_s=1.0, onset_s=0.3),
    CampaignRun("none", "baseline", "", "realtime", 1.0),
]
CAMPAIGN_IDS = [s.run_id for s in CAMPAIGN]


def _compare(out: Path, specs: list[RunSpec] = SPECS, **kw: Any) -> list[dict[str, Any]]:
    return run_compare(out, workers=2, specs=specs, run=fake_compare, **kw)


def _faults(out: Path, runs: list[CampaignRun] = CAMPAIGN, workers: int = 2) -> int:
    return faults_command(out, False, workers, runs=runs, run=fake_campaign)


def _read(path: Path) -> list[dict[str, str]]:
    with open(path, newline="", encoding="utf-8") as fh:
        return list(csv.DictReader(fh))


def _outputs(out: Path, *names: str) -> dict[str, bytes]:
    return {n: (out / n).read_bytes() for n in names}


def _stored(out: Path) -> dict[str, dict[str, Any]]:
    return {p.stem: json.loads(p.read_text()) for p in (out / "runs").glob("*.json")}


# --- compare ---------------------------------------------------------------------------------


def test_compare_again_runs_nothing_and_gives_the_same_rows(tmp_path: Path) -> None:
    out = tmp_path / "compare"
    seen: list[tuple[int, int, str]] = []
    first = _compare(out, progress=lambda d, n, r: seen.append((d, n, r["run_id"])))
    assert _executions(out) == Counter(IDS)
    assert [r["run_id"] for r in first] == IDS  # matrix order
    assert sorted(d for d, _, _ in seen) == list(range(1, 7)) and {n for _, n, _ in seen} == {6}
    csvs = _outputs(out, "results.csv", "closed_curve.csv")
    stored = _stored(out)
    assert set(stored) == set(IDS)
    record = stored[IDS[0]]
    assert record["spec"]["duration_s"] == 1.0 and record["spec"]["controller"] == "smc"
    assert "[[disturbance]]" in record["spec"]["scenario"]["text"]
    # what it resolved to, recorded too: the built-in base's text, the gains, the settings
    (base,) = record["spec"]["scenario"]["bases"]
    assert base["base"] == "default" and "[physics]" in base["text"]
    assert record["spec"]["gains"]["kv_per_s"] == [5.0, 5.0]
    assert record["spec"]["settings"]["rate_hz"] == 1000.0
    assert record["spec"]["initial_error_rad"] == [0.05, -0.05]
    assert record["spec"]["code"]["canarm"] and record["spec"]["code"]["source_sha256"]
    trace = out / "runs" / f"{IDS[0]}.npz"
    assert record["trace"]["size"] == trace.stat().st_size and len(record["trace"]["sha256"]) == 64
    assert record["row"]["hf_torque_power_fraction"] is None  # NaN: an empty cell either way
    assert not list((out / "runs").glob(".*"))  # no temporary file left behind

    seen.clear()
    reused: list[tuple[int, int]] = []
    again = _compare(
        out,
        progress=lambda d, n, r: seen.append((d, n, r["run_id"])),
        on_start=lambda n, k: reused.append((n, k)),
    )
    assert _executions(out) == Counter(IDS)  # nothing ran again
    assert again == first
    assert _outputs(out, "results.csv", "closed_curve.csv") == csvs
    assert _stored(out) == stored
    assert reused == [(6, 6)]
    assert seen == [(k + 1, 6, rid) for k, rid in enumerate(IDS)]  # reused runs count as done
    rows = _read(out / "results.csv")
    assert [r["run_id"] for r in rows] == [i for i in IDS if i.startswith("matrix-")]
    assert rows[0]["hf_torque_power_fraction"] == ""
    laps = _read(out / "closed_curve.csv")
    assert [(r["cycle"], r["complete"]) for r in laps] == [("0", "True"), ("1", "False")]


def test_interrupted_compare_keeps_what_finished_and_resumes_only_the_rest(
    tmp_path: Path,
) -> None:
    out = tmp_path / "compare"

    def ctrl_c_after_the_first(done: int, total: int, row: dict[str, Any]) -> None:
        raise KeyboardInterrupt

    with pytest.raises(BatchInterrupted) as caught:
        _compare(out, progress=ctrl_c_after_the_first)
    finished = [r["run_id"] for r in caught.value.rows]
    assert caught.value.total == 6 and 1 <= len(finished) < 6
    assert finished == [i for i in IDS if i in finished]  # in matrix order
    # what was going when the interrupt came finished and was kept; nothing else started
    assert _executions(out) == Counter(finished)
    assert set(_stored(out)) == set(finished)
    rows = _read(out / "results.csv")
    assert [r["run_id"] for r in rows] == [i for i in finished if i.startswith("matrix-")]
    assert (out / "closed_curve.csv").exists()

    resumed = _compare(out)
    assert _executions(out) == Counter(IDS)  # each run ran once, in one call or the other
    whole = tmp_path / "whole"
    assert resumed == _compare(whole)  # as if it had never been interrupted
    names = ("results.csv", "closed_curve.csv")
    assert _outputs(out, *names) == _outputs(whole, *names)


def test_a_row_recorded_for_another_spec_or_without_its_trace_is_not_reused(
    tmp_path: Path,
) -> None:
    out = tmp_path / "compare"
    _order(out, IDS[1], "error")  # could not start: recorded, tried again next time
    first = _compare(out)
    assert first[1]["status"] == "error" and _stored(out)[IDS[1]]["row"]["status"] == "error"
    # the same run id, another run: twice as long, the same id
    longer = [*SPECS[:3], RunSpec("ctpd", "default", 1, "a3", 0.0, duration_s=2.0), *SPECS[4:]]
    assert longer[3].run_id == IDS[3]
    (out / "runs" / f"{IDS[2]}.npz").unlink()  # a finished run whose trace is gone
    (out / "runs" / f"{IDS[5]}.json").write_text('{"run_id": "matrix-smc-pa')  # torn
    rows = _compare(out, longer)
    assert _executions(out) - Counter(IDS) == Counter([IDS[1], IDS[2], IDS[3], IDS[5]])
    assert rows[1]["status"] == "ok"
    assert rows[3]["cycles"] == 2000 and _stored(out)[IDS[3]]["spec"]["duration_s"] == 2.0
    # and back: the run of 1 s is not the one recorded now
    _compare(out)
    assert _executions(out)[IDS[3]] == 3 and sum(_executions(out).values()) == 11


def _retuned(monkeypatch: pytest.MonkeyPatch, controller: str, preset: str, **gains: Any) -> None:
    """As if ``preset`` had been re-tuned (scripts/tune.py, then its new gains in the code)."""
    entry = _REGISTRY[controller]
    presets = {**entry.presets, preset: dataclasses.replace(entry.presets[preset], **gains)}
    monkeypatch.setitem(
        _REGISTRY, controller, dataclasses.replace(entry, presets=MappingProxyType(presets))
    )


def _edited_default(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """As if the emulator's built-in ``default`` scenario had been edited."""
    builtin = host.studies.identity.builtin_scenarios_dir()
    assert builtin is not None
    edited = tmp_path / "scenarios"
    shutil.copytree(builtin, edited)
    text = (edited / "default.toml").read_text()
    (edited / "default.toml").write_text(text.replace("substep_hz = 8000", "substep_hz = 16000"))
    assert (edited / "default.toml").read_text() != text
    monkeypatch.setattr(host.studies.identity, "builtin_scenarios_dir", lambda: edited)


FEW = [
    RunSpec("smc", "tuned", 2, "a2", 0.1, duration_s=0.4),
    RunSpec("ctpd", "default", 1, "a3", 0.0, duration_s=0.4),
]
FEW_IDS = [s.run_id for s in FEW]


@pytest.mark.parametrize(
    "change",
    ["gains", "settings", "initial error", "built-in base", "host config", "code"],
)
def test_a_run_that_would_resolve_differently_under_the_same_spec_runs_again(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, change: str
) -> None:
    """The same spec and run id, but what it resolves to has changed: a re-tuned preset's
    gains, the run settings' defaults, the initial error, the built-in scenario the world
    starts from, the host config, the code. The rows no longer apply: those runs run again
    (and, once run, are reused again)."""
    out = tmp_path / "compare"
    _compare(out, FEW)
    assert _executions(out) == Counter(FEW_IDS)
    rerun = FEW_IDS
    again = FEW
    if change == "gains":
        _retuned(monkeypatch, "smc", "tuned", kv_per_s=(6.0, 6.0))
        rerun = FEW_IDS[:1]  # the ctpd run's gains are what they were
    elif change == "settings":
        monkeypatch.setattr(
            host.studies.compare.execution,
            "RunSettings",
            functools.partial(RunSettings, rate_hz=500.0),
        )
    elif change == "initial error":
        monkeypatch.setattr(
            host.studies.compare.execution, "_initial_error", lambda spec: (0.1, -0.1)
        )
    elif change == "built-in base":
        _edited_default(monkeypatch, tmp_path)
    elif change == "host config":
        host_config = HostConfig(joints=(JointConfig(0, torque_limit_nm=50.0), JointConfig(1)))
        again = [dataclasses.replace(s, inputs=StudyInputs(host=host_config)) for s in FEW]
    else:
        code = {**host.studies.identity.code_identity(), "source_sha256": "another tree"}
        monkeypatch.setattr(host.studies.compare.execution, "code_identity", lambda: code)
    _compare(out, again)
    assert _executions(out) == Counter(FEW_IDS) + Counter(rerun)
    _compare(out, again)
    assert _executions(out) == Counter(FEW_IDS) + Counter(rerun)


def test_a_row_whose_trace_is_not_the_one_recorded_is_not_reused(tmp_path: Path) -> None:
    out = tmp_path / "compare"
    _compare(out, FEW)
    # another trace under its name (a run of another spec, a copy from elsewhere)
    np.savez_compressed(out / "runs" / f"{FEW_IDS[0]}.npz", t=np.arange(7.0))
    _compare(out, FEW)
    assert _executions(out) == Counter(FEW_IDS) + Counter(FEW_IDS[:1])
    with np.load(out / "runs" / f"{FEW_IDS[0]}.npz") as trace:
        assert len(trace["t"]) == 3  # the run's own again


def test_an_interrupt_between_a_runs_trace_and_its_row_pairs_no_row_with_that_trace(
    tmp_path: Path,
) -> None:
    """A run of another spec under the same id, interrupted after it wrote its trace and
    before its row: the old row was deleted before it started, so the old spec is not
    reused next to the new trace; it runs again."""
    out = tmp_path / "compare"
    _compare(out, FEW)
    longer = [dataclasses.replace(FEW[0], duration_s=0.8), FEW[1]]
    assert longer[0].run_id == FEW_IDS[0]
    _order(out, FEW_IDS[0], "trace-then-ctrl-c")
    with pytest.raises(BatchInterrupted) as caught:
        _compare(out, longer)
    assert [r["run_id"] for r in caught.value.rows] == FEW_IDS[1:]  # reused
    assert not (out / "runs" / f"{FEW_IDS[0]}.json").exists()  # the old row is gone
    assert (out / "runs" / f"{FEW_IDS[0]}.npz").exists()  # the new trace, with no row
    rows = _compare(out, FEW)
    assert _executions(out) == Counter(FEW_IDS) + Counter([FEW_IDS[0]] * 2)
    assert rows[0]["cycles"] == 400
    with np.load(out / "runs" / f"{FEW_IDS[0]}.npz") as trace:
        assert len(trace["t"]) == 3


def _double(x: int) -> dict[str, Any]:
    time.sleep(0.1)
    return {"x": 2 * x}


def test_a_run_that_finished_is_kept_when_the_interrupt_comes_while_it_is_recorded() -> None:
    """A Ctrl-C that lands while a finished run's row is being recorded (in ``finished``,
    before it is stored): the interrupted batch still collects that row."""
    recorded: dict[int, dict[str, Any]] = {}
    calls: list[int] = []

    def finished(i: int, row: dict[str, Any]) -> None:
        calls.append(i)
        if len(calls) == 1:
            raise KeyboardInterrupt  # before this row was stored
        recorded[i] = row

    with pytest.raises(KeyboardInterrupt):
        run_in_workers(
            _double,
            [(1,), (2,), (3,)],
            1,
            None,
            finished,
            lambda i, row: None,
            lambda i, exc: pytest.fail(f"run {i} broke: {exc!r}"),
        )
    assert calls[0] in recorded and recorded[calls[0]] == {"x": 2 * (calls[0] + 1)}
    assert calls.count(calls[0]) == 2 and len(calls) == len(set(calls)) + 1


CTRL_C_SCRIPT = """
import sys
from pathlib import Path
sys.path.insert(0, {tests!r})
from test_batch_resume import fake_compare
from host.studies.compare import BatchInterrupted, RunSpec, run_compare
specs = [
    RunSpec("smc", "tuned", 2, "a2", 0.1, duration_s=1.0),
    RunSpec("smc", "tuned", 1, "a1", 0.0, duration_s=1.0),
    RunSpec("ctpd", "default", 2, "a2", 0.1, duration_s=40.0),
]
try:
    run_compare(Path({out!r}), workers=2, specs=specs, run=fake_compare)
except BatchInterrupted as exc:
    print(len(exc.rows), exc.total)
    sys.exit(130)
"""


def test_a_terminals_ctrl_c_stops_the_compare_and_its_workers_in_order(tmp_path: Path) -> None:
    """A terminal's Ctrl-C reaches the whole process group: the run going stops (and leaves
    no row), the idle worker ignores it, the command writes its CSV and raises, and no
    worker prints a traceback."""
    out = tmp_path / "compare"
    tests = str(Path(__file__).parent)
    proc = subprocess.Popen(
        [sys.executable, "-c", CTRL_C_SCRIPT.format(tests=tests, out=str(out))],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=Path(__file__).parents[1],
        start_new_session=True,  # a process group of its own, as a terminal's job
    )
    try:
        deadline = time.monotonic() + 30
        while len(list((out / "runs").glob("*.json"))) < 2:  # the long run alone is left
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no two runs finished in 30 s"
            time.sleep(0.05)
        time.sleep(0.3)  # one worker idle, the other in the long run
        os.killpg(proc.pid, signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    assert proc.returncode == 130, stderr
    assert stdout.split() == ["2", "3"]
    assert "Traceback" not in stderr, stderr
    long_run = "matrix-ctpd-default-case2-a2-me0p1"
    assert _executions(out)[long_run] == 1 and set(_stored(out)) == set(IDS[:2])
    assert [r["run_id"] for r in _read(out / "results.csv")] == IDS[:2]


# --- faults ------------------------------------------------------------------------------


def test_interrupted_campaign_reports_what_finished_and_resumes_only_the_rest(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "faults"
    _order(out, CAMPAIGN_IDS[2], "ctrl-c")  # a Ctrl-C reaches the third run half way
    assert _faults(out, workers=1) == 130
    err = capsys.readouterr().err
    assert "fault campaign interrupted: 2 of 5 runs finished" in err, err
    assert _executions(out) == Counter(CAMPAIGN_IDS[:3])  # the rest never started
    assert set(_stored(out)) == set(CAMPAIGN_IDS[:2])  # the interrupted run is no result
    rows = _read(out / "faults.csv")
    assert [r["run_id"] for r in rows] == CAMPAIGN_IDS[:2]
    assert rows[1]["rms_ratio"] != ""  # against the baseline, which finished
    report = (out / "report.md").read_text()
    assert report.startswith("# Fault campaign, interrupted\n")
    assert "interrupted: 2 of 5 runs" in report
    assert report.count("\n| ") == 3  # the header and the two finished runs

    assert _faults(out) == 0
    err = capsys.readouterr().err
    assert "2 of 5 runs already finished" in err and "faults: 3/5" in err, err
    assert "faults: 1/5" not in err and "faults: 2/5" not in err  # reused: no line each
    assert _executions(out) == Counter(CAMPAIGN_IDS) + Counter([CAMPAIGN_IDS[2]])
    report = (out / "report.md").read_text()
    assert "interrupted" not in report and report.count("\n| ") == 6
    whole = tmp_path / "whole"
    assert _faults(whole) == 0
    assert _outputs(out, "faults.csv") == _outputs(whole, "faults.csv")


def test_campaign_again_reuses_every_run_that_ran_and_retries_what_could_not(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "faults"
    _order(out, CAMPAIGN_IDS[3], "could-not-run")
    assert _faults(out) == 1  # a run that could not run is a crash
    assert _read(out / "faults.csv")[3]["status"] == "crashed"
    assert _faults(out) == 0  # tried again, alone
    assert _executions(out) == Counter(CAMPAIGN_IDS) + Counter([CAMPAIGN_IDS[3]])
    csv_bytes = _outputs(out, "faults.csv", "report.md")
    rows = run_campaign(out, runs=CAMPAIGN, run=fake_campaign)
    assert _executions(out) == Counter(CAMPAIGN_IDS) + Counter([CAMPAIGN_IDS[3]])
    assert [r["run_id"] for r in rows] == CAMPAIGN_IDS
    assert _outputs(out, "faults.csv") == {"faults.csv": csv_bytes["faults.csv"]}
    # another run under the same id (a later onset) is run again, the others are not
    moved = [*CAMPAIGN[:3], CampaignRun("payload", "1 kg", "payload=0.5:1", "lockstep", 1.0, 0.5)]
    assert moved[3].run_id == CAMPAIGN_IDS[3]
    rows = run_campaign(out, runs=moved, run=fake_campaign)
    assert _executions(out)[CAMPAIGN_IDS[3]] == 3 and sum(_executions(out).values()) == 7
    assert rows[3]["onset_s"] == 0.5
    capsys.readouterr()


def test_a_crashed_run_is_run_again(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A run that ran, left its trace and crashed (the emulator died): as compare retries its
    error runs, the campaign runs it again instead of reporting the old crash for ever."""
    out = tmp_path / "faults"
    runs = CAMPAIGN[:2]
    _order(out, CAMPAIGN_IDS[1], "crash")
    assert _faults(out, runs) == 1
    stored = _stored(out)[CAMPAIGN_IDS[1]]
    assert stored["row"]["status"] == "crashed" and stored["row"]["cycles"] == 50
    assert stored["trace"] is not None
    assert _faults(out, runs) == 0
    assert _executions(out) == Counter(CAMPAIGN_IDS[:2]) + Counter(CAMPAIGN_IDS[1:2])
    assert [r["status"] for r in _read(out / "faults.csv")] == ["survived", "survived"]
    capsys.readouterr()


@pytest.mark.parametrize("change", ["gains", "settings"])
def test_a_campaign_run_that_would_resolve_differently_runs_again(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, change: str
) -> None:
    """The campaign's controller preset re-tuned, or its run settings changed, with the same
    run ids: every run runs again."""
    out = tmp_path / "faults"
    runs = [dataclasses.replace(r, duration_s=0.5) for r in CAMPAIGN[:2]]
    rows = run_campaign(out, runs=runs, run=fake_campaign, workers=2)
    assert [r["status"] for r in rows] == ["survived", "survived"]
    if change == "gains":
        _retuned(monkeypatch, "ctpd", "default", kp_per_s2=500.0)
    else:
        monkeypatch.setattr(
            host.studies.campaign.execution,
            "RunSettings",
            functools.partial(RunSettings, feedback_hold_s=0.2),
        )
    run_campaign(out, runs=runs, run=fake_campaign, workers=2)
    assert _executions(out) == Counter(CAMPAIGN_IDS[:2] * 2)
    run_campaign(out, runs=runs, run=fake_campaign, workers=2)
    assert _executions(out) == Counter(CAMPAIGN_IDS[:2] * 2)


# --- through the real bench ------------------------------------------------------------------


def _mtimes(out: Path) -> dict[str, int]:
    return {p.name: p.stat().st_mtime_ns for p in (out / "runs").glob("*.*")}


@pytest.mark.crossprocess
def test_compare_through_the_bench_resumes(tmp_path: Path) -> None:
    specs = [
        RunSpec("smc", "tuned", 2, "a2", 0.1, duration_s=0.5),
        RunSpec("at2fsmc", "tuned", 2, "a2", 0.1, "figure8", 0.5, "closed"),
    ]
    out = tmp_path / "compare"
    first = run_compare(out, workers=2, specs=specs)
    assert [r["status"] for r in first] == ["ok", "ok"], first
    files = _mtimes(out)
    assert {f"{s.run_id}.{ext}" for s in specs for ext in ("json", "npz")} <= set(files)
    csvs = _outputs(out, "results.csv", "closed_curve.csv")
    assert run_compare(out, workers=2, specs=specs) == first
    assert _mtimes(out) == files  # nothing ran again
    assert _outputs(out, "results.csv", "closed_curve.csv") == csvs


@pytest.mark.crossprocess
def test_campaign_through_the_bench_resumes(tmp_path: Path) -> None:
    runs = [
        CampaignRun("none", "baseline", "", duration_s=0.3),
        CampaignRun("drop", "0.05", "drop=0.05", duration_s=0.3),
    ]
    out = tmp_path / "faults"
    assert faults_command(out, True, 2, runs=runs) == 0
    files = _mtimes(out)
    report = _outputs(out, "faults.csv", "report.md")
    rows = _read(out / "faults.csv")
    assert [r["status"] for r in rows] == ["survived", "survived"], rows
    assert float(rows[1]["rms_ratio"]) == 1.0
    assert faults_command(out, True, 2, runs=runs) == 0
    assert _mtimes(out) == files
    assert _outputs(out, "faults.csv", "report.md") == report


def _ctrl_c(args: list[str], out: Path, ready: str, n: int, wait_s: float) -> tuple[int, str]:
    """``canarm ARGS`` in a process group of its own, as a terminal's job; once ``n`` files
    match ``ready`` in ``out`` and ``wait_s`` more have passed, Ctrl-C: its exit status and
    stderr. Checks that nothing it started is left running."""
    import psutil

    proc = subprocess.Popen(
        [sys.executable, "-c", "from host.program import entry; entry()", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        cwd=Path(__file__).parents[1],
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 60
        while len(list(out.glob(ready))) < n:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, f"no {n} {ready} in 60 s"
            time.sleep(0.05)
        time.sleep(wait_s)
        family = psutil.Process(proc.pid).children(recursive=True)
        os.killpg(proc.pid, signal.SIGINT)
        _, stderr = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    _, alive = psutil.wait_procs(family, timeout=15)  # workers and emulators
    assert not alive, [p.cmdline() for p in alive]
    return proc.returncode, stderr


@pytest.mark.crossprocess
def test_ctrl_c_in_a_real_compare_leaves_no_row_of_the_runs_it_stopped(tmp_path: Path) -> None:
    """``canarm compare`` hit by a terminal's Ctrl-C in the middle of its runs: they stop
    (a run stopped half way is no result: no row file, no CSV row), the command says so and
    exits 130, and nothing it started is left running."""
    out = tmp_path / "compare"
    args = ["compare", "--quick", "--controller", "smc", "--workers", "2", "--out", str(out)]
    # both runs in their control loops (10 s and 16 s of simulated time)
    code, stderr = _ctrl_c(args, out, "runs/*/emulator.log", 2, 2.0)
    assert code == 130, stderr
    assert "compare interrupted" in stderr and "Traceback" not in stderr, stderr
    assert not list((out / "runs").glob("*.json"))
    assert _read(out / "results.csv") == [] and _read(out / "closed_curve.csv") == []


@pytest.mark.crossprocess
def test_ctrl_c_in_a_real_campaign_reports_the_runs_that_finished(tmp_path: Path) -> None:
    """``canarm faults --quick`` hit by a Ctrl-C once a run has finished: faults.csv and a
    report marked as interrupted hold the finished runs, and only those (a run stopped half
    way would have been a 'crashed' one)."""
    out = tmp_path / "faults"
    args = ["faults", "--quick", "--workers", "2", "--out", str(out)]
    code, stderr = _ctrl_c(args, out, "runs/*.json", 1, 0.3)
    assert code == 130, stderr
    assert "Traceback" not in stderr, stderr
    stored = _stored(out)
    match = re.search(r"fault campaign interrupted: (\d+) of 11 runs finished", stderr)
    assert match and int(match.group(1)) == len(stored) < 11, stderr
    rows = _read(out / "faults.csv")
    assert sorted(r["run_id"] for r in rows) == sorted(stored)
    # a run the interrupt had cut short would be 'crashed'; 'degraded' is a real result
    # (a real-time run on a loaded machine can end above the survival bound)
    assert {r["status"] for r in rows} <= {"survived", "safe-stopped", "degraded"}, rows
    report = (out / "report.md").read_text()
    assert f"interrupted: {len(stored)} of 11 runs" in report
    assert report.count("\n| ") == len(stored) + 1
