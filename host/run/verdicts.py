"""Verdicts on a run's figures that CI can gate on: checks asked for (``--check``) and the
warnings every degraded run gets without asking.

A check is ``NAME OP NUMBER`` over a ``metrics.json`` figure (``NAME[i]`` a list's element,
``NAME.KEY`` a dict's value), parsed before the run so that a typo is bad input, not a
failed run. A figure the run does not have (null, absent, NaN) fails its check: a gate that
passes on a missing number gates nothing. The degraded-run thresholds are named here so that
``canarm play``, the pytest plugin and the docs quote the same ones.
"""

from __future__ import annotations

import math
import operator
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from host.errors import CanarmError

__all__ = [
    "DEADLINE_MISS_SHARE_MAX",
    "EMULATOR_LOST_PERIODS_MAX",
    "FIGURES",
    "HELD_CYCLE_SHARE_MAX",
    "IMPLAUSIBLE_ESTIMATES_MAX",
    "NOT_FIGURES",
    "OPERATORS",
    "OVERRUN_SHARE_MAX",
    "STEP_RETRY_SHARE_MAX",
    "TORQUE_LIMITED_SHARE_MAX",
    "Check",
    "CheckError",
    "CheckResult",
    "degraded",
    "evaluate",
    "parse_check",
    "parse_checks",
    "record_checks",
]

FIGURES = frozenset(
    {
        "duration_s", "cycles", "cycles_planned", "control_period_s", "partial",
        "model_error",
        "rms_joint_error_rad", "max_joint_error_rad",
        "rms_joint_error_per_joint_rad", "max_joint_error_per_joint_rad",
        "rms_cartesian_error_m", "max_cartesian_error_m",
        "torque_total_variation_nm", "torque_total_variation_per_joint_nm",
        "torque_tv_rate_nm_s", "rms_torque_per_joint_nm", "peak_torque_per_joint_nm",
        "wall_time_s", "wall_time_total_s", "real_time_factor",
        "frames_sent", "frames_received", "echoes_dropped", "foreign_host_frames",
        "malformed_frames", "step_retries", "step_retry_share",
        "long_step_waits", "longest_step_wait_s",
        "deadline_misses", "deadline_miss_share",
        "period_jitter_us_p50", "period_jitter_us_p99",
        "feedback_hold_s", "held_cycles", "held_cycle_share", "max_held_cycles",
        "implausible_estimates", "controller_overruns",
        "controller_step_us_median", "controller_step_us_p99",
        "faults_injected", "emulator",
        "torque_limited_cycles", "torque_limited_share", "drive_limits", "script",
        "feedforward_limited_cycles", "feedforward_limited_share",
        "run_mcap_write_s", "run_mcap_frames_not_decoded", "live_view",
    }
)  # fmt: skip
"""The ``metrics.json`` keys a check may name: numbers and booleans (and lists and dicts of
them, reached by ``[i]`` and ``.KEY``; ``script`` is there in a scripted run only,
``live_view`` in a ``--live`` one)."""

NOT_FIGURES = frozenset(
    {
        "controller", "preset", "trajectory", "scenario", "mode", "seed", "stop_reason",
        "stop_kind", "error_source", "cpu_wakeup_latency", "machine", "faults",
        "drive_limits_source", "emulator_warnings", "degraded", "checks", "checks_passed",
        "run_mcap",
    }
)  # fmt: skip
"""The other ``metrics.json`` keys: what ran, texts, and the verdicts themselves."""

OPERATORS: dict[str, Callable[[Any, Any], bool]] = {
    "<=": operator.le,
    "<": operator.lt,
    ">=": operator.ge,
    ">": operator.gt,
    "==": operator.eq,
    "!=": operator.ne,
}
_NEGATION = {"<=": ">", "<": ">=", ">=": "<", ">": "<=", "==": "!=", "!=": "=="}

# Degraded-run thresholds: over these a run's figures are not the bench's normal ones.
DEADLINE_MISS_SHARE_MAX = 0.01
"""Real time: past 1 % late cycles the loop no longer runs at its rate (a loaded machine)."""
HELD_CYCLE_SHARE_MAX = 0.01
"""Past 1 % of cycles on extrapolated feedback the controller is not closing its own loop."""
TORQUE_LIMITED_SHARE_MAX = 0.01
"""Past 1 % of cycles limited by a drive, the arm did not get the controller's torques."""
STEP_RETRY_SHARE_MAX = 0.01
"""Lockstep: past 1 retry per 100 steps the bus is losing frames (the run stays exact)."""
OVERRUN_SHARE_MAX = 0.01
"""Real time: past 1 % of controller steps over the period, the controller cannot keep the
rate (in lockstep a slow step costs only wall time, and is not counted here)."""
IMPLAUSIBLE_ESTIMATES_MAX = 0
"""An estimate that cannot be true is a corrupted frame: a healthy bus has none."""
EMULATOR_LOST_PERIODS_MAX = 0
"""Real time: a lost emulator period is simulated time skipped (the machine too slow)."""

