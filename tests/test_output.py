"""host.run.output's one JSON writer writes every file as its own writer did: metrics.json,
the compare/faults run records, the sweep run records and bench.json.

Each ``_old_*`` below is the rule a file was written by before there was one writer, kept
here as the oracle; the data hold what those files hold (NaN, infinities, numpy scalars,
tuples, nested tables).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from host.run.output import jsonable, to_json, write_json, write_metrics
from host.studies.bench.common import num
from host.studies.store import as_stored


def _old_metrics(value: Any) -> Any:
    """metrics.json: every non-finite float null, numpy floats and integers as Python's."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, np.floating | np.integer):
        return _old_metrics(value.item())
    if isinstance(value, Mapping):
        return {k: _old_metrics(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_old_metrics(v) for v in value]
    return value


def _old_record(value: Any) -> Any:
    """The compare/faults run records: NaN null, infinities kept, keys as strings."""
    if isinstance(value, float) and math.isnan(value):
        return None
    if isinstance(value, Mapping):
        return {str(k): _old_record(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_old_record(v) for v in value]
    if isinstance(value, np.generic):
        return _old_record(value.item())
    return value


METRICS: dict[str, Any] = {
    "controller": "at2fsmc",
    "preset": None,
    "partial": False,
    "cycles": 6000,
    "rms_joint_error_rad": 0.007614679469836927,
    "rms_joint_error_per_joint_rad": [0.005316751598518619, 0.0054511921510808775],
    "real_time_factor": math.inf,
    "period_jitter_us_p50": math.nan,
    "controller_step_us_median": np.float64(22.94400002256225),
    "held_cycles": np.int64(3),
    "max_torque": np.float32(1.5),
    "peak": (np.float64(-math.inf), 2.0),
    "emulator": {"stats": {"frames_in": 18045, "overruns": 0}, "faults": {}},
}


def test_metrics_json_is_written_as_before(tmp_path: Path) -> None:
    want = json.dumps(_old_metrics(METRICS), indent=2) + "\n"
    assert to_json(METRICS) == want
    write_metrics(tmp_path / "metrics.json", METRICS)
    assert (tmp_path / "metrics.json").read_text(encoding="utf-8") == want


RECORD: dict[str, Any] = {
    "run_id": "matrix-smc-tuned-case2-a2-me0p1",
    "spec": {
        "controller": "smc",
        "overrides": (("eta", "0.4"),),
        "host": {"joints": [{"torque_limit_nm": math.inf}, {"torque_limit_nm": 50.0}]},
        "window_s": (8.0, 10.0),
        "initial_error_rad": (0.05, -0.05),
    },
    "trace": {"size": 1234, "sha256": "ab" * 32},
    "source_commit": None,
    "row": {
        "status": "ok",
        "rms_cartesian_error_m": np.float64(0.004),
        "hf_torque_power_fraction": math.nan,
        "step_time_us_median": np.float32(12.5),
        "in_layer": np.bool_(True),
        "laps": [{"index": 0, "complete": True, "max_cartesian_error_m": math.nan}],
        1: "an integer key",
    },
}


def test_run_records_are_written_as_before(tmp_path: Path) -> None:
    want = json.dumps(_old_record(RECORD), indent=1) + "\n"
    assert to_json(RECORD, indent=1, keep_infinity=True) == want
    path = tmp_path / "run.json"
    assert write_json(path, RECORD, indent=1, keep_infinity=True) == want
    assert path.read_text(encoding="utf-8") == want
    assert '"torque_limit_nm": Infinity' in want  # read back equal: the spec still matches
    assert as_stored(RECORD["spec"]) == json.loads(json.dumps(_old_record(RECORD["spec"])))
    assert as_stored(RECORD["spec"])["host"]["joints"][0]["torque_limit_nm"] == math.inf


def test_sweep_records_are_written_as_before() -> None:
    """A sweep record: its parameters (checked finite numbers, lists) as they are, its row's
    NaN null and infinities kept."""
    params = {"controller": "smc", "initial_error_rad": [0.0, 0.0], "gain.eta": math.inf}
    row = {"status": "ok", "rms_cartesian_error_m": 0.003, "hf": math.nan, "max": math.inf}
    old = {"key": "0123456789abcdef", **params}
    old.update({k: (None if isinstance(v, float) and v != v else v) for k, v in row.items()})
    record = jsonable({"key": "0123456789abcdef", **params, **row}, keep_infinity=True)
    assert record == {**old, "max": math.inf}
    assert to_json(record, indent=1, keep_infinity=True) == json.dumps(old, indent=1) + "\n"


def test_bench_json_is_written_as_before() -> None:
    """bench.json: its figures are rounded by ``num`` (non-finite ones None) before they are
    written, so the writer leaves them as they are."""
    result = {
        "schema": "canarm-bench/1",
        "quick": True,
        "machine": {"load_average_at_start": [0.5, 0.25, 0.12], "cores": 2},
        "lockstep": {"rtf": num(1.8234567), "wall": num(math.nan), "inf": num(math.inf, 1)},
        "total_wall_s": round(22.43, 1),
    }
    assert to_json(result) == json.dumps(result, indent=2) + "\n"
