"""The emulator's truth record: the true joint states a lockstep run keeps off the bus.

In lockstep the host can ask the emulator (``SimStepFlag.TRUTH_OFF_BUS``) to write each
step's ``Sim_AxisN_Truth`` frames to a file instead of sending them: two of the eight frames
of a cycle that a real bus would never carry. The record is the frames themselves, one per
line, ``time_us,arbitration_id (hex),data (hex)``, written by ``canarm-drive
--truth-record PATH``; the host decodes them with the same codec as frames off the bus, so a
run's trace is the same, byte for byte, whichever way its truth travelled.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from pathlib import Path

from dbc import Codec, CodecError, Frame, SimAxisTruth
from host.run.loop import RunRecord

__all__ = ["fill_truth", "read_truth_record"]


def read_truth_record(path: Path) -> list[tuple[int, Frame]]:
    """(time_us, frame) of every complete line; a torn last line (a killed emulator) is
    skipped. A missing file reads as empty."""
    try:
        text = path.read_text(encoding="ascii", errors="replace")
    except OSError:
        return []
    out = []
    for line in text.splitlines():
        parts = line.split(",")
        if len(parts) != 3:
            continue
        try:
            t_us, ident, data = int(parts[0]), int(parts[1], 16), bytes.fromhex(parts[2])
        except ValueError:
            continue
        out.append((t_us, Frame(ident, data, is_extended=True, is_remote=False, dlc=len(data))))
    return out


def fill_truth(
    rec: RunRecord,
    record: Iterable[tuple[int, Frame]],
    node_ids: Sequence[int],
    period_us: int,
    codec: Codec | None = None,
) -> int:
    """Put the recorded truth into the cycles that have none (NaN), in place.

    Cycle k of a lockstep run holds the state at k periods of simulated time. Returns how
    many cycles are still without truth for some joint (0 when the record was complete).
    """
    codec = codec or Codec()
    joint = {node: j for j, node in enumerate(node_ids)}
    for t_us, frame in record:
        if t_us % period_us:
            continue
        k = t_us // period_us
        if not 0 <= k < rec.cycles:
            continue
        try:
            msg = codec.decode(frame)
        except CodecError:
            continue
        if not isinstance(msg, SimAxisTruth) or msg.node_id not in joint:
            continue
        j = joint[msg.node_id]
        if math.isnan(rec.q[k, j]):
            rec.q[k, j] = msg.joint_position_rad
            rec.dq[k, j] = msg.joint_velocity_rad_s
    missing = 0
    for k in range(rec.cycles):
        if math.isnan(rec.q[k, 0]) or math.isnan(rec.q[k, 1]):
            missing += 1
    return missing
