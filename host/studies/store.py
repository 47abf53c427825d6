"""A batch's finished runs on disk, so that ``compare``, ``faults`` and ``sweep`` can resume:
each run's trace (``runs/<id>.npz``) and its record (``runs/<id>.json``: the row, what the
run ran, the trace's size and SHA-256), both written atomically; and the CSV tables made of
the rows.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from host.run.output import replace_atomically, to_json, write_json
from host.studies.identity import source_commit

if TYPE_CHECKING:
    from host.run.record import RunRecord

__all__ = [
    "RUNS_DIR",
    "as_stored",
    "forget_run",
    "save_trace",
    "trace_arrays",
    "store_row",
    "stored_row",
    "write_csv",
]

RUNS_DIR = "runs"


def write_csv(path: Path, rows: Iterable[dict[str, Any]], columns: Sequence[str]) -> None:
    """``rows`` as CSV with these columns (None and NaN as empty cells)."""
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=list(columns), extrasaction="ignore")
        w.writeheader()
        for row in rows:
            w.writerow({k: ("" if _empty(row.get(k)) else row.get(k)) for k in columns})


def _empty(value: object) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


def trace_arrays(rec: RunRecord) -> dict[str, np.ndarray]:
    """What a study keeps of a run to view it later: time, reference, joint angles and
    torques, and the controller's per-cycle diagnostics (``diag_<key>``; angles, torques and
    diagnostics as float32: a tenth of a microradian at a joint's range)."""
    arrays = {
        "t": rec.t,
        "q_ref": rec.q_ref.astype(np.float32),
        "q": rec.q.astype(np.float32),
        "tau": rec.tau.astype(np.float32),
    }
    arrays.update(
        {f"diag_{k}": v.astype(np.float32) for k, v in rec.diagnostics.items()
         if k not in rec.diagnostics_every}  # the per-cycle ones (not the sparse fuzzy/...)
    )  # fmt: skip
    return arrays


def save_trace(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    """A run's trace, ``np.savez_compressed`` of ``arrays``, written atomically."""
    replace_atomically(path, lambda fh: np.savez_compressed(fh, **arrays))  # type: ignore[arg-type]


def as_stored(value: Any) -> Any:
    """``value`` as it reads back from a run record (NaN as None, infinities kept)."""
    return json.loads(to_json(value, keep_infinity=True))


def _trace_digest(path: Path) -> dict[str, Any] | None:
    """What ties a row to its trace: the file's size and SHA-256 (None: no trace)."""
    digest = hashlib.sha256()
    try:
        with open(path, "rb") as fh:
            size = os.fstat(fh.fileno()).st_size
            for block in iter(lambda: fh.read(1 << 20), b""):
                digest.update(block)
    except FileNotFoundError:
        return None
    return {"size": size, "sha256": digest.hexdigest()}


def store_row(
    runs: Path, run_id: str, spec: Mapping[str, Any], row: Mapping[str, Any]
) -> dict[str, Any]:
    """Record a finished run: ``runs/<run_id>.json`` holds its row, ``spec`` (what it ran)
    and the size and SHA-256 of its trace ``runs/<run_id>.npz`` as it is now (None if there
    is none). Returns the row as stored, which is what a later invocation reuses."""
    record = {
        "run_id": run_id,
        "spec": spec,
        "trace": _trace_digest(runs / f"{run_id}.npz"),
        "source_commit": source_commit(),  # for the reader: not compared (code_identity is)
        "row": row,
    }
    text = write_json(runs / f"{run_id}.json", record, indent=1, keep_infinity=True)
    stored: dict[str, Any] = json.loads(text)["row"]
    return stored


def stored_row(runs: Path, run_id: str, spec: Mapping[str, Any]) -> dict[str, Any] | None:
    """The row recorded in ``runs/<run_id>.json`` if it was recorded for this very ``spec``
    and next to the trace ``runs/<run_id>.npz`` holds now (None if there is none, it is
    unreadable, it ran something else, it had no trace, or the trace is not the same)."""
    try:
        record = json.loads((runs / f"{run_id}.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or record.get("run_id") != run_id:
        return None
    row = record.get("row")
    if record.get("spec") != as_stored(spec) or not isinstance(row, dict):
        return None
    trace = record.get("trace")
    if trace is None or trace != _trace_digest(runs / f"{run_id}.npz"):
        return None
    return row


def forget_run(runs: Path, run_id: str) -> None:
    """Delete a run's row and trace before it runs again: until it finishes, no row of it is
    there to be paired with the new trace (or the old trace with the new row)."""
    for suffix in (".json", ".npz"):
        with contextlib.suppress(FileNotFoundError):
            (runs / f"{run_id}{suffix}").unlink()
