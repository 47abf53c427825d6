"""Verdicts CI can gate on (host/run/verdicts.py): ``--check`` parsing and evaluation, the
derived shares and degraded-run warnings of ``metrics.json``, and ``canarm play``'s exit
codes for them."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

from host.cli.main import main
from host.cli.options import EXIT_BAD_INPUT, EXIT_CHECK_FAILED, EXIT_PARTIAL
from host.cli.summary import timing_rows
from host.config import HostConfig
from host.drives.client import ClientStats
from host.run.loop import RunRecord, RunSettings
from host.run.summary import NO_LIMIT_COUNTS_ATTACHED, NO_LIMIT_COUNTS_MISSING, run_metrics
from host.run.verdicts import (
    FIGURES,
    NOT_FIGURES,
    OPERATORS,
    CheckError,
    degraded,
    evaluate,
    parse_check,
    parse_checks,
    record_checks,
)

ROOT = Path(__file__).resolve().parents[1]
CANARM = [sys.executable, "-c", "from host.cli.main import main; main()"]


def _judge(text: str, metrics: dict[str, Any]) -> tuple[bool, Any, str]:
    (r,) = evaluate([parse_check(text)], metrics)
    return r.passed, r.value, r.why


# --- parsing -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("op", "passes"),
    [
        ("<=", (True, True, False)),
        ("<", (True, False, False)),
        (">=", (False, True, True)),
        (">", (False, False, True)),
        ("==", (False, True, False)),
        ("!=", (True, False, True)),
    ],
)
def test_every_operator_against_a_bound_below_at_and_above(
    op: str, passes: tuple[bool, bool, bool]
) -> None:
    assert op in OPERATORS
    for cycles, expected in zip((9, 10, 11), passes, strict=True):
        assert _judge(f"cycles {op} 10", {"cycles": cycles})[0] is expected, (cycles, op)
        assert _judge(f"cycles{op}1e1", {"cycles": cycles})[0] is expected


def test_a_check_keeps_its_text_and_figure_and_takes_spaces() -> None:
    c = parse_check("  rms_cartesian_error_m <=  0.001 ")
    assert (c.text, c.figure, c.name, c.path, c.op, c.bound) == (
        "rms_cartesian_error_m <=  0.001",
        "rms_cartesian_error_m",
        "rms_cartesian_error_m",
        (),
        "<=",
        0.001,
    )
    c = parse_check("rms_torque_per_joint_nm [ 1 ] < -2.5")
    assert (c.figure, c.path, c.bound) == ("rms_torque_per_joint_nm[1]", ("1",), -2.5)
    assert parse_check("partial==false").bound is False
    assert parse_check("partial != TRUE").bound is True


def test_list_elements_dict_values_and_nested_figures() -> None:
    m = {
        "rms_torque_per_joint_nm": [3.0, 7.0],
        "torque_limited_cycles": {"0": 4, "1": 12},
        "emulator": {"stats": {"overruns": 0}},
    }
    assert _judge("rms_torque_per_joint_nm[1]<=7", m)[:2] == (True, 7.0)
    assert _judge("rms_torque_per_joint_nm[0]>3", m)[:2] == (False, 3.0)
    assert _judge("rms_torque_per_joint_nm.1==7", m)[0] is True
    assert _judge("torque_limited_cycles.0<=10", m)[:2] == (True, 4)
    assert _judge("torque_limited_cycles[1]<=10", m)[:2] == (False, 12)
    assert _judge("emulator.stats.overruns<=0", m)[:2] == (True, 0)
    # before JSON, node IDs may be int keys
    assert _judge("torque_limited_cycles.1<13", {"torque_limited_cycles": {1: 12}})[0] is True


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("", "is not NAME OP NUMBER"),
        ("cycles", "is not NAME OP NUMBER"),
        ("cycles=10", "is not NAME OP NUMBER"),
        ("cycles =< 10", "is not NAME OP NUMBER"),
        ("cycles<=", "is not NAME OP NUMBER"),
        ("<=10", "is not NAME OP NUMBER"),
        ("cycles <= 1 2", "is not NAME OP NUMBER"),
        ("cycles[x]<=1", "is not NAME OP NUMBER"),
        ("cycles<=ten", "'ten' is not a number (nor true/false)"),
        ("cycles<=nan", "the bound must be a finite number"),
        ("cycles<=inf", "the bound must be a finite number"),
        ("partial<true", "a boolean takes == or !=, not <"),
        ("rms_cartesian_eror_m<=0.001", "'rms_cartesian_eror_m' is unknown"),
        ("controller==1", "'controller' is no figure"),
        ("checks_passed==true", "'checks_passed' is no figure"),
    ],
)
def test_bad_checks_are_refused_naming_the_problem(text: str, fragment: str) -> None:
    with pytest.raises(CheckError) as info:
        parse_check(text)
    assert fragment in str(info.value) and repr(text) in str(info.value)
    with pytest.raises(CheckError):
        parse_checks(["cycles<=10", text])


# --- evaluation ----------------------------------------------------------------------------


def test_a_failed_check_names_figure_value_and_bound() -> None:
    passed, value, why = _judge("rms_cartesian_error_m<=0.001", {"rms_cartesian_error_m": 0.00213})
    assert (passed, value) == (False, 0.00213)
    assert why == "rms_cartesian_error_m = 0.00213 > 0.001 (the bound)"
    assert _judge("cycles>=3000", {"cycles": 2999})[2] == "cycles = 2999 < 3000 (the bound)"
    assert _judge("partial==false", {"partial": True})[2] == "partial = true != false (the bound)"


def test_a_figure_the_run_does_not_have_fails_its_check_saying_why() -> None:
    partial = {"rms_cartesian_error_m": None, "partial": True, "rms_torque_per_joint_nm": [1.0]}
    passed, value, why = _judge("rms_cartesian_error_m<=0.001", partial)
    assert (passed, value) == (False, None)
    assert why == (
        "rms_cartesian_error_m: no value (rms_cartesian_error_m is null in this run (not "
        "measured); the run stopped early), bound <= 0.001"
    )
    why = _judge("torque_limited_cycles.0<=1", {})[2]
    assert "torque_limited_cycles is absent from this run's metrics" in why
    why = _judge("rms_torque_per_joint_nm[1]<=1", partial)[2]
    assert "rms_torque_per_joint_nm has 1 elements, no [1]" in why
    why = _judge("torque_limited_cycles.2<=1", {"torque_limited_cycles": {"0": 1, "1": 2}})[2]
    assert "torque_limited_cycles has no '2', only 0, 1" in why
    assert _judge("torque_limited_cycles.0<=1", {"torque_limited_cycles": None})[:2] == (
        False,
        None,
    )
    # NaN, a text and a number where a boolean is asked fail too, never pass
    assert _judge("rms_cartesian_error_m<=1", {"rms_cartesian_error_m": float("nan")})[0] is False
    assert "is not a number" in _judge("emulator.reason<=1", {"emulator": {"reason": "x"}})[2]
    assert "is not a boolean" in _judge("cycles==true", {"cycles": 1})[2]
    assert "is not a number" in _judge("partial<=1", {"partial": False})[2]


def test_recorded_checks_are_json_and_say_whether_all_passed() -> None:
    metrics: dict[str, Any] = {"cycles": 300, "rms_cartesian_error_m": 2e-3}
    results = evaluate(parse_checks(["cycles==300", "rms_cartesian_error_m<=0.001"]), metrics)
    assert record_checks(metrics, results) is False
    assert json.loads(json.dumps(metrics["checks"])) == [
        {"check": "cycles==300", "figure": "cycles", "value": 300, "bound": 300.0, "passed": True},
        {
            "check": "rms_cartesian_error_m<=0.001",
            "figure": "rms_cartesian_error_m",
            "value": 2e-3,
            "bound": 0.001,
            "passed": False,
            "why": "rms_cartesian_error_m = 0.002 > 0.001 (the bound)",
        },
    ]
    assert metrics["checks_passed"] is False
    assert record_checks(metrics, []) is True and metrics["checks"] == []


# --- degraded runs -------------------------------------------------------------------------


def _figures(**over: Any) -> dict[str, Any]:
    m: dict[str, Any] = {
        "mode": "realtime",
        "cycles": 6000,
        "deadline_miss_share": 0.0,
        "held_cycle_share": 0.0,
        "step_retry_share": 0.0,
        "torque_limited_share": 0.0,
        "controller_overruns": 0,
        "implausible_estimates": 0,
        "emulator": {"stats": {"lost_periods": 0}},
    }
    m.update(over)
    return m


def test_a_sound_run_is_not_degraded_and_thresholds_are_exclusive() -> None:
    assert degraded(_figures()) == []
    at = dict.fromkeys(
        ("deadline_miss_share", "held_cycle_share", "step_retry_share", "torque_limited_share"),
        0.01,
    )
    assert degraded(_figures(**at, controller_overruns=60)) == []  # 1 % exactly: not over
    unknown = dict.fromkeys(at, None)
    assert degraded(_figures(**unknown, emulator=None)) == []  # no counts: nothing to judge


def test_the_issues_runs_are_degraded_in_one_text_each() -> None:
    issue = _figures(deadline_miss_share=3528 / 6000, held_cycle_share=0.44)
    assert degraded(issue) == [
        "58.8 % of deadlines missed (over 1 %)",
        "44 % of cycles on held feedback (over 1 %)",
    ]
    worst = _figures(
        torque_limited_share=0.02,
        step_retry_share=0.5,
        controller_overruns=61,
        implausible_estimates=2,
        emulator={"stats": {"lost_periods": 402}},
    )
    assert degraded(worst) == [
        "2 % of cycles torque-limited by a drive (over 1 %)",
        "50 % of lockstep steps retried (over 1 %)",
        "1.02 % of controller steps over the period (over 1 %)",
        "2 implausible estimates held (corrupted feedback)",
        "the emulator skipped 402 periods of simulated time (too slow)",
    ]
    # lockstep: a slow controller step or emulator period costs wall time, not the run
    lockstep = dict(worst, mode="lockstep")
    assert degraded(lockstep) == degraded(worst)[:2] + degraded(worst)[3:4]


def _record(cycles: int) -> RunRecord:
    rec = RunRecord.empty(cycles)
    rec.cycles = cycles
    return rec


def _run_metrics(
    rec: RunRecord, mode: str = "realtime", started: bool = False, **stats: int
) -> dict[str, Any]:
    return run_metrics(
        rec,
        HostConfig().arm,
        controller="ctpd",
        preset="tuned",
        trajectory="circle",
        scenario="default",
        mode=mode,
        settings=RunSettings(duration_s=1.0),
        stats=ClientStats(**stats),  # type: ignore[arg-type]
        model_error=0.0,
        wall_total_s=0.0,
        emulator_started=started,
    )


def test_run_metrics_derives_the_shares_and_lists_what_degraded() -> None:
    rec = _record(1000)
    rec.deadline_misses = 30
    rec.held[:44, 1] = 1  # 44 cycles on held feedback of one axis ...
    rec.held[40:50, 0] = 2  # ... and 10 of the other, 4 of them the same cycles
    rec.emulator = {"drive_limits": {"0": {"torque_limited_cycles": 5}, "1": {}}}
    m = _run_metrics(rec, step_retries=7)
    assert m["deadline_miss_share"] == 0.03 and m["held_cycles"] == 50
    assert m["held_cycle_share"] == 0.05 and m["step_retry_share"] == 0.007
    assert m["torque_limited_share"] == 0.005  # node 1's count unknown: the known maximum
    assert m["degraded"] == [
        "3 % of deadlines missed (over 1 %)",
        "5 % of cycles on held feedback (over 1 %)",
    ]
    none = _run_metrics(_record(0))
    assert [none[k] for k in ("deadline_miss_share", "held_cycle_share")] == [None, None]
    assert none["torque_limited_share"] is None and none["degraded"] == []


def test_a_missing_emulator_summary_is_named_as_such() -> None:
    started = _run_metrics(_record(10), mode="lockstep", started=True)
    assert started["drive_limits_source"] == NO_LIMIT_COUNTS_MISSING
    assert started["drive_limits_source"].startswith("the emulator's summary was not found")
    assert _run_metrics(_record(10))["drive_limits_source"] == NO_LIMIT_COUNTS_ATTACHED


def test_the_table_shows_timing_per_mode() -> None:
    rt = {
        "mode": "realtime",
        "deadline_misses": 3528,
        "deadline_miss_share": 0.588,
        "period_jitter_us_p50": 41.2,
        "period_jitter_us_p99": 3716.4,
        "held_cycles": 2640,
        "held_cycle_share": 0.44,
    }
    assert timing_rows(rt) == [
        ("deadline misses", "3528 (58.8 %)"),
        ("period jitter p50 / p99", "41 / 3716 µs"),
        ("cycles on held feedback", "2640 (44 %)"),
    ]
    ls = {"mode": "lockstep", "step_retries": 3, "step_retry_share": 0.01, "held_cycles": 0}
    assert timing_rows(ls) == [
        ("step retries", "3 (1 %)"),
        ("period jitter p50 / p99", "n/a (lockstep)"),
        ("cycles on held feedback", "0"),
    ]


# --- through the CLI -----------------------------------------------------------------------


def test_a_bad_check_is_one_line_and_exit_2_before_the_run(tmp_path: Path) -> None:
    out = tmp_path / "out"
    args = ["play", "--out", str(out), "--check", "cycles<=10", "--check", "rms_error<=1"]
    result = CliRunner().invoke(main, args)
    assert result.exit_code == EXIT_BAD_INPUT == 2
    assert result.output.strip().splitlines() == [
        "canarm: error: check 'rms_error<=1': 'rms_error' is unknown; figures: metrics.json's "
        "numbers, e.g. rms_cartesian_error_m, deadline_miss_share, held_cycle_share "
        "(docs/cli.md)"
    ]
    assert not out.exists()  # refused before the output folder was made


def _play(out: Path, *args: str) -> subprocess.CompletedProcess[str]:
    base = ["play", "circle", "--controller", "ctpd", "--scenario", "ideal", "--duration", "0.3"]
    return subprocess.run(
        [*CANARM, *base, "--out", str(out), "--quiet", *args],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=ROOT,
    )


def _retries_only(line: str) -> bool:
    """A degraded-run warning of lockstep retries alone: a starved machine's (the run's
    results are the same), which a test on a shared machine cannot rule out."""
    texts = line.removeprefix("canarm: warning: degraded run: ").split(", ")
    return line.startswith("canarm: warning: ") and all("steps retried" in t for t in texts)


def _metrics(out: Path) -> dict[str, Any]:
    return dict(json.loads((out / "metrics.json").read_text()))


@pytest.mark.crossprocess
def test_checks_pass_fail_and_are_recorded(tmp_path: Path) -> None:
    good = _play(
        tmp_path / "a", "--check", "rms_cartesian_error_m<=0.001", "--check", "partial==false"
    )
    assert good.returncode == 0, good.stderr
    # an ideal lockstep run: no failed check, and no warning but (on a starved machine)
    # lockstep's retries, which cost wall time only
    assert all(_retries_only(line) for line in good.stderr.splitlines()), good.stderr
    m = _metrics(tmp_path / "a")
    assert m["checks_passed"] is True and [c["passed"] for c in m["checks"]] == [True, True]
    assert m["checks"][0]["value"] == m["rms_cartesian_error_m"]
    assert all("lockstep steps retried" in text for text in m["degraded"])
    assert m["deadline_miss_share"] == 0.0 and m["held_cycle_share"] == 0.0  # lockstep
    # the list of figures a check may name is the metrics' keys, no more, no fewer
    # (and "script", which a scripted run's metrics have: tests/test_script.py)
    # and the feed-forward counts, which a setpoint controller's run has (test_setpoint_controllers)
    setpoint_only = {"feedforward_limited_cycles", "feedforward_limited_share"}
    live_only = {"live_view"}  # a --live run's (tests/test_live_view.py)
    assert FIGURES | NOT_FIGURES == set(m) | {"script"} | setpoint_only | live_only
    assert not FIGURES & NOT_FIGURES

    bad = _play(tmp_path / "b", "--check", "cycles==300", "--check", "rms_cartesian_error_m<=0")
    assert bad.returncode == EXIT_CHECK_FAILED == 3, bad.stderr
    value = _metrics(tmp_path / "b")["rms_cartesian_error_m"]
    assert [ln for ln in bad.stderr.splitlines() if not _retries_only(ln)] == [
        f"canarm: check failed: rms_cartesian_error_m = {value:.6g} > 0 (the bound)"
    ]
    checks = _metrics(tmp_path / "b")["checks"]
    assert [(c["figure"], c["passed"]) for c in checks] == [
        ("cycles", True),
        ("rms_cartesian_error_m", False),
    ]


@pytest.mark.crossprocess
def test_a_partial_run_exits_1_even_when_a_check_failed(tmp_path: Path) -> None:
    # 0.05 rad off the reference with a 0.01 rad limit: stopped at the first cycle, with
    # too few cycles for an error figure, so the check on it fails for want of a value.
    res = _play(
        tmp_path,
        "--initial-error", "0.05", "0", "--max-following-error", "0.01",
        "--check", "rms_cartesian_error_m<=1",
    )  # fmt: skip
    assert res.returncode == EXIT_PARTIAL == 1, res.stderr
    m = _metrics(tmp_path)
    assert m["partial"] is True and m["stop_kind"] == "following-error"
    assert m["rms_cartesian_error_m"] is None and m["checks_passed"] is False
    lines = res.stderr.splitlines()
    assert lines[0] == (
        "canarm: check failed: rms_cartesian_error_m: no value (rms_cartesian_error_m is null "
        "in this run (not measured); the run stopped early), bound <= 1"
    )
    assert lines[-1].startswith("canarm: run stopped early (")
    assert all(_retries_only(line) for line in lines[1:-1])


@pytest.mark.crossprocess
def test_held_feedback_warns_of_a_degraded_run_and_still_exits_0(tmp_path: Path) -> None:
    # Node 0's estimates stop for 20 ms at 0.1 s: in lockstep exactly 20 of 300 cycles
    # run on held feedback, 6.67 %, whatever the machine's load.
    res = _play(tmp_path, "--fault", "feedback_dropout=0.1:0.02@0")
    assert res.returncode == 0, res.stderr
    (line,) = res.stderr.splitlines()  # one line, whatever it lists
    m = _metrics(tmp_path)
    assert line == f"canarm: warning: degraded run: {', '.join(m['degraded'])}"
    assert m["held_cycles"] == 20 and m["held_cycle_share"] == pytest.approx(20 / 300)
    # (and, on a starved machine, lockstep's retries after it)
    assert m["degraded"][0] == "6.67 % of cycles on held feedback (over 1 %)"
    assert all("lockstep steps retried" in text for text in m["degraded"][1:])
    assert m["checks"] == [] and m["checks_passed"] is True
    assert np.isclose(m["faults_injected"]["feedback_dropout"], 20)