_NAME = r"[A-Za-z_][A-Za-z0-9_]*"
_CHECK = re.compile(
    rf"^\s*(?P<name>{_NAME})(?P<path>(?:\s*\[\s*\d+\s*\]|\.[A-Za-z0-9_]+)*)\s*"
    r"(?P<op><=|>=|==|!=|<|>)\s*(?P<bound>[^\s<>=!]+)\s*$"
)
_SEGMENT = re.compile(r"\[\s*(\d+)\s*\]|\.([A-Za-z0-9_]+)")


class CheckError(CanarmError):
    """A check that cannot be parsed, or names no figure: bad input."""


@dataclass(frozen=True, slots=True)
class Check:
    """One parsed check: ``figure`` (``name`` and the ``path`` into it) ``op`` ``bound``."""

    text: str
    figure: str
    """As written, without spaces: ``torque_limited_cycles.0``, ``rms_torque_per_joint_nm[1]``."""
    name: str
    path: tuple[str, ...]
    op: str
    bound: float | bool


@dataclass(frozen=True, slots=True)
class CheckResult:
    """A check against one run: the figure's ``value`` (None where the run has none),
    whether it ``passed``, and, when not, ``why`` in one line."""

    check: Check
    value: Any
    passed: bool
    why: str = ""

    def as_json(self) -> dict[str, Any]:
        """The check's entry in ``metrics.json``'s ``checks``."""
        entry: dict[str, Any] = {
            "check": self.check.text,
            "figure": self.check.figure,
            "value": self.value,
            "bound": self.check.bound,
            "passed": self.passed,
        }
        if not self.passed:
            entry["why"] = self.why
        return entry


def _bound(text: str, op: str, check: str) -> float | bool:
    low = text.lower()
    if low in ("true", "false"):
        if op not in ("==", "!="):
            raise CheckError(f"check {check!r}: a boolean takes == or !=, not {op}")
        return low == "true"
    try:
        number = float(text)
    except ValueError:
        raise CheckError(f"check {check!r}: {text!r} is not a number (nor true/false)") from None
    if not math.isfinite(number):
        raise CheckError(f"check {check!r}: the bound must be a finite number")
    return number


def parse_check(text: str) -> Check:
    """``rms_cartesian_error_m <= 0.001``, ``torque_limited_cycles.0<10``,
    ``max_joint_error_per_joint_rad[1] < 0.01``, ``partial == false``; raises
    :class:`CheckError` on bad syntax or a name that is no figure of ``metrics.json``."""
    match = _CHECK.match(text)
    if match is None:
        ops = ", ".join(OPERATORS)
        raise CheckError(f"check {text!r} is not NAME OP NUMBER (OP one of {ops})")
    name = match["name"]
    if name not in FIGURES:
        what = "is no figure (text or settings)" if name in NOT_FIGURES else "is unknown"
        raise CheckError(
            f"check {text!r}: {name!r} {what}; figures: metrics.json's numbers, "
            "e.g. rms_cartesian_error_m, deadline_miss_share, held_cycle_share (docs/cli.md)"
        )
    path = tuple(i or k for i, k in _SEGMENT.findall(match["path"]))
    figure = name + re.sub(r"\s+", "", match["path"])
    bound = _bound(match["bound"], match["op"], text)
    return Check(text.strip(), figure, name, path, match["op"], bound)


def parse_checks(texts: Sequence[str]) -> list[Check]:
    """Every check of ``texts``, in order (the first bad one raises)."""
    return [parse_check(t) for t in texts]


def _lookup(metrics: Mapping[str, Any], check: Check) -> tuple[Any, str]:
    """The figure's value, or None and why the run has none."""
    if check.name not in metrics:
        return None, f"{check.name} is absent from this run's metrics"
    value: Any = metrics[check.name]
    reached = check.name
    for key in check.path:
        if value is None:
            break
        if isinstance(value, Mapping):
            # a dict before JSON may have int keys (node IDs)
            at: Any = int(key) if key not in value and key.isdigit() else key
            if at not in value:
                known = ", ".join(str(k) for k in value) or "none"
                return None, f"{reached} has no {key!r}, only {known}"
            value = value[at]
        elif isinstance(value, list) and key.isdigit():
            if int(key) >= len(value):
                return None, f"{reached} has {len(value)} elements, no [{key}]"
            value = value[int(key)]
        else:
            return None, f"{reached} = {_show(value)} has no element {key!r}"
        reached += f".{key}"
    if value is None:
        return None, f"{reached} is null in this run (not measured)"
    return value, ""


def _show(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def _judge(check: Check, metrics: Mapping[str, Any]) -> CheckResult:
    value, why = _lookup(metrics, check)
    bound = check.bound
    if value is None:
        early = "; the run stopped early" if metrics.get("partial") else ""
        line = f"{check.figure}: no value ({why}{early}), bound {check.op} {_show(bound)}"
        return CheckResult(check, None, False, line)
    figure = check.figure
    if isinstance(bound, bool) != isinstance(value, bool) or not isinstance(value, int | float):
        kind = "a boolean" if isinstance(bound, bool) else "a number"
        return CheckResult(check, value, False, f"{figure} = {_show(value)} is not {kind}")
    if isinstance(value, float) and math.isnan(value):
        return CheckResult(check, value, False, f"{figure} is NaN in this run")
    if OPERATORS[check.op](value, bound):
        return CheckResult(check, value, True)
    line = f"{figure} = {_show(value)} {_NEGATION[check.op]} {_show(bound)} (the bound)"
    return CheckResult(check, value, False, line)


def evaluate(checks: Sequence[Check], metrics: Mapping[str, Any]) -> list[CheckResult]:
    """Each check judged on a run's metrics (``run_metrics``' dict or ``metrics.json``)."""
    return [_judge(c, metrics) for c in checks]


def record_checks(metrics: dict[str, Any], results: Sequence[CheckResult]) -> bool:
    """Put ``checks`` and ``checks_passed`` into ``metrics``; returns whether all passed."""
    metrics["checks"] = [r.as_json() for r in results]
    metrics["checks_passed"] = all(r.passed for r in results)
    return bool(metrics["checks_passed"])


def _pct(share: float) -> str:
    return f"{share * 100:.3g} %"


def _number(metrics: Mapping[str, Any], key: str) -> float | None:
    value = metrics.get(key)
    if isinstance(value, bool) or not isinstance(value, int | float) or math.isnan(value):
        return None
    return float(value)


def degraded(metrics: Mapping[str, Any]) -> list[str]:
    """Short texts, one per figure of ``metrics`` past its threshold (empty: a sound run),
    e.g. ``59 % of deadlines missed (over 1 %)``. Needs the derived shares of
    ``run_metrics``."""
    realtime = metrics.get("mode") == "realtime"
    found: list[str] = []
    over = (
        ("deadline_miss_share", DEADLINE_MISS_SHARE_MAX, "of deadlines missed"),
        ("held_cycle_share", HELD_CYCLE_SHARE_MAX, "of cycles on held feedback"),
        ("torque_limited_share", TORQUE_LIMITED_SHARE_MAX, "of cycles torque-limited by a drive"),
        ("step_retry_share", STEP_RETRY_SHARE_MAX, "of lockstep steps retried"),
        (
            "feedforward_limited_share",
            TORQUE_LIMITED_SHARE_MAX,
            "of cycles with a torque feed-forward clipped (host limit or frame range)",
        ),
    )
    for key, limit, what in over:
        share = _number(metrics, key)
        if share is not None and share > limit:
            found.append(f"{_pct(share)} {what} (over {_pct(limit)})")
    cycles = _number(metrics, "cycles")
    overruns = _number(metrics, "controller_overruns")
    if realtime and cycles and overruns and overruns / cycles > OVERRUN_SHARE_MAX:
        share = overruns / cycles
        found.append(
            f"{_pct(share)} of controller steps over the period (over {_pct(OVERRUN_SHARE_MAX)})"
        )
    implausible = _number(metrics, "implausible_estimates")
    if implausible is not None and implausible > IMPLAUSIBLE_ESTIMATES_MAX:
        found.append(f"{implausible:.0f} implausible estimates held (corrupted feedback)")
    emulator = metrics.get("emulator")
    stats = emulator.get("stats") if isinstance(emulator, Mapping) else None
    lost = _number(stats, "lost_periods") if isinstance(stats, Mapping) else None
    if realtime and lost is not None and lost > EMULATOR_LOST_PERIODS_MAX:
        found.append(f"the emulator skipped {lost:.0f} periods of simulated time (too slow)")
    return found
